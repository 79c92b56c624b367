//! A three-drawer cabinet (prismatic multibody joints, 0-0.30 m, friction-like
//! velocity motors), modelled on RLBench's open_drawer / close_drawer cabinet. Each
//! drawer has a handle standing off the front panel far enough for the Panda's fingers
//! to close around it: a vertical bar on two posts, a long bar, or a round knob.

use nalgebra::{Isometry3, Vector3};
use rapier3d::prelude::*;

use super::set_joint_coordinate;
use crate::convert::to_pose;

/// Drawer travel (m), as RLBench's drawers.
pub const DRAWER_TRAVEL: f64 = 0.30;
/// Force (N) a drawer's friction resists before it slides.
pub const DRAWER_FRICTION: f64 = 10.0;

/// One sliding drawer.
#[derive(Clone, Debug)]
pub struct Drawer {
    pub body: RigidBodyHandle,
    pub joint: MultibodyJointHandle,
    /// The part the fingers close on (bar or knob), what holds it off the panel, the
    /// front panel and the tray.
    pub handle: ColliderHandle,
    pub posts: Vec<ColliderHandle>,
    pub front: ColliderHandle,
    pub tray: ColliderHandle,
    /// World-frame opening direction and the body's position when closed.
    axis: Vector3<f64>,
    closed: Vector3<f64>,
}

impl Drawer {
    /// How far the drawer is open (m), from the physics state.
    pub fn opening(&self, world: &PhysicsWorld) -> f64 {
        let p = crate::convert::from_vector(world.bodies[self.body].translation());
        (p - self.closed).dot(&self.axis)
    }

    /// The world-frame direction the drawer opens in.
    pub fn axis(&self) -> Vector3<f64> {
        self.axis
    }
}

/// Handle styles (a variation family).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HandleStyle {
    /// A 7 cm vertical bar on two posts.
    Bar,
    /// A 11 cm vertical bar on two posts.
    LongBar,
    /// A round knob (3.6 cm across) on a stem.
    Knob,
}

impl HandleStyle {
    pub const ALL: [HandleStyle; 3] = [HandleStyle::Bar, HandleStyle::LongBar, HandleStyle::Knob];

    pub fn name(self) -> &'static str {
        match self {
            HandleStyle::Bar => "bar handle",
            HandleStyle::LongBar => "long bar handle",
            HandleStyle::Knob => "knob",
        }
    }
}

/// A fixed cabinet with drawers stacked bottom, middle, top.
#[derive(Clone, Debug)]
pub struct Cabinet {
    pub frame: RigidBodyHandle,
    pub drawers: Vec<Drawer>,
}

const CABINET_HALF: [f32; 3] = [0.2, 0.2, 0.255];
const DRAWER_HALF_HEIGHT: f32 = 0.07;
/// Vertical gap between drawers (m).
const DRAWER_GAP: f32 = 0.02;
const WALL: f32 = 0.01;
/// Height of the plinth under the cabinet (m).
pub const PLINTH_HEIGHT: f32 = 0.1;
/// Handle bar half extents (m): 1.6 cm square, 7 cm tall.
const HANDLE_HALF: [f32; 3] = [0.008, 0.008, 0.035];
/// Handle bar centre in front of the drawer body's origin (panel centre), m.
const HANDLE_STANDOFF: f32 = 0.065;
/// Height of the posts above and below the bar's centre (m).
const POST_HEIGHT: f32 = 0.027;

