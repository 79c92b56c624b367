//! lamp_on (RLBench, a novel task): press the switch on the lamp's base; the bulb lights
//! up. The lamp is one object: a round base with the switch at its front edge, a pole
//! at its back, a shade and a bulb on top, turned anywhere (RLBench spawns it at any
//! yaw). The press comes from above with the closed fingers lying across the
//! switch-to-pole line, so the hand's long side keeps clear of the pole, or, where the
//! forearm would touch the pole that way, along that line. Variations:
//! three lamp styles (base, switch and shade colours). Success: the switch went down
//! more than 3 mm (latched).

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

use super::push_button::ButtonEpisode;
use crate::objects::build_button;
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{Task, TaskEpisode, TaskGroup};

/// A lamp variation: its name, base colour, switch colour, shade colour and bulb
/// colours off and lit.
struct Lamp {
    name: &'static str,
    base: [u8; 3],
    switch: [u8; 3],
    shade: [u8; 3],
    bulb: ([u8; 3], [u8; 3]),
}

const LAMPS: [Lamp; 3] = [
    Lamp {
        name: "black",
        base: [40, 40, 45],
        switch: [220, 40, 40],
        shade: [60, 60, 70],
        bulb: ([120, 120, 110], [255, 240, 120]),
    },
    Lamp {
        name: "white",
        base: [230, 230, 225],
        switch: [40, 70, 220],
        shade: [240, 235, 220],
        bulb: ([110, 110, 105], [255, 230, 90]),
    },
    Lamp {
        name: "brass",
        base: [190, 150, 70],
        switch: [40, 170, 60],
        shade: [120, 30, 30],
        bulb: ([115, 115, 110], [255, 250, 170]),
    },
];
/// The lamp's base: radius and height (m).
const BASE_RADIUS: f32 = 0.11;
const BASE_HEIGHT: f32 = 0.015;
/// Where the switch and the pole stand on the base, along its local x (m).
const SWITCH_AT: f64 = 0.06;
const POLE_AT: f32 = -0.11;
const SWITCH_RADIUS: f32 = 0.012;

pub struct LampOn;

impl Task for LampOn {
    fn name(&self) -> &'static str {
        "lamp_on"
    }
    fn group(&self) -> TaskGroup {
        TaskGroup::Novel
    }
    fn variations(&self) -> usize {
        LAMPS.len()
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let lamp = LAMPS[v].name;
        vec![
            "turn on the light".to_string(),
            format!("press the switch on the base of the {lamp} lamp"),
            format!("switch on the {lamp} lamp"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let style = &LAMPS[v];
        let x = rng.uniform(0.4, 0.6);
        let y = rng.uniform(-0.22, 0.22);
        let yaw = rng.uniform(-std::f64::consts::PI, std::f64::consts::PI);
        let pose = placed(x, y, 0.0, yaw);
        let lamp = scene
            .world
            .insert_body(RigidBodyBuilder::fixed().pose(crate::convert::to_pose(&pose)));
        let object = format!("{} lamp", style.name);
        let add = |scene: &mut Scene, c: ColliderBuilder, part: &str, color: [u8; 3]| {
            let h = scene
                .world
                .colliders
                .insert_with_parent(c, lamp, &mut scene.world.bodies);
            scene.label(h, &object, part, color);
            h
        };
        let upright = Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0);
        add(
            scene,
            ColliderBuilder::cylinder(BASE_HEIGHT / 2.0, BASE_RADIUS)
                .rotation(upright)
                .translation(Vector::new(0.0, 0.0, BASE_HEIGHT / 2.0)),
            "base",
            style.base,
        );
        add(
            scene,
            ColliderBuilder::capsule_z(0.09, 0.009).translation(Vector::new(POLE_AT, 0.0, 0.11)),
            "pole",
            style.base,
        );
        add(
            scene,
            ColliderBuilder::cone(0.03, 0.045)
                .rotation(upright)
                .translation(Vector::new(POLE_AT, 0.0, 0.23)),
            "shade",
            style.shade,
        );
        let bulb = add(
            scene,
            ColliderBuilder::ball(0.022).translation(Vector::new(POLE_AT, 0.0, 0.205)),
            "bulb",
            style.bulb.0,
        );
        // The switch: a small spring button sitting on the base.
        let switch_pose = pose * Isometry3::translation(SWITCH_AT, 0.0, f64::from(BASE_HEIGHT));
        let button = build_button(&mut scene.world, &switch_pose, SWITCH_RADIUS);
        scene.label_body(button.base, &object, "base", style.base);
        scene.label_body(button.cap, &object, "switch", style.switch);
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        Box::new(ButtonEpisode {
            button,
            object,
            deepest: 0.0,
            light: vec![(bulb, style.bulb.1)],
            // Fingers across the switch-to-pole line, else turned 45 or 90 degrees from
            // it (the hand's long side then points toward the pole, 17 cm away, and the
            // forearm comes from another side).
            finger_axes: [0.0, 0.25, -0.25, 0.5]
                .iter()
                .map(|&k: &f64| {
                    turn * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), k * std::f64::consts::PI)
                        * Vector3::y()
                })
                .collect(),
            part: "switch",
        })
    }
}
