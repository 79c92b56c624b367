//! Recording an expert episode to disk and reading it back.

mod common;

use std::collections::BTreeMap;
use std::path::Path;

use common::{expert_actions, handle_position, scene};
use nalgebra::{Point3, Vector3};
use nrvlm_sim::camera::{Camera, Intrinsics};
use nrvlm_sim::episode::{
    read_depth_png, read_episode, write_episode, ActionRecord, CameraRecord, EpisodeIoError, EpisodeMeta,
    ImageRecord, LowDimRecord, Pose, StepRecord, Versions, FORMAT,
};
use nrvlm_sim::keyframes::{keypoint_discovery, steps};
use nrvlm_sim::motion::{keyframe_inputs, Executor, Run};
use nrvlm_sim::panda::FINGER_TRAVEL;
use nrvlm_sim::render::{render, Appearance, Light};

/// Runs the drawer expert, renders the front camera at every keyframe, writes the episode.
fn record(root: &Path) -> std::path::PathBuf {
    let (mut w, robot, cabinet) = scene();
    let handle = handle_position(&w, &cabinet.drawers[2]);
    let executor = Executor::default();
    let mut run = Run::start(&w, &robot, FINGER_TRAVEL);
    let actions = expert_actions(handle);
    for a in &actions {
        executor.execute(&mut w, &robot, &mut run, a).unwrap();
    }
    let keyframes = keypoint_discovery(&keyframe_inputs(&run.frames));
    let camera = Camera::look_at(
        "front",
        Intrinsics::from_fov(64, 64, 50f64.to_radians()),
        Point3::new(-0.2, 0.9, 1.0),
        Point3::new(0.6, 0.0, 0.3),
        Vector3::z(),
    );
    // Images are rendered from the final state here (the scene is not replayed per
    // frame in this test); the format does not care.
    let images: Vec<_> = keyframes
        .iter()
        .map(|&k| (k, render(&w, &camera, &Appearance::default(), &Light::default())))
        .collect();
    let dt = f64::from(w.integration_parameters.dt) * executor.steps_per_tick as f64;
    // Steps come from the keyframes; pairing them with actions and semantics is the
    // task layer's job, so this test fills them approximately.
    let step_records = steps(&keyframes)
        .into_iter()
        .enumerate()
        .map(|(i, range)| {
            let a = &actions[i.min(actions.len() - 1)];
            StepRecord {
                index: i as u32,
                start_frame: *range.start(),
                keyframe: *range.end(),
                action: ActionRecord {
                    pose: Pose::from(&a.pose),
                    gripper_open: a.gripper_open,
                    ignore_collisions: a.ignore_collisions,
                },
                verb: "pull".into(),
                object: "drawer".into(),
                part: "top handle".into(),
                contact_point: Some([handle.x, handle.y, handle.z]),
            }
        })
        .collect();
    let meta = EpisodeMeta {
        format: FORMAT.into(),
        task: "open_drawer".into(),
        variation: 2,
        split: "train".into(),
        index: 3,
        seed: 0,
        description: "open the top drawer".into(),
        control_dt: dt,
        frames: run.frames.len(),
        keyframes: keyframes.clone(),
        cameras: vec![CameraRecord::from(&camera)],
        steps: step_records,
        success: cabinet.drawers[2].opening(&w) > 0.15,
        failure: None,
        versions: Versions::default(),
    };
    let low_dim: Vec<LowDimRecord> = run
        .frames
        .iter()
        .map(|f| LowDimRecord {
            time: f.time,
            joint_positions: f.joint_positions.into(),
            joint_velocities: f.joint_velocities.into(),
            gripper_pose: Pose::from(&f.tcp),
            gripper_open: f.gripper_open,
        })
        .collect();
    let records: Vec<ImageRecord> = images
        .iter()
        .map(|(k, img)| ImageRecord {
            camera: "front",
            frame: *k,
            images: img,
        })
        .collect();
    write_episode(root, &meta, &low_dim, &records).unwrap()
}

fn all_files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let p = entry.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(
                    p.strip_prefix(dir).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                );
            }
        }
    }
    out
}

#[test]
fn an_episode_round_trips_with_the_rlbench_layout() {
    let root = tempfile::TempDir::new().unwrap();
    let dir = record(root.path());
    assert!(dir.ends_with("open_drawer/variation2/train/episode0003"));
    let (meta, low_dim) = read_episode(&dir).unwrap();
    assert!(meta.success);
    assert_eq!(low_dim.len(), meta.frames);
    assert_eq!(meta.steps.len(), meta.keyframes.len());
    let files = all_files(&dir);
    for k in &meta.keyframes {
        for kind in ["rgb", "depth", "mask"] {
            assert!(
                files.contains_key(&format!("front_{kind}/{k:04}.png")),
                "missing {kind} {k}"
            );
        }
    }
    // Depth comes back in metres to the millimetre.
    let depth = read_depth_png(&dir.join(format!("front_depth/{:04}.png", meta.keyframes[0]))).unwrap();
    assert_eq!((depth.width, depth.height), (64, 64));
    assert!(depth.data.iter().any(|&d| d > 0.3 && d < 3.0));
    // No temporary folder is left beside the episode.
    let siblings: Vec<_> = std::fs::read_dir(dir.parent().unwrap()).unwrap().collect();
    assert_eq!(siblings.len(), 1);
}

#[test]
fn the_same_episode_gives_the_same_bytes() {
    let (a, b) = (
        tempfile::TempDir::new().unwrap(),
        tempfile::TempDir::new().unwrap(),
    );
    assert_eq!(all_files(&record(a.path())), all_files(&record(b.path())));
}

#[test]
fn corrupt_episodes_are_clear_errors() {
    let root = tempfile::TempDir::new().unwrap();
    let dir = record(root.path());
    std::fs::write(dir.join("low_dim.jsonl"), "{\"time\": 0.0}\n").unwrap();
    match read_episode(&dir) {
        Err(EpisodeIoError::Parse { path, line, .. }) => {
            assert!(path.ends_with("low_dim.jsonl") && line == 1);
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
    std::fs::write(dir.join("episode.json"), "{ not json").unwrap();
    let err = read_episode(&dir).unwrap_err().to_string();
    assert!(err.contains("episode.json:1:"), "{err}");
    std::fs::remove_file(dir.join("episode.json")).unwrap();
    assert!(matches!(read_episode(&dir), Err(EpisodeIoError::Io { .. })));
}
