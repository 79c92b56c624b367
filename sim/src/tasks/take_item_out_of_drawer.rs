//! take_item_out_of_drawer (RLBench, a novel task): open the middle drawer by its handle,
//! let go, then pick the item inside it (graspable: attached when the fingers close on
//! it) and put it down in front of the cabinet. Variations: five items. Success: the
//! item is out of the drawer (outside its tray's box) and released.

use nalgebra::{Isometry3, Point3, Vector3};
use rapier3d::prelude::*;

use super::drawer_common::{approach, facing, feasible_tilt, handle_position, spawn_cabinet, DRAWERS};
use crate::convert::from_pose;
use crate::objects::Cabinet;
use crate::rng::Rng;
use crate::scene::Scene;
use crate::task::{first_solvable_now, gripper_pose, waypoint, Task, TaskEpisode, TaskGroup, Waypoint};

/// (name, half extents, colour): the items, narrow along their y, which the fingers
/// close across (so the hand's long side stays parallel to the cabinet's front).
const ITEMS: [(&str, [f32; 3], [u8; 3]); 5] = [
    ("red cube", [0.022, 0.022, 0.022], [200, 40, 40]),
    ("blue block", [0.035, 0.018, 0.02], [40, 70, 200]),
    ("green bar", [0.05, 0.016, 0.016], [40, 160, 60]),
    ("yellow box", [0.025, 0.025, 0.03], [230, 200, 40]),
    ("purple brick", [0.04, 0.02, 0.025], [130, 50, 150]),
];
/// The drawer holding each variation's item (0 bottom, 1 middle, 2 top). RLBench varies
/// the drawer among all three; here the items alternate between the middle and bottom
/// drawers: the top drawer, pulled out, puts the item ~0.8 m ahead of the base and
/// 0.6 m up, where the top-down pre-grasp has no IK solution (`nrvlm-sim check --task
/// take_item_out_of_drawer --episodes 10 --seed 91370` with the top drawer: 0/10, IK
/// position error 7-12 cm at the pre-grasp).
const DRAWER_OF: [usize; 5] = [1, 0, 1, 0, 1];
/// Where the cabinet stands (x range, |y| bound; m): nearer than for the drawer tasks,
/// since the item is reached down into the pulled-out drawer (x up to 1.05 fails 10-20%
/// of the episodes on IK at the lift or the pre-grasp).
const ITEM_CABINET_RANGE: ([f64; 2], f64) = ([0.92, 1.0], 0.1);
const PULL: f64 = 0.28;
const PRE_GRASP: f64 = 0.12;
/// Indices of the item waypoints (after approach, grasp, pull, release and retreat).
const APPROACH_ITEM: usize = 5;
const GRASP_ITEM: usize = 6;
const LIFT: usize = 7;
const PLACE: usize = 8;
/// Pre-grasp distance from the item along the reach down (m).
const ABOVE_ITEM: f64 = 0.15;
/// Tilts of the reach down to the item about the fingers' closing axis tried in order
/// (rad): with the top drawer's handle above, a hand straight down can put the arm
/// against it (`nrvlm-sim check --task take_item_out_of_drawer --seed 2000`: 8 of 250
/// episodes had no collision-free pre-grasp straight down).
const GRASP_TILTS: [f64; 3] = [0.0, 0.35, -0.35];
/// Lifts of the held item tried in order (up, towards the robot; m), all clear of the
/// front panel; the nearer ones where the straight lift leaves the Panda's reach
/// (seed 2000: 3 of 250 episodes).
const LIFTS: [(f64, f64); 3] = [(0.17, 0.0), (0.17, 0.03), (0.14, 0.0)];

pub struct TakeItemOutOfDrawer;

