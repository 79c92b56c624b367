//! The simulated arm, a scripted expert motion and the cabinet together: move to a
//! pre-grasp pose in front of the top drawer's handle, approach, close the fingers
//! on the bar, pull straight back. Success is read from the physics (the drawer's
//! displacement past RLBench's 0.15 m), not from the script.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use nrvlm_sim::objects::{build_cabinet, Cabinet, Drawer};
use nrvlm_sim::panda::{self, IkParams, Joints, FINGER_TRAVEL};
use nrvlm_sim::robot::Robot;
use rapier3d::prelude::*;

/// Downward tilt of the approach (rad): a fully horizontal hand at handle height needs
/// joint 6 past its limit, as on the real Panda.
const TILT: f64 = 0.5;

fn world() -> PhysicsWorld {
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::new(0.0, 0.0, -9.81);
    w
}

/// The TCP's approach direction: along +x, tilted down by [`TILT`].
fn approach() -> Vector3<f64> {
    Vector3::new(TILT.cos(), 0.0, -TILT.sin())
}

/// TCP approaching along [`approach`] with the fingers closing across a horizontal bar.
fn facing_the_cabinet(p: Vector3<f64>) -> Isometry3<f64> {
    let z = approach();
    let y = Vector3::new(TILT.sin(), 0.0, TILT.cos());
    let r = Matrix3::from_columns(&[y.cross(&z), y, z]);
    Isometry3::from_parts(
        Translation3::from(p),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

/// Steps the world `ticks` times holding the motor targets.
fn hold(w: &mut PhysicsWorld, robot: &Robot, q: &Joints, fingers: f64, ticks: usize) {
    for _ in 0..ticks {
        robot.command(w, q, fingers);
        w.step();
    }
}

/// Moves the TCP along a straight line through `steps` IK waypoints.
fn move_linear(
    w: &mut PhysicsWorld,
    robot: &Robot,
    q: &mut Joints,
    from: Vector3<f64>,
    to: Vector3<f64>,
    fingers: f64,
) {
    let steps = ((to - from).norm() / 0.005).ceil() as usize;
    for k in 1..=steps {
        let p = from + (to - from) * (k as f64 / steps as f64);
        *q = panda::inverse_kinematics(&facing_the_cabinet(p), q, &IkParams::default()).expect("reachable");
        hold(w, robot, q, fingers, 8);
    }
}

/// The arm at home and a cabinet 0.885 m in front of it, facing it (drawers open along -x).
fn scene() -> (PhysicsWorld, Robot, Cabinet) {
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

/// Joint-space move from home to the pre-grasp pose 12 cm back along the approach from
/// `target`, then a straight approach to `target` with the fingers open. Returns the joints.
fn reach(w: &mut PhysicsWorld, robot: &Robot, target: Vector3<f64>) -> Joints {
    let pre = target - approach() * 0.12;
    let mut q = panda::inverse_kinematics(&facing_the_cabinet(pre), &panda::home(), &IkParams::default())
        .expect("pre-grasp reachable");
    let home = panda::home();
    for k in 1..=60 {
        hold(
            w,
            robot,
            &(home + (q - home) * (k as f64 / 60.0)),
            FINGER_TRAVEL,
            4,
        );
    }
    move_linear(w, robot, &mut q, pre, target, FINGER_TRAVEL);
    q
}

fn handle_position(w: &PhysicsWorld, drawer: &Drawer) -> Vector3<f64> {
    let c = w.colliders[drawer.handle].position().translation;
    Vector3::new(f64::from(c.x), f64::from(c.y), f64::from(c.z))
}

#[test]
fn the_arm_opens_the_top_drawer_by_its_handle() {
    let (mut w, robot, cabinet) = scene();
    let drawer = cabinet.drawers[2].clone();
    let handle = handle_position(&w, &drawer);
    let mut q = reach(&mut w, &robot, handle);
    let reached = robot.tcp(&w).translation.vector;
    assert!(
        (reached - handle).norm() < 0.01,
        "TCP {reached} short of the handle {handle}"
    );

    // Close on the bar: the fingers stall on it at their force limit.
    hold(&mut w, &robot, &q, 0.0, 60);
    let grip = robot.finger_openings(&w);
    assert!(
        grip.iter().all(|&g| g > 0.002 && g < 0.015),
        "fingers did not close on the bar: {grip:?}"
    );

    // Pull straight back along the drawer's axis.
    let back = handle - Vector3::new(0.22, 0.0, 0.0);
    move_linear(&mut w, &robot, &mut q, handle, back, 0.0);
    let opened = drawer.opening(&w);
    assert!(opened > 0.15, "drawer opened only {opened:.3} m");
    // The others stayed shut, and nothing blew up.
    assert!(cabinet.drawers[0].opening(&w).abs() < 0.01 && cabinet.drawers[1].opening(&w).abs() < 0.01);
    assert!(robot.joint_positions(&w).iter().all(|v| v.is_finite()));
}

#[test]
fn closing_on_air_grasps_nothing_and_moves_nothing() {
    let (mut w, robot, cabinet) = scene();
    let drawer = cabinet.drawers[2].clone();
    // The same motion, 8 cm above the handle: the fingers close fully, the drawer stays.
    let beside = handle_position(&w, &drawer) + Vector3::new(0.0, 0.0, 0.08);
    let mut q = reach(&mut w, &robot, beside);
    hold(&mut w, &robot, &q, 0.0, 60);
    let grip = robot.finger_openings(&w);
    assert!(
        grip.iter().all(|&g| g < 1e-3),
        "fingers stopped on something: {grip:?}"
    );
    move_linear(
        &mut w,
        &robot,
        &mut q,
        beside,
        beside - Vector3::new(0.22, 0.0, 0.0),
        0.0,
    );
    assert!(
        drawer.opening(&w).abs() < 0.01,
        "drawer moved {}",
        drawer.opening(&w)
    );
}

#[test]
fn expert_actions_through_the_executor_open_the_drawer_with_keyframes_at_the_grasp() {
    use nrvlm_sim::keyframes::keypoint_discovery;
    use nrvlm_sim::motion::{keyframe_inputs, Action, Executor, Run};

    let (mut w, robot, cabinet) = scene();
    let drawer = cabinet.drawers[2].clone();
    let handle = handle_position(&w, &drawer);
    let action = |p: Vector3<f64>, open: bool| Action {
        pose: facing_the_cabinet(p),
        gripper_open: open,
        ignore_collisions: true,
    };
    let actions = [
        action(handle - approach() * 0.12, true),
        action(handle, true),
        action(handle, false),
        action(handle - Vector3::new(0.22, 0.0, 0.0), false),
    ];
    let executor = Executor::default();
    let mut run = Run::start(&w, &robot, FINGER_TRAVEL);
    for a in &actions {
        executor
            .execute(&mut w, &robot, &mut run, a)
            .expect("expert action executes");
    }
    assert!(
        drawer.opening(&w) > 0.15,
        "drawer opened only {:.3} m",
        drawer.opening(&w)
    );
    let keyframes = keypoint_discovery(&keyframe_inputs(&run.frames));
    // The gripper closing is a keyframe, and so is the last frame.
    let closed_at = run
        .frames
        .iter()
        .position(|f| !f.gripper_open)
        .expect("the gripper closed");
    assert!(
        keyframes.contains(&closed_at),
        "keyframes {keyframes:?}, gripper closed at {closed_at}"
    );
    assert_eq!(keyframes.last(), Some(&(run.frames.len() - 1)));
    assert!(run
        .frames
        .iter()
        .all(|f| f.joint_positions.iter().all(|v| v.is_finite())));
}

#[test]
fn unreachable_and_out_of_workspace_targets_are_errors() {
    use nrvlm_sim::motion::{Action, ActionError, Executor, Run};

    let (mut w, robot, _) = scene();
    let executor = Executor::default();
    let mut run = Run::start(&w, &robot, FINGER_TRAVEL);
    let far = Action {
        pose: facing_the_cabinet(Vector3::new(3.0, 0.0, 0.4)),
        gripper_open: true,
        ignore_collisions: true,
    };
    assert!(matches!(
        executor.execute(&mut w, &robot, &mut run, &far),
        Err(ActionError::OutsideWorkspace { .. })
    ));
    let behind = Action {
        pose: facing_the_cabinet(Vector3::new(-0.15, 0.0, 0.1)),
        gripper_open: true,
        ignore_collisions: true,
    };
    assert!(matches!(
        executor.execute(&mut w, &robot, &mut run, &behind),
        Err(ActionError::Unreachable(_))
    ));
}
