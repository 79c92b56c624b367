//! A door on a vertical hinge with a friction-like motor, in a housing: RLBench's
//! microwave (close_microwave), and its door in a frame (close_door, open_door). The
//! door may carry a lever handle on its own revolute joint with a return spring, and
//! may be locked (an over-strong friction motor) until a task unlocks it.
//!
//! Object frame: the closed door lies in the plane x = 0 with its outer face towards
//! -x, spanning y in [-w/2, w/2]; the hinge is the vertical line at y = +w/2. Opening
//! swings the free edge towards -x (towards a robot that the object faces), or, for a
//! door that `opens_away` (RLBench's door in a frame), towards +x.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

use super::{joint_coordinate, set_joint_coordinate};
use crate::convert::{to_pose, to_vector};

/// The housing around the door.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Housing {
    /// A hollow box `depth` deep behind the door (a microwave).
    Cabinet { depth: f64 },
    /// Two posts and a lintel (a door frame).
    Frame,
}

/// Shape and mechanics of a hinged door.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DoorSpec {
    pub width: f64,
    pub height: f64,
    pub thickness: f64,
    /// Height of the door's bottom edge above the object's base (m).
    pub bottom: f64,
    pub max_angle: f64,
    pub start_angle: f64,
    /// Torque (Nm) the hinge's friction resists.
    pub friction: f64,
    pub housing: Housing,
    /// A lever handle near the free edge, on a sprung revolute joint.
    pub handle: bool,
    /// Opening swings the free edge away from the outer face (+x) rather than toward it.
    pub opens_away: bool,
}

/// A lever handle on the door.
#[derive(Clone, Debug)]
pub struct DoorHandle {
    pub body: RigidBodyHandle,
    pub joint: MultibodyJointHandle,
    pub lever: ColliderHandle,
    pub stem: ColliderHandle,
}

/// Lever handle geometry (door frame): pivot height above the door's bottom as a
/// fraction of its height, distance of the pivot from the free edge, the lever's length
/// towards the hinge and its standoff from the door's outer face (m).
pub const HANDLE_HEIGHT: f64 = 0.42;
pub const HANDLE_FROM_EDGE: f64 = 0.05;
pub const LEVER_LENGTH: f64 = 0.1;
pub const LEVER_STANDOFF: f64 = 0.085;
/// The handle's travel (rad) and its return spring (Nm/rad).
pub const HANDLE_TRAVEL: f64 = 0.8;
const HANDLE_SPRING: f32 = 2.0;

/// A built hinged door.
#[derive(Clone, Debug)]
pub struct HingedDoor {
    pub base: RigidBodyHandle,
    pub door: RigidBodyHandle,
    pub joint: MultibodyJointHandle,
    pub panel: ColliderHandle,
    pub housing: Vec<ColliderHandle>,
    pub handle: Option<DoorHandle>,
    /// World pose of the hinge's bottom end (the object's rotation).
    pub hinge: Isometry3<f64>,
    pub spec: DoorSpec,
}

impl HingedDoor {
    /// Opening angle (rad): 0 closed.
    pub fn angle(&self, world: &PhysicsWorld) -> f64 {
        joint_coordinate(world, self.joint, 3)
    }

    /// The handle's turn (rad), 0 at rest.
    pub fn handle_angle(&self, world: &PhysicsWorld) -> f64 {
        self.handle
            .as_ref()
            .map_or(0.0, |h| joint_coordinate(world, h.joint, 3))
    }

    /// +1 when opening swings the free edge toward -x, -1 when away.
    fn swing(&self) -> f64 {
        if self.spec.opens_away {
            -1.0
        } else {
            1.0
        }
    }

    /// The world axis about which a positive opening turns the door.
    pub fn hinge_axis(&self) -> Vector3<f64> {
        self.hinge.rotation * (-Vector3::z() * self.swing())
    }

