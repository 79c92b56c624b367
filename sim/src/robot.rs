//! The Panda as rapier3d bodies: seven links on revolute multibody joints from the
//! modified-DH frames of [`crate::panda`], a hand on link 7, and two fingers on
//! prismatic joints. Joints are driven by force-limited position motors, so a
//! commanded motion that fights the scene stalls instead of pushing through it.
//! Robot bodies ignore gravity (the real arm compensates it) and do not collide
//! with each other.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

use crate::convert::{from_pose, to_pose, to_vector};
use crate::panda::{self, Joints, DOF, FINGER_TRAVEL, LOWER_LIMITS, UPPER_LIMITS};

/// Collision group of the robot's colliders (robot-robot contacts are off).
pub const ROBOT_GROUP: Group = Group::GROUP_1;
/// Joint torque limits (Nm), the Panda's.
pub const TORQUE_LIMITS: [f64; DOF] = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];
/// Finger force limit (N): the Panda hand's continuous grasp force.
pub const FINGER_FORCE: f64 = 70.0;

const JOINT_STIFFNESS: f32 = 2000.0;
const JOINT_DAMPING: f32 = 120.0;
const FINGER_STIFFNESS: f32 = 2000.0;
const FINGER_DAMPING: f32 = 60.0;

/// Rapier's revolute joints turn about their frame's x axis; ours turn about z.
fn z_as_x() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -std::f64::consts::FRAC_PI_2),
    )
}

/// Robot handles in the world.
#[derive(Clone, Debug)]
pub struct Robot {
    pub base: RigidBodyHandle,
    pub links: Vec<RigidBodyHandle>,
    pub joints: Vec<MultibodyJointHandle>,
    pub fingers: [RigidBodyHandle; 2],
    pub finger_joints: [MultibodyJointHandle; 2],
    base_pose: Isometry3<f64>,
    /// Each finger body's pose in link 7's frame when closed.
    finger_mounts: [Isometry3<f64>; 2],
}

fn robot_collider(shape: ColliderBuilder) -> ColliderBuilder {
    shape
        .collision_groups(InteractionGroups::new(
            ROBOT_GROUP,
            !ROBOT_GROUP,
            InteractionTestMode::And,
        ))
        .density(800.0)
        .friction(1.0)
}

