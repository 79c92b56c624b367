//! Recording expert demos: run the expert, keeping what the renderer reads at every
//! frame; once the run has given its keyframes, render the cameras at the frames the
//! recording keeps, pair every keyframe with its action and semantics, and write the
//! episode.
//!
//! Default recording: all four cameras at frame 0 and at every keyframe, plus the front
//! camera and the task's own view ([`crate::task::Task::view`], when it is another
//! camera) every other control tick (10 Hz video for the captioners); `All` renders
//! every camera at every tick.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nrvlm_core::time::ms_since;

use thiserror::Error;

use crate::camera::Camera;
use crate::episode::{
    write_episode_timed, ActionRecord, CameraRecord, EpisodeIoError, EpisodeMeta, ImageRecord, LowDimRecord,
    Pose, StepRecord, Versions, WriteTimes, FORMAT,
};
use crate::keyframes::steps;
use crate::motion::{Action, Executor, Frame};
use crate::render::{Appearance, Light, RenderPhases, RenderedFrame, Renderer};
use crate::rollout::{execute, execute_expert, LiveEpisode, SpawnError};
use crate::scene::{Scene, CAMERAS};
use crate::task::Waypoint;
use rapier3d::prelude::PhysicsWorld;

/// Which frames get images.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RecordMode {
    /// Four cameras at frame 0 and the keyframes, the front camera at 10 Hz.
    Keyframes,
    /// Every camera at every control tick.
    All,
    /// No images (low-dim only).
    None,
}

/// Control ticks between front-video frames (20 Hz control, 10 Hz video).
pub const VIDEO_EVERY: usize = 2;

