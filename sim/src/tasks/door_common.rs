//! Hinged doors' experts: a door standing open pushed shut along an arc with the closed
//! gripper's finger tips on its outer face (close_microwave), and the grasp of a door's
//! lever handle that close_door and open_door swing the door by.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::objects::hinged_door::{handle_pivot, HingedDoor, LEVER_STANDOFF};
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

/// `pose` turned by `angle` about the line through `point` along `axis`.
pub fn turned(
    pose: &Isometry3<f64>,
    point: &Vector3<f64>,
    axis: &Vector3<f64>,
    angle: f64,
) -> Isometry3<f64> {
    let r = UnitQuaternion::from_axis_angle(&Unit::new_normalize(*axis), angle);
    Translation3::from(*point) * r * Translation3::from(-point) * pose
}

/// The grasp of the lever handle of `door` as if the door were shut (angle 0): the TCP
/// pose, approaching the door tilted down by `tilt`, with the finger axis as vertical as
/// the tilt allows (`up` = 1 or -1: the hand is symmetric, and one of the two leaves
/// joint 7 room to turn), and the lever's pivot (world frame). The fingers hold the
/// lever `along` m from its pivot, toward the hinge.
pub fn lever_grasp(door: &HingedDoor, tilt: f64, up: f64, along: f64) -> (Isometry3<f64>, Vector3<f64>) {
    let pivot_local = handle_pivot(&door.spec);
    let grip_local = pivot_local + Vector3::new(-LEVER_STANDOFF, along, 0.0);
    let pivot = (door.hinge * pivot_local).coords;
    let grip = (door.hinge * grip_local).coords;
    let normal = door.outer_normal(0.0);
    let approach = -normal * tilt.cos() - Vector3::z() * tilt.sin();
    (gripper_pose(grip, approach, Vector3::z() * up), pivot)
}

/// `pose` moved `distance` back along its approach axis (the TCP's z).
pub fn backed_off(pose: &Isometry3<f64>, distance: f64) -> Isometry3<f64> {
    let approach = pose.rotation * Vector3::z();
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector - approach * distance),
        pose.rotation,
    )
}

/// Downward tilts of the approach to a lever handle tried in order (rad).
const LEVER_TILTS: [f64; 6] = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0];

/// The first lever-handle plan the arm can follow (see [`first_reachable`]), over the
/// approach tilts and both finger orientations: `plan(tilt, up)` builds one;
/// `fallback` indexes the candidates (tilt-major, `up` = 1 before -1) when none is clear.
pub fn first_reachable_lever_plan(
    scene: &Scene,
    fallback: usize,
    plan: impl Fn(f64, f64) -> Vec<Waypoint>,
) -> Vec<Waypoint> {
    let plans: Vec<Vec<Waypoint>> = LEVER_TILTS
        .iter()
        .flat_map(|&t| [plan(t, 1.0), plan(t, -1.0)])
        .collect();
    first_reachable(&plans, scene, fallback)
}
