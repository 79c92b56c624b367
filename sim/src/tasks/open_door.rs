//! open_door (RLBench, a novel task): the door in its frame is locked until its lever
//! handle is turned more than 25 degrees; grasp the lever, turn it down, and push the
//! door open, away from the robot, while holding it (as RLBench's door opens). Variations: two widths times two
//! colours. Success: the door opened more than 25 degrees.

use nalgebra::Vector3;

use super::door_common::{backed_off, first_reachable_lever_plan, lever_grasp, turned};
use crate::objects::hinged_door::{build_hinged_door, DoorSpec, HingedDoor, Housing};
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{waypoint, Task, TaskEpisode, TaskGroup, Waypoint};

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
/// How far the fingers turn the lever (rad), and where they hold it (m from its pivot):
/// near the lever's end by the hinge, so the hand clears the frame's post as the door
/// swings away with it.
const TURN: f64 = 0.65;
const GRIP_ALONG: f64 = 0.09;

pub struct OpenDoor;

impl Task for OpenDoor {
    fn name(&self) -> &'static str {
        "open_door"
    }
    fn group(&self) -> TaskGroup {
        TaskGroup::Novel
    }
    /// The fixed camera that sees this task's target parts most often (`nrvlm-sim stats`
    /// on `dataset --preset small --seed 4242`).
    fn view(&self) -> &'static str {
        "right_shoulder"
    }
    fn variations(&self) -> usize {
        WIDTHS.len() * COLORS.len()
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let (width, _) = WIDTHS[v / 2];
        let (color, ..) = COLORS[v % 2];
        vec![
            "open the door".to_string(),
            format!("turn the handle of the {width} {color} door and push it open"),
            format!("open the {color} door by its handle"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let (_, width) = WIDTHS[v / 2];
        let (color, frame, panel) = COLORS[v % 2];
        // Nearer than close_door's: the handle swings away from the robot.
        let x = rng.uniform(0.57, 0.65);
        let y = rng.uniform(-0.08, 0.15);
        let yaw = rng.uniform(-std::f64::consts::FRAC_PI_4, std::f64::consts::FRAC_PI_4);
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
            opens_away: true,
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
        Box::new(State {
            door,
            object,
            unlocked: false,
        })
    }
}

struct State {
    door: HingedDoor,
    object: String,
    unlocked: bool,
}

impl State {
    fn plan(&self, tilt: f64, up: f64) -> Vec<Waypoint> {
        let (grasp, pivot) = lever_grasp(&self.door, tilt, up, GRIP_ALONG);
        let pre = backed_off(&grasp, 0.12);
        let grip = grasp.translation.vector;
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
        // Then the door swings open about its hinge, away from the robot, the hand
        // holding the lever down.
        let hinge_point = self.door.hinge.translation.vector;
        let hinge_axis = self.door.hinge_axis();
        // Well past the 25-degree threshold: a replay of the keyframe poses lags the demo.
        // The hand keeps its orientation and only follows the arc: the fingers pinch the
        // horizontal lever from above and below, so the lever may turn between them
        // about the vertical, and the wrist need not turn with the door.
        for angle in [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7] {
            let mut p = turned(&turned_grasp, &hinge_point, &hinge_axis, angle);
            p.rotation = turned_grasp.rotation;
            w.push(waypoint(
                p,
                false,
                true,
                "push",
                o,
                "door",
                Some(p.translation.vector),
            ));
        }
        w
    }
}

impl TaskEpisode for State {
    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        first_reachable_lever_plan(scene, 4, |tilt, up| self.plan(tilt, up))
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