    /// World direction from the hinge to the free edge at opening `angle`.
    pub fn edge_direction(&self, angle: f64) -> Vector3<f64> {
        self.hinge.rotation * Vector3::new(-self.swing() * angle.sin(), -angle.cos(), 0.0)
    }

    /// World normal of the door's outer face at opening `angle`.
    pub fn outer_normal(&self, angle: f64) -> Vector3<f64> {
        self.hinge.rotation * Vector3::new(-angle.cos(), self.swing() * angle.sin(), 0.0)
    }

    /// A point on the outer face `along` m from the hinge, `up` m above the door's bottom.
    pub fn face_point(&self, angle: f64, along: f64, up: f64) -> Vector3<f64> {
        self.hinge.translation.vector
            + self.edge_direction(angle) * along
            + Vector3::z() * up
            + self.outer_normal(angle) * self.spec.thickness
    }

    /// Sets how hard the hinge holds (a lock is a very large friction).
    pub fn set_friction(&self, world: &mut PhysicsWorld, torque: f64) {
        if let Some((mb, link)) = world.multibody_joints.get_mut(self.joint) {
            if let Some(link) = mb.link_mut(link) {
                link.joint
                    .data
                    .set_motor_max_force(JointAxis::AngX, torque as f32);
            }
        }
    }
}

/// Builds the door and its housing with the object frame at `pose`.
pub fn build_hinged_door(world: &mut PhysicsWorld, pose: &Isometry3<f64>, spec: DoorSpec) -> HingedDoor {
    let base = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(pose)));
    let (w, h, t) = (spec.width, spec.height, spec.thickness);
    let wall = 0.012;
    let mut housing = Vec::new();
    let mut add_box = |world: &mut PhysicsWorld, centre: Vector3<f64>, half: Vector3<f64>| {
        housing.push(
            world.colliders.insert_with_parent(
                ColliderBuilder::cuboid(half.x as f32, half.y as f32, half.z as f32)
                    .translation(to_vector(&centre)),
                base,
                &mut world.bodies,
            ),
        );
    };
    let (bottom, top) = (spec.bottom, spec.bottom + h);
    match spec.housing {
        Housing::Cabinet { depth } => {
            let d = depth / 2.0;
            let hy = w / 2.0 + wall;
            // Bottom, top, back, left and right, leaving the front open for the door.
            add_box(
                world,
                Vector3::new(d, 0.0, bottom - wall / 2.0),
                Vector3::new(d, hy, wall / 2.0),
            );
            add_box(
                world,
                Vector3::new(d, 0.0, top + wall / 2.0),
                Vector3::new(d, hy, wall / 2.0),
            );
            add_box(
                world,
                Vector3::new(depth - wall / 2.0, 0.0, (bottom + top) / 2.0),
                Vector3::new(wall / 2.0, hy, h / 2.0),
            );
            for side in [1.0, -1.0] {
                add_box(
                    world,
                    Vector3::new(d, side * (w / 2.0 + wall / 2.0), (bottom + top) / 2.0),
                    Vector3::new(d, wall / 2.0, h / 2.0 + wall),
                );
            }
            if bottom > wall {
                // A plinth under the cabinet.
                add_box(
                    world,
                    Vector3::new(d, 0.0, (bottom - wall) / 2.0),
                    Vector3::new(d, hy, (bottom - wall) / 2.0),
                );
            }
        }
        Housing::Frame => {
            let post = 0.03;
            for side in [1.0, -1.0] {
                add_box(
                    world,
                    Vector3::new(
                        post / 2.0,
                        side * (w / 2.0 + post / 2.0 + 0.004),
                        (top + 0.03) / 2.0,
                    ),
                    Vector3::new(post / 2.0, post / 2.0, (top + 0.03) / 2.0),
                );
            }
            add_box(
                world,
                Vector3::new(post / 2.0, 0.0, top + 0.015 + 0.004),
                Vector3::new(post / 2.0, w / 2.0 + post + 0.004, 0.015),
            );
            // Feet, so the frame visibly stands on the table.
            for side in [1.0, -1.0] {
                add_box(
                    world,
                    Vector3::new(0.0, side * (w / 2.0 + post / 2.0 + 0.004), 0.01),
                    Vector3::new(0.08, post / 2.0, 0.01),
                );
            }
        }
    }
    // The door body's origin is on the hinge line at the door's bottom.
    let hinge_local = Vector3::new(0.0, w / 2.0, bottom);
    let hinge = pose * Translation3::from(hinge_local);
    let door = world.insert_body(RigidBodyBuilder::dynamic().can_sleep(false).pose(to_pose(&hinge)));
    let panel = world.colliders.insert_with_parent(
        ColliderBuilder::cuboid(
            (t / 2.0) as f32,
            (w / 2.0 - 0.004) as f32,
            (h / 2.0 - 0.003) as f32,
        )
        .translation(Vector::new(
            (-t / 2.0) as f32,
            (-w / 2.0) as f32,
            (h / 2.0) as f32,
        ))
        .density(300.0),
        door,
        &mut world.bodies,
    );
    let axis = if spec.opens_away { Vector::Z } else { Vector::NEG_Z };
    let joint = RevoluteJointBuilder::new(axis)
        .local_anchor1(to_vector(&hinge_local))
        .local_anchor2(Vector::ZERO)
        .limits([0.0, spec.max_angle as f32])
        .motor_model(MotorModel::ForceBased)
        // Friction: a stiff zero-velocity motor that can only push so hard.
        .motor_velocity(0.0, 5000.0)
        .motor_max_force(spec.friction as f32)
        .contacts_enabled(false);
    let joint = world
        .insert_multibody_joint(base, door, joint)
        .expect("a door on a fixed base is a valid multibody tree");
    let handle = spec.handle.then(|| build_handle(world, door, &spec));
    set_joint_coordinate(world, joint, spec.start_angle);
    HingedDoor {
        base,
        door,
        joint,
        panel,
        housing,
        handle,
        hinge: Isometry3::from_parts(hinge.translation, UnitQuaternion::from(pose.rotation)),
        spec,
    }
}

