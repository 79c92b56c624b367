//! open_grill (RLBench, a novel task): pinch the fin handle on the grill's lid from
//! above and lift the lid along its arc, the hand turning with it. Variations: two
//! sizes times two colours. Success: the lid opened more than 50 degrees.

use nalgebra::{Isometry3, Vector3};

use crate::objects::grill::{build_grill, Grill, LID_MAX};
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{gripper_pose, reachable_in_order, waypoint, Task, TaskEpisode, TaskGroup, Waypoint};

const SIZES: [(&str, [f64; 3]); 2] = [("", [0.11, 0.15, 0.07]), ("large", [0.12, 0.18, 0.075])];
const COLORS: [(&str, [u8; 3], [u8; 3]); 2] = [
    ("black", [40, 40, 45], [70, 70, 78]),
    ("red", [150, 30, 30], [190, 50, 45]),
];
const OPENED: f64 = 50.0 * std::f64::consts::PI / 180.0;

pub struct OpenGrill;

impl Task for OpenGrill {
    fn name(&self) -> &'static str {
        "open_grill"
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
        SIZES.len() * COLORS.len()
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let (size, _) = SIZES[v / 2];
        let (color, ..) = COLORS[v % 2];
        let name = if size.is_empty() {
            format!("{color} grill")
        } else {
            format!("{size} {color} grill")
        };
        vec![
            "open the grill".to_string(),
            format!("lift the lid of the {name}"),
            format!("grab the handle of the {name} lid and raise it"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let x = rng.uniform(0.48, 0.56);
        let y = rng.uniform(-0.12, 0.12);
        // RLBench: +-pi/2; past +-pi/4 the lift along the lid's arc leaves the Panda's
        // reach for some placements (+-pi/2: 86-96% expert success per variation over 50
        // episodes at seeds 1000 and 2000).
        let yaw = rng.uniform(-std::f64::consts::FRAC_PI_4, std::f64::consts::FRAC_PI_4);
        let grill = build_grill(&mut scene.world, &placed(x, y, 0.0, yaw), SIZES[v / 2].1);
        let (color, body, lid) = COLORS[v % 2];
        let object = format!("{color} grill");
        for &c in &grill.body_parts {
            scene.label(c, &object, "body", body);
        }
        scene.label(grill.lid_panel, &object, "lid", lid);
        scene.label(grill.handle, &object, "handle", [190, 190, 195]);
        Box::new(State { grill, object })
    }
}

struct State {
    grill: Grill,
    object: String,
}

impl TaskEpisode for State {
    fn expert(&self, _scene: &Scene) -> Vec<Waypoint> {
        let handle = self.grill.handle_closed();
        // Fingers close across the fin (along the grill's depth). The hand starts tilted
        // half the lift forward, so turning with the lid ends it tilted as far back.
        let forward = self.grill.hinge.rotation * Vector3::x();
        let down = (forward * (LID_MAX / 2.0).sin() - Vector3::z() * (LID_MAX / 2.0).cos()).normalize();
        // The finger pads on the fin's upper half keep the tips off the lid.
        let grasp: Isometry3<f64> = gripper_pose(handle + Vector3::new(0.0, 0.0, 0.018), down, forward);
        let above = gripper_pose(handle - down * 0.12, down, forward);
        let o = self.object.as_str();
        let mut w = vec![
            waypoint(above, true, false, "approach", o, "handle", None),
            waypoint(grasp, false, true, "grasp", o, "handle", Some(handle)),
        ];
        // Aim a little past the stop (the force-limited arm lags the lid), as far as
        // the arm reaches.
        let lift = |end: f64| -> Vec<Waypoint> {
            (1..=4)
                .map(|k| {
                    let pose = self.grill.carried(&grasp, end * f64::from(k) / 4.0);
                    waypoint(pose, false, true, "lift", o, "lid", Some(pose.translation.vector))
                })
                .collect()
        };
        let reachable = |tail: &[Waypoint]| {
            let plan: Vec<Waypoint> = w.iter().chain(tail).cloned().collect();
            reachable_in_order(&plan, |_, _, _| true)
        };
        let tail = [LID_MAX + 0.06, LID_MAX + 0.03, LID_MAX]
            .iter()
            .map(|&end| lift(end))
            .find(|t| reachable(t))
            .unwrap_or_else(|| lift(LID_MAX));
        w.extend(tail);
        w
    }

    fn success(&self, scene: &Scene) -> bool {
        self.grill.angle(&scene.world) > OPENED
    }

    fn progress(&self, scene: &Scene) -> String {
        format!(
            "lid open {:.3} rad (needs > {OPENED:.3})",
            self.grill.angle(&scene.world)
        )
    }
}
