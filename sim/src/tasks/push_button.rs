//! push_button (RLBench): press the button down with the closed gripper. The
//! variations are the button's colour (RLBench's first 8 colour names). Success: the
//! cap went down more than 3 mm at some tick (it springs back, so the condition latches).

use nalgebra::Vector3;

use rapier3d::prelude::ColliderHandle;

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
        let button = spawn_button(scene, rng, (0.38, 0.62), (-0.25, 0.25));
        let (name, color) = COLORS[variation];
        let object = format!("{name} button");
        scene.label_body(button.base, &object, "base", color);
        scene.label_body(button.cap, &object, "cap", [235, 235, 235]);
        Box::new(ButtonEpisode {
            button,
            object,
            deepest: 0.0,
            light: None,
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
    /// A collider that lights up (its new colour) once the button is pressed.
    pub light: Option<(ColliderHandle, [u8; 3])>,
}

impl TaskEpisode for ButtonEpisode {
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
        if self.deepest > PRESSED {
            if let Some((bulb, color)) = self.light.take() {
                let label = scene.appearance.label_of(bulb);
                scene.appearance.set(bulb, color, label);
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
