//! Recorded demos: RLBench's folder layout, byte-identical for the same (task,
//! variation, seed), keyframe steps with actions and semantics, images that decode to
//! the right depth and labels, a replay that succeeds, and clear errors for corrupt
//! episode folders.

mod common;

use std::path::Path;

use common::all_files;
use nrvlm_sim::dataset::reader::{recorded_views, RecordedEpisode};
use nrvlm_sim::episode::{read_episode, EpisodeIoError};
use nrvlm_sim::record::{record_demo, replay, Destination, RecordMode};
use nrvlm_sim::scene::{CAMERAS, IMAGE_SIZE};

fn record(root: &Path, task: &str, variation: usize, seed: u64) -> std::path::PathBuf {
    let dest = Destination {
        root: root.to_path_buf(),
        split: "train".into(),
        index: 3,
    };
    record_demo(task, variation, seed, RecordMode::Keyframes, &dest)
        .unwrap()
        .dir
}

#[test]
fn a_demo_is_laid_out_like_rlbench_with_keyframe_steps() {
    let root = tempfile::TempDir::new().unwrap();
    let dir = record(root.path(), "open_drawer", 2, 4);
    assert!(dir.ends_with("open_drawer/variation2/train/episode0003"));
    let (meta, low_dim) = read_episode(&dir).unwrap();
    assert!(meta.success, "{:?}", meta.failure);
    assert_eq!(meta.description, "open the top drawer");
    assert_eq!(low_dim.len(), meta.frames);
    assert_eq!(meta.steps.len(), meta.keyframes.len());
    assert_eq!(*meta.keyframes.last().unwrap(), meta.frames - 1);
    // Steps tile the demo from frame 0, each ending at its keyframe with that frame's pose.
    let mut start = 0;
    for (step, &k) in meta.steps.iter().zip(&meta.keyframes) {
        assert_eq!((step.start_frame, step.keyframe), (start, k));
        assert_eq!(step.action.pose, low_dim[k].gripper_pose);
        assert_eq!(step.action.gripper_open, low_dim[k].gripper_open);
        start = k;
    }
    // The gripper closing on the handle is a keyframe, and its step is the grasp.
    let closed = low_dim.iter().position(|r| !r.gripper_open).unwrap();
    let grasp = meta
        .steps
        .iter()
        .find(|s| s.keyframe == closed)
        .expect("closing is a keyframe");
    assert_eq!((grasp.verb.as_str(), grasp.part.as_str()), ("grasp", "handle"));
    assert!(grasp.contact_point.is_some());
    assert!(meta.steps.iter().any(|s| s.verb == "pull"));
    // Images: four cameras at frame 0 and at every keyframe, the front one at 10 Hz.
    let files = all_files(&dir);
    for cam in CAMERAS {
        for &k in std::iter::once(&0).chain(&meta.keyframes) {
            for kind in ["rgb", "depth", "mask"] {
                assert!(
                    files.contains_key(&format!("{cam}_{kind}/{k:04}.png")),
                    "missing {cam} {kind} {k}"
                );
            }
        }
    }
    let front = &meta.image_frames["front"];
    assert!((0..meta.frames).step_by(2).all(|f| front.contains(&f)));
    assert_eq!(meta.cameras.len(), 4);
    assert_eq!(meta.cameras[3].mount.as_deref(), Some("gripper"));
    // No temporary folder is left beside the episode.
    assert_eq!(std::fs::read_dir(dir.parent().unwrap()).unwrap().count(), 1);
}

#[test]
fn recorded_images_decode_to_depth_and_labels_that_fuse_into_the_scene() {
    let root = tempfile::TempDir::new().unwrap();
    let dir = record(root.path(), "push_button", 4, 2);
    let ep = RecordedEpisode::read(&dir).unwrap();
    let meta = &ep.meta;
    // The fixed cameras at frame 0, through the dataset reader.
    let recorded = recorded_views(&ep, 0, None, true).unwrap();
    assert_eq!(recorded.cameras.len(), 3);
    for (depth, mask) in recorded.depth.iter().zip(&recorded.labels) {
        assert_eq!((depth.width, depth.height), (IMAGE_SIZE, IMAGE_SIZE));
        assert!(depth.data.iter().any(|&d| d > 0.3 && d < 3.0));
        assert!(mask.data.iter().all(|&l| usize::from(l) <= meta.parts.len()));
    }
    // The button's cap is seen by some camera and labelled.
    let cap = meta
        .parts
        .iter()
        .position(|p| p.object.ends_with(" button") && p.part == "cap")
        .unwrap() as u16
        + 1;
    assert!(recorded.labels.iter().any(|l| l.data.contains(&cap)));
    let cloud = recorded.fuse();
    assert!(cloud.len() > 10_000);
    // Table points lie on z = 0 (to the millimetre of the depth PNGs).
    let table = meta.parts.iter().position(|p| p.object == "table").unwrap() as u16 + 1;
    let on_table: Vec<f32> = cloud
        .points
        .iter()
        .zip(&cloud.labels)
        .filter(|(_, &l)| l == table)
        .map(|(p, _)| p[2])
        .collect();
    assert!(on_table.len() > 1000);
    assert!(on_table.iter().all(|z| z.abs() < 0.01), "table points off z = 0");
}

#[test]
fn the_same_demo_gives_the_same_bytes_and_another_seed_does_not() {
    let (a, b, c) = (
        tempfile::TempDir::new().unwrap(),
        tempfile::TempDir::new().unwrap(),
        tempfile::TempDir::new().unwrap(),
    );
    let first = all_files(&record(a.path(), "turn_tap", 1, 9));
    assert_eq!(first, all_files(&record(b.path(), "turn_tap", 1, 9)));
    assert_ne!(first, all_files(&record(c.path(), "turn_tap", 1, 10)));
}

#[test]
fn replaying_the_keyframe_actions_succeeds_like_the_recording() {
    let root = tempfile::TempDir::new().unwrap();
    for (task, v, seed) in [
        ("open_drawer", 0, 1),
        ("close_drawer", 1, 2),
        ("close_box", 0, 3),
        ("turn_tap", 0, 4),
        ("push_button", 0, 5),
    ] {
        let dir = record(root.path(), task, v, seed);
        let report = replay(&dir).unwrap();
        assert!(report.success && report.recorded_success, "{task}: {report:?}");
        assert!(report.matches_recording, "{task}: {report:?}");
    }
}

#[test]
fn corrupt_episodes_are_clear_errors() {
    let root = tempfile::TempDir::new().unwrap();
    let dir = record(root.path(), "close_drawer", 0, 1);
    std::fs::write(dir.join("low_dim.jsonl"), "{\"time\": 0.0}\n").unwrap();
    match read_episode(&dir) {
        Err(EpisodeIoError::Parse { path, line, .. }) => {
            assert!(path.ends_with("low_dim.jsonl") && line == 1)
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
    std::fs::write(dir.join("episode.json"), "{ not json").unwrap();
    let err = read_episode(&dir).unwrap_err().to_string();
    assert!(err.contains("episode.json:1:"), "{err}");
    std::fs::remove_file(dir.join("episode.json")).unwrap();
    assert!(matches!(read_episode(&dir), Err(EpisodeIoError::Io { .. })));
    assert!(replay(&dir).is_err());
}
