//! close_box (RLBench): a box (three sizes, two colours) whose lid stands open at 135.5 degrees, leaning back over
//! its hinge towards the robot's left; push it up and over with the closed gripper until it
//! falls shut. Success: the lid is within 0.15 rad (8.6 degrees) of shut. (RLBench asks
//! for a 2.6 rad turn of a hinge whose range is 150 degrees, i.e. nearly shut; our lid's
//! range is 0..135.5 degrees, so the same state is a small closed angle.)

use super::lid_common::{spawn_pose, LidEpisode};
use crate::objects::lidded_box::{build_lidded_box, LidSpec};
use crate::rng::Rng;
use crate::scene::Scene;
use crate::task::{Task, TaskEpisode, TaskGroup};

/// Variations: box size (name, half extents, farthest centre x) times colour. The
/// large box's open lid stands out so far that, with its centre past x = 0.60, the
/// push's approach lies beyond the Panda's reach for every approach the expert tries
/// (`nrvlm-sim check --task close_box --variation 4` over seeds 1000, 2000, 3000: 3
/// of 150 unreachable with 0.64).
const SIZES: [(&str, [f64; 3], f64); 3] = [
    ("small", [0.08, 0.08, 0.04], 0.64),
    ("", [0.1, 0.1, 0.05], 0.64),
    ("large", [0.12, 0.11, 0.06], 0.60),
];
const COLORS: [(&str, [u8; 3], [u8; 3]); 2] = [
    ("blue", [70, 110, 170], [110, 150, 210]),
    ("green", [60, 140, 80], [110, 190, 120]),
];

pub struct CloseBox;

impl Task for CloseBox {
    fn name(&self) -> &'static str {
        "close_box"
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
        SIZES.len() * COLORS.len()
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let (size, _, _) = SIZES[v / COLORS.len()];
        let (color, _, _) = COLORS[v % COLORS.len()];
        let name = if size.is_empty() {
            format!("{color} box")
        } else {
            format!("{size} {color} box")
        };
        vec![
            "close box".to_string(),
            format!("close the lid on the {name}"),
            format!("push the lid of the {name} shut"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let (_, half, far_x) = SIZES[v / COLORS.len()];
        let (color, body, lid) = COLORS[v % COLORS.len()];
        let b = build_lidded_box(
            &mut scene.world,
            &spawn_pose(rng, std::f64::consts::FRAC_PI_8, far_x),
            LidSpec::open_box(half),
        );
        let object = format!("{color} box");
        for &w in &b.walls {
            scene.label(w, &object, "body", body);
        }
        scene.label(b.lid_collider, &object, "lid", lid);
        Box::new(LidEpisode {
            lid: b,
            object,
            part: "lid",
            arc: vec![2.2, 1.95, 1.7, 1.45, 1.2, 0.95],
        })
    }
}
