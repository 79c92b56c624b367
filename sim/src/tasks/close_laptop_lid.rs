//! close_laptop_lid (RLBench, a novel task): the laptop (a thin slab with a keyboard and
//! a trackpad, its screen on a hinge at the back edge with the display inside) stands
//! open at 105 degrees; push the screen over with the closed gripper until it falls shut. Variations: five
//! laptop proportions and colours. Success: the screen is within 0.15 rad of shut
//! (RLBench: moved more than 1.79 of its 1.83 rad).

use super::lid_common::{spawn_pose, LidEpisode};
use rapier3d::prelude::{ColliderBuilder, Vector};

use crate::objects::lidded_box::{build_lidded_box, LidSpec};
use crate::rng::Rng;
use crate::scene::Scene;
use crate::task::{Task, TaskEpisode, TaskGroup};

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

/// How far the laptop turns either way from facing the robot (rad). RLBench turns it
/// anywhere; past +-pi/4 the push from behind the screen leaves the Panda's reach for
/// some placements (+-3pi/8: 87-100% expert success per variation, `nrvlm-sim check
/// --task close_laptop_lid --episodes 30 --seed 777`; +-pi/4: 100%).
const LAPTOP_YAW: f64 = std::f64::consts::FRAC_PI_4;
/// The laptop's centre at most this far from the robot (m).
const FAR_X: f64 = 0.64;

pub struct CloseLaptopLid;

impl Task for CloseLaptopLid {
    fn name(&self) -> &'static str {
        "close_laptop_lid"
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
            &spawn_pose(rng, LAPTOP_YAW, FAR_X),
            LidSpec::laptop(half_width, half_depth),
        );
        let object = format!("{name} laptop");
        for &w in &b.walls {
            scene.label(w, &object, "base", base);
        }
        scene.label(b.lid_collider, &object, "screen", screen);
        // What makes it a laptop: a keyboard and a trackpad on the base, a display on the
        // screen's inner face (thin plates; the lid and the base do not collide).
        let [hx, hy, hz] = b.spec.half.map(|h| h as f32);
        let plate = |scene: &mut Scene, body, centre: [f32; 3], half: [f32; 2]| {
            scene.world.colliders.insert_with_parent(
                ColliderBuilder::cuboid(half[0], half[1], 0.0006).translation(Vector::from(centre)),
                body,
                &mut scene.world.bodies,
            )
        };
        let top = 2.0 * hz + 0.0006;
        let keys = plate(scene, b.base, [-0.3 * hx, 0.0, top], [0.5 * hx, 0.85 * hy]);
        scene.label(keys, &object, "keyboard", base.map(|c| c / 3));
        let pad = plate(scene, b.base, [0.6 * hx, 0.0, top], [0.25 * hx, 0.28 * hy]);
        scene.label(pad, &object, "base", base.map(|c| (u16::from(c) * 9 / 10) as u8));
        let display = plate(scene, b.lid, [hx, 0.0, -0.0006], [0.85 * hx, 0.9 * hy]);
        scene.label(display, &object, "screen", [35, 55, 95]);
        Box::new(LidEpisode {
            lid: b,
            object,
            part: "screen",
            arc: vec![1.65, 1.4, 1.15, 0.9],
        })
    }
}
