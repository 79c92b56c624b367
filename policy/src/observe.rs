//! Observations: the four cameras' depth fused into one point cloud (table top dropped,
//! a seeded subset of the configured size) plus the agent state. The same code reads a
//! recorded episode's PNGs (training, offline accuracy) and renders a live scene
//! (rollouts); live depth is rounded to the millimetre as the PNGs store it.

use nalgebra::Isometry3;
use nrvlm_core::Rng;
use nrvlm_sim::camera::{fuse_point_cloud, PointCloud, View};
use nrvlm_sim::dataset::reader::{recorded_views, RecordedEpisode};
use nrvlm_sim::episode::{read_episode, LowDimRecord};
use nrvlm_sim::scene::{Scene, TABLETOP_BOUNDS};

use crate::error::{PolicyError, Result};

/// Points `[x, y, z, r, g, b]` (colour in -0.5..0.5) and the 4-d agent state
/// `[gripper open, x, y, z]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    pub cloud: Vec<[f32; 6]>,
    pub state: [f32; 4],
}

/// The index of the cloud point nearest to `p` (rows `[x, y, z, ..]`).
pub fn nearest_point<const N: usize>(cloud: &[[f32; N]], p: &[f32; 3]) -> usize {
    let mut best = (0, f32::INFINITY);
    for (i, q) in cloud.iter().enumerate() {
        let d = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2);
        if d < best.1 {
            best = (i, d);
        }
    }
    best.0
}

/// Keeps points above `min_height` and draws `n` of them from `seed` (without
/// replacement when there are enough, else with).
pub fn sample_cloud(cloud: &PointCloud, min_height: f32, n: usize, seed: u64) -> Result<Vec<[f32; 6]>> {
    let kept: Vec<usize> = (0..cloud.len())
        .filter(|&i| cloud.points[i][2] > min_height)
        .collect();
    if kept.is_empty() {
        return Err(PolicyError::Invalid(
            "the cameras see no point above the table".into(),
        ));
    }
    let chosen: Vec<usize> = Rng::new(seed)
        .sample_indices(kept.len(), n)
        .into_iter()
        .map(|i| kept[i])
        .collect();
    Ok(chosen
        .into_iter()
        .map(|i| {
            let p = cloud.points[i];
            let c = cloud.colors[i];
            let col = |v: u8| f32::from(v) / 255.0 - 0.5;
            [p[0], p[1], p[2], col(c[0]), col(c[1]), col(c[2])]
        })
        .collect())
}

/// The agent state: gripper open (1 or 0), then the gripper's position (metres).
pub fn state(open: bool, tcp: &Isometry3<f64>) -> [f32; 4] {
    let t = tcp.translation.vector;
    [if open { 1.0 } else { 0.0 }, t.x as f32, t.y as f32, t.z as f32]
}

/// Renders the scene's four cameras and fuses them.
pub fn observe_scene(
    scene: &Scene,
    gripper_open: bool,
    points: usize,
    min_height: f32,
    seed: u64,
) -> Result<Observation> {
    let cameras = scene.cameras();
    let mut frames: Vec<_> = cameras.iter().map(|c| scene.render(c)).collect();
    for f in &mut frames {
        for d in &mut f.depth.data {
            *d = (f64::from(*d) * 1000.0).round().clamp(0.0, 65535.0) as f32 / 1000.0;
        }
    }
    let views: Vec<View> = cameras
        .iter()
        .zip(&frames)
        .map(|(camera, f)| View {
            camera,
            depth: &f.depth,
            rgb: &f.rgb,
            labels: &f.labels,
        })
        .collect();
    let cloud = fuse_point_cloud(&views, &TABLETOP_BOUNDS);
    let tcp = scene.robot.tcp(&scene.world);
    Ok(Observation {
        cloud: sample_cloud(&cloud, min_height, points, seed)?,
        state: state(gripper_open, &tcp),
    })
}

/// A recorded episode's per-tick records (`low_dim.jsonl`), the error naming its folder.
pub fn read_low_dim(ep: &RecordedEpisode) -> Result<Vec<LowDimRecord>> {
    let (_, low_dim) = read_episode(&ep.dir).map_err(|err| PolicyError::File {
        path: ep.dir.clone(),
        message: err.to_string(),
    })?;
    Ok(low_dim)
}

/// The record of tick `frame`, the error naming the episode's `low_dim.jsonl`.
pub fn low_dim_at<'a>(
    ep: &RecordedEpisode,
    low_dim: &'a [LowDimRecord],
    frame: usize,
) -> Result<&'a LowDimRecord> {
    low_dim.get(frame).ok_or_else(|| PolicyError::File {
        path: ep.dir.join("low_dim.jsonl"),
        message: format!("no line for frame {frame}"),
    })
}

/// The fused cloud recorded at `frame` of an episode (part labels read when `labels`)
/// and the agent state there (the four cameras must have images at `frame`: frame 0 and
/// every keyframe do).
pub fn recorded_cloud(
    ep: &RecordedEpisode,
    low_dim: &[LowDimRecord],
    frame: usize,
    labels: bool,
) -> Result<(PointCloud, [f32; 4])> {
    let rec = low_dim_at(ep, low_dim, frame)?;
    let gripper: Isometry3<f64> = (&rec.gripper_pose).into();
    let cloud = recorded_views(ep, frame, Some(&gripper), labels)?.fuse();
    Ok((cloud, state(rec.gripper_open, &gripper)))
}

/// The observation recorded at `frame` of an episode: [`recorded_cloud`], sampled.
pub fn observe_recorded(
    ep: &RecordedEpisode,
    low_dim: &[LowDimRecord],
    frame: usize,
    points: usize,
    min_height: f32,
    seed: u64,
) -> Result<Observation> {
    let (cloud, state) = recorded_cloud(ep, low_dim, frame, false)?;
    Ok(Observation {
        cloud: sample_cloud(&cloud, min_height, points, seed)?,
        state,
    })
}
