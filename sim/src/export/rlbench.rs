//! The RLBench writer: the folders `rlbench.utils.get_stored_demos` (and PerAct's fork of
//! it) reads.
//!
//! `<out>/<split>/<task>/variation<v>/episodes/episode<n>/` (episodes renumbered from 0 in
//! id order; `<out>/episodes.json` maps each back to its nrvlm id) with
//! - `low_dim_obs.pkl`: an `rlbench.demo.Demo` of one `rlbench.backend.observation.Observation`
//!   per frame: `joint_positions`, `joint_velocities`, `gripper_open` (1.0 / 0.0),
//!   `gripper_pose` (position, quaternion xyzw), `gripper_matrix`, `gripper_joint_positions`
//!   (not simulated per finger: the commanded opening, 0.04 m a finger open, 0 closed),
//!   `ignore_collisions` (of the step under way), image fields None as RLBench saves them,
//!   forces and task state None (not recorded), and `misc` with every camera's
//!   `<cam>_camera_extrinsics` (camera-to-world, OpenCV axes; the wrist camera's at that
//!   frame), `<cam>_camera_intrinsics`, `<cam>_camera_near` / `_far`;
//! - `variation_descriptions.pkl` (the goal descriptions), `variation_number.pkl`;
//! - `<cam>_rgb/<i>.png`, `<cam>_depth/<i>.png` (depth normalised between near and far,
//!   RGB-coded with `DEPTH_SCALE` = 2^24 - 1 as RLBench's `float_array_to_rgb_image`; a
//!   pixel that hit nothing reads far), `<cam>_mask/<i>.png` (label `l` as the RGB-coded
//!   handle `R + 256 G + 65536 B`; `episode.json`'s `parts[l - 1]` names it);
//! - `step_instructions.json`: each step's frames and instruction (nrvlm's own addition).

use std::path::Path;

use nalgebra::Isometry3;
use serde_json::json;

use super::pickle::{dumps, matrix, vector, Py};
use super::{read_bytes, write_file, ExportEpisode, Result};
use crate::camera::Image;
use crate::episode::{image_path, read_depth_png, read_mask_png, write_rgb_png, Pose};

/// RLBench's `DEPTH_SCALE` in the PerAct-era datasets (24-bit RGB-coded depth).
pub const DEPTH_SCALE: f64 = 16_777_215.0;
/// The near and far planes the depth is normalised between (m).
pub const NEAR: f64 = 0.01;
pub const FAR: f64 = 10.0;
/// Each Panda finger's travel when open (m).
const FINGER_OPEN: f64 = 0.04;

