//! A two-handled tap, modelled on RLBench's turn_tap: a fixed body with a spout and two
//! lever handles, each on a revolute joint about the vertical with a friction-like
//! velocity motor, turned by closing the fingers around the lever and rotating the hand.

use nalgebra::{Isometry3, Translation3, Vector3};
use rapier3d::prelude::*;

use super::joint_coordinate;
use crate::convert::{from_pose, to_pose};

/// Torque (Nm) a handle's friction resists before it turns.
pub const TAP_FRICTION: f64 = 0.12;
/// Height of the levers' centre above the tap's base (m).
pub const LEVER_HEIGHT: f64 = 0.09;
/// Lever half extents (m) at the default length: long along the handle's local y (towards the other handle),
/// so the hand closing across it spans the tap's x and clears the column.
pub const LEVER_HALF: [f64; 3] = [0.009, 0.045, 0.008];
/// Distance of each handle from the tap's centre along its local y (m).
pub const HANDLE_OFFSET: f64 = 0.11;

/// One handle of the tap.
#[derive(Clone, Debug)]
pub struct TapHandle {
    pub body: RigidBodyHandle,
    pub joint: MultibodyJointHandle,
    pub lever: ColliderHandle,
    pub stem: ColliderHandle,
}

impl TapHandle {
    /// The handle's rotation from its start (rad, counter-clockwise seen from above).
    pub fn angle(&self, world: &PhysicsWorld) -> f64 {
        joint_coordinate(world, self.joint, 3)
    }

    /// World pose of the lever's centre.
    pub fn lever_pose(&self, world: &PhysicsWorld) -> Isometry3<f64> {
        from_pose(world.colliders[self.lever].position())
    }
}

/// The tap: `handles[0]` is the left one (local +y), `handles[1]` the right one.
#[derive(Clone, Debug)]
pub struct Tap {
    pub base: RigidBodyHandle,
    pub body_parts: Vec<ColliderHandle>,
    pub handles: [TapHandle; 2],
}

/// Builds the tap with its base centre at `pose` (z up; the spout points along local -x).
/// Builds the tap; `lever_half_length` (m) sets the levers' reach (RLBench's is ~4.5 cm).
pub fn build_tap(world: &mut PhysicsWorld, pose: &Isometry3<f64>, lever_half_length: f64) -> Tap {
    let base = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(pose)));
    let mut body_parts = Vec::new();
    let mut add = |world: &mut PhysicsWorld, centre: [f32; 3], half: [f32; 3]| {
        let c = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(half[0], half[1], half[2]).translation(Vector::from(centre)),
            base,
            &mut world.bodies,
        );
        body_parts.push(c);
    };
    // Plinth, column and spout, all below the hand when it holds a lever.
    add(world, [0.0, 0.0, 0.01], [0.05, 0.16, 0.01]);
    add(world, [0.0, 0.0, 0.07], [0.02, 0.02, 0.05]);
    add(world, [-0.05, 0.0, 0.108], [0.05, 0.012, 0.012]);
    let handles = [1.0, -1.0].map(|side| {
        let anchor = Vector::new(0.0, (side * HANDLE_OFFSET) as f32, 0.02);
        let start = pose * Translation3::new(0.0, side * HANDLE_OFFSET, 0.02);
        let body = world.insert_body(RigidBodyBuilder::dynamic().can_sleep(false).pose(to_pose(&start)));
        // A thin stem, so the closing fingers pass either side of it below the lever.
        let stem_half = ((LEVER_HEIGHT - 0.02) / 2.0) as f32;
        let stem = world.colliders.insert_with_parent(
            ColliderBuilder::cylinder(stem_half, 0.005)
                .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .translation(Vector::new(0.0, 0.0, stem_half))
                .density(500.0),
            body,
            &mut world.bodies,
        );
        let [lx, _, lz] = LEVER_HALF.map(|v| v as f32);
        let ly = lever_half_length as f32;
        let lever = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(lx, ly, lz)
                .translation(Vector::new(0.0, 0.0, (LEVER_HEIGHT - 0.02) as f32))
                .density(500.0),
            body,
            &mut world.bodies,
        );
        let joint = RevoluteJointBuilder::new(Vector::Z)
            .local_anchor1(anchor)
            .local_anchor2(Vector::ZERO)
            .limits([-3.0, 3.0])
            .motor_model(MotorModel::ForceBased)
            .motor_velocity(0.0, 50.0)
            .motor_max_force(TAP_FRICTION as f32)
            .contacts_enabled(false);
        let joint = world
            .insert_multibody_joint(base, body, joint)
            .expect("a handle on a fixed base is a valid multibody tree");
        TapHandle {
            body,
            joint,
            lever,
            stem,
        }
    });
    Tap {
        base,
        body_parts,
        handles,
    }
}

/// World position of a tap handle's lever centre before it turns.
pub fn lever_position(pose: &Isometry3<f64>, side: f64) -> Vector3<f64> {
    (pose * nalgebra::Point3::new(0.0, side * HANDLE_OFFSET, LEVER_HEIGHT)).coords
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_handle_holds_against_a_small_torque_and_turns_under_a_large_one() {
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::new(0.0, 0.0, -9.81);
        let tap = build_tap(&mut w, &Isometry3::translation(0.5, 0.0, 0.0), LEVER_HALF[1]);
        let lever = tap.handles[0].lever_pose(&w).translation.vector;
        assert!((lever - lever_position(&Isometry3::translation(0.5, 0.0, 0.0), 1.0)).norm() < 1e-4);
        for (torque, turns) in [(0.5 * TAP_FRICTION, false), (4.0 * TAP_FRICTION, true)] {
            let start = tap.handles[0].angle(&w);
            for _ in 0..120 {
                let b = &mut w.bodies[tap.handles[0].body];
                b.reset_torques(true);
                b.add_torque(Vector::new(0.0, 0.0, torque as f32), true);
                w.step();
            }
            let turned = tap.handles[0].angle(&w) - start;
            assert_eq!(turned > 0.2, turns, "torque {torque}: turned {turned}");
        }
        assert!(tap.handles[1].angle(&w).abs() < 1e-3);
    }
}
