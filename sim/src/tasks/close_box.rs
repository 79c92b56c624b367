//! close_box (RLBench): the box's lid stands open at 135.5 degrees, leaning back over
//! its hinge towards the robot's left; push it up and over with the closed gripper until it
//! falls shut. Success: the lid is within 0.15 rad (8.6 degrees) of shut. (RLBench asks
//! for a 2.6 rad turn of a hinge whose range is 150 degrees, i.e. nearly shut; our lid's
//! range is 0..135.5 degrees, so the same state is a small closed angle.)

use nalgebra::Vector3;

use crate::objects::lidded_box::{build_lidded_box, LiddedBox, LID_THICKNESS};
use crate::objects::LID_OPEN_ANGLE;
use crate::panda::{self, IkParams};
use crate::planner::CollisionChecker;
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{gripper_pose, waypoint, Split, Task, TaskEpisode, Waypoint, FINGER_TIP_BEYOND_TCP};

/// Largest lid angle counted as shut (rad).
const SHUT: f64 = 0.15;
/// Where along the lid the finger tips push, as a fraction of its length.
const PUSH_AT: f64 = 0.7;
/// Lid angles the push passes through (rad), from the open stop to past upright.
const ARC: [f64; 5] = [2.2, 1.95, 1.7, 1.45, 1.2];
/// Downward tilts of the approach from the box's near-to-far axis tried in order (rad).
const TILTS: [f64; 5] = [0.35, 0.6, 0.85, 1.1, 1.35];

pub struct CloseBox;

impl Task for CloseBox {
    fn name(&self) -> &'static str {
        "close_box"
    }
    fn split(&self) -> Split {
        Split::Train
    }
    fn variations(&self) -> usize {
        1
    }
    fn descriptions(&self, _variation: usize) -> Vec<String> {
        vec![
            "close box".to_string(),
            "close the lid on the box".to_string(),
            "push the box lid shut".to_string(),
        ]
    }
    fn spawn(&self, scene: &mut Scene, _variation: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        // The hinge faces +y, so the open lid leans towards the robot's left, where the
        // hand can get under it from the side (RLBench: rotation +-pi/8).
        let x = rng.uniform(0.52, 0.64);
        let y = rng.uniform(-0.22, -0.12);
        let yaw = -std::f64::consts::FRAC_PI_2
            + rng.uniform(-std::f64::consts::FRAC_PI_8, std::f64::consts::FRAC_PI_8);
        let b = build_lidded_box(&mut scene.world, &placed(x, y, 0.0, yaw));
        for &w in &b.walls {
            scene.label(w, "box", "body", [70, 110, 170]);
        }
        scene.label(b.lid_collider, "box", "lid", [110, 150, 210]);
        Box::new(Episode { b })
    }
}

struct Episode {
    b: LiddedBox,
}

impl Episode {
    /// TCP position putting the finger tips `gap` off the lid's outer face at `angle`.
    fn tcp_at(&self, angle: f64, gap: f64, approach: &Vector3<f64>) -> Vector3<f64> {
        let face = self.b.hinge.translation.vector
            + self.b.lid_direction(angle) * (PUSH_AT * self.b.lid_length())
            + self.b.lid_normal(angle) * LID_THICKNESS;
        face + self.b.lid_normal(angle) * gap - approach * FINGER_TIP_BEYOND_TCP
    }
}

impl Episode {
    /// The expert's waypoints with the approach tilted down by `tilt`.
    fn plan(&self, tilt: f64) -> Vec<Waypoint> {
        let forward = self.b.hinge.rotation * Vector3::x();
        let approach = forward * tilt.cos() - Vector3::z() * tilt.sin();
        let side = Vector3::z().cross(&forward);
        let pose = |p: Vector3<f64>| gripper_pose(p, approach, side);
        let start = LID_OPEN_ANGLE - 0.05;
        let contact = |a: f64| {
            Some(
                self.b.hinge.translation.vector
                    + self.b.lid_direction(a) * (PUSH_AT * self.b.lid_length())
                    + self.b.lid_normal(a) * LID_THICKNESS,
            )
        };
        let mut w = vec![
            waypoint(
                pose(self.tcp_at(start, 0.08, &approach)),
                false,
                false,
                "approach",
                "box",
                "lid",
                None,
            ),
            waypoint(
                pose(self.tcp_at(start, 0.0, &approach)),
                false,
                true,
                "reach",
                "box",
                "lid",
                contact(start),
            ),
        ];
        // Pressing 1 cm into the lid along the arc keeps the force-limited arm pushing it.
        for &a in &ARC {
            w.push(waypoint(
                pose(self.tcp_at(a, -0.01, &approach)),
                false,
                true,
                "push",
                "box",
                "lid",
                contact(a),
            ));
        }
        let last = *ARC.last().expect("the arc has points");
        let back = self.tcp_at(last, 0.0, &approach) - forward * 0.08 + Vector3::z() * 0.05;
        w.push(waypoint(pose(back), true, true, "retreat", "box", "lid", None));
        w
    }
}

impl TaskEpisode for Episode {
    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        let plans = TILTS.map(|t| self.plan(t));
        let checker = CollisionChecker::new(scene);
        // The first tilt whose every waypoint solves IK in order from home, with the
        // approach (taken with collisions on) clear of the box.
        let feasible = plans.iter().find(|w| {
            let mut q = panda::home();
            w.iter().enumerate().all(|(i, wp)| {
                match panda::inverse_kinematics(&wp.action.pose, &q, &IkParams::default()) {
                    Ok(next) => {
                        q = next;
                        i > 0 || !checker.collides(&q)
                    }
                    Err(_) => false,
                }
            })
        });
        feasible.unwrap_or(&plans[0]).clone()
    }

    fn success(&self, scene: &Scene) -> bool {
        self.b.angle(&scene.world) < SHUT
    }

    fn progress(&self, scene: &Scene) -> String {
        format!("lid at {:.3} rad (shut below {SHUT})", self.b.angle(&scene.world))
    }
}
