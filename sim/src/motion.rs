//! Executing actions: `[pose, gripper_open, ignore_collisions]` as RLBench's action
//! mode does, on the simulated arm. The arm follows a straight Cartesian path through
//! IK waypoints (falling back to a joint-space move when the path's first waypoint is
//! out of reach from the current posture), then the gripper opens or closes until the
//! fingers stop. A frame is recorded every control tick.
//!
//! Collision-aware planning (RRT-Connect when `ignore_collisions` is false and the
//! straight path collides) is not here yet: every path is taken as it is, and contacts
//! stall the force-limited joints instead of passing through.

use nalgebra::{Isometry3, Translation3, Vector3};
use rapier3d::prelude::PhysicsWorld;
use thiserror::Error;

use crate::keyframes::{gripper_open_from_fraction, KeyframeInput};
use crate::panda::{self, IkParams, Joints, FINGER_TRAVEL};
use crate::robot::Robot;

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
}

/// How actions are executed.
#[derive(Clone, Debug, PartialEq)]
pub struct Executor {
    /// Physics steps per control tick (RLBench records at 20 Hz; rapier steps at 60 Hz).
    pub steps_per_tick: usize,
    /// Spacing of the Cartesian path's IK waypoints (m).
    pub path_step: f64,
    /// Largest joint change per control tick on joint-space moves (rad).
    pub joint_step: f64,
    /// Control ticks the gripper may take to open or close.
    pub gripper_ticks: usize,
    /// Control ticks the arm may take to settle on the path's end...
    pub settle_ticks: usize,
    /// ...until every joint is this close to its target (rad).
    pub settle_tolerance: f64,
    /// Axis-aligned box the TCP target must lie in (robot base frame, m).
    pub workspace: ([f64; 3], [f64; 3]),
    pub ik: IkParams,
}

impl Default for Executor {
    fn default() -> Self {
        Executor {
            steps_per_tick: 3,
            path_step: 0.02,
            joint_step: 0.05,
            gripper_ticks: 20,
            settle_ticks: 30,
            settle_tolerance: 0.005,
            workspace: ([-0.2, -0.8, -0.1], [1.2, 0.8, 1.2]),
            // Millimetre waypoints are plenty for a position-controlled arm.
            ik: IkParams {
                max_iterations: 500,
                position_tolerance: 1e-3,
                orientation_tolerance: 5e-3,
                ..IkParams::default()
            },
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
}

impl Run {
    /// Starts at the robot's current joints with the fingers' current target.
    pub fn start(world: &PhysicsWorld, robot: &Robot, finger_target: f64) -> Self {
        let mut run = Run {
            q: robot.joint_positions(world),
            finger_target,
            frames: Vec::new(),
            ticks: 0,
        };
        run.record(world, robot, 0.0);
        run
    }

    fn record(&mut self, world: &PhysicsWorld, robot: &Robot, dt: f64) {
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

impl Executor {
    fn tick(&self, world: &mut PhysicsWorld, robot: &Robot, run: &mut Run) {
        for _ in 0..self.steps_per_tick {
            robot.command(world, &run.q, run.finger_target);
            world.step();
        }
        run.ticks += 1;
        let dt = f64::from(world.integration_parameters.dt) * self.steps_per_tick as f64;
        run.record(world, robot, dt);
    }

    /// Executes one action: move, then actuate the gripper.
    pub fn execute(
        &self,
        world: &mut PhysicsWorld,
        robot: &Robot,
        run: &mut Run,
        action: &Action,
    ) -> Result<(), ActionError> {
        let p = action.pose.translation.vector;
        let (lo, hi) = self.workspace;
        if (0..3).any(|i| p[i] < lo[i] || p[i] > hi[i]) {
            return Err(ActionError::OutsideWorkspace {
                position: [p.x, p.y, p.z],
            });
        }
        let start = panda::tcp(&run.q);
        let distance = (p - start.translation.vector).norm();
        let waypoints = ((distance / self.path_step).ceil() as usize).max(1);
        let first = interpolate(&start, &action.pose, 1.0 / waypoints as f64);
        if panda::inverse_kinematics(&first, &run.q, &self.ik).is_ok() {
            for k in 1..=waypoints {
                let target = interpolate(&start, &action.pose, k as f64 / waypoints as f64);
                run.q = panda::inverse_kinematics(&target, &run.q, &self.ik)
                    .map_err(|e| ActionError::Unreachable(e.to_string()))?;
                self.tick(world, robot, run);
            }
        } else {
            // A large reorientation: solve for the goal and move in joint space.
            let goal = panda::inverse_kinematics(&action.pose, &run.q, &self.ik)
                .or_else(|_| panda::inverse_kinematics(&action.pose, &panda::home(), &self.ik))
                .map_err(|e| ActionError::Unreachable(e.to_string()))?;
            let from = run.q;
            let largest = (goal - from).amax();
            let ticks = ((largest / self.joint_step).ceil() as usize).max(1);
            for k in 1..=ticks {
                run.q = from + (goal - from) * (k as f64 / ticks as f64);
                self.tick(world, robot, run);
            }
        }
        // Let the arm catch up with the path before the gripper acts.
        for _ in 0..self.settle_ticks {
            if (robot.joint_positions(world) - run.q).amax() < self.settle_tolerance {
                break;
            }
            self.tick(world, robot, run);
        }
        let finger_target = if action.gripper_open { FINGER_TRAVEL } else { 0.0 };
        if finger_target != run.finger_target {
            run.finger_target = finger_target;
            let mut previous = robot.finger_openings(world);
            for tick in 0..self.gripper_ticks {
                self.tick(world, robot, run);
                let now = robot.finger_openings(world);
                // Stop when the fingers reach their target or stall (< 1 mm per tick),
                // giving them two ticks to get going.
                let moved = (now[0] - previous[0]).abs().max((now[1] - previous[1]).abs());
                let there = now.iter().all(|f| (f - finger_target).abs() < 5e-4);
                if there || (tick >= 2 && moved < 1e-3) {
                    break;
                }
                previous = now;
            }
        }
        Ok(())
    }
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
