//! A task's world: the table, the Panda at home, the task's objects, what each
//! collider looks like and which part it is, the bodies registered as graspable and
//! the current grasp, and the four cameras.
//!
//! The world frame is the robot base frame, with the table top at z = 0.
//!
//! Grasping is RLBench's: when the fingers close and both touch a body registered as
//! graspable, the body is attached to the hand (a fixed joint) and released when the
//! gripper opens. Everything else (handles, lids, buttons) moves only through contact.

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, Intrinsics, SceneBounds};
use crate::convert::{from_pose, to_pose};
use crate::panda::{self, FINGER_TRAVEL};
use crate::render::{render, Appearance, Light, RenderPhases, RenderedFrame, Renderer, Room, Texture};
use crate::robot::Robot;

/// Camera names, in recording order.
pub const CAMERAS: [&str; 4] = ["front", "left_shoulder", "right_shoulder", "wrist"];
/// Image size of every camera (RLBench's PerAct setting).
pub const IMAGE_SIZE: u32 = 128;

/// What points are kept in, for our base frame (the table top and what stands on it).
pub const TABLETOP_BOUNDS: SceneBounds = SceneBounds {
    min: [-0.2, -0.7, -0.01],
    max: [1.3, 0.7, 1.2],
};

/// Solver iterations per physics step (rapier's default is 4).
const SOLVER_ITERATIONS: usize = 8;
/// Natural frequency of contact constraints (Hz; rapier's default is 30).
const CONTACT_FREQUENCY: f32 = 120.0;

/// Table top extent (m): x from -0.3 to 1.3, y +-0.8, 4 cm thick, top at z = 0.
const TABLE_HALF: [f32; 3] = [0.8, 0.8, 0.02];
const TABLE_CENTRE_X: f32 = 0.5;

/// One named part; its segmentation label is its index in [`Scene::parts`] plus one.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Part {
    pub object: String,
    pub part: String,
}

/// An attached grasp.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grasp {
    pub body: RigidBodyHandle,
    pub joint: ImpulseJointHandle,
}

/// A task's world.
pub struct Scene {
    pub world: PhysicsWorld,
    pub robot: Robot,
    pub appearance: Appearance,
    pub parts: Vec<Part>,
    pub graspable: Vec<RigidBodyHandle>,
    pub grasp: Option<Grasp>,
    pub light: Light,
}

