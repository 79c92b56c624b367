//! Executing actions: `[pose, gripper_open, ignore_collisions]` as RLBench's action
//! mode does, on the simulated arm. The arm takes a straight Cartesian path through IK
//! waypoints when it can; when that path is out of reach, or collides and collisions
//! are not ignored, it moves in joint space, straight if that is free, else along an
//! RRT-Connect path ([`crate::planner`]). Then the gripper opens or closes until the
//! fingers stop, attaching or releasing a graspable body ([`Scene::try_grasp`]). A
//! frame is recorded every control tick.

use nalgebra::{Isometry3, Translation3, Vector3};
use thiserror::Error;

use crate::keyframes::{gripper_open_from_fraction, KeyframeInput};
use crate::panda::{self, IkParams, Joints, FINGER_TRAVEL};
use crate::planner::{rrt_connect, CollisionChecker, RrtParams};
use crate::rng::Rng;
use crate::scene::Scene;

/// One RLBench-style action.
#[derive(Clone, Debug, PartialEq)]
pub struct Action {
    /// Target TCP pose in the robot base frame.
    pub pose: Isometry3<f64>,
    pub gripper_open: bool,
    pub ignore_collisions: bool,
}

/// The state recorded at a control tick.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub time: f64,
    pub joint_positions: Joints,
    pub joint_velocities: Joints,
    pub tcp: Isometry3<f64>,
    /// Each finger's opening (m).
    pub fingers: [f64; 2],
    /// RLBench's binary state: fingers more than 90% open.
    pub gripper_open: bool,
}

impl Frame {
    /// What keyframe discovery needs.
    pub fn keyframe_input(&self) -> KeyframeInput {
        KeyframeInput {
            gripper_open: self.gripper_open,
            joint_velocities: self.joint_velocities.iter().copied().collect(),
        }
    }
}

/// Why an action could not be executed (RLBench's `InvalidActionError`).
#[derive(Clone, Debug, PartialEq, Error)]
pub enum ActionError {
    #[error("target pose is not reachable: {0}")]
    Unreachable(String),
    #[error("target position {position:?} is outside the workspace")]
    OutsideWorkspace { position: [f64; 3] },
    #[error("no collision-free path to the target: {0}")]
    NoPath(String),
}

/// How actions are executed.
#[derive(Clone, Debug, PartialEq)]
pub struct Executor {
    /// Physics steps per control tick (RLBench records at 20 Hz; rapier steps at 60 Hz).
    pub steps_per_tick: usize,
    /// Spacing of the Cartesian path's IK waypoints (m)...
    pub path_step: f64,
    /// ...and of its rotation (rad).
    pub rotation_step: f64,
    /// Largest joint change per control tick on joint-space moves (rad).
    pub joint_step: f64,
    /// A Cartesian path whose IK solution jumps more than this between waypoints (rad)
    /// is abandoned for a joint-space move.
    pub max_joint_jump: f64,
    /// Control ticks the gripper may take to open or close.
    pub gripper_ticks: usize,
    /// Control ticks the arm may take to settle on the path's end...
    pub settle_ticks: usize,
    /// ...until every joint is this close to its target (rad) or has stalled, and moves
    /// slower than `rest_velocity` (rad/s; half PerAct's "stopped" threshold, so the
    /// end of every action is a keyframe).
    pub settle_tolerance: f64,
    pub rest_velocity: f64,
    /// Axis-aligned box the TCP target must lie in (robot base frame, m).
    pub workspace: ([f64; 3], [f64; 3]),
    pub ik: IkParams,
    pub rrt: RrtParams,
    /// PerAct's evaluation: a collision-checked action whose planning fails is tried
    /// again ignoring collisions (RLBench itself fails it; so do we by default).
    pub retry_ignoring_collisions: bool,
}

impl Default for Executor {
    fn default() -> Self {
        Executor {
            steps_per_tick: 3,
            path_step: 0.02,
            rotation_step: 0.08,
            joint_step: 0.05,
            max_joint_jump: 0.4,
            gripper_ticks: 20,
            settle_ticks: 30,
            settle_tolerance: 0.005,
            rest_velocity: 0.05,
            workspace: ([-0.2, -0.8, -0.05], [1.2, 0.8, 1.2]),
            // Millimetre waypoints are plenty for a position-controlled arm.
            ik: IkParams {
                max_iterations: 500,
                position_tolerance: 1e-3,
                orientation_tolerance: 5e-3,
                ..IkParams::default()
            },
            rrt: RrtParams::default(),
            retry_ignoring_collisions: false,
        }
    }
}

