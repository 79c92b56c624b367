//! An umbrella standing in an umbrella stand, modelled on RLBench's
//! take_umbrella_out_of_umbrella_stand: the stand is a fixed open tube, the umbrella a
//! free body (shaft, furled canopy, handle) registered as graspable by the task.

use nalgebra::{Isometry3, Point3, Vector3};
use rapier3d::prelude::*;

use crate::convert::{from_pose, to_pose};

/// Stand geometry (m): inner radius and height of the tube.
pub const STAND_RADIUS: f64 = 0.055;
pub const STAND_HEIGHT: f64 = 0.18;
/// Umbrella geometry (m): the shaft's length from tip to the handle's base.
pub const UMBRELLA_LENGTH: f64 = 0.34;
pub const HANDLE_LENGTH: f64 = 0.08;

/// The stand and its umbrella.
#[derive(Clone, Debug)]
pub struct UmbrellaStand {
    pub stand: RigidBodyHandle,
    pub stand_parts: Vec<ColliderHandle>,
    pub umbrella: RigidBodyHandle,
    pub canopy: Vec<ColliderHandle>,
    pub handle: ColliderHandle,
    /// World position of the stand's top centre.
    pub top: Vector3<f64>,
}

impl UmbrellaStand {
    /// World position of the umbrella's tip (its lowest point when upright).
    pub fn tip(&self, world: &PhysicsWorld) -> Vector3<f64> {
        (from_pose(world.bodies[self.umbrella].position()) * Point3::new(0.0, 0.0, -UMBRELLA_LENGTH / 2.0))
            .coords
    }

    /// World position of the handle's centre.
    pub fn handle_position(&self, world: &PhysicsWorld) -> Vector3<f64> {
        from_pose(world.colliders[self.handle].position())
            .translation
            .vector
    }
}

/// Builds the stand with its base centre at `pose` and the umbrella upright in it.
pub fn build_umbrella_stand(world: &mut PhysicsWorld, pose: &Isometry3<f64>) -> UmbrellaStand {
    let stand = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(pose)));
    let mut stand_parts = Vec::new();
    // A base disk and twelve staves around the tube.
    stand_parts.push(
        world.colliders.insert_with_parent(
            ColliderBuilder::cylinder(0.01, (STAND_RADIUS + 0.02) as f32)
                .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .translation(Vector::new(0.0, 0.0, 0.01)),
            stand,
            &mut world.bodies,
        ),
    );
    let staves = 12;
    for k in 0..staves {
        let a = k as f64 * std::f64::consts::TAU / staves as f64;
        let r = STAND_RADIUS + 0.008;
        stand_parts.push(
            world.colliders.insert_with_parent(
                ColliderBuilder::cuboid(0.008, 0.016, (STAND_HEIGHT / 2.0) as f32)
                    .rotation(Vector::new(0.0, 0.0, a as f32))
                    .translation(Vector::new(
                        (r * a.cos()) as f32,
                        (r * a.sin()) as f32,
                        (STAND_HEIGHT / 2.0) as f32,
                    )),
                stand,
                &mut world.bodies,
            ),
        );
    }
    let centre = pose * Point3::new(0.0, 0.0, 0.021 + UMBRELLA_LENGTH / 2.0);
    let umbrella = world.insert_body(
        RigidBodyBuilder::dynamic()
            .can_sleep(false)
            .pose(to_pose(&Isometry3::from_parts(
                centre.coords.into(),
                pose.rotation,
            )))
            .angular_damping(1.0),
    );
    let along_z = Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0);
    let half = (UMBRELLA_LENGTH / 2.0) as f32;
    // The shaft, the furled canopy round its lower two thirds, and the handle on top.
    let canopy = vec![
        world.colliders.insert_with_parent(
            ColliderBuilder::cylinder(half, 0.008)
                .rotation(along_z)
                .density(600.0),
            umbrella,
            &mut world.bodies,
        ),
        world.colliders.insert_with_parent(
            ColliderBuilder::cylinder(0.1, 0.03)
                .rotation(along_z)
                .translation(Vector::new(0.0, 0.0, -half + 0.13))
                .density(150.0),
            umbrella,
            &mut world.bodies,
        ),
    ];
    let handle = world.colliders.insert_with_parent(
        ColliderBuilder::cylinder((HANDLE_LENGTH / 2.0) as f32, 0.013)
            .rotation(along_z)
            .translation(Vector::new(0.0, 0.0, half + (HANDLE_LENGTH / 2.0) as f32))
            .density(500.0)
            .friction(1.2),
        umbrella,
        &mut world.bodies,
    );
    UmbrellaStand {
        stand,
        stand_parts,
        umbrella,
        canopy,
        handle,
        top: (pose * Point3::new(0.0, 0.0, STAND_HEIGHT)).coords,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_umbrella_stays_in_its_stand() {
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::new(0.0, 0.0, -9.81);
        let s = build_umbrella_stand(&mut w, &Isometry3::translation(0.5, 0.2, 0.0));
        for _ in 0..180 {
            w.step();
        }
        let tip = s.tip(&w);
        assert!(tip.z < 0.05 && (tip.xy() - Vector3::new(0.5, 0.2, 0.0).xy()).norm() < STAND_RADIUS);
        let handle = s.handle_position(&w);
        assert!(handle.z > STAND_HEIGHT + 0.15, "handle at {handle}");
    }
}
