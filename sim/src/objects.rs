//! Articulated objects built from procedural boxes: a three-drawer cabinet
//! (prismatic multibody joints, 0-0.30 m, friction-like velocity motors) and a
//! spring-return push button (prismatic, -7..+3 mm, force-based position motor),
//! modelled on RLBench's open_drawer / close_drawer and push_button objects.

use nalgebra::{Isometry3, Vector3};
use rapier3d::prelude::*;

use crate::convert::{from_pose, to_pose, to_vector};

/// Drawer travel (m), as RLBench's drawers.
pub const DRAWER_TRAVEL: f64 = 0.30;
/// Force (N) a drawer's friction resists before it slides.
pub const DRAWER_FRICTION: f64 = 10.0;
/// Button travel (m): pressed down to -7 mm, resting at 0, up to +3 mm.
pub const BUTTON_LIMITS: [f64; 2] = [-0.007, 0.003];

/// One sliding drawer.
#[derive(Clone, Debug)]
pub struct Drawer {
    pub body: RigidBodyHandle,
    pub joint: MultibodyJointHandle,
    pub handle: ColliderHandle,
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

/// A fixed cabinet with drawers stacked bottom, middle, top.
#[derive(Clone, Debug)]
pub struct Cabinet {
    pub frame: RigidBodyHandle,
    pub drawers: Vec<Drawer>,
}

const CABINET_HALF: [f32; 3] = [0.2, 0.2, 0.225];
const DRAWER_HALF_HEIGHT: f32 = 0.06;
const WALL: f32 = 0.01;

/// Builds the cabinet with its back on local -x and drawers opening along local +x.
/// `pose` places the cabinet's base centre in the world.
pub fn build_cabinet(world: &mut PhysicsWorld, pose: &Isometry3<f64>, initial_openings: [f64; 3]) -> Cabinet {
    let frame = world.insert_body(RigidBodyBuilder::fixed().pose(to_pose(pose)));
    let [hx, hy, hz] = CABINET_HALF;
    let walls = [
        // back, left, right, top, bottom
        (Vector::new(-hx + WALL, 0.0, hz), Vector::new(WALL, hy, hz)),
        (Vector::new(0.0, -hy + WALL, hz), Vector::new(hx, WALL, hz)),
        (Vector::new(0.0, hy - WALL, hz), Vector::new(hx, WALL, hz)),
        (Vector::new(0.0, 0.0, 2.0 * hz - WALL), Vector::new(hx, hy, WALL)),
        (Vector::new(0.0, 0.0, WALL), Vector::new(hx, hy, WALL)),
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
        let z = 2.0 * WALL + DRAWER_HALF_HEIGHT + k as f32 * (2.0 * DRAWER_HALF_HEIGHT + 0.015);
        let closed_local = Vector::new(hx - 0.01, 0.0, z);
        let start = Isometry3::translation(
            f64::from(closed_local.x) + opening,
            0.0,
            f64::from(closed_local.z),
        );
        let world_start = pose * start;
        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(to_pose(&world_start))
                .linear_damping(0.5),
        );
        // Front panel, tray and a bar handle in front of the panel.
        let inner = hy - 2.0 * WALL - 0.005;
        world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(0.01, inner, DRAWER_HALF_HEIGHT).density(300.0),
            body,
            &mut world.bodies,
        );
        world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(hx - 0.03, inner, 0.005)
                .translation(Vector::new(-(hx - 0.03), 0.0, -DRAWER_HALF_HEIGHT + 0.005))
                .density(300.0),
            body,
            &mut world.bodies,
        );
        let handle = world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(0.01, 0.06, 0.008)
                .translation(Vector::new(0.045, 0.0, 0.0))
                .density(300.0),
            body,
            &mut world.bodies,
        );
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
        let closed_world =
            pose * Isometry3::translation(f64::from(closed_local.x), 0.0, f64::from(closed_local.z));
        drawers.push(Drawer {
            body,
            joint,
            handle,
            axis: pose.rotation * Vector3::x(),
            closed: closed_world.translation.vector,
        });
    }
    Cabinet { frame, drawers }
}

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
    let cap = world.insert_body(RigidBodyBuilder::dynamic().pose(to_pose(&rest)));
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
        let cab = build_cabinet(&mut w, &pose, [0.0; 3]);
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
        let cab = build_cabinet(&mut w, &Isometry3::translation(0.6, 0.0, 0.75), [0.0; 3]);
        pull(&mut w, &cab.drawers[0], 0.5 * DRAWER_FRICTION, 120);
        assert!(
            cab.drawers[0].opening(&w) < 0.01,
            "opening {}",
            cab.drawers[0].opening(&w)
        );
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

    #[test]
    fn stepping_is_deterministic() {
        let run = || {
            let mut w = world();
            let cab = build_cabinet(&mut w, &Isometry3::translation(0.6, 0.0, 0.75), [0.0, 0.1, 0.0]);
            pull(&mut w, &cab.drawers[2], 30.0, 100);
            (cab.drawers[2].opening(&w), cab.drawers[1].opening(&w))
        };
        assert_eq!(run(), run());
    }
}
