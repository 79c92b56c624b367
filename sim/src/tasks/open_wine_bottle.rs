//! open_wine_bottle (RLBench): grasp the bottle's screw cap from above, twist it off
//! (it comes free once turned more than 150 degrees) and lift it away. The cap is
//! graspable: it is attached to the hand when the fingers close on it. Variations: five
//! bottle colours. Success: the cap is lifted clear of the neck.

use nalgebra::{UnitQuaternion, Vector3};

use crate::objects::wine_bottle::{build_wine_bottle, WineBottle};
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{gripper_pose, reachable_in_order, waypoint, Task, TaskEpisode, TaskGroup, Waypoint};

const BOTTLES: [(&str, [u8; 3]); 5] = [
    ("green", [30, 110, 50]),
    ("brown", [110, 60, 30]),
    ("blue", [40, 70, 150]),
    ("red", [140, 30, 40]),
    ("black", [30, 30, 35]),
];
/// The cap comes free after this much turning (rad), RLBench's 150 degrees.
const FREED_AFTER: f64 = 150.0 * std::f64::consts::PI / 180.0;
/// The expert turns the cap this far (rad), in this many steps: past the 150 degrees, since
/// the fingers slip on the cap by up to ~0.25 rad over the twist (2.85 rad left some caps at
/// 2.61, short of 2.618).
const TWIST: f64 = 3.1;
const TWIST_STEPS: u32 = 6;
const LIFT: f64 = 0.1;
/// Clearance of the cap above the neck that counts as off (m).
const OFF: f64 = 0.04;

pub struct OpenWineBottle;

impl Task for OpenWineBottle {
    fn name(&self) -> &'static str {
        "open_wine_bottle"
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
        BOTTLES.len()
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let c = BOTTLES[v].0;
        vec![
            "open wine bottle".to_string(),
            format!("unscrew the cap of the {c} bottle"),
            format!("twist the cap off the {c} wine bottle and lift it"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let x = rng.uniform(0.42, 0.56);
        let y = rng.uniform(-0.18, 0.18);
        let bottle = build_wine_bottle(&mut scene.world, &placed(x, y, 0.0, 0.0));
        let (name, color) = BOTTLES[v];
        let object = format!("{name} bottle");
        for &c in &bottle.bottle_parts {
            scene.label(c, &object, "body", color);
        }
        scene.label(bottle.cap_collider, &object, "cap", [200, 170, 60]);
        scene.graspable.push(bottle.cap);
        Box::new(State {
            bottle,
            object,
            turned: 0.0,
        })
    }
}

struct State {
    bottle: WineBottle,
    object: String,
    /// How far the cap was turned before it came free (rad).
    turned: f64,
}

impl State {
    fn plan(&self, cap: Vector3<f64>, yaw: f64) -> Vec<Waypoint> {
        let finger_axis = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a) * Vector3::x();
        let down = -Vector3::z();
        let grasp_at = cap + Vector3::new(0.0, 0.0, 0.01);
        let o = self.object.as_str();
        let mut w = vec![
            waypoint(
                gripper_pose(grasp_at + Vector3::new(0.0, 0.0, 0.12), down, finger_axis(yaw)),
                true,
                false,
                "approach",
                o,
                "cap",
                None,
            ),
            waypoint(
                gripper_pose(grasp_at, down, finger_axis(yaw)),
                false,
                true,
                "grasp",
                o,
                "cap",
                Some(cap),
            ),
        ];
        // Anticlockwise, seen from above, unscrews.
        for k in 1..=TWIST_STEPS {
            let a = yaw + TWIST * f64::from(k) / f64::from(TWIST_STEPS);
            w.push(waypoint(
                gripper_pose(grasp_at, down, finger_axis(a)),
                false,
                true,
                "twist",
                o,
                "cap",
                Some(cap),
            ));
        }
        let end = yaw + TWIST;
        w.push(waypoint(
            gripper_pose(grasp_at + Vector3::new(0.0, 0.0, LIFT), down, finger_axis(end)),
            false,
            true,
            "lift",
            o,
            "cap",
            None,
        ));
        w
    }
}

impl TaskEpisode for State {
    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        let cap = self.bottle.cap_position(&scene.world);
        // Start the hand turned so joint 7 has room for the whole twist.
        let plans: Vec<Vec<Waypoint>> = (0..32)
            .map(|k| {
                self.plan(
                    cap,
                    -std::f64::consts::PI + f64::from(k) * std::f64::consts::PI / 16.0,
                )
            })
            .collect();
        // Each twist must be a turn of the wrist (joint 7 moving by the twist, the rest
        // nearly still), so the straight path turns the cap rather than swinging the arm
        // through another IK branch, which can turn it backwards.
        let step = TWIST / f64::from(TWIST_STEPS);
        let twists = 2..2 + TWIST_STEPS as usize;
        let feasible = plans.iter().find(|w| {
            reachable_in_order(w, |i, previous, q| {
                let d = q - previous;
                d.amax() < 1.2
                    && (!twists.contains(&i)
                        || ((d[6].abs() - step).abs() < 0.2 && d.rows(0, 6).amax() < 0.3))
            })
        });
        feasible.unwrap_or(&plans[0]).clone()
    }

    /// Past 150 degrees the cap leaves the thread.
    fn update(&mut self, scene: &mut Scene) {
        if self.bottle.joint.is_some() {
            let angle = self.bottle.cap_angle(&scene.world);
            self.turned = self.turned.max(angle);
            if angle > FREED_AFTER {
                self.bottle.free_cap(&mut scene.world);
            }
        }
    }

    fn success(&self, scene: &Scene) -> bool {
        self.bottle.joint.is_none() && self.bottle.cap_position(&scene.world).z > self.bottle.neck_top.z + OFF
    }

    fn progress(&self, scene: &Scene) -> String {
        format!(
            "cap turned {:.3} rad ({}), {:.3} m above the neck (needs {OFF})",
            self.turned,
            if self.bottle.joint.is_none() {
                "free"
            } else {
                "on the thread"
            },
            self.bottle.cap_position(&scene.world).z - self.bottle.neck_top.z
        )
    }
}