#[derive(Debug, Error)]
pub enum RecordError {
    #[error(transparent)]
    Spawn(#[from] SpawnError),
    #[error(transparent)]
    Io(#[from] EpisodeIoError),
}

/// Where the episode goes and under which split and index.
#[derive(Clone, Debug, PartialEq)]
pub struct Destination {
    pub root: PathBuf,
    pub split: String,
    pub index: usize,
}

/// A recorded demo: the metadata written, the episode's folder and where the time went.
#[derive(Clone, Debug)]
pub struct Recorded {
    pub meta: EpisodeMeta,
    pub dir: PathBuf,
    pub phases: RecordPhases,
}

/// Wall time of each part of a recording (ms).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RecordPhases {
    /// The first run of the expert, which finds the keyframes (no images).
    pub keyframe_pass_ms: f64,
    /// Copying what the renderer reads from the scene at every frame.
    pub snapshot_ms: f64,
    /// The renderer's passes over every image of the episode.
    pub render: RenderPhases,
    /// Encoding the images as PNG, and writing the episode's files.
    pub write: WriteTimes,
}

impl RecordPhases {
    /// Adds `other`'s times to these.
    pub fn add(&mut self, other: &RecordPhases) {
        self.keyframe_pass_ms += other.keyframe_pass_ms;
        self.snapshot_ms += other.snapshot_ms;
        self.render.add(&other.render);
        self.write.encode_ms += other.write.encode_ms;
        self.write.write_ms += other.write.write_ms;
    }
}

/// Which cameras to render at `frame`: the video frames show the front camera and the
/// task's own view (`view`, [`crate::task::Task::view`]).
fn cameras_at(mode: RecordMode, frame: usize, keyframes: &[usize], view: &'static str) -> Vec<&'static str> {
    match mode {
        RecordMode::None => Vec::new(),
        RecordMode::All => CAMERAS.to_vec(),
        RecordMode::Keyframes if frame == 0 || keyframes.contains(&frame) => CAMERAS.to_vec(),
        RecordMode::Keyframes if frame.is_multiple_of(VIDEO_EVERY) => {
            if view == CAMERAS[0] {
                vec![view]
            } else {
                vec![CAMERAS[0], view]
            }
        }
        RecordMode::Keyframes => Vec::new(),
    }
}

/// The index of the action being executed at `frame`.
fn action_at(action_ends: &[usize], frame: usize) -> usize {
    action_ends
        .iter()
        .position(|&end| frame <= end)
        .unwrap_or(action_ends.len().saturating_sub(1))
}

/// The steps between keyframes with PerAct's action labels: the gripper pose and
/// open state observed at the keyframe, and the collision flag of the action that
/// led to it (the one running at frame k - 1); semantics from that expert waypoint.
pub fn step_records(
    frames: &[Frame],
    keyframes: &[usize],
    action_ends: &[usize],
    waypoints: &[Waypoint],
) -> Vec<StepRecord> {
    steps(keyframes)
        .into_iter()
        .enumerate()
        .map(|(i, range)| {
            let k = *range.end();
            let w = action_at(action_ends, k.saturating_sub(1)).min(waypoints.len().saturating_sub(1));
            let wp = &waypoints[w];
            StepRecord {
                index: i as u32,
                waypoint: w,
                start_frame: *range.start(),
                keyframe: k,
                action: ActionRecord {
                    pose: Pose::from(&frames[k].tcp),
                    gripper_open: frames[k].gripper_open,
                    ignore_collisions: wp.action.ignore_collisions,
                },
                verb: wp.verb.to_string(),
                object: wp.object.clone(),
                part: wp.part.clone(),
                contact_point: wp.contact_point.map(|p| [p.x, p.y, p.z]),
            }
        })
        .collect()
}

pub fn low_dim_records(frames: &[Frame]) -> Vec<LowDimRecord> {
    frames
        .iter()
        .map(|f| LowDimRecord {
            time: f.time,
            joint_positions: f.joint_positions.into(),
            joint_velocities: f.joint_velocities.into(),
            gripper_pose: Pose::from(&f.tcp),
            gripper_open: f.gripper_open,
        })
        .collect()
}

/// Records the expert demo of (task, variation, seed) under `dest`.
pub fn record_demo(
    task: &str,
    variation: usize,
    seed: u64,
    mode: RecordMode,
    dest: &Destination,
) -> Result<Recorded, RecordError> {
    let executor = Executor::default();
    let mut phases = RecordPhases::default();
    let clock = Instant::now();
    let mut episode = LiveEpisode::spawn(task, variation, seed)?;
    let view = crate::tasks::by_name(task).map_or(CAMERAS[0], |t| t.view());
    let cameras0 = episode.scene.cameras();
    let wrist_offset = {
        let tcp = episode.scene.robot.tcp(&episode.scene.world);
        tcp.inverse() * cameras0[3].pose
    };
    // Which frames need which cameras is known once the keyframes are, at the end: keep
    // what the renderer reads at every frame, and render afterwards.
    let mut snapshots: Vec<Snapshot> = Vec::new();
    let mut snapshot_ms = 0.0;
    let (waypoints, outcome) = execute_expert(&mut episode, &executor, &mut |scene, _| {
        if mode != RecordMode::None {
            let clock = Instant::now();
            snapshots.push(Snapshot::of(scene));
            snapshot_ms += ms_since(clock);
        }
    });
    let keyframes = outcome.keyframes();
    phases.keyframe_pass_ms = ms_since(clock) - snapshot_ms;
    phases.snapshot_ms = snapshot_ms;

    let mut images: Vec<(usize, &'static str, RenderedFrame)> = Vec::new();
    let mut renderer = Renderer::new();
    for (frame_index, snapshot) in snapshots.iter().enumerate() {
        for name in cameras_at(mode, frame_index, &keyframes, view) {
            let cam = snapshot
                .cameras
                .iter()
                .find(|c| c.name == name)
                .expect("the scene has every camera");
            images.push((
                frame_index,
                name,
                snapshot.render(&mut renderer, cam, &mut phases.render),
            ));
        }
    }
    drop(snapshots);

    let mut cameras: Vec<CameraRecord> = cameras0.iter().map(CameraRecord::from).collect();
    cameras[3].pose = Pose::from(&wrist_offset);
    cameras[3].mount = Some("gripper".to_string());
    let mut image_frames: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for (frame, name, _) in &images {
        image_frames.entry(name.to_string()).or_default().push(*frame);
    }
    let meta = EpisodeMeta {
        format: FORMAT.to_string(),
        task: task.to_string(),
        variation,
        split: dest.split.clone(),
        index: dest.index,
        seed,
        description: episode.task.descriptions(variation)[0].clone(),
        descriptions: episode.task.descriptions(variation),
        control_dt: executor.control_dt(&episode.scene),
        frames: outcome.frames.len(),
        keyframes: keyframes.clone(),
        cameras,
        image_frames,
        parts: episode.scene.parts.clone(),
        steps: step_records(&outcome.frames, &keyframes, &outcome.action_ends, &waypoints),
        success: outcome.success,
        failure: outcome.failure.clone(),
        versions: Versions::default(),
    };
    let records: Vec<ImageRecord<'_>> = images
        .iter()
        .map(|(frame, camera, img)| ImageRecord {
            camera,
            frame: *frame,
            images: img,
        })
        .collect();
    let dir = write_episode_timed(
        &dest.root,
        &meta,
        &low_dim_records(&outcome.frames),
        &records,
        &mut phases.write,
    )?;
    Ok(Recorded { meta, dir, phases })
}

/// What the renderer reads from a scene at one frame: the bodies and colliders with
/// the broad phase that indexes them, their look, the light and the cameras.
struct Snapshot {
    world: PhysicsWorld,
    appearance: Appearance,
    light: Light,
    cameras: Vec<Camera>,
}

impl Snapshot {
    fn of(scene: &Scene) -> Self {
        let mut world = PhysicsWorld::new();
        world.bodies = scene.world.bodies.clone();
        world.colliders = scene.world.colliders.clone();
        world.broad_phase = scene.world.broad_phase.clone();
        Snapshot {
            world,
            appearance: scene.appearance.clone(),
            light: scene.light,
            cameras: scene.cameras(),
        }
    }

    fn render(&self, renderer: &mut Renderer, camera: &Camera, phases: &mut RenderPhases) -> RenderedFrame {
        renderer.render(&self.world, camera, &self.appearance, &self.light, phases)
    }
}

/// The episode folder a recording would land in.
pub fn destination_dir(dest: &Destination, task: &str, variation: usize) -> PathBuf {
    dest.root.join(crate::episode::episode_path(
        task,
        variation,
        &dest.split,
        dest.index,
    ))
}

/// Whether `path` can take an episode: it exists as a folder or can be created.
pub fn ensure_writable(path: &Path) -> Result<(), EpisodeIoError> {
    std::fs::create_dir_all(path).map_err(|source| EpisodeIoError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// What replaying a recorded episode's keyframe actions gave.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ReplayReport {
    pub success: bool,
    pub recorded_success: bool,
    /// Replay reached every recorded keyframe pose within tolerance with the same gripper
    /// state, and ended with the recorded outcome.
    pub matches_recording: bool,
    /// Largest distance between a replayed step end and its recorded keyframe pose (m).
    pub max_position_error: f64,
    pub actions: usize,
    pub failure: Option<String>,
}

/// Tolerance on replayed keyframe positions (m): where the arm stalls against a handle
/// or a button differs by a centimetre or so between runs that start from slightly
/// different states.
pub const REPLAY_TOLERANCE: f64 = 0.02;

/// Re-executes the keyframe actions of the episode in `dir` (what a PerAct-style policy
/// that predicted them perfectly would do) from the same spawned scene.
pub fn replay(dir: &Path) -> Result<ReplayReport, RecordError> {
    let (meta, _) = crate::episode::read_episode(dir)?;
    replay_steps(&meta.task, meta.variation, meta.seed, &meta.steps, meta.success)
}

/// Replays `steps` (their keyframe actions) from the spawned (task, variation, seed).
pub fn replay_steps(
    task: &str,
    variation: usize,
    seed: u64,
    steps: &[StepRecord],
    recorded_success: bool,
) -> Result<ReplayReport, RecordError> {
    let mut episode = LiveEpisode::spawn(task, variation, seed)?;
    let actions: Vec<Action> = steps.iter().map(|s| Action::from(&s.action)).collect();
    // As PerAct evaluates: a collision-checked action that cannot be planned is retried
    // ignoring collisions (the recorded pose may be reached with another arm posture).
    let executor = Executor {
        retry_ignoring_collisions: true,
        ..Executor::default()
    };
    let outcome = execute(&mut episode, &actions, &executor, false, &mut |_, _| {});
    let mut max_error: f64 = 0.0;
    let mut same_gripper = outcome.action_ends.len() == actions.len();
    for (end, action) in outcome.action_ends.iter().zip(&actions) {
        let f = &outcome.frames[*end];
        max_error = max_error.max((f.tcp.translation.vector - action.pose.translation.vector).norm());
        same_gripper &= f.gripper_open == action.gripper_open;
    }
    Ok(ReplayReport {
        success: outcome.success,
        recorded_success,
        matches_recording: same_gripper
            && max_error < REPLAY_TOLERANCE
            && outcome.success == recorded_success,
        max_position_error: max_error,
        actions: actions.len(),
        failure: outcome.failure,
    })
}