/// The arm's commanded state during an episode, and the frames recorded so far.
#[derive(Clone, Debug)]
pub struct Run {
    pub q: Joints,
    pub finger_target: f64,
    pub frames: Vec<Frame>,
    ticks: usize,
    /// Seeds the planner's samples, one stream per episode.
    rng: Rng,
}

impl Run {
    /// Starts at the robot's current joints with the fingers' current target.
    pub fn start(scene: &Scene, finger_target: f64, seed: u64) -> Self {
        let mut run = Run {
            q: scene.robot.joint_positions(&scene.world),
            finger_target,
            frames: Vec::new(),
            ticks: 0,
            rng: Rng::derive(seed, 0x504C_414E),
        };
        run.record(scene, 0.0);
        run
    }

    fn record(&mut self, scene: &Scene, dt: f64) {
        let (world, robot) = (&scene.world, &scene.robot);
        let q = robot.joint_positions(world);
        let velocities = match self.frames.last() {
            Some(prev) if dt > 0.0 => (q - prev.joint_positions) / dt,
            _ => Joints::zeros(),
        };
        let fingers = robot.finger_openings(world);
        self.frames.push(Frame {
            time: self.ticks as f64 * dt,
            joint_positions: q,
            joint_velocities: velocities,
            tcp: robot.tcp(world),
            fingers,
            gripper_open: gripper_open_from_fraction(fingers.iter().sum::<f64>() / (2.0 * FINGER_TRAVEL)),
        });
    }
}

/// Called after every control tick with the scene and the frame just recorded (the
/// task's scripted mechanisms, such as a lock that opens, may change the scene).
pub type TickHook<'a> = dyn FnMut(&mut Scene, &Frame) + 'a;

impl Executor {
    /// The control period (s).
    pub fn control_dt(&self, scene: &Scene) -> f64 {
        f64::from(scene.world.integration_parameters.dt) * self.steps_per_tick as f64
    }

    fn tick(&self, scene: &mut Scene, run: &mut Run, hook: &mut TickHook<'_>) {
        for _ in 0..self.steps_per_tick {
            scene.robot.command(&mut scene.world, &run.q, run.finger_target);
            scene.world.step();
        }
        run.ticks += 1;
        let dt = self.control_dt(scene);
        run.record(scene, dt);
        let frame = run.frames.last().expect("a frame was just recorded");
        hook(scene, frame);
    }

    /// Runs `ticks` control ticks holding the current targets.
    pub fn hold(&self, scene: &mut Scene, run: &mut Run, ticks: usize, hook: &mut TickHook<'_>) {
        for _ in 0..ticks {
            self.tick(scene, run, hook);
        }
    }

    /// IK waypoints along the straight TCP path to `target`, if every one solves
    /// without a jump.
    fn cartesian_path(&self, from: &Joints, target: &Isometry3<f64>) -> Option<Vec<Joints>> {
        let start = panda::tcp(from);
        let distance = (target.translation.vector - start.translation.vector).norm();
        let angle = start.rotation.angle_to(&target.rotation);
        let n = ((distance / self.path_step).max(angle / self.rotation_step).ceil() as usize).max(1);
        let mut q = *from;
        let mut path = Vec::with_capacity(n);
        for k in 1..=n {
            let pose = interpolate(&start, target, k as f64 / n as f64);
            let next = panda::inverse_kinematics(&pose, &q, &self.ik).ok()?;
            if (next - q).amax() > self.max_joint_jump {
                return None;
            }
            q = next;
            path.push(q);
        }
        Some(path)
    }

    /// Executes one action: move, then actuate the gripper.
    pub fn execute(
        &self,
        scene: &mut Scene,
        run: &mut Run,
        action: &Action,
        hook: &mut TickHook<'_>,
    ) -> Result<(), ActionError> {
        match self.execute_once(scene, run, action, hook) {
            // Planning fails before the arm moves, so the retry starts from the same state.
            Err(ActionError::NoPath(_)) if self.retry_ignoring_collisions && !action.ignore_collisions => {
                let anyway = Action {
                    ignore_collisions: true,
                    ..action.clone()
                };
                self.execute_once(scene, run, &anyway, hook)
            }
            other => other,
        }
    }

