//! The simulated arm, a scripted expert motion and the cabinet together: move to a
//! pre-grasp pose in front of the top drawer's handle, approach, close the fingers
//! on the bar, pull straight back. Success is read from the physics (the drawer's
//! displacement past RLBench's 0.15 m), not from the script.

mod common;

use common::{approach, facing_the_cabinet, handle_position, hold, scene};
use nalgebra::Vector3;
use nrvlm_sim::panda::{self, IkParams, Joints, FINGER_TRAVEL};
use nrvlm_sim::robot::Robot;
use rapier3d::prelude::*;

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
    use nrvlm_sim::motion::{keyframe_inputs, Executor, Run};

    let (mut w, robot, cabinet) = scene();
    let drawer = cabinet.drawers[2].clone();
    let handle = handle_position(&w, &drawer);
    let actions = common::expert_actions(handle);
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
