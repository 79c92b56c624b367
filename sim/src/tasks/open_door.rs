//! open_door (RLBench, a novel task): the door in its frame is locked until its lever
//! handle is turned more than 25 degrees; grasp the lever, turn it down, and swing the
//! door open towards the robot while holding it. Variations: two widths times two
//! colours. Success: the door opened more than 25 degrees.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use crate::objects::hinged_door::{
    build_hinged_door, handle_pivot, DoorSpec, HingedDoor, Housing, LEVER_STANDOFF,
};
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{first_reachable, gripper_pose, waypoint, Split, Task, TaskEpisode, Waypoint};

const WIDTHS: [(&str, f64); 2] = [("narrow", 0.28), ("wide", 0.34)];
const COLORS: [(&str, [u8; 3], [u8; 3]); 2] = [
    ("brown", [120, 80, 50], [160, 110, 70]),
    ("grey", [110, 110, 115], [170, 170, 175]),
];
const UNLOCK: f64 = 25.0 * std::f64::consts::PI / 180.0;
const OPENED: f64 = 25.0 * std::f64::consts::PI / 180.0;
const MAX_OPEN: f64 = std::f64::consts::FRAC_PI_2;
/// A locked hinge: friction no arm can beat.
const LOCKED: f64 = 500.0;
const FRICTION: f64 = 0.8;
/// Where the fingers hold the lever, from its pivot (m), and how far they turn it (rad).
const GRIP_ALONG: f64 = 0.065;
const TURN: f64 = 0.65;
const TILTS: [f64; 6] = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0];

pub struct OpenDoor;

impl Task for OpenDoor {
    fn name(&self) -> &'static str {
        "open_door"
    }
    fn split(&self) -> Split {
        Split::Novel
    }
    fn variations(&self) -> usize {
        WIDTHS.len() * COLORS.len()
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let (width, _) = WIDTHS[v / 2];
        let (color, ..) = COLORS[v % 2];
        vec![
            "open the door".to_string(),
            format!("turn the handle of the {width} {color} door and pull it open"),
            format!("open the {color} door by its handle"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let (_, width) = WIDTHS[v / 2];
        let (color, frame, panel) = COLORS[v % 2];
        let x = rng.uniform(0.62, 0.7);
        let y = rng.uniform(-0.02, 0.12);
        let yaw = rng.uniform(-std::f64::consts::FRAC_PI_8, std::f64::consts::FRAC_PI_8);
        let spec = DoorSpec {
            width,
            height: 0.42,
            thickness: 0.025,
            bottom: 0.02,
            max_angle: MAX_OPEN,
            start_angle: 0.0,
            friction: LOCKED,
            housing: Housing::Frame,
            handle: true,
        };
        let door = build_hinged_door(&mut scene.world, &placed(x, y, 0.0, yaw), spec);
        let object = format!("{color} door");
        for &c in &door.housing {
            scene.label(c, &object, "frame", frame);
        }
        scene.label(door.panel, &object, "door", panel);
        if let Some(h) = &door.handle {
            scene.label(h.lever, &object, "handle", [200, 200, 205]);
            scene.label(h.stem, &object, "handle", [200, 200, 205]);
        }
        Box::new(Episode {
            door,
            object,
            unlocked: false,
        })
    }
}

struct Episode {
    door: HingedDoor,
    object: String,
    unlocked: bool,
}

/// `pose` turned by `angle` about the line through `point` along `axis`.
fn turned(pose: &Isometry3<f64>, point: &Vector3<f64>, axis: &Vector3<f64>, angle: f64) -> Isometry3<f64> {
    let r = UnitQuaternion::from_axis_angle(&Unit::new_normalize(*axis), angle);
    Translation3::from(*point) * r * Translation3::from(-point) * pose
}

impl Episode {
    fn plan(&self, tilt: f64, up: f64) -> Vec<Waypoint> {
        let spec = &self.door.spec;
        let pivot_local = handle_pivot(spec);
        let grip_local = pivot_local + Vector3::new(-LEVER_STANDOFF, GRIP_ALONG, 0.0);
        let pivot = (self.door.hinge * pivot_local).coords;
        let grip = (self.door.hinge * grip_local).coords;
        let normal = self.door.outer_normal(0.0);
        let approach = -normal * tilt.cos() - Vector3::z() * tilt.sin();
        // Fingers close across the horizontal lever: the finger axis is as vertical as
        // the tilted approach allows (either way up: the hand is symmetric, and one of
        // the two leaves joint 7 room for the turn).
        let grasp = gripper_pose(grip, approach, Vector3::z() * up);
        let pre = Isometry3::from_parts(Translation3::from(grip - approach * 0.12), grasp.rotation);
        let o = self.object.as_str();
        let mut w = vec![
            waypoint(pre, true, false, "approach", o, "handle", None),
            waypoint(grasp, false, true, "grasp", o, "handle", Some(grip)),
        ];
        // Turning the lever down is a turn about the door's outward normal at the pivot.
        let handle_axis = self.door.hinge.rotation * -Vector3::x();
        // In three steps, so each stays a short Cartesian move around the pivot.
        for k in 1..=3 {
            let p = turned(&grasp, &pivot, &handle_axis, TURN * f64::from(k) / 3.0);
            w.push(waypoint(
                p,
                false,
                true,
                "turn",
                o,
                "handle",
                Some(p.translation.vector),
            ));
        }
        let turned_grasp = turned(&grasp, &pivot, &handle_axis, TURN);
        // Then the door swings open about its hinge, the hand holding the lever down.
        let hinge_point = self.door.hinge.translation.vector;
        let hinge_axis = self.door.hinge.rotation * -Vector3::z();
        // Well past the 25-degree threshold: a replay of the keyframe poses lags the demo.
        for angle in [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7] {
            let p = turned(&turned_grasp, &hinge_point, &hinge_axis, angle);
            w.push(waypoint(
                p,
                false,
                true,
                "pull",
                o,
                "door",
                Some(p.translation.vector),
            ));
        }
        w
    }
}

impl TaskEpisode for Episode {
    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        let plans: Vec<Vec<Waypoint>> = TILTS
            .iter()
            .flat_map(|&t| [self.plan(t, 1.0), self.plan(t, -1.0)])
            .collect();
        first_reachable(&plans, scene, 4)
    }

    /// The lock opens (and stays open) once the handle is turned far enough.
    fn update(&mut self, scene: &mut Scene) {
        if !self.unlocked && self.door.handle_angle(&scene.world) > UNLOCK {
            self.unlocked = true;
            self.door.set_friction(&mut scene.world, FRICTION);
        }
    }

    fn success(&self, scene: &Scene) -> bool {
        self.door.angle(&scene.world) > OPENED
    }

    fn progress(&self, scene: &Scene) -> String {
        format!(
            "door open {:.3} rad (needs > {OPENED:.3}), handle turned {:.3} rad, {}",
            self.door.angle(&scene.world),
            self.door.handle_angle(&scene.world),
            if self.unlocked { "unlocked" } else { "locked" }
        )
    }
}
