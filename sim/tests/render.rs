//! The renderer's pixels: its per-frame bins against rapier's query pipeline, and a
//! `Renderer`'s reuse of earlier frames against rendering afresh, on every task's expert
//! demo (the arm, doors, drawers, lids and items moving; all four cameras).

use nrvlm_sim::motion::Executor;
use nrvlm_sim::render::{render, render_through_pipeline, RenderPhases, Renderer};
use nrvlm_sim::rollout::{execute_expert, LiveEpisode};

/// Every task's scene, seen by all four cameras at several ticks of its expert demo
/// (arm, gripper and objects moving, the wrist camera among them): the binned
/// renderer gives exactly the pixels of the query pipeline.
#[test]
fn bins_give_the_query_pipelines_pixels() {
    let mut frames = 0;
    for (k, task) in nrvlm_sim::tasks::ALL.iter().enumerate() {
        let mut episode = LiveEpisode::spawn(task.name(), 0, k as u64).expect("registry tasks spawn");
        let mut tick = 0usize;
        let mut compare = |scene: &nrvlm_sim::scene::Scene, _: &nrvlm_sim::motion::Frame| {
            if tick.is_multiple_of(23) {
                for cam in scene.cameras() {
                    let mut phases = RenderPhases::default();
                    let binned = render(&scene.world, &cam, &scene.appearance, &scene.light);
                    let reference = render_through_pipeline(
                        &scene.world,
                        &cam,
                        &scene.appearance,
                        &scene.light,
                        &mut phases,
                    );
                    let differ: Vec<usize> = (0..binned.rgb.data.len())
                        .filter(|&i| {
                            binned.rgb.data[i] != reference.rgb.data[i]
                                || binned.depth.data[i] != reference.depth.data[i]
                                || binned.labels.data[i] != reference.labels.data[i]
                        })
                        .collect();
                    let show = |i: &usize| {
                        format!(
                            "pixel {i}: rgb {:?} / {:?}, label {} / {}, depth {} / {}",
                            binned.rgb.data[*i],
                            reference.rgb.data[*i],
                            binned.labels.data[*i],
                            reference.labels.data[*i],
                            binned.depth.data[*i],
                            reference.depth.data[*i]
                        )
                    };
                    assert!(
                        differ.is_empty(),
                        "{} tick {tick} camera {}: {} pixels differ (bins / pipeline), first {:?}",
                        task.name(),
                        cam.name,
                        differ.len(),
                        differ.iter().take(3).map(show).collect::<Vec<_>>()
                    );
                    frames += 1;
                }
            }
            tick += 1;
        };
        execute_expert(&mut episode, &Executor::default(), &mut compare);
    }
    assert!(frames > 100, "{frames} frames compared");
}

/// Every task's expert demo through one `Renderer`, the four cameras every third
/// tick (the arm, doors, drawers, lids and items moving, the lamp lighting up): the
/// same pixels as rendering each frame afresh.
#[test]
fn the_renderer_gives_the_pixels_of_a_fresh_render() {
    let mut phases = RenderPhases::default();
    for (k, task) in nrvlm_sim::tasks::ALL.iter().enumerate() {
        let mut episode = LiveEpisode::spawn(task.name(), 0, 100 + k as u64).expect("registry tasks spawn");
        let mut renderer = Renderer::new();
        let mut tick = 0usize;
        let mut compare = |scene: &nrvlm_sim::scene::Scene, _: &nrvlm_sim::motion::Frame| {
            if tick.is_multiple_of(3) {
                for cam in scene.cameras() {
                    let fresh = render(&scene.world, &cam, &scene.appearance, &scene.light);
                    let cached = scene.render_with(&mut renderer, &cam, &mut phases);
                    assert!(fresh == cached, "{} tick {tick} camera {}", task.name(), cam.name);
                }
            }
            tick += 1;
        };
        execute_expert(&mut episode, &Executor::default(), &mut compare);
    }
    // The kept frames gave a good share of the pixels.
    assert!(
        phases.reused_pixels * 4 > phases.pixels,
        "{} of {} pixels reused",
        phases.reused_pixels,
        phases.pixels
    );
}

/// A cube that flies past a low camera, from behind it into view and across the floor,
/// under a grazing light that casts its shadow far from where the cube is seen (and
/// from where it is, into tiles its box never reaches): a fresh render gives the query
/// pipeline's pixels, and a `Renderer` redraws exactly those at every position.
#[test]
fn the_renderer_follows_long_shadows_and_boxes_behind_the_camera() {
    use nalgebra::{Point3, Vector3};
    use nrvlm_sim::camera::{Camera, Intrinsics};
    use nrvlm_sim::render::{Appearance, Light};
    use rapier3d::prelude::*;

    let mut world = PhysicsWorld::new();
    let floor = world.insert_body(RigidBodyBuilder::fixed());
    let floor_c = world.colliders.insert_with_parent(
        ColliderBuilder::cuboid(4.0, 4.0, 0.01).translation(Vector::new(0.0, 0.0, -0.01)),
        floor,
        &mut world.bodies,
    );
    let cube = world.insert_body(RigidBodyBuilder::kinematic_position_based());
    let cube_c =
        world
            .colliders
            .insert_with_parent(ColliderBuilder::cuboid(0.1, 0.1, 0.1), cube, &mut world.bodies);
    let mut look = Appearance::default();
    look.set(floor_c, [200, 200, 200], 1);
    look.set(cube_c, [200, 60, 40], 2);
    let light = Light {
        direction: Vector3::new(1.0, 0.4, -0.25).normalize(),
        ambient: 0.3,
        shadows: true,
    };
    let camera = Camera::look_at(
        "low",
        Intrinsics::from_fov(64, 48, 70f64.to_radians()),
        Point3::new(0.0, 0.0, 0.3),
        Point3::new(2.0, 0.0, 0.0),
        Vector3::z(),
    );
    let mut renderer = Renderer::new();
    let mut phases = RenderPhases::default();
    for k in 0..40 {
        // From 1 m behind the eye (x = -1) to 2.9 m in front of it, drifting sideways.
        let x = -1.0 + 0.1 * k as f32;
        world.bodies[cube].set_position(Pose::translation(x, 0.3 * (0.4 * k as f32).sin(), 0.35), true);
        world.step();
        let fresh = render(&world, &camera, &look, &light);
        let reference = render_through_pipeline(&world, &camera, &look, &light, &mut RenderPhases::default());
        assert!(
            fresh == reference,
            "position {k} (x = {x}): bins and pipeline differ"
        );
        let kept = renderer.render(&world, &camera, &look, &light, &mut phases);
        assert!(
            fresh == kept,
            "position {k} (x = {x}): the renderer's frame differs"
        );
    }
    assert!(phases.reused_pixels * 4 > phases.pixels, "{phases:?}");
}