/// Builds the cabinet with its back on local -x and drawers opening along local +x.
/// `pose` places the bottom centre of the cabinet's box in the world; a plinth of
/// [`PLINTH_HEIGHT`] stands below it (place the pose that high above the table), which
/// lifts the bottom handle to where the Panda can face it.
pub fn build_cabinet(
    world: &mut PhysicsWorld,
    pose: &Isometry3<f64>,
    initial_openings: [f64; 3],
    style: HandleStyle,
) -> Cabinet {
    let frame = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(pose)));
    let [hx, hy, hz] = CABINET_HALF;
    let walls = [
        // back, left, right, top, bottom
        (Vector::new(-hx + WALL, 0.0, hz), Vector::new(WALL, hy, hz)),
        (Vector::new(0.0, -hy + WALL, hz), Vector::new(hx, WALL, hz)),
        (Vector::new(0.0, hy - WALL, hz), Vector::new(hx, WALL, hz)),
        (Vector::new(0.0, 0.0, 2.0 * hz - WALL), Vector::new(hx, hy, WALL)),
        (Vector::new(0.0, 0.0, WALL), Vector::new(hx, hy, WALL)),
        // The plinth it stands on.
        (
            Vector::new(0.0, 0.0, -PLINTH_HEIGHT / 2.0),
            Vector::new(hx - 0.02, hy - 0.02, PLINTH_HEIGHT / 2.0),
        ),
    ];
    for (centre, half) in walls {
        world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(half.x, half.y, half.z).translation(centre),
            frame,
            &mut world.bodies,
        );
    }
    let mut drawers = Vec::new();
    for (k, opening) in initial_openings.iter().enumerate() {
        let z = 2.0 * WALL + DRAWER_HALF_HEIGHT + k as f32 * (2.0 * DRAWER_HALF_HEIGHT + DRAWER_GAP);
        let closed_local = Vector::new(hx - 0.01, 0.0, z);
        let closed_pose =
            pose * Isometry3::translation(f64::from(closed_local.x), 0.0, f64::from(closed_local.z));
        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .can_sleep(false)
                .pose(to_pose(&closed_pose))
                .linear_damping(0.5),
        );
        // Front panel, tray and a bar handle in front of the panel.
        let inner = hy - 2.0 * WALL - 0.005;
        let front = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(0.01, inner, DRAWER_HALF_HEIGHT).density(300.0),
            body,
            &mut world.bodies,
        );
        let tray = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(hx - 0.03, inner, 0.005)
                .translation(Vector::new(-(hx - 0.03), 0.0, -DRAWER_HALF_HEIGHT + 0.005))
                .density(300.0),
            body,
            &mut world.bodies,
        );
        let (handle, posts) = build_handle(world, body, style);
        let joint = PrismaticJointBuilder::new(Vector::X)
            .local_anchor1(closed_local)
            .local_anchor2(Vector::ZERO)
            .limits([0.0, DRAWER_TRAVEL as f32])
            // Friction: a stiff zero-velocity motor that can only push so hard, so
            // the drawer holds still below DRAWER_FRICTION and slides above it.
            .motor_model(MotorModel::ForceBased)
            .motor_velocity(0.0, 5000.0)
            .motor_max_force(DRAWER_FRICTION as f32)
            .contacts_enabled(false);
        let joint = world
            .insert_multibody_joint(frame, body, joint)
            .expect("a drawer on a fixed frame is a valid multibody tree");
        set_joint_coordinate(world, joint, *opening);
        drawers.push(Drawer {
            body,
            joint,
            handle,
            posts,
            front,
            tray,
            axis: pose.rotation * Vector3::x(),
            closed: closed_pose.translation.vector,
        });
    }
    Cabinet { frame, drawers }
}

