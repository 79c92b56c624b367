//! Articulated objects built from procedural boxes and cylinders, one per file, each
//! with reduced-coordinate multibody joints (limits, friction-like velocity motors,
//! springs where the real object has one) and a reading of its joint state. Object
//! bodies never sleep: a nudged lid or a teleported joint must move on the next step.

pub mod button;
pub mod cabinet;
pub mod grill;
pub mod hinged_door;
pub mod lidded_box;
pub mod sliding_cabinet;
pub mod tap;
pub mod umbrella;
pub mod wine_bottle;

pub use button::{build_button, Button, BUTTON_LIMITS};
pub use cabinet::{build_cabinet, Cabinet, Drawer, DRAWER_FRICTION, DRAWER_TRAVEL};
pub use lidded_box::{build_lidded_box, LidSpec, LiddedBox, LID_OPEN_ANGLE, SCREEN_OPEN_ANGLE};
pub use tap::{build_tap, Tap};

use rapier3d::prelude::{JointAxesMask, MultibodyJointHandle, PhysicsWorld};

/// One generalized coordinate of a multibody joint (0 = a prismatic slide, 3 = a
/// revolute angle), NaN if the joint is gone.
pub fn joint_coordinate(world: &PhysicsWorld, handle: MultibodyJointHandle, index: usize) -> f64 {
    world
        .multibody_joints
        .get(handle)
        .and_then(|(mb, link)| mb.link(link))
        .map_or(f64::NAN, |l| f64::from(l.joint().coords()[index]))
}

/// Moves a single-axis multibody joint to `value` at once and updates its bodies
/// (episode set-up: a drawer that starts open, a lid that starts raised).
pub fn set_joint_coordinate(world: &mut PhysicsWorld, handle: MultibodyJointHandle, value: f64) {
    let Some((mb, link_id)) = world.multibody_joints.get_mut(handle) else {
        return;
    };
    let Some(link) = mb.link_mut(link_id) else {
        return;
    };
    // A revolute joint locks the linear axes and keeps its angle in coordinate 3; a
    // prismatic one keeps its slide in coordinate 0.
    let revolute = link.joint().data.locked_axes.contains(JointAxesMask::LIN_X);
    let index = if revolute { 3 } else { 0 };
    let delta = value - f64::from(link.joint().coords()[index]);
    link.joint.apply_displacement(&[delta as f32]);
    mb.forward_kinematics(&world.bodies, true);
    mb.update_rigid_bodies(&mut world.bodies, true);
}
