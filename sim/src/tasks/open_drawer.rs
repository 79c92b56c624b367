//! open_drawer (RLBench): grip the handle of the bottom, middle or top drawer of one
//! of three cabinet styles (bar, long bar or knob handles) and pull it open. Success: the drawer slid out more than 0.15 m.

use crate::objects::Cabinet;
use crate::rng::Rng;
use crate::scene::Scene;
use crate::task::{waypoint, Task, TaskEpisode, TaskGroup, Waypoint};

use super::drawer_common::{
    approach, facing, feasible_tilt, handle_part, handle_position, spawn_cabinet, style_words, variation,
    CABINET_RANGE, DRAWERS, VARIATIONS,
};

/// RLBench's success threshold (m).
const OPENED: f64 = 0.15;
/// Pre-grasp distance back along the approach (m) and pull length (m).
const PRE_GRASP: f64 = 0.12;
const PULL: f64 = 0.22;

pub struct OpenDrawer;

impl Task for OpenDrawer {
    fn name(&self) -> &'static str {
        "open_drawer"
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
    fn descriptions(&self, v: usize) -> Vec<String> {
        let d = DRAWERS[variation(v).0];
        let (cabinet, handle) = style_words(v);
        vec![
            format!("open the {d} drawer"),
            format!("grip the {d} {handle} and pull the {d} drawer open"),
            format!("slide the {d} drawer of the {cabinet} cabinet open"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let cabinet = spawn_cabinet(scene, rng, [0.0; 3], v, CABINET_RANGE);
        Box::new(State {
            cabinet,
            variation: v,
        })
    }
}

struct State {
    cabinet: Cabinet,
    variation: usize,
}

impl TaskEpisode for State {
    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        let drawer = &self.cabinet.drawers[variation(self.variation).0];
        let handle = handle_position(scene, drawer);
        let axis = drawer.axis();
        let pull = handle + axis * PULL;
        let tilt = feasible_tilt(scene, drawer, |t| {
            vec![handle - approach(drawer, t) * PRE_GRASP, handle, pull]
        });
        let object = format!("{} drawer", DRAWERS[variation(self.variation).0]);
        let part = handle_part(self.variation);
        vec![
            waypoint(
                facing(drawer, tilt, handle - approach(drawer, tilt) * PRE_GRASP),
                true,
                false,
                "approach",
                &object,
                part,
                None,
            ),
            waypoint(
                facing(drawer, tilt, handle),
                false,
                true,
                "grasp",
                &object,
                part,
                Some(handle),
            ),
            waypoint(
                facing(drawer, tilt, pull),
                false,
                true,
                "pull",
                &object,
                part,
                Some(pull),
            ),
        ]
    }

    fn success(&self, scene: &Scene) -> bool {
        self.cabinet.drawers[variation(self.variation).0].opening(&scene.world) > OPENED
    }

    fn progress(&self, scene: &Scene) -> String {
        format!(
            "{} drawer open {:.3} m (needs > {OPENED})",
            DRAWERS[variation(self.variation).0],
            self.cabinet.drawers[variation(self.variation).0].opening(&scene.world)
        )
    }
}
