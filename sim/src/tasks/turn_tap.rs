//! turn_tap (RLBench): close the fingers around the left or right lever of one of three
//! tap styles and turn it. Success: that handle turned more than 90 degrees.

use nalgebra::{UnitQuaternion, Vector3};

use crate::objects::tap::lever_position;
use crate::objects::{build_tap, Tap};
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{gripper_pose, reachable_in_order, waypoint, Task, TaskEpisode, TaskGroup, Waypoint};

const SIDES: [&str; 2] = ["left", "right"];
/// A tap style: name, lever half length (m), body colour, left and right lever colours.
struct TapStyle {
    name: &'static str,
    lever: f64,
    body: [u8; 3],
    levers: [[u8; 3]; 2],
}

const STYLES: [TapStyle; 3] = [
    TapStyle {
        name: "chrome",
        lever: 0.045,
        body: [190, 190, 200],
        levers: [[200, 60, 60], [60, 90, 200]],
    },
    TapStyle {
        name: "brass",
        lever: 0.035,
        body: [190, 150, 70],
        levers: [[170, 40, 40], [40, 60, 170]],
    },
    TapStyle {
        name: "black",
        lever: 0.055,
        body: [50, 50, 55],
        levers: [[220, 90, 90], [90, 120, 230]],
    },
];
/// RLBench's success threshold (rad).
const TURNED: f64 = std::f64::consts::FRAC_PI_2;
/// The expert turns a little past the threshold (rad).
const TURN: f64 = 2.2;
/// ...in this many equal steps.
const TURN_STEPS: u32 = 2;

pub struct TurnTap;

impl Task for TurnTap {
    fn name(&self) -> &'static str {
        "turn_tap"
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
        SIDES.len() * STYLES.len()
    }
    fn descriptions(&self, variation: usize) -> Vec<String> {
        let s = SIDES[variation % 2];
        let style = STYLES[variation / 2].name;
        vec![
            format!("turn {s} tap"),
            format!("rotate the {s} tap"),
            format!("grasp the {s} handle of the {style} tap and turn it"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, variation: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let x = rng.uniform(0.50, 0.60);
        let y = rng.uniform(-0.12, 0.12);
        let yaw = rng.uniform(-std::f64::consts::FRAC_PI_4, std::f64::consts::FRAC_PI_4);
        let pose = placed(x, y, 0.0, yaw);
        let TapStyle {
            lever, body, levers, ..
        } = STYLES[variation / 2];
        let tap = build_tap(&mut scene.world, &pose, lever);
        scene.label_body(tap.base, "tap", "body", body);
        for ((h, s), color) in tap.handles.iter().zip(SIDES).zip(levers) {
            scene.label_body(h.body, &format!("{s} tap"), "handle", color);
        }
        let side = if variation.is_multiple_of(2) { 1.0 } else { -1.0 };
        Box::new(State {
            tap,
            variation: variation % 2,
            lever: lever_position(&pose, side),
            yaw,
        })
    }
}

struct State {
    tap: Tap,
    variation: usize,
    lever: Vector3<f64>,
    yaw: f64,
}

impl State {
    /// The expert's waypoints with the fingers closing along `across` (perpendicular to
    /// the lever) and the hand turning by `direction * TURN`.
    fn plan(&self, across: Vector3<f64>, direction: f64) -> Vec<Waypoint> {
        let object = format!("{} tap", SIDES[self.variation]);
        let down = -Vector3::z();
        let turned = |angle: f64| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle) * across;
        let grasp = gripper_pose(self.lever, down, across);
        let above = gripper_pose(self.lever + Vector3::new(0.0, 0.0, 0.1), down, across);
        let mut w = vec![
            waypoint(above, true, false, "approach", &object, "handle", None),
            waypoint(grasp, false, true, "grasp", &object, "handle", Some(self.lever)),
        ];
        for k in 1..=TURN_STEPS {
            let angle = direction * TURN * f64::from(k) / f64::from(TURN_STEPS);
            w.push(waypoint(
                gripper_pose(self.lever, down, turned(angle)),
                false,
                true,
                "turn",
                &object,
                "handle",
                Some(self.lever),
            ));
        }
        w
    }
}

impl TaskEpisode for State {
    fn expert(&self, _scene: &Scene) -> Vec<Waypoint> {
        // Fingers close across the lever, which starts along the tap's local y. The left
        // tap turns anticlockwise (seen from above), the right one clockwise. The hand is
        // symmetric under a half turn, so it can start either way round; the right tap
        // tries the hand turned by pi first, which usually leaves joint 7 room to turn.
        let direction = if self.variation == 0 { 1.0 } else { -1.0 };
        let across = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw) * Vector3::x();
        let plans = [
            self.plan(across * direction, direction),
            self.plan(-across * direction, direction),
        ];
        // Each turn must be a turn of the wrist (joint 7 moving by the step, the rest
        // nearly still): where joint 7 runs out of range the straight path fails and
        // the arm swings through another IK branch, which lets go of the lever
        // (`nrvlm-sim check --task turn_tap` over seeds 1000 and 2000 lost 5 of 150
        // right-tap episodes that way).
        let step = TURN / f64::from(TURN_STEPS);
        let turns = 2..2 + TURN_STEPS as usize;
        let feasible = plans.iter().find(|w| {
            reachable_in_order(w, |i, previous, q| {
                let d = q - previous;
                !turns.contains(&i) || ((d[6].abs() - step).abs() < 0.2 && d.rows(0, 6).amax() < 0.3)
            })
        });
        feasible.unwrap_or(&plans[0]).clone()
    }

    fn success(&self, scene: &Scene) -> bool {
        self.tap.handles[self.variation].angle(&scene.world).abs() > TURNED
    }

    fn progress(&self, scene: &Scene) -> String {
        format!(
            "{} tap turned {:.3} rad (needs > {TURNED:.3})",
            SIDES[self.variation],
            self.tap.handles[self.variation].angle(&scene.world)
        )
    }
}
