//! A policy's bad actions get the physically right outcome: a grasp beside the handle
//! holds nothing and pulls nothing, closing on air closes fully, a target behind the
//! cabinet has no collision-free path, and targets outside the workspace or out of
//! reach are invalid actions. Plus RLBench's grasp attachment for graspable bodies.

use nalgebra::{Isometry3, Vector3};
use nrvlm_sim::motion::{Action, ActionError, Executor, Run};
use nrvlm_sim::panda::FINGER_TRAVEL;
use nrvlm_sim::rollout::{execute, LiveEpisode};
use nrvlm_sim::scene::Scene;
use nrvlm_sim::task::gripper_pose;
use rapier3d::prelude::*;

/// The open_drawer expert's grasp and pull, moved by `offset`.
fn shifted_expert(ep: &LiveEpisode, offset: Vector3<f64>) -> Vec<Action> {
    ep.expert()
        .into_iter()
        .map(|w| {
            let mut a = w.action;
            a.pose.translation.vector += offset;
            a
        })
        .collect()
}

fn top_drawer_opening(ep: &LiveEpisode) -> f64 {
    let cabinet_drawer = ep.state.progress(&ep.scene);
    // "top drawer open 0.123 m (needs > 0.15)"
    cabinet_drawer.split_whitespace().nth(3).unwrap().parse().unwrap()
}

#[test]
fn the_expert_opens_the_drawer_and_the_same_motion_beside_the_handle_does_not() {
    let mut ep = LiveEpisode::spawn("open_drawer", 2, 11).unwrap();
    let actions = shifted_expert(&ep, Vector3::zeros());
    let out = execute(&mut ep, &actions, &Executor::default(), false, &mut |_, _| {});
    assert!(out.success, "{:?}", out.failure);

    // 12 cm to the side of the bar, past the open fingers: they close on nothing, and
    // the pull leaves the drawer shut.
    let mut ep = LiveEpisode::spawn("open_drawer", 2, 11).unwrap();
    let side = Vector3::y() * 0.12;
    let actions = shifted_expert(&ep, side);
    let out = execute(&mut ep, &actions, &Executor::default(), false, &mut |_, _| {});
    assert!(!out.success);
    assert!(top_drawer_opening(&ep).abs() < 0.02, "{}", out.progress);
    // Nothing holds the handle at the end.
    let scene = &ep.scene;
    let holding = scene.world.narrow_phase.contact_pairs().any(|p| {
        let names = [scene.part_name(p.collider1), scene.part_name(p.collider2)];
        p.has_any_active_contact()
            && names.contains(&"robot/finger".to_string())
            && names.contains(&"top drawer/handle".to_string())
    });
    assert!(!holding, "a finger touches the handle");
}

#[test]
fn closing_on_air_closes_fully_and_moves_nothing() {
    let mut ep = LiveEpisode::spawn("open_drawer", 2, 11).unwrap();
    // 10 cm above the handle, well clear of the cabinet.
    let actions: Vec<Action> = shifted_expert(&ep, Vector3::new(0.0, 0.0, 0.12));
    let out = execute(
        &mut ep,
        &actions[..2],
        &Executor::default(),
        false,
        &mut |_, _| {},
    );
    let last = out.frames.last().unwrap();
    assert!(last.fingers.iter().all(|&f| f < 0.001), "{:?}", last.fingers);
    assert!(!last.gripper_open);
    assert!(top_drawer_opening(&ep).abs() < 0.005);
}

