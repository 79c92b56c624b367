//! lamp_on (RLBench, a novel task): press the button beside the lamp; the bulb lights up.
//! Variations: three lamp styles (shade and button colours). Success: the button went
//! down more than 3 mm (latched).

use rapier3d::prelude::*;

use super::push_button::{spawn_button, ButtonEpisode};
use crate::rng::Rng;
use crate::scene::Scene;
use crate::task::{Split, Task, TaskEpisode};

/// A lamp variation: its name, stand colour, button colour (name and value) and bulb
/// colours off and lit.
struct Lamp {
    name: &'static str,
    stand: [u8; 3],
    button: (&'static str, [u8; 3]),
    bulb: ([u8; 3], [u8; 3]),
}

const LAMPS: [Lamp; 3] = [
    Lamp {
        name: "black",
        stand: [40, 40, 45],
        button: ("red", [220, 40, 40]),
        bulb: ([120, 120, 110], [255, 240, 120]),
    },
    Lamp {
        name: "white",
        stand: [230, 230, 225],
        button: ("blue", [40, 70, 220]),
        bulb: ([110, 110, 105], [255, 230, 90]),
    },
    Lamp {
        name: "brass",
        stand: [190, 150, 70],
        button: ("green", [40, 170, 60]),
        bulb: ([115, 115, 110], [255, 250, 170]),
    },
];

pub struct LampOn;

impl Task for LampOn {
    fn name(&self) -> &'static str {
        "lamp_on"
    }
    fn split(&self) -> Split {
        Split::Novel
    }
    fn variations(&self) -> usize {
        LAMPS.len()
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let (lamp, button) = (LAMPS[v].name, LAMPS[v].button.0);
        vec![
            "turn on the light".to_string(),
            format!("press the {button} button to switch on the {lamp} lamp"),
            format!("push the button of the {lamp} lamp"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let Lamp {
            name: lamp,
            stand: stand_color,
            button: (button_name, button_color),
            bulb: (bulb_off, bulb_lit),
        } = LAMPS[v];
        let button = spawn_button(scene, rng, (0.4, 0.6), (-0.2, 0.15));
        let at = scene.world.bodies[button.base].translation();
        // The lamp stands 15 cm to the button's left: a base, a pole and the bulb.
        let stand = scene
            .world
            .insert_body(RigidBodyBuilder::fixed().translation(Vector::new(at.x, at.y + 0.15, 0.0)));
        let add = |scene: &mut Scene, c: ColliderBuilder, part: &str, color: [u8; 3]| {
            let h = scene
                .world
                .colliders
                .insert_with_parent(c, stand, &mut scene.world.bodies);
            scene.label(h, &format!("{lamp} lamp"), part, color);
            h
        };
        add(
            scene,
            ColliderBuilder::cylinder(0.01, 0.05)
                .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .translation(Vector::new(0.0, 0.0, 0.01)),
            "stand",
            stand_color,
        );
        add(
            scene,
            ColliderBuilder::capsule_z(0.1, 0.008).translation(Vector::new(0.0, 0.0, 0.13)),
            "stand",
            stand_color,
        );
        let bulb = add(
            scene,
            ColliderBuilder::ball(0.035).translation(Vector::new(0.0, 0.0, 0.27)),
            "bulb",
            bulb_off,
        );
        let object = format!("{button_name} button");
        scene.label_body(button.base, &object, "base", button_color);
        scene.label_body(button.cap, &object, "cap", [235, 235, 235]);
        Box::new(ButtonEpisode {
            button,
            object,
            deepest: 0.0,
            light: Some((bulb, bulb_lit)),
        })
    }
}
