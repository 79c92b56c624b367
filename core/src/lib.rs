//! nrvlm-core: the plumbing every nrvlm crate shares, with no domain in it and no
//! candle. Each module is the one place its tool lives:
//!
//! - [`records`]: the instruction-record JSONL schema, its reader and writer;
//! - [`rng`]: SplitMix64, FNV-1a and seed derivation (every random choice of the
//!   toolkit flows from an explicit seed through it);
//! - [`fs`]: atomic file writes (a temporary sibling, then a rename);
//! - [`cli`]: what every binary does the same way: one-line errors and exit codes,
//!   `--format text|json`, JSON printing, progress bars;
//! - [`table`]: aligned plain-text tables for human output;
//! - [`provenance`]: what produced a report (tool, version, commit, command line);
//! - [`alloc`]: the allocator option every binary sets at start;
//! - [`time`]: milliseconds since an instant, for phase timers and benches;
//! - `testing` (feature `testing`): proptest strategies the readers' property tests share.

pub mod alloc;
pub mod cli;
pub mod error;
pub mod fs;
pub mod log;
pub mod provenance;
pub mod records;
pub mod rng;
pub mod table;
#[cfg(any(test, feature = "testing"))]
pub mod testing;
pub mod time;

pub use error::CoreError;
pub use provenance::Provenance;
pub use records::InstructionRecord;
pub use rng::Rng;
pub use table::Table;
