//! A cabinet with two sliding doors, modelled on RLBench's slide_cabinet_open: the
//! left door runs in the outer track and opens by sliding right, the right door runs
//! in the inner track and opens by sliding left; each has a friction motor and a
//! vertical bar handle near its outer edge.
//!
//! Object frame: the cabinet's front faces -x; +y is the robot's left when the cabinet
//! faces the robot; the base is at z = 0.

use nalgebra::{Isometry3, Vector3};
use rapier3d::prelude::*;

use super::joint_coordinate;
use crate::convert::{from_pose, to_pose, to_vector};

/// Cabinet half extents (m): depth, width, height.
const HALF: [f64; 3] = [0.15, 0.2, 0.16];
const PLINTH: f64 = 0.1;
const WALL: f64 = 0.012;
/// How far each door can slide (m) and the force its friction resists (N).
pub const DOOR_TRAVEL: f64 = 0.16;
pub const DOOR_FRICTION: f64 = 8.0;
/// Handle standoff from the door's face (m); the inner door's handle stands further
/// out, so fingers around it pass in front of the outer door.
const HANDLE_STANDOFF: f64 = 0.065;
const INNER_HANDLE_STANDOFF: f64 = 0.11;

/// One sliding door.
#[derive(Clone, Debug)]
pub struct SlidingDoor {
    pub body: RigidBodyHandle,
    pub joint: MultibodyJointHandle,
    pub panel: ColliderHandle,
    pub handle: ColliderHandle,
    pub posts: Vec<ColliderHandle>,
    /// The world direction the door opens in.
    pub axis: Vector3<f64>,
}

impl SlidingDoor {
    /// How far the door has slid open (m).
    pub fn opening(&self, world: &PhysicsWorld) -> f64 {
        joint_coordinate(world, self.joint, 0)
    }

    /// The handle bar's centre (world frame).
    pub fn handle_position(&self, world: &PhysicsWorld) -> Vector3<f64> {
        from_pose(world.colliders[self.handle].position())
            .translation
            .vector
    }
}

/// The cabinet: `doors[0]` is the left one, `doors[1]` the right one.
#[derive(Clone, Debug)]
pub struct SlidingCabinet {
    pub body: RigidBodyHandle,
    pub walls: Vec<ColliderHandle>,
    pub doors: [SlidingDoor; 2],
    /// World direction out of the cabinet's front.
    pub front: Vector3<f64>,
}

pub fn build_sliding_cabinet(world: &mut PhysicsWorld, pose: &Isometry3<f64>) -> SlidingCabinet {
    let body = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(pose)));
    let [hx, hy, hz] = HALF;
    let z0 = PLINTH;
    let mut walls = Vec::new();
    let mut add = |world: &mut PhysicsWorld, c: [f64; 3], h: [f64; 3]| {
        walls.push(world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(h[0] as f32, h[1] as f32, h[2] as f32).translation(Vector::new(
                c[0] as f32,
                c[1] as f32,
                c[2] as f32,
            )),
            body,
            &mut world.bodies,
        ));
    };
    add(world, [0.0, 0.0, z0 / 2.0], [hx - 0.02, hy - 0.02, z0 / 2.0]);
    add(world, [0.0, 0.0, z0 + WALL / 2.0], [hx, hy, WALL / 2.0]);
    add(
        world,
        [0.0, 0.0, z0 + 2.0 * hz - WALL / 2.0],
        [hx, hy, WALL / 2.0],
    );
    add(world, [hx - WALL / 2.0, 0.0, z0 + hz], [WALL / 2.0, hy, hz]);
    for side in [1.0, -1.0] {
        add(
            world,
            [0.0, side * (hy - WALL / 2.0), z0 + hz],
            [hx, WALL / 2.0, hz],
        );
    }
    let door_half = [0.008, hy / 2.0, hz - WALL - 0.004];
    let make = |world: &mut PhysicsWorld, left: bool| {
        // The left door runs in the outer track, the right one behind it, more than
        // rapier's 2 cm contact prediction apart so they never rub.
        let track_x = if left { -hx - 0.055 } else { -hx - 0.013 };
        let centre_y = if left { hy / 2.0 } else { -hy / 2.0 };
        let local = Vector3::new(track_x, centre_y, z0 + hz);
        let start = pose * Isometry3::translation(local.x, local.y, local.z);
        let door = world.insert_body(
            RigidBodyBuilder::dynamic()
                .can_sleep(false)
                .pose(to_pose(&start))
                .linear_damping(0.5),
        );
        let panel = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(
                door_half[0] as f32,
                (door_half[1] - 0.003) as f32,
                door_half[2] as f32,
            )
            .density(300.0),
            door,
            &mut world.bodies,
        );
        // The handle near the door's outer edge.
        let standoff = if left {
            HANDLE_STANDOFF
        } else {
            INNER_HANDLE_STANDOFF
        };
        let edge_y = if left {
            door_half[1] - 0.045
        } else {
            -(door_half[1] - 0.045)
        };
        let handle = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(0.008, 0.008, 0.04)
                .translation(Vector::new(-(standoff as f32), edge_y as f32, 0.0))
                .density(300.0),
            door,
            &mut world.bodies,
        );
        let post_half = (standoff - 0.016) / 2.0;
        let posts = [1.0f32, -1.0]
            .map(|s| {
                world.colliders.insert_with_parent(
                    ColliderBuilder::cuboid(post_half as f32, 0.005, 0.005)
                        .translation(Vector::new(-(0.008 + post_half) as f32, edge_y as f32, s * 0.032))
                        .density(300.0),
                    door,
                    &mut world.bodies,
                )
            })
            .to_vec();
        let axis_local = if left { -Vector::Y } else { Vector::Y };
        let joint = PrismaticJointBuilder::new(axis_local)
            .local_anchor1(to_vector(&local))
            .local_anchor2(Vector::ZERO)
            .limits([0.0, DOOR_TRAVEL as f32])
            .motor_model(MotorModel::ForceBased)
            .motor_velocity(0.0, 5000.0)
            .motor_max_force(DOOR_FRICTION as f32)
            .contacts_enabled(false);
        let joint = world
            .insert_multibody_joint(body, door, joint)
            .expect("a sliding door on a fixed cabinet is a valid multibody tree");
        let axis = pose.rotation * if left { -Vector3::y() } else { Vector3::y() };
        SlidingDoor {
            body: door,
            joint,
            panel,
            handle,
            posts,
            axis,
        }
    };
    let left = make(world, true);
    let right = make(world, false);
    SlidingCabinet {
        body,
        walls,
        doors: [left, right],
        front: pose.rotation * -Vector3::x(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_door_slides_open_along_its_axis_and_holds_otherwise() {
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::new(0.0, 0.0, -9.81);
        let c = build_sliding_cabinet(&mut w, &Isometry3::translation(0.7, 0.0, 0.0));
        for _ in 0..30 {
            w.step();
        }
        assert!(c.doors.iter().all(|d| d.opening(&w).abs() < 1e-3));
        for _ in 0..120 {
            let b = &mut w.bodies[c.doors[1].body];
            b.reset_forces(true);
            b.add_force(to_vector(&(c.doors[1].axis * 25.0)), true);
            w.step();
        }
        assert!(
            c.doors[1].opening(&w) > 0.1,
            "right door at {}",
            c.doors[1].opening(&w)
        );
        assert!(c.doors[0].opening(&w).abs() < 1e-3);
    }
}
