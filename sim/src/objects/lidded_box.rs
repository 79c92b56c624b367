//! A base with a hinged lid: RLBench's close_box (a box whose lid starts open at 135.5
//! degrees) and close_laptop_lid (a thin base whose screen starts at 105 degrees). The
//! lid turns about a hinge on the base's local -x edge, starts open on its stop, and is
//! free apart from light damping, so once pushed past upright it falls shut.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

use super::{joint_coordinate, set_joint_coordinate};
use crate::convert::{to_pose, to_vector};

/// The box lid's open stop (rad), RLBench's 135.5 degrees.
pub const LID_OPEN_ANGLE: f64 = 135.5 * std::f64::consts::PI / 180.0;
/// The laptop screen's open stop (rad), RLBench's 105 degrees.
pub const SCREEN_OPEN_ANGLE: f64 = 105.0 * std::f64::consts::PI / 180.0;
const WALL: f64 = 0.008;

/// Shape of a lidded base.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LidSpec {
    /// Base half extents (m); the lid covers the base's top.
    pub half: [f64; 3],
    /// Walls around the base (a box) or a solid slab (a laptop).
    pub walls: bool,
    pub lid_thickness: f64,
    /// Where the lid starts, on its open stop (rad).
    pub open_angle: f64,
}

impl LidSpec {
    /// A box of the given half extents (RLBench's is about 0.1 x 0.1 x 0.05).
    pub fn open_box(half: [f64; 3]) -> Self {
        LidSpec {
            half,
            walls: true,
            lid_thickness: 0.01,
            open_angle: LID_OPEN_ANGLE,
        }
    }

    /// A laptop: a slab base and a thin screen.
    pub fn laptop(half_width: f64, half_depth: f64) -> Self {
        LidSpec {
            half: [half_depth, half_width, 0.01],
            walls: false,
            lid_thickness: 0.008,
            open_angle: SCREEN_OPEN_ANGLE,
        }
    }
}

/// A lidded box.
#[derive(Clone, Debug)]
pub struct LiddedBox {
    pub base: RigidBodyHandle,
    pub lid: RigidBodyHandle,
    pub joint: MultibodyJointHandle,
    pub walls: Vec<ColliderHandle>,
    pub lid_collider: ColliderHandle,
    /// World pose of the hinge line's centre (x along the lid when closed, y along the hinge).
    pub hinge: Isometry3<f64>,
    pub spec: LidSpec,
}

impl LiddedBox {
    /// The lid's opening angle (rad): 0 closed, `spec.open_angle` fully open.
    pub fn angle(&self, world: &PhysicsWorld) -> f64 {
        joint_coordinate(world, self.joint, 3)
    }

    /// The lid's length from the hinge (m).
    pub fn lid_length(&self) -> f64 {
        2.0 * self.spec.half[0]
    }

    /// World direction from the hinge along the lid at opening `angle`.
    pub fn lid_direction(&self, angle: f64) -> Vector3<f64> {
        self.hinge.rotation * Vector3::new(angle.cos(), 0.0, angle.sin())
    }

    /// World normal of the lid's outer (top when closed) face at opening `angle`.
    pub fn lid_normal(&self, angle: f64) -> Vector3<f64> {
        self.hinge.rotation * Vector3::new(-angle.sin(), 0.0, angle.cos())
    }
}

/// Builds the base with its bottom centre at `pose` (z up), the hinge on local -x.
pub fn build_lidded_box(world: &mut PhysicsWorld, pose: &Isometry3<f64>, spec: LidSpec) -> LiddedBox {
    let base = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(pose)));
    let [hx, hy, hz] = spec.half;
    let parts: Vec<(Vector3<f64>, Vector3<f64>)> = if spec.walls {
        vec![
            (
                Vector3::new(0.0, 0.0, WALL / 2.0),
                Vector3::new(hx, hy, WALL / 2.0),
            ),
            (
                Vector3::new(-hx + WALL / 2.0, 0.0, hz),
                Vector3::new(WALL / 2.0, hy, hz),
            ),
            (
                Vector3::new(hx - WALL / 2.0, 0.0, hz),
                Vector3::new(WALL / 2.0, hy, hz),
            ),
            (
                Vector3::new(0.0, -hy + WALL / 2.0, hz),
                Vector3::new(hx, WALL / 2.0, hz),
            ),
            (
                Vector3::new(0.0, hy - WALL / 2.0, hz),
                Vector3::new(hx, WALL / 2.0, hz),
            ),
        ]
    } else {
        vec![(Vector3::new(0.0, 0.0, hz), Vector3::new(hx, hy, hz))]
    };
    let walls = parts
        .iter()
        .map(|(c, h)| {
            world.colliders.insert_with_parent(
                ColliderBuilder::cuboid(h.x as f32, h.y as f32, h.z as f32).translation(to_vector(c)),
                base,
                &mut world.bodies,
            )
        })
        .collect();
    // The lid body's origin is on the hinge line; closed, the lid extends along +x.
    let hinge_local = Vector3::new(-hx, 0.0, 2.0 * hz);
    let hinge = pose * Translation3::from(hinge_local);
    let lid = world.insert_body(
        RigidBodyBuilder::dynamic()
            .can_sleep(false)
            .pose(to_pose(&hinge))
            .angular_damping(0.3),
    );
    let lid_collider = world.colliders.insert_with_parent(
        ColliderBuilder::cuboid(hx as f32, hy as f32, (spec.lid_thickness / 2.0) as f32)
            .translation(Vector::new(hx as f32, 0.0, (spec.lid_thickness / 2.0) as f32))
            .density(400.0),
        lid,
        &mut world.bodies,
    );
    // Turning about -y lifts the +x edge.
    let joint = RevoluteJointBuilder::new(Vector::NEG_Y)
        .local_anchor1(to_vector(&hinge_local))
        .local_anchor2(Vector::ZERO)
        .limits([0.0, spec.open_angle as f32])
        .contacts_enabled(false);
    let joint = world
        .insert_multibody_joint(base, lid, joint)
        .expect("a lid on a fixed base is a valid multibody tree");
    set_joint_coordinate(world, joint, spec.open_angle);
    LiddedBox {
        base,
        lid,
        joint,
        walls,
        lid_collider,
        hinge: Isometry3::from_parts(hinge.translation, UnitQuaternion::from(pose.rotation)),
        spec,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_open_lid_rests_on_its_stop_and_a_closed_one_stays_shut() {
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::new(0.0, 0.0, -9.81);
        let b = build_lidded_box(
            &mut w,
            &Isometry3::translation(0.5, 0.0, 0.0),
            LidSpec::open_box([0.1, 0.1, 0.05]),
        );
        for _ in 0..120 {
            w.step();
        }
        assert!(
            (b.angle(&w) - LID_OPEN_ANGLE).abs() < 0.02,
            "lid at {}",
            b.angle(&w)
        );
        // The lid's far edge is where lid_direction says.
        let tip_expected = b.hinge.translation.vector + b.lid_direction(b.angle(&w)) * b.lid_length();
        let lid_pose = crate::convert::from_pose(w.bodies[b.lid].position());
        let tip = lid_pose * nalgebra::Point3::new(b.lid_length(), 0.0, 0.0);
        assert!(
            (tip.coords - tip_expected).norm() < 0.01,
            "tip {tip} vs {tip_expected}"
        );
        set_joint_coordinate(&mut w, b.joint, 0.3);
        for _ in 0..180 {
            w.step();
        }
        assert!(b.angle(&w) < 0.02, "lid did not fall shut: {}", b.angle(&w));
    }
}