impl Robot {
    /// Builds the arm at `base_pose`; call [`Robot::teleport`] to put it at home
    /// (it starts with every joint at 0, where joint 4 is outside its limits).
    pub fn build(world: &mut PhysicsWorld, base_pose: &Isometry3<f64>) -> Robot {
        let base = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(base_pose)));
        // The pedestal (links 0 and 1 below joint 2), so the arm does not float.
        world.colliders.insert_with_parent(
            robot_collider(ColliderBuilder::capsule_z(0.12, 0.07)).translation(Vector::new(0.0, 0.0, 0.19)),
            base,
            &mut world.bodies,
        );
        let zero = Joints::zeros();
        let frames = panda::link_frames(&zero);
        let mut links = Vec::with_capacity(DOF);
        let mut joints = Vec::with_capacity(DOF);
        let mut parent = base;
        let mut parent_frame = Isometry3::identity();
        for i in 0..DOF {
            let frame = frames[i];
            let body = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(to_pose(&(base_pose * frame)))
                    .gravity_scale(0.0)
                    .angular_damping(0.5)
                    // A stalled arm must still answer new motor targets.
                    .can_sleep(false),
            );
            // A capsule from this joint to the next one (or to the flange for link 7).
            let next = if i + 1 < DOF {
                (frame.inverse() * Point3::from(frames[i + 1].translation.vector)).coords
            } else {
                Vector3::new(0.0, 0.0, panda::FLANGE_OFFSET)
            };
            let a = Vector3::zeros();
            world.colliders.insert_with_parent(
                robot_collider(ColliderBuilder::capsule_from_endpoints(
                    to_vector(&a),
                    to_vector(&next),
                    0.05,
                )),
                body,
                &mut world.bodies,
            );
            let in_parent: Isometry3<f64> = parent_frame.inverse() * frame;
            let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .local_frame1(to_pose(&(in_parent * z_as_x())))
                .local_frame2(to_pose(&z_as_x()))
                .limits(JointAxis::AngX, [LOWER_LIMITS[i] as f32, UPPER_LIMITS[i] as f32])
                .motor_model(JointAxis::AngX, MotorModel::ForceBased)
                .motor_position(JointAxis::AngX, 0.0, JOINT_STIFFNESS, JOINT_DAMPING)
                .motor_max_force(JointAxis::AngX, TORQUE_LIMITS[i] as f32)
                .contacts_enabled(false)
                .build();
            let handle = world
                .insert_multibody_joint(parent, body, joint)
                .expect("the arm is a tree");
            links.push(body);
            joints.push(handle);
            parent = body;
            parent_frame = frame;
        }
        // Hand: a box on the flange, turned like the real hand.
        let hand_local = Isometry3::from_parts(
            Translation3::new(0.0, 0.0, panda::FLANGE_OFFSET + 0.03),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), panda::HAND_YAW),
        );
        world.colliders.insert_with_parent(
            robot_collider(ColliderBuilder::cuboid(0.03, 0.1, 0.03)).position(to_pose(&hand_local)),
            parent,
            &mut world.bodies,
        );
        // Fingers slide along the hand's y axis, one on each side.
        let mut fingers = Vec::new();
        let mut finger_joints = Vec::new();
        let mut finger_mounts = Vec::new();
        for side in [1.0, -1.0] {
            let finger_local = hand_local * Translation3::new(0.0, side * 0.01, 0.03 + 0.045);
            finger_mounts.push(finger_local);
            let body = world.insert_body(
                RigidBodyBuilder::dynamic()
                    .pose(to_pose(&(base_pose * frames[DOF - 1] * finger_local)))
                    .gravity_scale(0.0)
                    .can_sleep(false),
            );
            world.colliders.insert_with_parent(
                robot_collider(ColliderBuilder::cuboid(0.01, 0.01, 0.025)).friction(1.5),
                body,
                &mut world.bodies,
            );
            let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
                .local_frame1(to_pose(&(finger_local * y_as_x(side))))
                .local_frame2(to_pose(&y_as_x(side)))
                .limits(JointAxis::LinX, [0.0, FINGER_TRAVEL as f32])
                .motor_model(JointAxis::LinX, MotorModel::ForceBased)
                .motor_position(JointAxis::LinX, 0.0, FINGER_STIFFNESS, FINGER_DAMPING)
                .motor_max_force(JointAxis::LinX, FINGER_FORCE as f32)
                .contacts_enabled(false)
                .build();
            finger_joints.push(
                world
                    .insert_multibody_joint(parent, body, joint)
                    .expect("the fingers hang off link 7"),
            );
            fingers.push(body);
        }
        Robot {
            base,
            links,
            joints,
            fingers: [fingers[0], fingers[1]],
            finger_joints: [finger_joints[0], finger_joints[1]],
            base_pose: *base_pose,
            finger_mounts: [finger_mounts[0], finger_mounts[1]],
        }
    }

    /// Puts the arm at `q` and the fingers at `finger_opening` at once (episode set-up),
    /// with the motors holding there.
    pub fn teleport(&self, world: &mut PhysicsWorld, q: &Joints, finger_opening: f64) {
        let current = self.joint_positions(world);
        let fingers = self.finger_openings(world);
        let moves = (0..DOF).map(|i| (self.joints[i], q[i] - current[i])).chain(
            self.finger_joints
                .iter()
                .zip(fingers)
                .map(|(&h, f)| (h, finger_opening - f)),
        );
        for (handle, delta) in moves {
            if let Some((mb, link)) = world.multibody_joints.get_mut(handle) {
                if let Some(link) = mb.link_mut(link) {
                    link.joint.apply_displacement(&[delta as f32]);
                }
            }
        }
        if let Some((mb, _)) = world.multibody_joints.get_mut(self.joints[0]) {
            mb.forward_kinematics(&world.bodies, true);
            mb.update_rigid_bodies(&mut world.bodies, true);
        }
        self.command(world, q, finger_opening);
    }

    /// Sets the position targets of the arm joints and of each finger's opening (m).
    pub fn command(&self, world: &mut PhysicsWorld, q: &Joints, finger_opening: f64) {
        for (i, &h) in self.joints.iter().enumerate() {
            set_target(
                world,
                h,
                JointAxis::AngX,
                q[i] as f32,
                JOINT_STIFFNESS,
                JOINT_DAMPING,
            );
        }
        let f = finger_opening.clamp(0.0, FINGER_TRAVEL) as f32;
        for &h in &self.finger_joints {
            set_target(world, h, JointAxis::LinX, f, FINGER_STIFFNESS, FINGER_DAMPING);
        }
    }

    /// Joint positions read back from the physics state.
    pub fn joint_positions(&self, world: &PhysicsWorld) -> Joints {
        Joints::from_fn(|i, _| coordinate(world, self.joints[i], 3))
    }

    /// Each finger's opening (m) from the physics state.
    pub fn finger_openings(&self, world: &PhysicsWorld) -> [f64; 2] {
        [
            coordinate(world, self.finger_joints[0], 0),
            coordinate(world, self.finger_joints[1], 0),
        ]
    }

    /// The TCP pose implied by the simulated link 7 (world frame).
    pub fn tcp(&self, world: &PhysicsWorld) -> Isometry3<f64> {
        let link7 = from_pose(world.bodies[self.links[DOF - 1]].position());
        let frames = panda::link_frames(&Joints::zeros());
        // tcp(q) = frame7(q) * (frame7(0)^-1 * tcp(0)): the TCP is rigid on link 7.
        link7 * (frames[DOF - 1].inverse() * panda::tcp(&Joints::zeros()))
    }

    /// Finger `i`'s body pose in link 7's frame at `opening` (m): finger 0 slides along
    /// the hand's +y, finger 1 along -y.
    pub fn finger_in_link7(&self, i: usize, opening: f64) -> Isometry3<f64> {
        let side = if i == 0 { 1.0 } else { -1.0 };
        self.finger_mounts[i] * Translation3::new(0.0, side * opening, 0.0)
    }

    pub fn base_pose(&self) -> Isometry3<f64> {
        self.base_pose
    }
}

