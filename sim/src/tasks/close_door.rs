//! close_door (RLBench): a door in its frame stands 30 degrees open, away from the robot
//! (hinge 0..30 degrees with friction, as RLBench's door that opens away); grip its
//! lever handle and pull the door shut along its arc, then let go and back off.
//! Variations: two widths times two colours. Success: it turned more than 25 degrees
//! (RLBench's threshold).

use nalgebra::Vector3;

use super::door_common::{backed_off, first_reachable_lever_plan, lever_grasp, turned};
use crate::objects::hinged_door::{build_hinged_door, DoorSpec, HingedDoor, Housing};
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{waypoint, Task, TaskEpisode, TaskGroup, Waypoint};

const WIDTHS: [(&str, f64); 2] = [("narrow", 0.26), ("wide", 0.32)];
/// (name, frame colour, door colour).
const COLORS: [(&str, [u8; 3], [u8; 3]); 2] = [
    ("brown", [120, 80, 50], [160, 110, 70]),
    ("white", [210, 210, 205], [235, 235, 230]),
];
const START: f64 = 30.0 * std::f64::consts::PI / 180.0;
const TURNED: f64 = 25.0 * std::f64::consts::PI / 180.0;
/// Door angles the held handle passes through on the way shut (rad), a little past the
/// stop so the force-limited arm keeps it there.
const ARC: [f64; 5] = [0.4, 0.28, 0.16, 0.04, -0.12];

pub struct CloseDoor;

impl Task for CloseDoor {
    fn name(&self) -> &'static str {
        "close_door"
    }
    fn group(&self) -> TaskGroup {
        TaskGroup::Train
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
        let (width, _) = WIDTHS[v / COLORS.len()];
        let (color, ..) = COLORS[v % COLORS.len()];
        vec![
            "close the door".to_string(),
            format!("shut the {width} {color} door"),
            format!("grip the handle of the {color} door and pull it closed"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let (_, width) = WIDTHS[v / COLORS.len()];
        let (color, frame, panel) = COLORS[v % COLORS.len()];
        let x = rng.uniform(0.6, 0.68);
        let y = rng.uniform(-0.15, 0.12);
        let yaw = rng.uniform(-std::f64::consts::FRAC_PI_4, std::f64::consts::FRAC_PI_4);
        let spec = DoorSpec {
            width,
            height: 0.42,
            thickness: 0.025,
            bottom: 0.02,
            max_angle: START,
            start_angle: START,
            friction: 1.0,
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
        Box::new(State { door, object })
    }
}

struct State {
    door: HingedDoor,
    object: String,
}

impl State {
    fn plan(&self, tilt: f64, up: f64) -> Vec<Waypoint> {
        let (closed_grasp, _) = lever_grasp(&self.door, tilt, up, 0.065);
        let hinge = self.door.hinge.translation.vector;
        let axis = self.door.hinge_axis();
        let at = |angle: f64| turned(&closed_grasp, &hinge, &axis, angle);
        let grasp = at(self.door.spec.start_angle);
        let o = self.object.as_str();
        let mut w = vec![
            waypoint(
                backed_off(&grasp, 0.12),
                true,
                false,
                "approach",
                o,
                "handle",
                None,
            ),
            waypoint(
                grasp,
                false,
                true,
                "grasp",
                o,
                "handle",
                Some(grasp.translation.vector),
            ),
        ];
        for angle in ARC {
            let p = at(angle);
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
        let shut = at(*ARC.last().expect("the arc has points"));
        w.push(waypoint(shut, true, true, "release", o, "handle", None));
        let back = backed_off(&shut, 0.1);
        w.push(waypoint(
            nalgebra::Isometry3::from_parts(
                (back.translation.vector + Vector3::z() * 0.03).into(),
                back.rotation,
            ),
            true,
            true,
            "retreat",
            o,
            "door",
            None,
        ));
        w
    }
}

impl TaskEpisode for State {
    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        first_reachable_lever_plan(scene, 0, |tilt, up| self.plan(tilt, up))
    }

    fn success(&self, scene: &Scene) -> bool {
        self.door.angle(&scene.world) < START - TURNED
    }

    fn progress(&self, scene: &Scene) -> String {
        format!(
            "door open {:.3} rad (shut below {:.3})",
            self.door.angle(&scene.world),
            START - TURNED
        )
    }
}
