//! A wine bottle with a screw cap, modelled on RLBench's open_wine_bottle: the bottle is
//! fixed on the table, the cap turns on a revolute joint about the bottle's axis with a
//! little friction; once unscrewed far enough the task frees it (removes the joint) and
//! it can be lifted off.

use nalgebra::{Isometry3, Point3, Vector3};
use rapier3d::prelude::*;

use super::joint_coordinate;
use crate::convert::{from_pose, to_pose};

/// Bottle geometry (m).
pub const BODY_RADIUS: f64 = 0.035;
pub const BODY_HEIGHT: f64 = 0.17;
pub const NECK_RADIUS: f64 = 0.014;
pub const NECK_HEIGHT: f64 = 0.07;
pub const CAP_RADIUS: f64 = 0.017;
pub const CAP_HEIGHT: f64 = 0.03;
const CAP_FRICTION: f64 = 0.05;

#[derive(Clone, Debug)]
pub struct WineBottle {
    pub bottle: RigidBodyHandle,
    pub bottle_parts: Vec<ColliderHandle>,
    pub cap: RigidBodyHandle,
    pub cap_collider: ColliderHandle,
    /// The cap's screw joint, until the cap comes free.
    pub joint: Option<MultibodyJointHandle>,
    /// World position of the neck's top centre.
    pub neck_top: Vector3<f64>,
}

impl WineBottle {
    /// How far the cap has been unscrewed (rad, anticlockwise seen from above); once
    /// freed, the last value is kept by the caller.
    pub fn cap_angle(&self, world: &PhysicsWorld) -> f64 {
        self.joint.map_or(f64::NAN, |j| joint_coordinate(world, j, 3))
    }

    /// World position of the cap's centre.
    pub fn cap_position(&self, world: &PhysicsWorld) -> Vector3<f64> {
        from_pose(world.bodies[self.cap].position()).translation.vector
    }

    /// Frees the cap from the bottle.
    pub fn free_cap(&mut self, world: &mut PhysicsWorld) {
        if let Some(j) = self.joint.take() {
            world.remove_multibody_joint(j);
        }
    }
}

pub fn build_wine_bottle(world: &mut PhysicsWorld, pose: &Isometry3<f64>) -> WineBottle {
    let bottle = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(pose)));
    let up = Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0);
    let mut bottle_parts = Vec::new();
    for (radius, half, centre) in [
        (BODY_RADIUS, BODY_HEIGHT / 2.0, BODY_HEIGHT / 2.0),
        (0.025, 0.015, BODY_HEIGHT + 0.015),
        (NECK_RADIUS, NECK_HEIGHT / 2.0, BODY_HEIGHT + NECK_HEIGHT / 2.0),
    ] {
        bottle_parts.push(
            world.colliders.insert_with_parent(
                ColliderBuilder::cylinder(half as f32, radius as f32)
                    .rotation(up)
                    .translation(Vector::new(0.0, 0.0, centre as f32)),
                bottle,
                &mut world.bodies,
            ),
        );
    }
    let neck_top_local = Vector3::new(0.0, 0.0, BODY_HEIGHT + NECK_HEIGHT);
    // The cap sits on the neck's top (not around it), so it separates cleanly once freed.
    let cap_local = neck_top_local + Vector3::new(0.0, 0.0, CAP_HEIGHT / 2.0 + 0.001);
    let cap_pose = pose * Isometry3::translation(cap_local.x, cap_local.y, cap_local.z);
    let cap = world.insert_body(
        RigidBodyBuilder::dynamic()
            .can_sleep(false)
            .pose(to_pose(&cap_pose)),
    );
    let cap_collider = world.colliders.insert_with_parent(
        ColliderBuilder::cylinder((CAP_HEIGHT / 2.0) as f32, CAP_RADIUS as f32)
            .rotation(up)
            .density(800.0)
            .friction(1.2),
        cap,
        &mut world.bodies,
    );
    let joint = RevoluteJointBuilder::new(Vector::Z)
        .local_anchor1(Vector::new(
            cap_local.x as f32,
            cap_local.y as f32,
            cap_local.z as f32,
        ))
        .local_anchor2(Vector::ZERO)
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(0.0, 50.0)
        .motor_max_force(CAP_FRICTION as f32)
        .contacts_enabled(false);
    let joint = world
        .insert_multibody_joint(bottle, cap, joint)
        .expect("a cap on a fixed bottle is a valid multibody tree");
    WineBottle {
        bottle,
        bottle_parts,
        cap,
        cap_collider,
        joint: Some(joint),
        neck_top: (pose * Point3::from(neck_top_local)).coords,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cap_turns_on_the_neck_and_comes_off_once_freed() {
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::new(0.0, 0.0, -9.81);
        let mut b = build_wine_bottle(&mut w, &Isometry3::translation(0.5, 0.0, 0.0));
        for _ in 0..60 {
            let cap = &mut w.bodies[b.cap];
            cap.reset_torques(true);
            cap.add_torque(Vector::new(0.0, 0.0, 0.2), true);
            w.step();
        }
        assert!(b.cap_angle(&w) > 0.5, "cap turned {}", b.cap_angle(&w));
        let on = b.cap_position(&w);
        assert!((on.z - b.neck_top.z).abs() < 0.02);
        b.free_cap(&mut w);
        for _ in 0..30 {
            let cap = &mut w.bodies[b.cap];
            cap.reset_forces(true);
            cap.add_force(Vector::new(0.0, 0.0, 2.0), true);
            w.step();
        }
        assert!(b.cap_position(&w).z > on.z + 0.05, "freed cap did not lift");
    }
}
