//! What close_microwave and close_door share: a door standing open on a vertical hinge,
//! pushed shut along an arc with the closed gripper's finger tips on its outer face.

use nalgebra::Vector3;

use crate::objects::hinged_door::HingedDoor;
use crate::scene::Scene;
use crate::task::{first_reachable, gripper_pose, waypoint, TaskEpisode, Waypoint, FINGER_TIP_BEYOND_TCP};

/// Downward tilts of the approach tried in order (rad).
const TILTS: [f64; 6] = [0.2, 0.4, 0.6, 0.8, 1.0, 1.2];

/// One door-closing episode.
pub struct DoorPushEpisode {
    pub door: HingedDoor,
    pub object: String,
    pub part: &'static str,
    /// Where the finger tips push: distance from the hinge (fraction of the width) and
    /// height above the door's bottom (fraction of its height).
    pub along: f64,
    pub up: f64,
    /// Door angles the push passes through (rad), ending a little past shut.
    pub arc: Vec<f64>,
    /// Largest angle counted as shut (rad).
    pub shut: f64,
}

impl DoorPushEpisode {
    fn contact(&self, angle: f64) -> Vector3<f64> {
        self.door.face_point(
            angle,
            self.along * self.door.spec.width,
            self.up * self.door.spec.height,
        )
    }

    fn approach(&self, angle: f64, tilt: f64) -> Vector3<f64> {
        -self.door.outer_normal(angle) * tilt.cos() - Vector3::z() * tilt.sin()
    }

    fn tcp_at(&self, angle: f64, gap: f64, tilt: f64) -> Vector3<f64> {
        self.contact(angle) + self.door.outer_normal(angle) * gap
            - self.approach(angle, tilt) * FINGER_TIP_BEYOND_TCP
    }

    fn plan(&self, tilt: f64) -> Vec<Waypoint> {
        let pose = |angle: f64, gap: f64| {
            gripper_pose(
                self.tcp_at(angle, gap, tilt),
                self.approach(angle, tilt),
                Vector3::z().cross(&self.approach(angle, tilt)),
            )
        };
        let start = self.door.spec.start_angle - 0.05;
        let (o, p) = (self.object.as_str(), self.part);
        let mut w = vec![
            waypoint(pose(start, 0.08), false, false, "approach", o, p, None),
            waypoint(
                pose(start, 0.0),
                false,
                true,
                "reach",
                o,
                p,
                Some(self.contact(start)),
            ),
        ];
        for &a in &self.arc {
            w.push(waypoint(
                pose(a, -0.01),
                false,
                true,
                "push",
                o,
                p,
                Some(self.contact(a.max(0.0))),
            ));
        }
        let last = *self.arc.last().expect("the arc has points");
        w.push(waypoint(
            pose(last.max(0.0), 0.08),
            false,
            true,
            "retreat",
            o,
            p,
            None,
        ));
        w
    }
}

impl TaskEpisode for DoorPushEpisode {
    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        first_reachable(&TILTS.map(|t| self.plan(t)), scene, 0)
    }

    fn success(&self, scene: &Scene) -> bool {
        self.door.angle(&scene.world) < self.shut
    }

    fn progress(&self, scene: &Scene) -> String {
        format!(
            "{} open {:.3} rad (shut below {})",
            self.part,
            self.door.angle(&scene.world),
            self.shut
        )
    }
}
