//! close_laptop_lid (RLBench, a novel task): the laptop's screen stands open at 105
//! degrees; push it over with the closed gripper until it falls shut. Variations: five
//! laptop proportions and colours. Success: the screen is within 0.15 rad of shut
//! (RLBench: moved more than 1.79 of its 1.83 rad).

use super::lid_common::{spawn_pose, LidEpisode};
use crate::objects::lidded_box::{build_lidded_box, LidSpec};
use crate::rng::Rng;
use crate::scene::Scene;
use crate::task::{Split, Task, TaskEpisode};

/// A laptop variation.
struct Laptop {
    name: &'static str,
    half_width: f64,
    half_depth: f64,
    base: [u8; 3],
    screen: [u8; 3],
}

const fn laptop(
    name: &'static str,
    half_width: f64,
    half_depth: f64,
    base: [u8; 3],
    screen: [u8; 3],
) -> Laptop {
    Laptop {
        name,
        half_width,
        half_depth,
        base,
        screen,
    }
}

const LAPTOPS: [Laptop; 5] = [
    laptop("silver", 0.15, 0.1, [190, 190, 195], [60, 60, 70]),
    laptop("black", 0.16, 0.11, [45, 45, 50], [30, 30, 40]),
    laptop("small white", 0.12, 0.085, [230, 230, 230], [80, 80, 90]),
    laptop("wide grey", 0.18, 0.11, [120, 120, 128], [40, 40, 50]),
    laptop("blue", 0.14, 0.095, [60, 80, 150], [30, 30, 40]),
];

pub struct CloseLaptopLid;

impl Task for CloseLaptopLid {
    fn name(&self) -> &'static str {
        "close_laptop_lid"
    }
    fn split(&self) -> Split {
        Split::Novel
    }
    fn variations(&self) -> usize {
        LAPTOPS.len()
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let name = LAPTOPS[v].name;
        vec![
            "close laptop lid".to_string(),
            format!("close the lid of the {name} laptop"),
            format!("shut the {name} laptop"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let Laptop {
            name,
            half_width,
            half_depth,
            base,
            screen,
        } = LAPTOPS[v];
        let b = build_lidded_box(
            &mut scene.world,
            &spawn_pose(rng),
            LidSpec::laptop(half_width, half_depth),
        );
        let object = format!("{name} laptop");
        for &w in &b.walls {
            scene.label(w, &object, "base", base);
        }
        scene.label(b.lid_collider, &object, "screen", screen);
        Box::new(LidEpisode {
            lid: b,
            object,
            part: "screen",
            arc: vec![1.65, 1.4, 1.15, 0.9],
        })
    }
}