    fn execute_once(
        &self,
        scene: &mut Scene,
        run: &mut Run,
        action: &Action,
        hook: &mut TickHook<'_>,
    ) -> Result<(), ActionError> {
        let p = action.pose.translation.vector;
        let (lo, hi) = self.workspace;
        if (0..3).any(|i| p[i] < lo[i] || p[i] > hi[i]) || !p.iter().all(|v| v.is_finite()) {
            return Err(ActionError::OutsideWorkspace {
                position: [p.x, p.y, p.z],
            });
        }
        let mut linear = self.cartesian_path(&run.q, &action.pose);
        let mut checker = None;
        if !action.ignore_collisions {
            let mut c = CollisionChecker::new(scene);
            c.allow_contacts_at(&run.q);
            if linear.as_ref().is_some_and(|path| {
                let mut prev = run.q;
                path.iter().any(|q| {
                    let blocked = !c.segment_free(&prev, q, self.rrt.resolution);
                    prev = *q;
                    blocked
                })
            }) {
                linear = None;
            }
            checker = Some(c);
        }
        let joint_path = match linear {
            Some(path) => path,
            None => {
                // Prefer a goal posture that is free when collisions count.
                let free = |q: &Joints| checker.as_ref().is_none_or(|c| !c.collides(q));
                let goal = panda::inverse_kinematics_where(&action.pose, &run.q, &self.ik, free)
                    .map_err(|e| ActionError::Unreachable(e.to_string()))?;
                let corners = match &checker {
                    None => vec![run.q, goal],
                    Some(c) => rrt_connect(&run.q, &goal, c, &self.rrt, &mut run.rng).ok_or_else(|| {
                        ActionError::NoPath(if c.collides(&goal) {
                            "the target configuration collides with the scene".to_string()
                        } else {
                            format!("RRT-Connect found none in {} iterations", self.rrt.max_iterations)
                        })
                    })?,
                };
                densify(&corners, self.joint_step)
            }
        };
        drop(checker);
        for q in joint_path {
            run.q = q;
            self.tick(scene, run, hook);
        }
        // Let the arm come to rest at the path's end (on target, or stalled against
        // something) before the gripper acts, as a planned path ends at zero velocity.
        for _ in 0..self.settle_ticks {
            let last = run.frames.last().expect("the run records every tick");
            let on_target =
                (scene.robot.joint_positions(&scene.world) - run.q).amax() < self.settle_tolerance;
            if last.joint_velocities.amax() < self.rest_velocity && (on_target || run.ticks > 0) {
                break;
            }
            self.tick(scene, run, hook);
        }
        let finger_target = if action.gripper_open { FINGER_TRAVEL } else { 0.0 };
        if finger_target != run.finger_target {
            if action.gripper_open {
                scene.release();
            }
            run.finger_target = finger_target;
            let mut previous = scene.robot.finger_openings(&scene.world);
            for tick in 0..self.gripper_ticks {
                self.tick(scene, run, hook);
                let now = scene.robot.finger_openings(&scene.world);
                // Stop when the fingers reach their target or stall (< 1 mm per tick),
                // giving them two ticks to get going.
                let moved = (now[0] - previous[0]).abs().max((now[1] - previous[1]).abs());
                let there = now.iter().all(|f| (f - finger_target).abs() < 5e-4);
                if there || (tick >= 2 && moved < 1e-3) {
                    break;
                }
                previous = now;
            }
            if !action.gripper_open {
                scene.try_grasp();
            }
        }
        Ok(())
    }
}

/// Joint-space corners filled in so no joint moves more than `step` between points
/// (the first corner, the current state, is left out).
fn densify(corners: &[Joints], step: f64) -> Vec<Joints> {
    let mut out = Vec::new();
    for pair in corners.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let n = (((b - a).amax() / step).ceil() as usize).max(1);
        out.extend((1..=n).map(|k| a + (b - a) * (k as f64 / n as f64)));
    }
    out
}

/// Pose `t` of the way from `a` to `b` (linear position, spherical rotation).
fn interpolate(a: &Isometry3<f64>, b: &Isometry3<f64>, t: f64) -> Isometry3<f64> {
    let p: Vector3<f64> = a.translation.vector.lerp(&b.translation.vector, t);
    let r = a.rotation.try_slerp(&b.rotation, t, 1e-9).unwrap_or(b.rotation);
    Isometry3::from_parts(Translation3::from(p), r)
}

/// Keyframe inputs of recorded frames.
pub fn keyframe_inputs(frames: &[Frame]) -> Vec<KeyframeInput> {
    frames.iter().map(Frame::keyframe_input).collect()
}