/// The handle of one drawer on its body (origin at the front panel's centre).
fn build_handle(
    world: &mut PhysicsWorld,
    body: RigidBodyHandle,
    style: HandleStyle,
) -> (ColliderHandle, Vec<ColliderHandle>) {
    let add = |world: &mut PhysicsWorld, c: ColliderBuilder| {
        world
            .colliders
            .insert_with_parent(c.density(300.0), body, &mut world.bodies)
    };
    match style {
        HandleStyle::Bar | HandleStyle::LongBar => {
            let (half_height, post_height) = if style == HandleStyle::Bar {
                (HANDLE_HALF[2], POST_HEIGHT)
            } else {
                (0.055, 0.045)
            };
            let handle = add(
                world,
                ColliderBuilder::cuboid(HANDLE_HALF[0], HANDLE_HALF[1], half_height)
                    .translation(Vector::new(HANDLE_STANDOFF, 0.0, 0.0)),
            );
            let post_half = (HANDLE_STANDOFF - HANDLE_HALF[0] - 0.01) / 2.0;
            let posts = [1.0f32, -1.0]
                .map(|side| {
                    add(
                        world,
                        ColliderBuilder::cuboid(post_half, 0.005, 0.005).translation(Vector::new(
                            0.01 + post_half,
                            0.0,
                            side * post_height,
                        )),
                    )
                })
                .to_vec();
            (handle, posts)
        }
        HandleStyle::Knob => {
            // Cylinders are along y in parry; turn them to point out of the panel (x).
            let along_x = Vector::new(0.0, 0.0, std::f32::consts::FRAC_PI_2);
            let stem_half = (HANDLE_STANDOFF - 0.01 - 0.008) / 2.0;
            let stem = add(
                world,
                ColliderBuilder::cylinder(stem_half, 0.006)
                    .rotation(along_x)
                    .translation(Vector::new(0.01 + stem_half, 0.0, 0.0)),
            );
            let knob = add(
                world,
                ColliderBuilder::cylinder(0.01, 0.018)
                    .rotation(along_x)
                    .translation(Vector::new(HANDLE_STANDOFF, 0.0, 0.0)),
            );
            (knob, vec![stem])
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::to_vector;

    fn world() -> PhysicsWorld {
        let mut w = PhysicsWorld::new();
        w.gravity = Vector::new(0.0, 0.0, -9.81);
        w
    }

    fn pull(world: &mut PhysicsWorld, drawer: &Drawer, newtons: f64, steps: usize) {
        for _ in 0..steps {
            let body = &mut world.bodies[drawer.body];
            body.reset_forces(true);
            body.add_force(to_vector(&(drawer.axis() * newtons)), true);
            world.step();
        }
        world.bodies[drawer.body].reset_forces(true);
    }

    #[test]
    fn a_pulled_drawer_opens_to_its_limit_and_stays() {
        let mut w = world();
        let pose = Isometry3::translation(0.6, 0.0, 0.75);
        let cab = build_cabinet(&mut w, &pose, [0.0; 3], HandleStyle::Bar);
        let middle = cab.drawers[1].clone();
        for _ in 0..20 {
            w.step();
        }
        assert!(
            middle.opening(&w).abs() < 1e-3,
            "closed drawer drifted: {}",
            middle.opening(&w)
        );
        pull(&mut w, &middle, 40.0, 240);
        let open = middle.opening(&w);
        assert!(
            open > DRAWER_TRAVEL - 0.01 && open < DRAWER_TRAVEL + 0.005,
            "opening {open}"
        );
        for _ in 0..120 {
            w.step();
        }
        assert!((middle.opening(&w) - open).abs() < 0.01, "drawer slid on its own");
        // The other drawers did not move.
        assert!(cab.drawers[0].opening(&w).abs() < 1e-3 && cab.drawers[2].opening(&w).abs() < 1e-3);
    }

    #[test]
    fn a_weak_pull_does_not_beat_the_friction() {
        let mut w = world();
        let cab = build_cabinet(
            &mut w,
            &Isometry3::translation(0.6, 0.0, 0.75),
            [0.0; 3],
            HandleStyle::Bar,
        );
        pull(&mut w, &cab.drawers[0], 0.5 * DRAWER_FRICTION, 120);
        assert!(
            cab.drawers[0].opening(&w) < 0.01,
            "opening {}",
            cab.drawers[0].opening(&w)
        );
    }

    #[test]
    fn stepping_is_deterministic() {
        let run = || {
            let mut w = world();
            let cab = build_cabinet(
                &mut w,
                &Isometry3::translation(0.6, 0.0, 0.75),
                [0.0, 0.1, 0.0],
                HandleStyle::Knob,
            );
            pull(&mut w, &cab.drawers[2], 30.0, 100);
            (cab.drawers[2].opening(&w), cab.drawers[1].opening(&w))
        };
        assert_eq!(run(), run());
    }
}
