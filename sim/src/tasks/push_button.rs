//! push_button (RLBench): press the button down with the closed gripper. As in RLBench's
//! `push_button.py`, the cap is red and turns cyan once the button is pressed, and the
//! variations are the base's colour, from RLBench's colour list without red and lime
//! (which that file drops because the cap shows them): maroon, green, blue, navy, yellow,
//! cyan, magenta, silver (the first 8 of its list). Success: the cap went down more than
//! 3 mm at some tick (it springs back, so the condition latches).

use nalgebra::Vector3;

use rapier3d::prelude::ColliderHandle;

use crate::objects::{build_button, Button};
use crate::rng::Rng;
use crate::scene::Scene;
use crate::task::{
    gripper_pose, reachable_in_order, waypoint, Task, TaskEpisode, TaskGroup, Waypoint, COLORS,
    FINGER_TIP_BEYOND_TCP,
};

/// Variations: the base colours, RLBench's `push_button.py` list (its `colors` without
/// red and lime), first eight.
const BASE_COLORS: [(&str, [u8; 3]); 8] = [
    COLORS[1], COLORS[3], COLORS[4], COLORS[5], COLORS[6], COLORS[7], COLORS[8], COLORS[9],
];
const VARIATIONS: usize = BASE_COLORS.len();
/// The cap before and after the press (RLBench: red, then cyan).
pub(super) const CAP_COLOR: [u8; 3] = [220, 30, 30];
pub(super) const CAP_PRESSED_COLOR: [u8; 3] = [0, 230, 230];
/// RLBench's success threshold (m).
const PRESSED: f64 = 0.003;
const CAP_RADIUS: f32 = 0.025;
/// Height of the cap's top above the button's base when at rest (m).
const CAP_TOP: f64 = 0.038;
/// How far below the cap's resting top the finger tips aim (m; past the 7 mm stop).
const PRESS_DEPTH: f64 = 0.012;

pub struct PushButton;

impl Task for PushButton {
    fn name(&self) -> &'static str {
        "push_button"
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
        VARIATIONS
    }
    fn descriptions(&self, variation: usize) -> Vec<String> {
        let c = BASE_COLORS[variation].0;
        vec![
            format!("push the {c} button"),
            format!("press the {c} button"),
            format!("press down the button with the {c} base"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, variation: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let button = spawn_button(scene, rng, (0.38, 0.62), (-0.25, 0.25));
        let (name, color) = BASE_COLORS[variation];
        let object = format!("{name} button");
        scene.label_body(button.base, &object, "base", color);
        scene.label_body(button.cap, &object, "cap", CAP_COLOR);
        let cap = scene.world.bodies[button.cap].colliders()[0];
        Box::new(ButtonEpisode {
            button,
            object,
            deepest: 0.0,
            light: vec![(cap, CAP_PRESSED_COLOR)],
            finger_axes: vec![Vector3::y()],
            part: "cap",
        })
    }
}

/// Spawns a button of `radius` at a random place on the table (RLBench's range).
pub(super) fn spawn_button(
    scene: &mut Scene,
    rng: &mut Rng,
    x_range: (f64, f64),
    y_range: (f64, f64),
) -> Button {
    let x = rng.uniform(x_range.0, x_range.1);
    let y = rng.uniform(y_range.0, y_range.1);
    build_button(
        &mut scene.world,
        &nalgebra::Isometry3::translation(x, y, 0.0),
        CAP_RADIUS,
    )
}

/// Pressing a button, shared with lamp_on.
pub(super) struct ButtonEpisode {
    pub button: Button,
    pub object: String,
    /// Deepest press seen so far (m, positive down).
    pub deepest: f64,
    /// Colliders that change colour (to the one given) once the button is pressed.
    pub light: Vec<(ColliderHandle, [u8; 3])>,
    /// Axes the closed fingers may lie along while pressing, in order of preference: the
    /// expert takes the first whose approach is reachable and clear of the scene.
    pub finger_axes: Vec<Vector3<f64>>,
    /// The pressed part's name ("cap", "switch").
    pub part: &'static str,
}

impl TaskEpisode for ButtonEpisode {
    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        let base = crate::convert::from_pose(scene.world.bodies[self.button.base].position());
        let top = base.translation.vector + Vector3::new(0.0, 0.0, CAP_TOP);
        let down = -Vector3::z();
        let press = top + Vector3::new(0.0, 0.0, FINGER_TIP_BEYOND_TCP - PRESS_DEPTH);
        let plan = |fingers: Vector3<f64>| {
            vec![
                waypoint(
                    gripper_pose(top + Vector3::new(0.0, 0.0, 0.1), down, fingers),
                    false,
                    false,
                    "approach",
                    &self.object,
                    self.part,
                    None,
                ),
                waypoint(
                    gripper_pose(press, down, fingers),
                    false,
                    true,
                    "press",
                    &self.object,
                    self.part,
                    Some(top),
                ),
            ]
        };
        if self.finger_axes.len() == 1 {
            return plan(self.finger_axes[0]);
        }
        // A plan is clear when the approach and the hand just above the cap (fingers 2 cm
        // over it, where the press has not touched it yet) are free of the scene.
        let checker = crate::planner::CollisionChecker::new(scene);
        let probe_at = top + Vector3::new(0.0, 0.0, FINGER_TIP_BEYOND_TCP + 0.02);
        let clear = |fingers: Vector3<f64>| {
            let mut probe = plan(fingers);
            probe[1].action.pose = gripper_pose(probe_at, down, fingers);
            reachable_in_order(&probe, |_, _, q| !checker.collides(q))
        };
        let fingers = self
            .finger_axes
            .iter()
            .copied()
            .find(|&f| clear(f))
            .unwrap_or(self.finger_axes[0]);
        plan(fingers)
    }

    fn update(&mut self, scene: &mut Scene) {
        self.deepest = self.deepest.max(-self.button.displacement(&scene.world));
        if self.deepest > PRESSED {
            for (collider, color) in std::mem::take(&mut self.light) {
                let label = scene.appearance.label_of(collider);
                scene.appearance.set(collider, color, label);
            }
        }
    }

    fn success(&self, scene: &Scene) -> bool {
        self.deepest.max(-self.button.displacement(&scene.world)) > PRESSED
    }

    fn progress(&self, _scene: &Scene) -> String {
        format!("button pressed at most {:.4} m (needs > {PRESSED})", self.deepest)
    }
}
