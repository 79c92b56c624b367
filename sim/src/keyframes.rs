//! Keyframes as PerAct's `keypoint_discovery` finds them in RLBench demos.
//!
//! A frame `i > 0` is a keyframe when the gripper's open state changes at `i`, when
//! `i` is the last frame, or when the arm is *stopped* at `i`: every joint velocity
//! within 0.1, a stop buffer at or below zero, `i` not the second-to-last frame, and
//! the gripper state equal at `i-2`, `i-1`, `i` and `i+1` (for `i < n - 2`; like the
//! Python original, `i-1` and `i-2` wrap around to the end of the demo for the first
//! two frames). After each frame the buffer becomes 4 if stopped, else decreases by
//! one, so stops are at least five frames apart. Finally, if the last two keyframes
//! are adjacent frames, the second-to-last is dropped.

/// PerAct's velocity threshold for "stopped" (rad/s, every joint).
pub const STOPPING_DELTA: f64 = 0.1;
/// Frames a stop blocks the next one for.
const STOP_BUFFER: i32 = 4;
/// RLBench's `gripper_open`: the fingers are more than 90% open.
pub const OPEN_FRACTION: f64 = 0.9;

/// What keyframe discovery reads from one recorded frame.
#[derive(Clone, Debug, PartialEq)]
pub struct KeyframeInput {
    pub gripper_open: bool,
    pub joint_velocities: Vec<f64>,
}

/// RLBench's binary `gripper_open` from the finger opening as a fraction of its maximum.
pub fn gripper_open_from_fraction(fraction: f64) -> bool {
    fraction > OPEN_FRACTION
}

/// Python-style index `i - back` (negative indices count from the end).
fn wrapped(n: usize, i: usize, back: usize) -> usize {
    (i + n - back % n) % n
}

fn is_stopped(frames: &[KeyframeInput], i: usize, stop_buffer: i32, delta: f64) -> bool {
    let n = frames.len();
    let second_to_last = i + 2 == n;
    let open = |k: usize| frames[k].gripper_open;
    let gripper_unchanged = i + 2 < n
        && open(i) == open(i + 1)
        && open(i) == open(wrapped(n, i, 1))
        && open(wrapped(n, i, 2)) == open(wrapped(n, i, 1));
    // numpy `allclose(v, 0, atol=delta)`: |v| <= delta for every joint (NaN fails).
    let small_velocity = frames[i].joint_velocities.iter().all(|v| v.abs() <= delta);
    stop_buffer <= 0 && small_velocity && !second_to_last && gripper_unchanged
}

/// Keyframe indices of a demo (PerAct `keypoint_discovery` with `stopping_delta` 0.1).
pub fn keypoint_discovery(frames: &[KeyframeInput]) -> Vec<usize> {
    keypoint_discovery_with_delta(frames, STOPPING_DELTA)
}

/// [`keypoint_discovery`] with another velocity threshold.
pub fn keypoint_discovery_with_delta(frames: &[KeyframeInput], delta: f64) -> Vec<usize> {
    let mut keyframes = Vec::new();
    let Some(first) = frames.first() else {
        return keyframes;
    };
    let mut prev_open = first.gripper_open;
    let mut stop_buffer = 0;
    for (i, frame) in frames.iter().enumerate() {
        let stopped = is_stopped(frames, i, stop_buffer, delta);
        stop_buffer = if stopped { STOP_BUFFER } else { stop_buffer - 1 };
        let last = i + 1 == frames.len();
        if i != 0 && (frame.gripper_open != prev_open || last || stopped) {
            keyframes.push(i);
        }
        prev_open = frame.gripper_open;
    }
    if keyframes.len() > 1 && keyframes[keyframes.len() - 1] - 1 == keyframes[keyframes.len() - 2] {
        keyframes.remove(keyframes.len() - 2);
    }
    keyframes
}

