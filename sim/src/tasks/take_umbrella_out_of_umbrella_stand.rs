//! take_umbrella_out_of_umbrella_stand (RLBench): grasp the umbrella's handle from
//! above and lift it out of its stand (the umbrella is graspable: it is attached to the
//! hand when the fingers close on it). Variations: two umbrella colours times two stand
//! colours. Success: the umbrella's tip is above the stand's rim.

use nalgebra::Vector3;

use crate::objects::umbrella::{build_umbrella_stand, UmbrellaStand};
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{gripper_pose, waypoint, Task, TaskEpisode, TaskGroup, Waypoint};

const UMBRELLAS: [(&str, [u8; 3]); 2] = [("red", [200, 40, 40]), ("navy", [30, 40, 110])];
const STANDS: [(&str, [u8; 3]); 2] = [("black", [40, 40, 45]), ("silver", [180, 180, 190])];
/// Height the expert lifts the umbrella by (m).
const LIFT: f64 = 0.22;

pub struct TakeUmbrellaOutOfUmbrellaStand;

impl Task for TakeUmbrellaOutOfUmbrellaStand {
    fn name(&self) -> &'static str {
        "take_umbrella_out_of_umbrella_stand"
    }
    fn group(&self) -> TaskGroup {
        TaskGroup::Train
    }
    /// The fixed camera that sees this task's target parts most often (`nrvlm-sim stats`
    /// on `dataset --preset small --seed 4242`).
    fn view(&self) -> &'static str {
        "left_shoulder"
    }
    fn variations(&self) -> usize {
        UMBRELLAS.len() * STANDS.len()
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let umbrella = UMBRELLAS[v / 2].0;
        let stand = STANDS[v % 2].0;
        vec![
            "take umbrella out of umbrella stand".to_string(),
            format!("lift the {umbrella} umbrella out of the {stand} stand"),
            format!("grasp the {umbrella} umbrella by its handle and pull it out of the stand"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let x = rng.uniform(0.42, 0.56);
        let y = rng.uniform(-0.16, 0.16);
        let yaw = rng.uniform(-std::f64::consts::PI, std::f64::consts::PI);
        let s = build_umbrella_stand(&mut scene.world, &placed(x, y, 0.0, yaw));
        let (umbrella, color) = UMBRELLAS[v / 2];
        let (_, stand_color) = STANDS[v % 2];
        for &c in &s.stand_parts {
            scene.label(c, "umbrella stand", "body", stand_color);
        }
        let object = format!("{umbrella} umbrella");
        for &c in &s.canopy {
            scene.label(c, &object, "canopy", color);
        }
        scene.label(s.handle, &object, "handle", [60, 40, 30]);
        scene.graspable.push(s.umbrella);
        Box::new(State { s, object })
    }
}

struct State {
    s: UmbrellaStand,
    object: String,
}

impl TaskEpisode for State {
    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        let handle = self.s.handle_position(&scene.world);
        let down = -Vector3::z();
        let pose = |p: Vector3<f64>| gripper_pose(p, down, Vector3::y());
        let o = self.object.as_str();
        vec![
            waypoint(
                pose(handle + Vector3::new(0.0, 0.0, 0.12)),
                true,
                false,
                "approach",
                o,
                "handle",
                None,
            ),
            waypoint(pose(handle), false, true, "grasp", o, "handle", Some(handle)),
            waypoint(
                pose(handle + Vector3::new(0.0, 0.0, LIFT)),
                false,
                true,
                "lift",
                o,
                "handle",
                None,
            ),
        ]
    }

    fn success(&self, scene: &Scene) -> bool {
        self.s.tip(&scene.world).z > self.s.top.z + 0.01
    }

    fn progress(&self, scene: &Scene) -> String {
        format!(
            "umbrella tip at z {:.3} m (needs > {:.3}, the stand's rim)",
            self.s.tip(&scene.world).z,
            self.s.top.z + 0.01
        )
    }
}