/// The pivot of the handle in the door body's frame.
pub fn handle_pivot(spec: &DoorSpec) -> Point3<f64> {
    Point3::new(
        -spec.thickness,
        -(spec.width - HANDLE_FROM_EDGE),
        spec.height * HANDLE_HEIGHT,
    )
}

fn build_handle(world: &mut PhysicsWorld, door: RigidBodyHandle, spec: &DoorSpec) -> DoorHandle {
    let pivot = handle_pivot(spec);
    let door_pose = crate::convert::from_pose(world.bodies[door].position());
    let body = world.insert_body(
        RigidBodyBuilder::dynamic()
            .can_sleep(false)
            .pose(to_pose(&(door_pose * Translation3::from(pivot.coords)))),
    );
    let stem_half = (LEVER_STANDOFF / 2.0) as f32;
    // Parry cylinders run along y; the stem points out of the door (-x).
    let stem = world.colliders.insert_with_parent(
        ColliderBuilder::cylinder(stem_half, 0.008)
            .rotation(Vector::new(0.0, 0.0, std::f32::consts::FRAC_PI_2))
            .translation(Vector::new(-stem_half, 0.0, 0.0))
            .density(400.0),
        body,
        &mut world.bodies,
    );
    let lever = world.colliders.insert_with_parent(
        ColliderBuilder::cuboid(0.009, (LEVER_LENGTH / 2.0) as f32, 0.009)
            .translation(Vector::new(
                -(LEVER_STANDOFF as f32),
                (LEVER_LENGTH / 2.0) as f32,
                0.0,
            ))
            .density(400.0),
        body,
        &mut world.bodies,
    );
    // Turning the lever's free end down is a rotation about the door's outward normal.
    let joint = RevoluteJointBuilder::new(Vector::NEG_X)
        .local_anchor1(to_vector(&pivot.coords))
        .local_anchor2(Vector::ZERO)
        .limits([0.0, HANDLE_TRAVEL as f32])
        .motor_model(MotorModel::ForceBased)
        .motor_position(0.0, HANDLE_SPRING, 0.1)
        .contacts_enabled(false);
    let joint = world
        .insert_multibody_joint(door, body, joint)
        .expect("a handle on a door is a valid multibody tree");
    DoorHandle {
        body,
        joint,
        lever,
        stem,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn microwave() -> DoorSpec {
        DoorSpec {
            width: 0.28,
            height: 0.2,
            thickness: 0.02,
            bottom: 0.02,
            max_angle: std::f64::consts::FRAC_PI_2,
            start_angle: 0.7,
            friction: 0.5,
            housing: Housing::Cabinet { depth: 0.3 },
            handle: false,
            opens_away: false,
        }
    }

    #[test]
    fn the_door_starts_open_holds_and_its_geometry_matches() {
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::new(0.0, 0.0, -9.81);
        let d = build_hinged_door(&mut w, &Isometry3::translation(0.6, 0.0, 0.0), microwave());
        for _ in 0..60 {
            w.step();
        }
        assert!((d.angle(&w) - 0.7).abs() < 0.01, "door at {}", d.angle(&w));
        // The panel's centre is half a width along the edge direction, just outside the hinge plane.
        let panel = crate::convert::from_pose(w.colliders[d.panel].position())
            .translation
            .vector;
        let expected = d.face_point(d.angle(&w), 0.14, 0.1) - d.outer_normal(d.angle(&w)) * 0.01;
        assert!((panel - expected).norm() < 0.01, "{panel} vs {expected}");
        // Opening swings the free edge towards -x.
        assert!(d.edge_direction(0.7).x < 0.0);
    }

    #[test]
    fn a_door_that_opens_away_swings_its_free_edge_to_plus_x() {
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::new(0.0, 0.0, -9.81);
        let spec = DoorSpec {
            opens_away: true,
            housing: Housing::Frame,
            ..microwave()
        };
        let d = build_hinged_door(&mut w, &Isometry3::translation(0.6, 0.0, 0.0), spec);
        for _ in 0..30 {
            w.step();
        }
        assert!((d.angle(&w) - 0.7).abs() < 0.01, "door at {}", d.angle(&w));
        assert!(d.edge_direction(0.7).x > 0.0);
        let panel = crate::convert::from_pose(w.colliders[d.panel].position())
            .translation
            .vector;
        let expected = d.face_point(0.7, 0.14, 0.1) - d.outer_normal(0.7) * 0.01;
        assert!((panel - expected).norm() < 0.01, "{panel} vs {expected}");
    }

    #[test]
    fn a_door_handle_springs_back_and_a_lock_holds_against_a_push() {
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::new(0.0, 0.0, -9.81);
        let spec = DoorSpec {
            start_angle: 0.0,
            handle: true,
            housing: Housing::Frame,
            height: 0.4,
            width: 0.3,
            ..microwave()
        };
        let d = build_hinged_door(&mut w, &Isometry3::translation(0.6, 0.0, 0.0), spec);
        d.set_friction(&mut w, 1000.0);
        let h = d.handle.clone().unwrap();
        for _ in 0..60 {
            let b = &mut w.bodies[d.door];
            b.reset_forces(true);
            b.add_force(Vector::new(-20.0, 0.0, 0.0), true);
            let lever = &mut w.bodies[h.body];
            lever.reset_torques(true);
            lever.add_torque(Vector::new(-1.0, 0.0, 0.0), true);
            w.step();
        }
        assert!(d.angle(&w) < 0.01, "locked door moved to {}", d.angle(&w));
        assert!(
            d.handle_angle(&w) > 0.2,
            "handle turned only {}",
            d.handle_angle(&w)
        );
        for _ in 0..120 {
            w.bodies[h.body].reset_torques(true);
            w.step();
        }
        assert!(
            d.handle_angle(&w) < 0.05,
            "handle did not return: {}",
            d.handle_angle(&w)
        );
    }
}
