//! close_drawer (RLBench): the bottom, middle or top drawer (of one of three cabinet
//! styles) starts 0.10 m open; push it
//! shut with the closed gripper. Success: it moved in more than 0.06 m.

use nalgebra::Vector3;

use crate::objects::Cabinet;
use crate::rng::Rng;
use crate::scene::Scene;
use crate::task::{waypoint, Task, TaskEpisode, TaskGroup, Waypoint, FINGER_TIP_BEYOND_TCP};

use super::drawer_common::{
    approach, facing, feasible_tilt, handle_part, handle_position, spawn_cabinet, style_words, variation,
    CABINET_RANGE, DRAWERS, VARIATIONS,
};

const START_OPENING: f64 = 0.10;
/// RLBench's success threshold (m).
const MOVED: f64 = 0.06;
/// Where the push starts, in front of the handle (m), and how far past the closed
/// position the finger tips aim (m; negative: they stop 1 cm short, so the hand stays
/// clear of the cabinet front).
const PRE_PUSH: f64 = 0.08;
const OVERSHOOT: f64 = -0.01;
/// How far below the bar's centre the finger tips push (m).
const PUSH_BELOW_CENTRE: f64 = 0.02;

pub struct CloseDrawer;

impl Task for CloseDrawer {
    fn name(&self) -> &'static str {
        "close_drawer"
    }
    fn group(&self) -> TaskGroup {
        TaskGroup::Novel
    }
    /// The fixed camera that sees this task's target parts most often (`nrvlm-sim stats`
    /// on `dataset --preset small --seed 4242`).
    fn view(&self) -> &'static str {
        "left_shoulder"
    }
    fn variations(&self) -> usize {
        VARIATIONS
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let d = DRAWERS[variation(v).0];
        let (cabinet, _) = style_words(v);
        vec![
            format!("close the {d} drawer"),
            format!("push the {d} drawer shut"),
            format!("slide the {d} drawer of the {cabinet} cabinet closed"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let mut openings = [0.0; 3];
        openings[variation(v).0] = START_OPENING;
        let cabinet = spawn_cabinet(scene, rng, openings, v, CABINET_RANGE);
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
        // The finger tips push on the lower half of the bar, which keeps the hand below
        // its top end.
        let handle = handle - Vector3::z() * PUSH_BELOW_CENTRE;
        let tip = |t: f64| approach(drawer, t) * FINGER_TIP_BEYOND_TCP;
        let start = |t: f64| handle + axis * PRE_PUSH - tip(t);
        let end = |t: f64| handle - axis * (drawer.opening(&scene.world) + OVERSHOOT) - tip(t);
        let tilt = feasible_tilt(scene, drawer, |t| vec![start(t), end(t)]);
        let object = format!("{} drawer", DRAWERS[variation(self.variation).0]);
        let part = handle_part(self.variation);
        let closed_handle = handle - axis * drawer.opening(&scene.world);
        let here = scene.robot.tcp(&scene.world);
        vec![
            // Close the fingers first, so nothing can hook behind the handle on the way.
            waypoint(here, false, true, "close", "gripper", "fingers", None),
            waypoint(
                facing(drawer, tilt, start(tilt)),
                false,
                false,
                "approach",
                &object,
                part,
                None,
            ),
            waypoint(
                facing(drawer, tilt, end(tilt)),
                false,
                true,
                "push",
                &object,
                part,
                Some(closed_handle),
            ),
        ]
    }

    fn success(&self, scene: &Scene) -> bool {
        START_OPENING - self.cabinet.drawers[variation(self.variation).0].opening(&scene.world) > MOVED
    }

    fn progress(&self, scene: &Scene) -> String {
        format!(
            "{} drawer still open {:.3} m (must move in > {MOVED} from {START_OPENING})",
            DRAWERS[variation(self.variation).0],
            self.cabinet.drawers[variation(self.variation).0].opening(&scene.world)
        )
    }
}