impl Task for TakeItemOutOfDrawer {
    fn name(&self) -> &'static str {
        "take_item_out_of_drawer"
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
        ITEMS.len()
    }
    fn descriptions(&self, v: usize) -> Vec<String> {
        let item = ITEMS[v].0;
        let drawer = DRAWERS[DRAWER_OF[v]];
        vec![
            "take item out of the drawer".to_string(),
            format!("open the {drawer} drawer and take the {item} out"),
            format!("get the {item} from the {drawer} drawer"),
        ]
    }
    fn spawn(&self, scene: &mut Scene, v: usize, rng: &mut Rng) -> Box<dyn TaskEpisode> {
        // The wooden cabinet with bar handles (variation 2 of the drawer tasks).
        let cabinet = spawn_cabinet(scene, rng, [0.0; 3], 2, ITEM_CABINET_RANGE);
        let drawer_index = DRAWER_OF[v];
        let drawer = &cabinet.drawers[drawer_index];
        let (name, half, color) = ITEMS[v];
        // In the front part of the tray, so it comes out with the drawer, but far enough
        // behind the front panel for the hand to reach down past the panel.
        let drawer_pose = from_pose(scene.world.bodies[drawer.body].position());
        let inside = -rng.uniform(0.085, 0.11);
        let side = rng.uniform(-0.06, 0.06);
        let tray_top = -0.07 + 0.01;
        let at = drawer_pose * Point3::new(inside, side, tray_top + f64::from(half[2]) + 0.002);
        let yaw = rng.uniform(-0.3, 0.3);
        let body = scene
            .world
            .insert_body(
                RigidBodyBuilder::dynamic()
                    .can_sleep(false)
                    .pose(crate::convert::to_pose(&Isometry3::from_parts(
                        at.coords.into(),
                        drawer_pose.rotation
                            * nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
                    ))),
            );
        let c = scene.world.colliders.insert_with_parent(
            ColliderBuilder::cuboid(half[0], half[1], half[2])
                .density(400.0)
                .friction(1.0),
            body,
            &mut scene.world.bodies,
        );
        scene.label(c, name, "body", color);
        scene.graspable.push(body);
        Box::new(State {
            cabinet,
            drawer: drawer_index,
            item: body,
            name,
        })
    }
}

struct State {
    cabinet: Cabinet,
    /// Which of the cabinet's drawers holds the item.
    drawer: usize,
    item: RigidBodyHandle,
    name: &'static str,
}

impl State {
    fn item_pose(&self, scene: &Scene) -> Isometry3<f64> {
        from_pose(scene.world.bodies[self.item].position())
    }

    /// Whether the item's centre lies inside its drawer's tray box.
    fn in_drawer(&self, scene: &Scene) -> bool {
        let drawer = &self.cabinet.drawers[self.drawer];
        let local = from_pose(scene.world.bodies[drawer.body].position()).inverse()
            * Point3::from(self.item_pose(scene).translation.vector);
        local.x < 0.01 && local.x > -0.36 && local.y.abs() < 0.18 && local.z > -0.08 && local.z < 0.07
    }
}

/// Straight down tilted by `tilt` about `axis`.
fn tilted_down(tilt: f64, axis: &Vector3<f64>) -> Vector3<f64> {
    nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(*axis), tilt) * -Vector3::z()
}

impl State {
    /// The item's narrow axis, signed so the hand turns least from `now`.
    fn across(&self, item: &Isometry3<f64>, now: &Isometry3<f64>) -> Vector3<f64> {
        let along = item.rotation * Vector3::y();
        let at = item.translation.vector;
        let turn = |a: Vector3<f64>| {
            gripper_pose(at, -Vector3::z(), a)
                .rotation
                .angle_to(&now.rotation)
        };
        if turn(along) <= turn(-along) {
            along
        } else {
            -along
        }
    }
}

impl TaskEpisode for State {
    /// The item steps follow the item (and then the hand holding it) as they are.
    fn refine(&self, scene: &Scene, index: usize, planned: &Waypoint) -> Waypoint {
        let tcp = scene.robot.tcp(&scene.world);
        let item = self.item_pose(scene);
        let axis = self.cabinet.drawers[self.drawer].axis();
        let mut w = planned.clone();
        match index {
            APPROACH_ITEM => {
                // The fingers close across the item's narrow side, the hand turned the
                // nearer way round unless only the other one fits.
                let across = self.across(&item, &tcp);
                let grasp_at = item.translation.vector + Vector3::new(0.0, 0.0, 0.006);
                let poses: Vec<Isometry3<f64>> = GRASP_TILTS
                    .iter()
                    .flat_map(|&t| {
                        [across, -across].map(|a| {
                            let down = tilted_down(t, &a);
                            gripper_pose(grasp_at - down * ABOVE_ITEM, down, a)
                        })
                    })
                    .collect();
                w.action.pose = poses[first_solvable_now(scene, &poses, true)];
            }
            GRASP_ITEM => {
                // Down along the approach the hand took.
                let across = self.across(&item, &tcp);
                let grasp_at = item.translation.vector + Vector3::new(0.0, 0.0, 0.006);
                let now = tcp.rotation * Vector3::z();
                let down = GRASP_TILTS
                    .map(|t| tilted_down(t, &across))
                    .into_iter()
                    .max_by(|a, b| a.dot(&now).total_cmp(&b.dot(&now)))
                    .expect("there are tilts");
                w.action.pose = gripper_pose(grasp_at, down, across);
                w.contact_point = Some(item.translation.vector);
            }
            LIFT => {
                let poses = LIFTS.map(|(up, out)| {
                    Isometry3::from_parts(
                        (tcp.translation.vector + Vector3::z() * up + axis * out).into(),
                        tcp.rotation,
                    )
                });
                w.action.pose = poses[first_solvable_now(scene, &poses, false)];
            }
            PLACE => {
                let drop = tcp.translation.vector + axis * 0.2 - Vector3::new(0.0, 0.0, 0.04);
                w.action.pose.translation.vector = drop;
                w.contact_point = Some(drop);
            }
            _ => {}
        }
        if index >= LIFT {
            w.action.pose.rotation = tcp.rotation;
        }
        w
    }