/// Rapier's prismatic joints slide along their frame's x axis; fingers slide along ±y.
fn y_as_x(side: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), side * std::f64::consts::FRAC_PI_2),
    )
}

fn set_target(
    world: &mut PhysicsWorld,
    handle: MultibodyJointHandle,
    axis: JointAxis,
    target: f32,
    k: f32,
    d: f32,
) {
    if let Some((mb, link)) = world.multibody_joints.get_mut(handle) {
        if let Some(link) = mb.link_mut(link) {
            link.joint.data.set_motor_position(axis, target, k, d);
        }
    }
}

/// One generalized coordinate of a multibody joint (3 = the revolute angle, 0 = the slide).
fn coordinate(world: &PhysicsWorld, handle: MultibodyJointHandle, index: usize) -> f64 {
    world
        .multibody_joints
        .get(handle)
        .and_then(|(mb, link)| mb.link(link))
        .map_or(f64::NAN, |l| f64::from(l.joint().coords()[index]))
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
    fn the_simulated_arm_holds_home_and_matches_the_kinematics() {
        let mut w = world();
        let robot = Robot::build(&mut w, &Isometry3::identity());
        robot.teleport(&mut w, &panda::home(), FINGER_TRAVEL);
        for _ in 0..60 {
            w.step();
        }
        let q = robot.joint_positions(&w);
        assert!((q - panda::home()).amax() < 2e-3, "joints drifted: {q}");
        let tcp = robot.tcp(&w);
        assert!((tcp.translation.vector - panda::tcp(&q).translation.vector).norm() < 1e-3);
        assert!(tcp.rotation.angle_to(&panda::tcp(&q).rotation) < 1e-3);
    }

    #[test]
    fn link_capsules_join_consecutive_joints() {
        let mut w = world();
        let robot = Robot::build(&mut w, &Isometry3::identity());
        robot.teleport(&mut w, &panda::home(), FINGER_TRAVEL);
        w.step();
        // At home nothing of the arm reaches past the hand (x ~ 0.6 m) or the elbow (z ~ 0.7 m):
        // capsules run between consecutive joint origins only.
        for (_, c) in w.colliders.iter() {
            if c.collision_groups().memberships == ROBOT_GROUP {
                let aabb = c.compute_aabb();
                assert!(
                    aabb.maxs.x < 0.7 && aabb.maxs.z < 0.8,
                    "collider reaches {:?}",
                    aabb.maxs
                );
            }
        }
    }

    #[test]
    fn motors_track_a_commanded_pose() {
        let mut w = world();
        let robot = Robot::build(&mut w, &Isometry3::identity());
        let home = panda::home();
        for _ in 0..400 {
            robot.command(&mut w, &home, FINGER_TRAVEL);
            w.step();
        }
        let q = robot.joint_positions(&w);
        assert!((q - home).amax() < 0.02, "tracking error {}", (q - home).amax());
        let expected = panda::tcp(&home).translation.vector;
        let got = robot.tcp(&w).translation.vector;
        assert!((got - expected).norm() < 0.01, "tcp {got} vs {expected}");
        let f = robot.finger_openings(&w);
        assert!(
            (f[0] - FINGER_TRAVEL).abs() < 2e-3 && (f[1] - FINGER_TRAVEL).abs() < 2e-3,
            "fingers {f:?}"
        );
    }
}