#[test]
fn a_target_behind_the_cabinet_has_no_collision_free_path() {
    let mut ep = LiveEpisode::spawn("open_drawer", 1, 4).unwrap();
    let handle = ep.expert()[1].action.pose;
    // 35 cm further along the approach: inside/behind the cabinet.
    let behind = Isometry3::from_parts(
        (handle.translation.vector + handle.rotation * Vector3::z() * 0.35).into(),
        handle.rotation,
    );
    let action = Action {
        pose: behind,
        gripper_open: true,
        ignore_collisions: false,
    };
    let out = execute(&mut ep, &[action], &Executor::default(), false, &mut |_, _| {});
    let failure = out.failure.unwrap();
    assert!(
        failure.contains("no collision-free path") || failure.contains("not reachable"),
        "{failure}"
    );
    assert_eq!(out.action_ends.len(), 0);
}

#[test]
fn targets_outside_the_workspace_or_reach_are_invalid_actions() {
    let mut scene = Scene::new();
    scene.settle(5);
    let executor = Executor::default();
    let mut run = Run::start(&scene, FINGER_TRAVEL, 0);
    let down = -Vector3::z();
    let far = Action {
        pose: gripper_pose(Vector3::new(3.0, 0.0, 0.4), down, Vector3::y()),
        gripper_open: true,
        ignore_collisions: true,
    };
    assert!(matches!(
        executor.execute(&mut scene, &mut run, &far, &mut |_, _| {}),
        Err(ActionError::OutsideWorkspace { .. })
    ));
    let nan = Action {
        pose: gripper_pose(Vector3::new(f64::NAN, 0.0, 0.4), down, Vector3::y()),
        ..far.clone()
    };
    assert!(executor
        .execute(&mut scene, &mut run, &nan, &mut |_, _| {})
        .is_err());
    // Inside the box but beyond the arm's reach.
    let beyond = Action {
        pose: gripper_pose(Vector3::new(1.15, 0.7, 0.1), down, Vector3::y()),
        ..far
    };
    assert!(matches!(
        executor.execute(&mut scene, &mut run, &beyond, &mut |_, _| {}),
        Err(ActionError::Unreachable(_))
    ));
}

#[test]
fn a_graspable_block_is_attached_on_close_carried_and_released_on_open() {
    let mut scene = Scene::new();
    let block = scene.world.insert_body(
        RigidBodyBuilder::dynamic()
            .translation(Vector::new(0.5, 0.1, 0.025))
            .can_sleep(false),
    );
    let c = scene.world.colliders.insert_with_parent(
        ColliderBuilder::cuboid(0.025, 0.025, 0.025)
            .density(300.0)
            .friction(1.0),
        block,
        &mut scene.world.bodies,
    );
    scene.label(c, "block", "body", [200, 40, 40]);
    scene.graspable.push(block);
    scene.settle(20);
    let executor = Executor::default();
    let mut run = Run::start(&scene, FINGER_TRAVEL, 0);
    let down = -Vector3::z();
    let at = |p: Vector3<f64>, open: bool| Action {
        pose: gripper_pose(p, down, Vector3::y()),
        gripper_open: open,
        ignore_collisions: true,
    };
    let centre = Vector3::new(0.5, 0.1, 0.025);
    for a in [at(centre + Vector3::new(0.0, 0.0, 0.12), true), at(centre, false)] {
        executor
            .execute(&mut scene, &mut run, &a, &mut |_, _| {})
            .unwrap();
    }
    assert!(
        scene.grasp.is_some_and(|g| g.body == block),
        "the block was not grasped"
    );
    executor
        .execute(
            &mut scene,
            &mut run,
            &at(centre + Vector3::new(0.0, 0.0, 0.2), false),
            &mut |_, _| {},
        )
        .unwrap();
    let lifted = scene.world.bodies[block].translation().z;
    assert!(lifted > 0.15, "block at z {lifted}");
    executor
        .execute(
            &mut scene,
            &mut run,
            &at(centre + Vector3::new(0.0, 0.0, 0.2), true),
            &mut |_, _| {},
        )
        .unwrap();
    assert!(scene.grasp.is_none());
    scene.settle(90);
    let dropped = scene.world.bodies[block].translation().z;
    assert!(dropped < 0.05, "released block still at z {dropped}");
}
