//! close_door (RLBench): a door in its frame stands 30 degrees open (hinge 0..30
//! degrees with friction); push it shut with the closed gripper. Variations: two widths
//! times two colours. Success: it turned more than 25 degrees (RLBench's threshold).

use super::door_common::DoorPushEpisode;
use crate::objects::hinged_door::{build_hinged_door, DoorSpec, Housing};
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{Split, Task, TaskEpisode};

const WIDTHS: [(&str, f64); 2] = [("narrow", 0.26), ("wide", 0.32)];
/// (name, frame colour, door colour).
const COLORS: [(&str, [u8; 3], [u8; 3]); 2] = [
    ("brown", [120, 80, 50], [160, 110, 70]),
    ("white", [210, 210, 205], [235, 235, 230]),
];
const START: f64 = 30.0 * std::f64::consts::PI / 180.0;
const TURNED: f64 = 25.0 * std::f64::consts::PI / 180.0;

pub struct CloseDoor;

impl Task for CloseDoor {
    fn name(&self) -> &'static str {
        "close_door"
    }
    fn split(&self) -> Split {
        Split::Train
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
            format!("push the {color} door closed"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let (_, width) = WIDTHS[v / COLORS.len()];
        let (color, frame, panel) = COLORS[v % COLORS.len()];
        let x = rng.uniform(0.6, 0.68);
        let y = rng.uniform(-0.12, 0.08);
        let yaw = rng.uniform(-std::f64::consts::FRAC_PI_8, std::f64::consts::FRAC_PI_8);
        let spec = DoorSpec {
            width,
            height: 0.42,
            thickness: 0.025,
            bottom: 0.02,
            max_angle: START,
            start_angle: START,
            friction: 1.0,
            housing: Housing::Frame,
            handle: false,
        };
        let door = build_hinged_door(&mut scene.world, &placed(x, y, 0.0, yaw), spec);
        let object = format!("{color} door");
        for &c in &door.housing {
            scene.label(c, &object, "frame", frame);
        }
        scene.label(door.panel, &object, "door", panel);
        Box::new(DoorPushEpisode {
            door,
            object,
            part: "door",
            along: 0.8,
            up: 0.45,
            arc: vec![0.3, 0.12, -0.05],
            shut: START - TURNED,
        })
    }
}