    fn expert(&self, scene: &Scene) -> Vec<Waypoint> {
        let drawer = &self.cabinet.drawers[self.drawer];
        let handle = handle_position(scene, drawer);
        let axis = drawer.axis();
        let pull = handle + axis * PULL;
        let tilt = feasible_tilt(scene, drawer, |t| {
            vec![handle - approach(drawer, t) * PRE_GRASP, handle, pull]
        });
        // The item travels with the drawer.
        let item = self.item_pose(scene);
        let at = item.translation.vector + axis * PULL;
        // Fingers close across the item's narrow side (its y), with the hand turned
        // whichever way of the two is nearer the one it holds now.
        let across = self.across(&item, &facing(drawer, tilt, pull));
        let down = -Vector3::z();
        let grasp_at = at + Vector3::new(0.0, 0.0, 0.006);
        // Lifted clear of the drawer's front panel before moving out over it.
        let above = grasp_at + Vector3::new(0.0, 0.0, ABOVE_ITEM);
        let lifted = grasp_at + Vector3::new(0.0, 0.0, LIFTS[0].0);
        let out = lifted + axis * 0.2;
        let drop = out - Vector3::new(0.0, 0.0, 0.04);
        let object = format!("{} drawer", DRAWERS[self.drawer]);
        let d = object.as_str();
        vec![
            waypoint(
                facing(drawer, tilt, handle - approach(drawer, tilt) * PRE_GRASP),
                true,
                false,
                "approach",
                d,
                "handle",
                None,
            ),
            waypoint(
                facing(drawer, tilt, handle),
                false,
                true,
                "grasp",
                d,
                "handle",
                Some(handle),
            ),
            waypoint(
                facing(drawer, tilt, pull),
                false,
                true,
                "pull",
                d,
                "handle",
                Some(pull),
            ),
            waypoint(
                facing(drawer, tilt, pull),
                true,
                true,
                "release",
                d,
                "handle",
                None,
            ),
            waypoint(
                facing(
                    drawer,
                    tilt,
                    pull - approach(drawer, tilt) * 0.04 + Vector3::z() * 0.1,
                ),
                true,
                true,
                "retreat",
                d,
                "handle",
                None,
            ),
            waypoint(
                gripper_pose(above, down, across),
                true,
                false,
                "approach",
                self.name,
                "body",
                None,
            ),
            waypoint(
                gripper_pose(grasp_at, down, across),
                false,
                true,
                "grasp",
                self.name,
                "body",
                Some(at),
            ),
            waypoint(
                gripper_pose(lifted, down, across),
                false,
                true,
                "lift",
                self.name,
                "body",
                None,
            ),
            waypoint(
                gripper_pose(drop, down, across),
                true,
                true,
                "place",
                self.name,
                "body",
                Some(drop),
            ),
        ]
    }

    fn success(&self, scene: &Scene) -> bool {
        !self.in_drawer(scene) && scene.grasp.is_none()
    }

    fn progress(&self, scene: &Scene) -> String {
        let p = self.item_pose(scene).translation.vector;
        format!(
            "{} at ({:.3}, {:.3}, {:.3}), {} the drawer, {}",
            self.name,
            p.x,
            p.y,
            p.z,
            if self.in_drawer(scene) { "in" } else { "out of" },
            if scene.grasp.is_some() { "held" } else { "released" }
        )
    }
}
