//! Interim simulator benchmark until `nrvlm-sim bench` exists:
//! `cargo run --release -p nrvlm-sim --example bench`.
//! Prints physics steps per second (arm + three-drawer cabinet, single thread) and the
//! time of one four-camera 128x128 RGB-D + label frame (single thread and all cores).

use std::time::Instant;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use nrvlm_sim::camera::{Camera, Intrinsics};
use nrvlm_sim::objects::build_cabinet;
use nrvlm_sim::panda;
use nrvlm_sim::render::{render, Appearance, Light};
use nrvlm_sim::robot::Robot;
use rapier3d::prelude::*;

fn main() {
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::new(0.0, 0.0, -9.81);
    let robot = Robot::build(&mut w, &Isometry3::identity());
    robot.teleport(&mut w, &panda::home(), panda::FINGER_TRAVEL);
    let pose = Isometry3::from_parts(
        Translation3::new(0.885, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI),
    );
    build_cabinet(&mut w, &pose, [0.0, 0.1, 0.0]);

    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("thread pool");
    let steps = 20_000;
    let t = Instant::now();
    one.install(|| {
        for i in 0..steps {
            // Keep the arm moving so nothing sleeps.
            let mut q = panda::home();
            q[0] = 0.3 * (i as f64 * 0.01).sin();
            robot.command(&mut w, &q, panda::FINGER_TRAVEL);
            w.step();
        }
    });
    let per_s = steps as f64 / t.elapsed().as_secs_f64();
    println!(
        "physics: {per_s:.0} steps/s single thread ({} colliders, dt 1/60)",
        w.colliders.len()
    );

    let cameras: Vec<Camera> = (0..4)
        .map(|i| {
            Camera::look_at(
                "bench",
                Intrinsics::from_fov(128, 128, 50f64.to_radians()),
                Point3::new(1.5, -0.8 + 0.5 * f64::from(i), 1.3),
                Point3::new(0.5, 0.0, 0.3),
                Vector3::z(),
            )
        })
        .collect();
    let look = Appearance::default();
    let frames = 20;
    let time_frames = || {
        let t = Instant::now();
        for _ in 0..frames {
            for c in &cameras {
                std::hint::black_box(render(&w, c, &look, &Light::default()));
            }
        }
        t.elapsed().as_secs_f64() * 1e3 / f64::from(frames)
    };
    let single = one.install(time_frames);
    let all = time_frames();
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    println!(
        "render: {single:.1} ms per four-camera 128x128 frame single thread, {all:.1} ms on {cores} threads"
    );
}