fn homogeneous(pose: &Pose) -> [[f64; 4]; 4] {
    let iso: Isometry3<f64> = pose.into();
    let m = iso.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

fn pose_vector(pose: &Pose) -> Vec<f64> {
    pose.position.iter().chain(&pose.quaternion).copied().collect()
}

/// Depth in metres (0: nothing hit) as RLBench's RGB-coded normalised depth.
pub fn depth_to_rgb(depth: &Image<f32>) -> Image<[u8; 3]> {
    let data = depth
        .data
        .iter()
        .map(|&d| {
            let d = if d <= 0.0 { FAR } else { f64::from(d) };
            let v = ((d - NEAR) / (FAR - NEAR)).clamp(0.0, 1.0);
            let p = (v * DEPTH_SCALE + 0.5).floor() as u32;
            [(p >> 16) as u8, (p >> 8) as u8, p as u8]
        })
        .collect();
    Image {
        width: depth.width,
        height: depth.height,
        data,
    }
}

/// Part labels as RLBench's RGB-coded handles.
pub fn mask_to_rgb(mask: &Image<u16>) -> Image<[u8; 3]> {
    let data = mask.data.iter().map(|&l| [l as u8, (l >> 8) as u8, 0]).collect();
    Image {
        width: mask.width,
        height: mask.height,
        data,
    }
}

/// One frame's `Observation`.
fn observation(ep: &ExportEpisode, frame: usize) -> Py {
    let m = &ep.episode.meta;
    let r = &ep.low_dim[frame];
    let step = &m.steps[ep.step_of_frame(frame)];
    let opened = if r.gripper_open { 1.0 } else { 0.0 };
    let mut misc = Vec::new();
    for cam in &m.cameras {
        let pose = if cam.mount.as_deref() == Some("gripper") {
            let world: Isometry3<f64> = (&r.gripper_pose).into();
            let local: Isometry3<f64> = (&cam.pose).into();
            Pose::from(&(world * local))
        } else {
            cam.pose
        };
        let k = cam.intrinsics;
        misc.push((
            format!("{}_camera_extrinsics", cam.name),
            matrix(&homogeneous(&pose)),
        ));
        misc.push((
            format!("{}_camera_intrinsics", cam.name),
            matrix(&[[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]]),
        ));
        misc.push((format!("{}_camera_near", cam.name), Py::Float(NEAR)));
        misc.push((format!("{}_camera_far", cam.name), Py::Float(FAR)));
    }
    let mut state: Vec<(String, Py)> = Vec::new();
    for cam in ["left_shoulder", "right_shoulder", "overhead", "wrist", "front"] {
        for kind in ["rgb", "depth", "point_cloud", "mask"] {
            state.push((format!("{cam}_{kind}"), Py::None));
        }
    }
    state.extend([
        ("joint_velocities".to_string(), vector(&r.joint_velocities)),
        ("joint_positions".to_string(), vector(&r.joint_positions)),
        ("joint_forces".to_string(), Py::None),
        ("gripper_open".to_string(), Py::Float(opened)),
        ("gripper_pose".to_string(), vector(&pose_vector(&r.gripper_pose))),
        (
            "gripper_matrix".to_string(),
            matrix(&homogeneous(&r.gripper_pose)),
        ),
        (
            "gripper_joint_positions".to_string(),
            vector(&[FINGER_OPEN * opened, FINGER_OPEN * opened]),
        ),
        ("gripper_touch_forces".to_string(), Py::None),
        ("task_low_dim_state".to_string(), Py::None),
        (
            "ignore_collisions".to_string(),
            Py::Float(if step.action.ignore_collisions { 1.0 } else { 0.0 }),
        ),
        ("misc".to_string(), Py::Dict(misc)),
    ]);
    Py::Object {
        module: "rlbench.backend.observation".into(),
        name: "Observation".into(),
        state,
    }
}

fn write_episode(ep: &ExportEpisode, cameras: &[String], dir: &Path) -> Result<()> {
    let m = &ep.episode.meta;
    for cam in cameras {
        for kind in ["rgb", "depth", "mask"] {
            let folder = dir.join(format!("{cam}_{kind}"));
            std::fs::create_dir_all(&folder).map_err(nrvlm_core::error::io(&folder))?;
        }
        for f in 0..m.frames {
            let src = |kind: &str| image_path(&ep.episode.dir, cam, kind, f);
            let dst = |kind: &str| dir.join(format!("{cam}_{kind}")).join(format!("{f}.png"));
            write_file(&dst("rgb"), &read_bytes(&src("rgb"))?)?;
            let depth = depth_to_rgb(&read_depth_png(&src("depth"))?);
            write_rgb_png(&dst("depth"), &depth)?;
            let mask = mask_to_rgb(&read_mask_png(&src("mask"))?);
            write_rgb_png(&dst("mask"), &mask)?;
        }
    }
    let demo = Py::Object {
        module: "rlbench.demo".into(),
        name: "Demo".into(),
        state: vec![
            (
                "_observations".into(),
                Py::List((0..m.frames).map(|f| observation(ep, f)).collect()),
            ),
            ("random_seed".into(), Py::None),
            ("num_reset_attempts".into(), Py::None),
            ("variation_number".into(), Py::Int(m.variation as i64)),
        ],
    };
    write_file(&dir.join("low_dim_obs.pkl"), &dumps(&demo))?;
    let descriptions = Py::List(m.descriptions.iter().map(|d| Py::Str(d.clone())).collect());
    write_file(&dir.join("variation_descriptions.pkl"), &dumps(&descriptions))?;
    write_file(
        &dir.join("variation_number.pkl"),
        &dumps(&Py::Int(m.variation as i64)),
    )?;
    let steps: Vec<_> = m
        .steps
        .iter()
        .zip(&ep.step_texts)
        .map(|(s, text)| json!({"step": s.index, "start_frame": s.start_frame, "keyframe": s.keyframe, "text": text}))
        .collect();
    let doc = json!({"episode": ep.episode.id, "steps": steps});
    write_file(
        &dir.join("step_instructions.json"),
        nrvlm_core::cli::json_pretty(&doc).as_bytes(),
    )
}

/// Writes the RLBench folders of `episodes` into `root`.
pub fn write(
    episodes: &[ExportEpisode],
    cameras: &[String],
    root: &Path,
    tick: &(dyn Fn() + Sync),
) -> Result<()> {
    use rayon::prelude::*;
    // Renumber within each (split, task, variation), in id order.
    let mut next: std::collections::BTreeMap<(String, String, usize), usize> = Default::default();
    let places: Vec<String> = episodes
        .iter()
        .map(|ep| {
            let m = &ep.episode.meta;
            let n = next
                .entry((m.split.clone(), m.task.clone(), m.variation))
                .or_insert(0);
            let place = format!(
                "{}/{}/variation{}/episodes/episode{n}",
                m.split, m.task, m.variation
            );
            *n += 1;
            place
        })
        .collect();
    episodes
        .par_iter()
        .zip(&places)
        .try_for_each(|(ep, place)| -> Result<()> {
            write_episode(ep, cameras, &root.join(place))?;
            tracing::debug!(episode = %ep.episode.id, to = %place, "exported");
            tick();
            Ok(())
        })?;
    let map: Vec<_> = episodes
        .iter()
        .zip(&places)
        .map(|(ep, place)| json!({"episode": ep.episode.id, "path": place}))
        .collect();
    let doc = json!({"format": "nrvlm-rlbench-export/1", "depth_scale": DEPTH_SCALE, "near": NEAR, "far": FAR, "episodes": map});
    write_file(
        &root.join("episodes.json"),
        nrvlm_core::cli::json_pretty(&doc).as_bytes(),
    )
}
