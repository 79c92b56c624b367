//! A spring-return push button (prismatic, -7..+3 mm, force-based position motor),
//! modelled on RLBench's push_button.

use nalgebra::{Isometry3, Vector3};
use rapier3d::prelude::*;

use crate::convert::{from_pose, to_pose, to_vector};

/// Button travel (m): pressed down to -7 mm, resting at 0, up to +3 mm.
pub const BUTTON_LIMITS: [f64; 2] = [-0.007, 0.003];

/// A push button on a fixed base: pressing it down moves it along -z against a spring.
#[derive(Clone, Debug)]
pub struct Button {
    pub base: RigidBodyHandle,
    pub cap: RigidBodyHandle,
    pub joint: MultibodyJointHandle,
    rest: Vector3<f64>,
    up: Vector3<f64>,
}

impl Button {
    /// Displacement of the cap along its axis (m): negative when pressed.
    pub fn displacement(&self, world: &PhysicsWorld) -> f64 {
        let p = from_pose(world.bodies[self.cap].position()).translation.vector;
        (p - self.rest).dot(&self.up)
    }
}

/// Builds a button whose base sits at `pose` (z up) with a cap of `radius`.
pub fn build_button(world: &mut PhysicsWorld, pose: &Isometry3<f64>, radius: f32) -> Button {
    let base = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(pose)));
    world.colliders.insert_with_parent(
        ColliderBuilder::cuboid(radius + 0.02, radius + 0.02, 0.01).translation(Vector::new(0.0, 0.0, 0.01)),
        base,
        &mut world.bodies,
    );
    let rest_local = Vector::new(0.0, 0.0, 0.03);
    let rest = pose * Isometry3::translation(0.0, 0.0, f64::from(rest_local.z));
    let cap = world.insert_body(RigidBodyBuilder::dynamic().can_sleep(false).pose(to_pose(&rest)));
    world.colliders.insert_with_parent(
        ColliderBuilder::cylinder(0.008, radius)
            .rotation(to_vector(&(Vector3::x() * std::f64::consts::FRAC_PI_2)))
            .density(500.0),
        cap,
        &mut world.bodies,
    );
    let joint = PrismaticJointBuilder::new(Vector::Z)
        .local_anchor1(rest_local)
        .local_anchor2(Vector::ZERO)
        .limits([BUTTON_LIMITS[0] as f32, BUTTON_LIMITS[1] as f32])
        // RLBench's spring: K 250, C 6.25, as a force-based position motor.
        .motor_model(MotorModel::ForceBased)
        .motor_position(0.0, 250.0, 6.25)
        .contacts_enabled(false);
    let joint = world
        .insert_multibody_joint(base, cap, joint)
        .expect("a button on a fixed base is a valid multibody tree");
    Button {
        base,
        cap,
        joint,
        rest: rest.translation.vector,
        up: pose.rotation * Vector3::z(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world() -> PhysicsWorld {
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::new(0.0, 0.0, -9.81);
        w
    }

    #[test]
    fn the_button_is_pressed_and_springs_back() {
        let mut w = world();
        let button = build_button(&mut w, &Isometry3::translation(0.5, 0.1, 0.75), 0.025);
        for _ in 0..60 {
            w.step();
        }
        assert!(
            button.displacement(&w).abs() < 1e-3,
            "rest {}",
            button.displacement(&w)
        );
        for _ in 0..60 {
            let cap = &mut w.bodies[button.cap];
            cap.reset_forces(true);
            cap.add_force(Vector::new(0.0, 0.0, -20.0), true);
            w.step();
        }
        let pressed = button.displacement(&w);
        assert!(
            pressed < -0.003 && pressed > BUTTON_LIMITS[0] - 0.002,
            "pressed {pressed}"
        );
        w.bodies[button.cap].reset_forces(true);
        for _ in 0..120 {
            w.step();
        }
        assert!(
            button.displacement(&w).abs() < 1e-3,
            "did not return: {}",
            button.displacement(&w)
        );
    }
}
