//! What close_box and close_laptop_lid share: a lid standing open on its stop beside
//! the hinge, pushed up and over along an arc with the closed gripper's finger tips
//! until gravity takes it shut. The hinge faces the robot's left (+y), where the hand
//! can get at the lid's outer face from the side.

use nalgebra::Vector3;

use crate::objects::lidded_box::LiddedBox;
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{first_reachable, gripper_pose, waypoint, TaskEpisode, Waypoint, FINGER_TIP_BEYOND_TCP};

/// Largest lid angle counted as shut (rad).
pub const SHUT: f64 = 0.15;
/// Where along the lid the finger tips push, as a fraction of its length.
const PUSH_AT: f64 = 0.7;
/// Downward tilts of the approach from the hinge-to-lid axis tried in order (rad).
const TILTS: [f64; 6] = [0.35, 0.6, 0.85, 1.1, 1.35, 1.5];

/// A placement for a lidded object: hinge facing +y, turned by up to `yaw` either way
/// (RLBench: +-pi/8 for the box), its centre at most `far_x` from the robot.
pub fn spawn_pose(rng: &mut Rng, yaw: f64, far_x: f64) -> nalgebra::Isometry3<f64> {
    let x = rng.uniform(0.52, far_x);
    let y = rng.uniform(-0.22, -0.12);
    let yaw = -std::f64::consts::FRAC_PI_2 + rng.uniform(-yaw, yaw);
    placed(x, y, 0.0, yaw)
}

/// One lid-closing episode.
pub struct LidEpisode {
    pub lid: LiddedBox,
    pub object: String,
    pub part: &'static str,
    /// Lid angles the push passes through (rad), from near the stop to past upright.
    pub arc: Vec<f64>,
}

impl LidEpisode {
    /// TCP position putting the finger tips `gap` off the lid's outer face at `angle`.
    fn tcp_at(&self, angle: f64, gap: f64, approach: &Vector3<f64>) -> Vector3<f64> {
        self.contact(angle) + self.lid.lid_normal(angle) * gap - approach * FINGER_TIP_BEYOND_TCP
    }

    fn contact(&self, angle: f64) -> Vector3<f64> {
        self.lid.hinge.translation.vector
            + self.lid.lid_direction(angle) * (PUSH_AT * self.lid.lid_length())
            + self.lid.lid_normal(angle) * self.lid.spec.lid_thickness
    }

    /// The expert's waypoints with the approach tilted down by `tilt`.
    fn plan(&self, tilt: f64) -> Vec<Waypoint> {
        let forward = self.lid.hinge.rotation * Vector3::x();
        let approach = forward * tilt.cos() - Vector3::z() * tilt.sin();
        let side = Vector3::z().cross(&forward);
        let pose = |p: Vector3<f64>| gripper_pose(p, approach, side);
        let start = self.lid.spec.open_angle - 0.05;
        let (o, p) = (self.object.as_str(), self.part);
        let mut w = vec![
            waypoint(
                pose(self.tcp_at(start, 0.08, &approach)),
                false,
                false,
                "approach",
                o,
                p,
                None,
            ),
            waypoint(
                pose(self.tcp_at(start, 0.0, &approach)),
                false,
                true,
                "reach",
                o,
                p,
                Some(self.contact(start)),
            ),
        ];
        // Pressing 1 cm into the lid along the arc keeps the force-limited arm pushing it.
        for &a in &self.arc {
            w.push(waypoint(
                pose(self.tcp_at(a, -0.01, &approach)),
                false,
                true,
                "push",
                o,
                p,
                Some(self.contact(a)),
            ));
        }
        // Back off along the lid's outer normal and up, out of the way of the falling lid.
        let last = *self.arc.last().expect("the arc has points");
        let back = self.tcp_at(last, 0.08, &approach) + Vector3::z() * 0.06;
        w.push(waypoint(pose(back), false, true, "retreat", o, p, None));
        w
    }
}

impl TaskEpisode for LidEpisode {
    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        // The first tilt whose every waypoint solves IK in order from home, with the
        // approach (taken with collisions on) clear of the object.
        first_reachable(&TILTS.map(|t| self.plan(t)), scene, 0)
    }

    fn success(&self, scene: &Scene) -> bool {
        self.lid.angle(&scene.world) < SHUT
    }

    fn progress(&self, scene: &Scene) -> String {
        format!(
            "{} at {:.3} rad (shut below {SHUT})",
            self.part,
            self.lid.angle(&scene.world)
        )
    }
}
