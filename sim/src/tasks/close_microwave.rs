//! close_microwave (RLBench, a novel task): the microwave (a box with a windowed door,
//! a bar handle by the door's free edge and a turntable inside) stands with its door 40
//! degrees open (hinge 0..90 degrees with friction); push the door shut with the closed
//! gripper, as RLBench's expert does (no grasp). Variations:
//! three sizes times two colours. Success: the door is within 0.1 rad of its stop.

use rapier3d::prelude::{ColliderBuilder, Vector};

use super::door_common::DoorPushEpisode;
use crate::objects::hinged_door::{build_hinged_door, DoorSpec, Housing};
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{Task, TaskEpisode, TaskGroup};

/// (name, width, height, depth).
const SIZES: [(&str, f64, f64, f64); 3] = [
    ("small", 0.24, 0.16, 0.26),
    ("", 0.28, 0.19, 0.3),
    ("large", 0.32, 0.22, 0.32),
];
/// (name, body colour, door colour).
const COLORS: [(&str, [u8; 3], [u8; 3]); 2] = [
    ("white", [225, 225, 225], [60, 60, 65]),
    ("black", [45, 45, 50], [90, 95, 110]),
];

pub struct CloseMicrowave;

impl Task for CloseMicrowave {
    fn name(&self) -> &'static str {
        "close_microwave"
    }
    fn group(&self) -> TaskGroup {
        TaskGroup::Novel
    }
    /// The fixed camera that sees this task's target parts most often (`nrvlm-sim stats`
    /// on `dataset --preset small --seed 4242`).
    fn view(&self) -> &'static str {
        "left_shoulder"
    }
    fn variations(&self) -> usize {
        SIZES.len() * COLORS.len()
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let (size, ..) = SIZES[v / COLORS.len()];
        let (color, ..) = COLORS[v % COLORS.len()];
        let name = if size.is_empty() {
            format!("{color} microwave")
        } else {
            format!("{size} {color} microwave")
        };
        vec![
            "close microwave".to_string(),
            format!("shut the door of the {name}"),
            format!("push the {name} door closed"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let (_, width, height, depth) = SIZES[v / COLORS.len()];
        let (color, body, door_color) = COLORS[v % COLORS.len()];
        let x = rng.uniform(0.62, 0.7);
        let y = rng.uniform(-0.12, 0.08);
        let yaw = rng.uniform(-std::f64::consts::FRAC_PI_8, std::f64::consts::FRAC_PI_8);
        let spec = DoorSpec {
            width,
            height,
            thickness: 0.02,
            bottom: 0.03,
            max_angle: std::f64::consts::FRAC_PI_2,
            start_angle: 40f64.to_radians(),
            friction: 0.5,
            housing: Housing::Cabinet { depth },
            handle: false,
            opens_away: false,
        };
        let door = build_hinged_door(&mut scene.world, &placed(x, y, 0.0, yaw), spec);
        let object = format!("{color} microwave");
        for &c in &door.housing {
            scene.label(c, &object, "body", body);
        }
        scene.label(door.panel, &object, "door", door_color);
        // What makes it a microwave: a window in the door, a vertical bar handle by its
        // free edge, and a turntable plate inside (all on the door or housing bodies).
        let (w, h, t) = (width as f32, height as f32, 0.02f32);
        let on_door = |scene: &mut Scene, c: ColliderBuilder| {
            scene
                .world
                .colliders
                .insert_with_parent(c, door.door, &mut scene.world.bodies)
        };
        // The door body's frame: origin on the hinge at the door's bottom, the panel
        // spanning y in [-w, 0] with its outer face at x = -t.
        let window = on_door(
            scene,
            ColliderBuilder::cuboid(0.0008, 0.3 * w, 0.3 * h).translation(Vector::new(
                -t - 0.0008,
                -0.45 * w,
                0.5 * h,
            )),
        );
        scene.label(window, &object, "door", [25, 30, 35]);
        let bar = on_door(
            scene,
            ColliderBuilder::cuboid(0.008, 0.008, 0.35 * h).translation(Vector::new(
                -t - 0.02,
                -0.9 * w,
                0.5 * h,
            )),
        );
        scene.label(bar, &object, "handle", [170, 170, 175]);
        for post in [0.25f32, 0.75] {
            let c = on_door(
                scene,
                ColliderBuilder::cuboid(0.006, 0.005, 0.005).translation(Vector::new(
                    -t - 0.006,
                    -0.9 * w,
                    post * h,
                )),
            );
            scene.label(c, &object, "handle", [170, 170, 175]);
        }
        let plate = scene.world.colliders.insert_with_parent(
            ColliderBuilder::cylinder(0.002, 0.35 * w.min(depth as f32))
                .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .translation(Vector::new(depth as f32 / 2.0, 0.0, 0.03 + 0.004)),
            door.base,
            &mut scene.world.bodies,
        );
        scene.label(plate, &object, "body", [210, 215, 220]);
        Box::new(DoorPushEpisode {
            door,
            object,
            part: "door",
            along: 0.65,
            up: 0.5,
            arc: vec![0.5, 0.3, 0.1, -0.05],
            shut: 0.1,
        })
    }
}
