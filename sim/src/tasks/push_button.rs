//! push_button (RLBench): press the button down with the closed gripper. The
//! variations are the button's colour (RLBench's first 8 colour names). Success: the
//! cap went down more than 3 mm at some tick (it springs back, so the condition latches).

use nalgebra::Vector3;

use crate::objects::{build_button, Button};
use crate::rng::Rng;
use crate::scene::Scene;
use crate::task::{
    gripper_pose, waypoint, Split, Task, TaskEpisode, Waypoint, COLORS, FINGER_TIP_BEYOND_TCP,
};

/// Variations: the first eight of RLBench's colours.
const VARIATIONS: usize = 8;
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
    fn split(&self) -> Split {
        Split::Train
    }
    fn variations(&self) -> usize {
        VARIATIONS
    }
    fn descriptions(&self, variation: usize) -> Vec<String> {
        let c = COLORS[variation].0;
        vec![
            format!("push the {c} button"),
            format!("press the {c} button"),
            format!("press down the button with the {c} base"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, variation: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let x = rng.uniform(0.38, 0.62);
        let y = rng.uniform(-0.25, 0.25);
        let button = build_button(
            &mut scene.world,
            &nalgebra::Isometry3::translation(x, y, 0.0),
            CAP_RADIUS,
        );
        let (name, color) = COLORS[variation];
        let object = format!("{name} button");
        scene.label_body(button.base, &object, "base", color);
        scene.label_body(button.cap, &object, "cap", [235, 235, 235]);
        Box::new(Episode {
            button,
            object,
            deepest: 0.0,
        })
    }
}

struct Episode {
    button: Button,
    object: String,
    /// Deepest press seen so far (m, positive down).
    deepest: f64,
}

impl TaskEpisode for Episode {
    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        let base = crate::convert::from_pose(scene.world.bodies[self.button.base].position());
        let top = base.translation.vector + Vector3::new(0.0, 0.0, CAP_TOP);
        let down = -Vector3::z();
        let fingers = Vector3::y();
        let press = top + Vector3::new(0.0, 0.0, FINGER_TIP_BEYOND_TCP - PRESS_DEPTH);
        vec![
            waypoint(
                gripper_pose(top + Vector3::new(0.0, 0.0, 0.1), down, fingers),
                false,
                false,
                "approach",
                &self.object,
                "cap",
                None,
            ),
            waypoint(
                gripper_pose(press, down, fingers),
                false,
                true,
                "press",
                &self.object,
                "cap",
                Some(top),
            ),
        ]
    }

    fn update(&mut self, scene: &mut Scene) {
        self.deepest = self.deepest.max(-self.button.displacement(&scene.world));
    }

    fn success(&self, scene: &Scene) -> bool {
        self.deepest.max(-self.button.displacement(&scene.world)) > PRESSED
    }

    fn progress(&self, _scene: &Scene) -> String {
        format!("button pressed at most {:.4} m (needs > {PRESSED})", self.deepest)
    }
}
