//! A grill with a lid hinged at the back, modelled on RLBench's open_grill: the lid
//! turns 0..60 degrees about a horizontal hinge with a friction motor (it stays where it
//! is left) and carries an upright fin handle near its front edge.
//!
//! Object frame: the front faces -x (towards the robot), the hinge runs along y at the
//! back top edge; the base is at z = 0.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

use super::joint_coordinate;
use crate::convert::{from_pose, to_pose, to_vector};

pub const LID_MAX: f64 = 60.0 * std::f64::consts::PI / 180.0;
pub const LID_FRICTION: f64 = 0.5;
const LID_THICKNESS: f64 = 0.012;
/// The fin handle (lid frame): distance from the front edge, height above the lid.
const FIN_FROM_FRONT: f64 = 0.05;
const FIN_HALF: [f64; 3] = [0.006, 0.05, 0.035];

#[derive(Clone, Debug)]
pub struct Grill {
    pub base: RigidBodyHandle,
    pub body_parts: Vec<ColliderHandle>,
    pub lid: RigidBodyHandle,
    pub joint: MultibodyJointHandle,
    pub lid_panel: ColliderHandle,
    pub handle: ColliderHandle,
    /// World pose of the hinge's centre; its y axis is the hinge axis.
    pub hinge: Isometry3<f64>,
    /// The handle fin's centre in the lid frame.
    pub handle_local: Point3<f64>,
}

impl Grill {
    pub fn angle(&self, world: &PhysicsWorld) -> f64 {
        joint_coordinate(world, self.joint, 3)
    }

    /// The world pose `pose` would have if carried with the lid from closed to `angle`.
    pub fn carried(&self, pose: &Isometry3<f64>, angle: f64) -> Isometry3<f64> {
        let turn = UnitQuaternion::from_axis_angle(&(self.hinge.rotation * Vector3::y_axis()), angle);
        let about = Isometry3::from_parts(self.hinge.translation, turn)
            * Translation3::from(-self.hinge.translation.vector);
        about * pose
    }

    /// The handle fin's centre in the world with the lid closed.
    pub fn handle_closed(&self) -> Vector3<f64> {
        (self.hinge * self.handle_local).coords
    }

    pub fn handle_now(&self, world: &PhysicsWorld) -> Vector3<f64> {
        from_pose(world.colliders[self.handle].position())
            .translation
            .vector
    }
}

/// Builds the grill: `half` = (depth, width, height) half extents of the body.
pub fn build_grill(world: &mut PhysicsWorld, pose: &Isometry3<f64>, half: [f64; 3]) -> Grill {
    let base = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(pose)));
    let [hx, hy, hz] = half;
    let body_parts = vec![world.colliders.insert_with_parent(
        ColliderBuilder::cuboid(hx as f32, hy as f32, hz as f32)
            .translation(Vector::new(0.0, 0.0, hz as f32)),
        base,
        &mut world.bodies,
    )];
    let hinge_local = Vector3::new(hx, 0.0, 2.0 * hz);
    let hinge = pose * Translation3::from(hinge_local);
    let lid = world.insert_body(RigidBodyBuilder::dynamic().can_sleep(false).pose(to_pose(&hinge)));
    let lid_panel = world.colliders.insert_with_parent(
        ColliderBuilder::cuboid(hx as f32, hy as f32, (LID_THICKNESS / 2.0) as f32)
            .translation(Vector::new(-hx as f32, 0.0, (LID_THICKNESS / 2.0) as f32))
            .density(400.0),
        lid,
        &mut world.bodies,
    );
    let handle_local = Point3::new(-2.0 * hx + FIN_FROM_FRONT, 0.0, LID_THICKNESS + FIN_HALF[2]);
    let handle = world.colliders.insert_with_parent(
        ColliderBuilder::cuboid(FIN_HALF[0] as f32, FIN_HALF[1] as f32, FIN_HALF[2] as f32)
            .translation(to_vector(&handle_local.coords))
            .density(400.0)
            .friction(1.2),
        lid,
        &mut world.bodies,
    );
    // Turning about +y lifts the front edge.
    let joint = RevoluteJointBuilder::new(Vector::Y)
        .local_anchor1(to_vector(&hinge_local))
        .local_anchor2(Vector::ZERO)
        .limits([0.0, LID_MAX as f32])
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(0.0, 5000.0)
        .motor_max_force(LID_FRICTION as f32)
        .contacts_enabled(false);
    let joint = world
        .insert_multibody_joint(base, lid, joint)
        .expect("a lid on a fixed grill is a valid multibody tree");
    Grill {
        base,
        body_parts,
        lid,
        joint,
        lid_panel,
        handle,
        hinge: Isometry3::from_parts(hinge.translation, UnitQuaternion::from(pose.rotation)),
        handle_local: Point3::from(handle_local.coords),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lid_stays_shut_and_carried_poses_follow_it() {
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::new(0.0, 0.0, -9.81);
        let g = build_grill(&mut w, &Isometry3::translation(0.6, 0.0, 0.0), [0.12, 0.15, 0.06]);
        for _ in 0..60 {
            w.step();
        }
        assert!(g.angle(&w).abs() < 0.01);
        assert!((g.handle_now(&w) - g.handle_closed()).norm() < 1e-3);
        super::super::set_joint_coordinate(&mut w, g.joint, 0.5);
        w.step();
        let carried = g.carried(
            &Isometry3::from_parts(g.handle_closed().into(), UnitQuaternion::identity()),
            0.5,
        );
        assert!((g.handle_now(&w) - carried.translation.vector).norm() < 0.01);
        // The friction holds the opened lid up.
        for _ in 0..60 {
            w.step();
        }
        assert!((g.angle(&w) - 0.5).abs() < 0.02, "lid fell to {}", g.angle(&w));
    }
}