/// The steps of a demo: frame ranges `[start, keyframe]` between consecutive keyframes
/// (the first starts at frame 0).
pub fn steps(keyframes: &[usize]) -> Vec<std::ops::RangeInclusive<usize>> {
    let mut start = 0;
    keyframes
        .iter()
        .map(|&k| {
            let r = start..=k;
            start = k;
            r
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A demo from (gripper open, moving) per frame; moving frames have velocity 0.5.
    fn demo(spec: &[(bool, bool)]) -> Vec<KeyframeInput> {
        spec.iter()
            .map(|&(open, moving)| KeyframeInput {
                gripper_open: open,
                joint_velocities: vec![if moving { 0.5 } else { 0.0 }; 7],
            })
            .collect()
    }

    fn moving(open: bool, n: usize) -> Vec<(bool, bool)> {
        vec![(open, true); n]
    }

    fn resting(open: bool, n: usize) -> Vec<(bool, bool)> {
        vec![(open, false); n]
    }

    #[test]
    fn gripper_changes_and_the_last_frame_are_keyframes() {
        // Move with the gripper open, close it at frame 10, move on closed to the end.
        let spec = [moving(true, 10), moving(false, 10)].concat();
        assert_eq!(keypoint_discovery(&demo(&spec)), vec![10, 19]);
    }

    #[test]
    fn a_stop_is_a_keyframe_and_blocks_the_next_four_frames() {
        // Frames 0..9 moving, 10..19 at rest, 20..29 moving.
        let spec = [moving(true, 10), resting(true, 10), moving(true, 10)].concat();
        // Stops at 10 and then (buffer 4 -> 0 after frames 11..14) at 15; the last frame.
        assert_eq!(keypoint_discovery(&demo(&spec)), vec![10, 15, 29]);
    }

    #[test]
    fn second_to_last_adjacent_keyframe_is_dropped() {
        // Gripper changes at the second-to-last frame: keyframes 8 and 9 collapse to 9.
        let spec = [moving(true, 8), moving(false, 2)].concat();
        assert_eq!(keypoint_discovery(&demo(&spec)), vec![9]);
    }

    #[test]
    fn a_gripper_change_suppresses_stops_around_it() {
        // At rest throughout; the gripper closes at frame 6 of 16. Frames 0 and 1 are not
        // stopped: `i-1` / `i-2` wrap to the (closed) end of the demo, as in Python.
        // 2 stops (buffer blocks 3..6); 6 is the gripper change; 7 sees open at i-2;
        // 8 stops, 13 stops, 14 is second to last, 15 is last.
        let spec = [resting(true, 6), resting(false, 10)].concat();
        assert_eq!(keypoint_discovery(&demo(&spec)), vec![2, 6, 8, 13, 15]);
    }

    #[test]
    fn stops_are_at_least_five_frames_apart() {
        // At rest with the gripper open for 8 frames, then closed and moving.
        // 2 stops; 3..6 are blocked by the buffer; 7 sees the closed frame 8 ahead;
        // 8 is the gripper change; 11 is last.
        let spec = [resting(true, 8), moving(false, 4)].concat();
        assert_eq!(keypoint_discovery(&demo(&spec)), vec![2, 8, 11]);
    }

    #[test]
    fn short_and_empty_demos() {
        assert!(keypoint_discovery(&[]).is_empty());
        assert!(keypoint_discovery(&demo(&[(true, false)])).is_empty());
        assert_eq!(
            keypoint_discovery(&demo(&[(true, false), (true, false)])),
            vec![1]
        );
    }

    #[test]
    fn nan_velocities_never_count_as_stopped() {
        let mut d = demo(&resting(true, 12));
        for f in &mut d {
            f.joint_velocities[3] = f64::NAN;
        }
        assert_eq!(keypoint_discovery(&d), vec![11]);
    }

    #[test]
    fn steps_are_slices_between_keyframes() {
        assert_eq!(steps(&[10, 15, 29]), vec![0..=10, 10..=15, 15..=29]);
        assert!((gripper_open_from_fraction(0.95)) && !gripper_open_from_fraction(0.9));
    }
}
