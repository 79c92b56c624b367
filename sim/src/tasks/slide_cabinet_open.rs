//! slide_cabinet_open (RLBench): grip the handle of the cabinet's left or right sliding
//! door, slide it open and let go. Variations: which door, times two cabinet colours.
//! Success: the door slid more than 0.06 m and the gripper holds nothing (it is open).

use nalgebra::Vector3;

use crate::objects::sliding_cabinet::{build_sliding_cabinet, SlidingCabinet};
use crate::panda::FINGER_TRAVEL;
use crate::planner::CollisionChecker;
use crate::rng::Rng;
use crate::scene::{placed, Scene};
use crate::task::{gripper_pose, reachable_in_order, waypoint, Task, TaskEpisode, TaskGroup, Waypoint};

const DOORS: [&str; 2] = ["left", "right"];
/// (name, body colour, door colour).
const STYLES: [(&str, [u8; 3], [u8; 3]); 2] = [
    ("wooden", [140, 96, 62], [185, 140, 95]),
    ("white", [215, 215, 210], [240, 240, 236]),
];
const OPENED: f64 = 0.06;
const SLIDE: f64 = 0.12;
const TILTS: [f64; 6] = [0.0, 0.2, 0.4, 0.6, 0.8, 1.0];

pub struct SlideCabinetOpen;

impl Task for SlideCabinetOpen {
    fn name(&self) -> &'static str {
        "slide_cabinet_open"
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
        DOORS.len() * STYLES.len()
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let door = DOORS[v % 2];
        let style = STYLES[v / 2].0;
        vec![
            format!("slide {door} door open"),
            format!("slide the {door} door of the {style} cabinet open"),
            format!("grip the {door} handle and slide the door aside"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        let x = rng.uniform(0.74, 0.82);
        let y = rng.uniform(-0.15, 0.15);
        let yaw = rng.uniform(-std::f64::consts::FRAC_PI_4, std::f64::consts::FRAC_PI_4);
        let cabinet = build_sliding_cabinet(&mut scene.world, &placed(x, y, 0.0, yaw));
        let (_, body, door_color) = STYLES[v / 2];
        for &w in &cabinet.walls {
            scene.label(w, "cabinet", "body", body);
        }
        for (d, name) in cabinet.doors.iter().zip(DOORS) {
            let object = format!("{name} door");
            scene.label(d.panel, &object, "panel", door_color);
            for &c in std::iter::once(&d.handle).chain(&d.posts) {
                scene.label(c, &object, "handle", [90, 90, 100]);
            }
        }
        Box::new(State { cabinet, door: v % 2 })
    }
}

struct State {
    cabinet: SlidingCabinet,
    door: usize,
}

impl State {
    fn plan(&self, scene: &Scene, tilt: f64) -> Vec<Waypoint> {
        let d = &self.cabinet.doors[self.door];
        let handle = d.handle_position(&scene.world);
        let approach = -self.cabinet.front * tilt.cos() - Vector3::z() * tilt.sin();
        let across = Vector3::z().cross(&self.cabinet.front);
        let pose = |p: Vector3<f64>| gripper_pose(p, approach, across);
        let slid = handle + d.axis * SLIDE;
        let object = format!("{} door", DOORS[self.door]);
        let o = object.as_str();
        vec![
            waypoint(
                pose(handle - approach * 0.12),
                true,
                false,
                "approach",
                o,
                "handle",
                None,
            ),
            waypoint(pose(handle), false, true, "grasp", o, "handle", Some(handle)),
            waypoint(pose(slid), false, true, "slide", o, "handle", Some(slid)),
            waypoint(pose(slid), true, true, "release", o, "handle", None),
            waypoint(
                pose(slid - approach * 0.1),
                true,
                true,
                "retreat",
                o,
                "handle",
                None,
            ),
        ]
    }
}

impl TaskEpisode for State {
    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        let checker = CollisionChecker::new(scene);
        let own = scene.world.bodies[self.cabinet.doors[self.door].body].colliders();
        let plans: Vec<Vec<Waypoint>> = TILTS.iter().map(|&t| self.plan(scene, t)).collect();
        let feasible = plans.iter().find(|w| {
            reachable_in_order(w, |i, _, q| {
                let contacts = checker.contacts(q);
                if i == 0 {
                    contacts.is_empty()
                } else {
                    contacts.iter().all(|c| own.contains(c))
                }
            })
        });
        feasible.unwrap_or(&plans[2]).clone()
    }

    fn success(&self, scene: &Scene) -> bool {
        let f = scene.robot.finger_openings(&scene.world);
        let open_gripper = f.iter().all(|&o| o > 0.9 * FINGER_TRAVEL);
        self.cabinet.doors[self.door].opening(&scene.world) > OPENED && open_gripper && scene.grasp.is_none()
    }

    fn progress(&self, scene: &Scene) -> String {
        format!(
            "{} door slid {:.3} m (needs > {OPENED} and an open gripper)",
            DOORS[self.door],
            self.cabinet.doors[self.door].opening(&scene.world)
        )
    }
}
