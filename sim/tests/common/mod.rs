//! Scene helpers shared by the simulator's integration tests.
#![allow(dead_code)] // each test file uses a different subset

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use nrvlm_sim::motion::Action;
use nrvlm_sim::objects::{build_cabinet, Cabinet, Drawer};
use nrvlm_sim::panda::{self, Joints, FINGER_TRAVEL};
use nrvlm_sim::robot::Robot;
use rapier3d::prelude::*;

/// Downward tilt of the approach (rad): a fully horizontal hand at handle height needs
/// joint 6 past its limit, as on the real Panda.
pub const TILT: f64 = 0.5;

pub fn world() -> PhysicsWorld {
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::new(0.0, 0.0, -9.81);
    w
}

/// The TCP's approach direction: along +x, tilted down by [`TILT`].
pub fn approach() -> Vector3<f64> {
    Vector3::new(TILT.cos(), 0.0, -TILT.sin())
}

/// TCP approaching along [`approach`] with the fingers closing across a horizontal bar.
pub fn facing_the_cabinet(p: Vector3<f64>) -> Isometry3<f64> {
    let z = approach();
    let y = Vector3::new(TILT.sin(), 0.0, TILT.cos());
    let r = Matrix3::from_columns(&[y.cross(&z), y, z]);
    Isometry3::from_parts(
        Translation3::from(p),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

/// Steps the world `ticks` times holding the motor targets.
pub fn hold(w: &mut PhysicsWorld, robot: &Robot, q: &Joints, fingers: f64, ticks: usize) {
    for _ in 0..ticks {
        robot.command(w, q, fingers);
        w.step();
    }
}

/// The arm at home and a cabinet 0.885 m in front of it, facing it (drawers open along -x).
pub fn scene() -> (PhysicsWorld, Robot, Cabinet) {
    let mut w = world();
    let robot = Robot::build(&mut w, &Isometry3::identity());
    robot.teleport(&mut w, &panda::home(), FINGER_TRAVEL);
    let pose = Isometry3::from_parts(
        Translation3::new(0.885, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    );
    let cabinet = build_cabinet(&mut w, &pose, [0.0; 3]);
    hold(&mut w, &robot, &panda::home(), FINGER_TRAVEL, 10);
    (w, robot, cabinet)
}

pub fn handle_position(w: &PhysicsWorld, drawer: &Drawer) -> Vector3<f64> {
    let c = w.colliders[drawer.handle].position().translation;
    Vector3::new(f64::from(c.x), f64::from(c.y), f64::from(c.z))
}

/// The expert's actions for a drawer handle at `handle`: pre-grasp, grasp (close), pull.
pub fn expert_actions(handle: Vector3<f64>) -> Vec<Action> {
    let action = |p: Vector3<f64>, open: bool| Action {
        pose: facing_the_cabinet(p),
        gripper_open: open,
        ignore_collisions: true,
    };
    vec![
        action(handle - approach() * 0.12, true),
        action(handle, false),
        action(handle - Vector3::new(0.22, 0.0, 0.0), false),
    ]
}
