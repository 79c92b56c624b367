//! The collision checker sees the scene, and RRT-Connect finds a free way around a wall
//! the straight joint-space move would go through.

use nalgebra::Vector3;
use nrvlm_sim::panda::{self, IkParams};
use nrvlm_sim::planner::{rrt_connect, CollisionChecker, RrtParams};
use nrvlm_sim::rng::Rng;
use nrvlm_sim::scene::Scene;
use nrvlm_sim::task::gripper_pose;
use rapier3d::prelude::*;

fn scene_with_wall() -> Scene {
    let mut scene = Scene::new();
    let wall = scene
        .world
        .insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.5, 0.0, 0.12)));
    let c = scene.world.colliders.insert_with_parent(
        ColliderBuilder::cuboid(0.15, 0.01, 0.12),
        wall,
        &mut scene.world.bodies,
    );
    scene.label(c, "wall", "body", [90, 90, 90]);
    scene.settle(2);
    scene
}

#[test]
fn rrt_connect_goes_around_a_wall() {
    let scene = scene_with_wall();
    let checker = CollisionChecker::new(&scene);
    let ik = |y: f64| {
        let pose = gripper_pose(Vector3::new(0.5, y, 0.08), -Vector3::z(), Vector3::x());
        panda::inverse_kinematics(&pose, &panda::home(), &IkParams::default()).unwrap()
    };
    let (start, goal) = (ik(0.15), ik(-0.15));
    assert!(!checker.collides(&start) && !checker.collides(&goal));
    let params = RrtParams::default();
    assert!(
        !checker.segment_free(&start, &goal, params.resolution),
        "the straight move should hit the wall"
    );
    let path =
        rrt_connect(&start, &goal, &checker, &params, &mut Rng::new(3)).expect("a path around the wall");
    assert_eq!(path.first(), Some(&start));
    assert_eq!(path.last(), Some(&goal));
    for pair in path.windows(2) {
        assert!(checker.segment_free(&pair[0], &pair[1], params.resolution));
    }
    // Same seed, same path.
    assert_eq!(
        path,
        rrt_connect(&start, &goal, &checker, &params, &mut Rng::new(3)).unwrap()
    );
}

#[test]
fn a_goal_inside_the_wall_has_no_path() {
    let scene = scene_with_wall();
    let checker = CollisionChecker::new(&scene);
    let inside = gripper_pose(Vector3::new(0.5, 0.0, 0.1), -Vector3::z(), Vector3::x());
    let goal = panda::inverse_kinematics(&inside, &panda::home(), &IkParams::default()).unwrap();
    assert!(checker.collides(&goal));
    let start = scene.robot.joint_positions(&scene.world);
    assert!(rrt_connect(&start, &goal, &checker, &RrtParams::default(), &mut Rng::new(0)).is_none());
}