impl Scene {
    /// The table and the arm at home with the gripper open.
    pub fn new() -> Scene {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        // Stiffer contacts and more solver iterations than rapier's game-oriented
        // defaults: the arm can push with a couple of hundred newtons, and a finger
        // pressed into a lever must not sink into it.
        world.integration_parameters.num_solver_iterations = SOLVER_ITERATIONS;
        world.integration_parameters.contact_softness.natural_frequency = CONTACT_FREQUENCY;
        world
            .integration_parameters
            .static_contact_softness
            .natural_frequency = 2.0 * CONTACT_FREQUENCY;
        let robot = Robot::build(&mut world, &Isometry3::identity());
        robot.teleport(&mut world, &panda::home(), FINGER_TRAVEL);
        let mut scene = Scene {
            world,
            robot,
            appearance: Appearance::default(),
            parts: Vec::new(),
            graspable: Vec::new(),
            grasp: None,
            light: Light::default(),
        };
        let table = scene.world.insert_body(RigidBodyBuilder::fixed());
        let [hx, hy, hz] = TABLE_HALF;
        let top = scene.world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(hx, hy, hz).translation(Vector::new(TABLE_CENTRE_X, 0.0, -hz)),
            table,
            &mut scene.world.bodies,
        );
        scene.label(top, "table", "top", [176, 140, 104]);
        scene.appearance.set_texture(top, Texture::Wood);
        scene.appearance.room = Some(Room::default());
        let r = scene.robot.clone();
        let pedestal = scene.world.bodies[r.base].colliders().to_vec();
        for c in pedestal {
            scene.label(c, "robot", "base", [226, 226, 230]);
        }
        for (i, &link) in r.links.iter().enumerate() {
            let colliders = scene.world.bodies[link].colliders().to_vec();
            for (k, c) in colliders.into_iter().enumerate() {
                // Link 7 carries the hand box after its capsule.
                if i + 1 == r.links.len() && k > 0 {
                    scene.label(c, "robot", "hand", [60, 60, 66]);
                } else {
                    scene.label(c, "robot", "arm", [226, 226, 230]);
                }
            }
        }
        for &finger in &r.fingers {
            let colliders = scene.world.bodies[finger].colliders().to_vec();
            for c in colliders {
                scene.label(c, "robot", "finger", [40, 40, 44]);
            }
        }
        scene
    }

    /// Gives `collider` the colour and the label of (`object`, `part`).
    pub fn label(&mut self, collider: ColliderHandle, object: &str, part: &str, color: [u8; 3]) {
        let index = match self
            .parts
            .iter()
            .position(|p| p.object == object && p.part == part)
        {
            Some(i) => i,
            None => {
                self.parts.push(Part {
                    object: object.to_string(),
                    part: part.to_string(),
                });
                self.parts.len() - 1
            }
        };
        self.appearance.set(collider, color, (index + 1) as u16);
    }

    /// Labels every collider of `body`.
    pub fn label_body(&mut self, body: RigidBodyHandle, object: &str, part: &str, color: [u8; 3]) {
        let colliders = self.world.bodies[body].colliders().to_vec();
        for c in colliders {
            self.label(c, object, part, color);
        }
    }

    /// Steps physics `steps` times with the arm holding its current targets (RLBench
    /// settles a freshly spawned scene the same way).
    pub fn settle(&mut self, steps: usize) {
        let q = self.robot.joint_positions(&self.world);
        let f = self.robot.finger_openings(&self.world);
        let opening = (f[0] + f[1]) / 2.0;
        for _ in 0..steps {
            self.robot.command(&mut self.world, &q, opening);
            self.world.step();
        }
    }

    /// Attaches a graspable body that both fingers touch, if any (call after closing).
    pub fn try_grasp(&mut self) {
        if self.grasp.is_some() {
            return;
        }
        let touches = |world: &PhysicsWorld, finger: RigidBodyHandle, body: RigidBodyHandle| {
            world.bodies[finger].colliders().iter().any(|&fc| {
                world.bodies[body].colliders().iter().any(|&bc| {
                    world
                        .narrow_phase
                        .contact_pair(fc, bc)
                        .is_some_and(|p| p.has_any_active_contact())
                })
            })
        };
        let fingers = self.robot.fingers;
        let held = self
            .graspable
            .iter()
            .copied()
            .find(|&b| touches(&self.world, fingers[0], b) && touches(&self.world, fingers[1], b));
        if let Some(body) = held {
            let hand = *self.robot.links.last().expect("the arm has links");
            let hand_pose = from_pose(self.world.bodies[hand].position());
            let body_pose = from_pose(self.world.bodies[body].position());
            let joint = FixedJointBuilder::new()
                .local_frame1(to_pose(&(hand_pose.inverse() * body_pose)))
                .local_frame2(Pose::IDENTITY)
                .contacts_enabled(false);
            let joint = self.world.insert_impulse_joint(hand, body, joint);
            self.grasp = Some(Grasp { body, joint });
        }
    }

    /// Lets go of the grasped body, if any (call when the gripper opens).
    pub fn release(&mut self) {
        if let Some(g) = self.grasp.take() {
            self.world.remove_impulse_joint(g.joint);
        }
    }

    /// The four cameras at the current state (the wrist camera rides on the hand).
    pub fn cameras(&self) -> Vec<Camera> {
        let fixed = |name: &str, eye: [f64; 3], target: [f64; 3]| {
            Camera::look_at(
                name,
                Intrinsics::from_fov(IMAGE_SIZE, IMAGE_SIZE, 55f64.to_radians()),
                Point3::from(eye),
                Point3::from(target),
                Vector3::z(),
            )
        };
        let tcp = self.robot.tcp(&self.world);
        // Behind and above the fingers, looking along the approach direction, as on
        // RLBench's hand-mounted camera.
        let wrist = Camera {
            name: "wrist".to_string(),
            intrinsics: Intrinsics::from_fov(IMAGE_SIZE, IMAGE_SIZE, 70f64.to_radians()),
            // Turned so the fingers are at the bottom of the image.
            pose: tcp
                * Translation3::new(0.06, 0.0, -0.11)
                * nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        };
        vec![
            fixed("front", [1.15, -0.75, 1.05], [0.5, 0.0, 0.15]),
            fixed("left_shoulder", [-0.05, 0.75, 0.9], [0.6, 0.0, 0.1]),
            fixed("right_shoulder", [-0.05, -0.75, 0.9], [0.6, 0.0, 0.1]),
            wrist,
        ]
    }

    /// Renders one camera.
    pub fn render(&self, camera: &Camera) -> RenderedFrame {
        render(&self.world, camera, &self.appearance, &self.light)
    }

    /// [`Scene::render`] through `renderer`, which reuses what it rendered of this scene
    /// before (the same pixels, faster for cameras at rest), adding each pass's wall time
    /// to `phases`.
    pub fn render_with(
        &self,
        renderer: &mut Renderer,
        camera: &Camera,
        phases: &mut RenderPhases,
    ) -> RenderedFrame {
        renderer.render(&self.world, camera, &self.appearance, &self.light, phases)
    }

    /// Whether every body is finite and on the table's footprint (nothing blew up or fell off).
    pub fn sane(&self) -> Result<(), String> {
        for (_, body) in self.world.bodies.iter() {
            let p = from_pose(body.position()).translation.vector;
            if !p.iter().all(|v| v.is_finite()) {
                return Err("a body's pose is not finite".to_string());
            }
            let (lo, hi) = (TABLETOP_BOUNDS.min, TABLETOP_BOUNDS.max);
            if (0..3).any(|i| p[i] < lo[i] - 0.2 || p[i] > hi[i] + 0.2) {
                return Err(format!("a body left the scene: at {:?}", [p.x, p.y, p.z]));
            }
        }
        Ok(())
    }

    /// Deepest penetration between two colliders in contact (m) and the two parts.
    pub fn deepest_penetration(&self) -> (f64, String) {
        let mut deepest = (0.0f64, String::new());
        for pair in self.world.narrow_phase.contact_pairs() {
            for manifold in pair.manifolds() {
                for point in &manifold.points {
                    let depth = f64::from(-point.dist);
                    if depth > deepest.0 {
                        deepest = (
                            depth,
                            format!(
                                "{} / {}",
                                self.part_name(pair.collider1),
                                self.part_name(pair.collider2)
                            ),
                        );
                    }
                }
            }
        }
        deepest
    }

    /// "object/part" of a collider, "unlabelled" when it has no part.
    pub fn part_name(&self, collider: ColliderHandle) -> String {
        match self.appearance.label_of(collider) {
            0 => "unlabelled".to_string(),
            l => {
                let p = &self.parts[usize::from(l) - 1];
                format!("{}/{}", p.object, p.part)
            }
        }
    }
}

impl Default for Scene {
    fn default() -> Self {
        Scene::new()
    }
}

/// A pose `p` in the world turned by `yaw` about z (a helper for spawn rotations).
pub fn placed(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}
