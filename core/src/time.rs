//! Wall-clock timing for phase timers and benches.

use std::time::Instant;

/// Milliseconds since `clock`.
pub fn ms_since(clock: Instant) -> f64 {
    clock.elapsed().as_secs_f64() * 1e3
}
