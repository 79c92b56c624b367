//! The interface every task implements, in the manner of RLBench's `Task` and
//! ManiSkill's environments: build the scene for a variation with a sampled placement,
//! the expert's waypoints with their semantics, and a success condition read from
//! the physics state.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::motion::Action;
use crate::panda::{self, IkParams, Joints};
use crate::rng::Rng;
use crate::scene::Scene;

/// Which half of the benchmark a task belongs to (NrVLM: 8 train tasks, 7 novel).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskGroup {
    Train,
    Novel,
}

impl TaskGroup {
    pub fn as_str(self) -> &'static str {
        match self {
            TaskGroup::Train => "train",
            TaskGroup::Novel => "novel",
        }
    }
}

/// One expert waypoint: the action and what it means.
#[derive(Clone, Debug, PartialEq)]
pub struct Waypoint {
    pub action: Action,
    /// The step's action verb ("approach", "grasp", "pull", "push", "press", "turn", ...).
    pub verb: &'static str,
    /// The object and part the step acts on (as named in the scene's parts).
    pub object: String,
    pub part: String,
    /// Where the gripper touches the part at the end of the step (world frame), if it does.
    pub contact_point: Option<Vector3<f64>>,
}

/// A task: a scene family, its variations and its expert.
pub trait Task: Sync {
    /// The registry name (`open_drawer`).
    fn name(&self) -> &'static str;
    fn group(&self) -> TaskGroup;
    fn variations(&self) -> usize;
    /// Ways to say the variation's goal; the first is the canonical one.
    fn descriptions(&self, variation: usize) -> Vec<String>;
    /// The camera that shows the parts this task manipulates (the captioning view of
    /// `nrvlm-gen caption --camera auto`), chosen from `nrvlm-sim stats`'s visibility
    /// figures.
    fn view(&self) -> &'static str {
        "front"
    }
    /// Adds the task's objects to `scene` for `variation`, placed with `rng`
    /// (`variation < self.variations()`).
    fn spawn(&self, scene: &mut Scene, variation: usize, rng: &mut Rng) -> Box<dyn TaskEpisode>;
}

/// One spawned episode of a task.
pub trait TaskEpisode {
    /// The expert's waypoints from the freshly spawned state.
    fn expert(&self, scene: &Scene) -> Vec<Waypoint>;
    /// Waypoint `index` as it should be executed now (called just before it runs):
    /// tasks whose later waypoints follow an object that moves (an item carried by its
    /// drawer) recompute them here. The default keeps the plan.
    fn refine(&self, _scene: &Scene, _index: usize, planned: &Waypoint) -> Waypoint {
        planned.clone()
    }
    /// Called after every control tick: conditions that latch (a pressed button) and
    /// scripted mechanisms (a door that unlocks, a cap that comes free).
    fn update(&mut self, _scene: &mut Scene) {}
    /// Whether the task is solved, read from the physics state.
    fn success(&self, scene: &Scene) -> bool;
    /// The quantity success thresholds, for failure reports ("drawer opened 0.04 m").
    fn progress(&self, scene: &Scene) -> String;
}

/// A TCP pose at `position` approaching along `approach` with the fingers closing
/// along `finger_axis` (made orthogonal to the approach).
pub fn gripper_pose(
    position: Vector3<f64>,
    approach: Vector3<f64>,
    finger_axis: Vector3<f64>,
) -> Isometry3<f64> {
    let z = approach.normalize();
    let y = (finger_axis - z * finger_axis.dot(&z)).normalize();
    let x = y.cross(&z);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Isometry3::from_parts(
        Translation3::from(position),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// A waypoint builder: `waypoint(pose, open, ignore).verb(...)`.
pub fn waypoint(
    pose: Isometry3<f64>,
    gripper_open: bool,
    ignore_collisions: bool,
    verb: &'static str,
    object: &str,
    part: &str,
    contact_point: Option<Vector3<f64>>,
) -> Waypoint {
    Waypoint {
        action: Action {
            pose,
            gripper_open,
            ignore_collisions,
        },
        verb,
        object: object.to_string(),
        part: part.to_string(),
        contact_point,
    }
}

/// Whether every waypoint of `plan` solves IK in order, starting from home, with each
/// solution accepted by `accept(index, previous joints, solution)` (collision-free,
/// no big jump, ...). Experts use it to pick, among candidate plans (approach tilts,
/// hand turns), the first one the arm can follow.
pub fn reachable_in_order(
    plan: &[Waypoint],
    mut accept: impl FnMut(usize, &Joints, &Joints) -> bool,
) -> bool {
    let mut q = panda::home();
    plan.iter().enumerate().all(|(i, wp)| {
        match panda::inverse_kinematics(&wp.action.pose, &q, &IkParams::default()) {
            Ok(next) if accept(i, &q, &next) => {
                q = next;
                true
            }
            _ => false,
        }
    })
}

/// The first of `plans` the arm can follow in order from home with its first waypoint (the
/// approach, taken with collisions checked) clear of the scene; `plans[fallback]` if none is.
pub fn first_reachable(
    plans: &[Vec<Waypoint>],
    scene: &crate::scene::Scene,
    fallback: usize,
) -> Vec<Waypoint> {
    let checker = crate::planner::CollisionChecker::new(scene);
    plans
        .iter()
        .find(|w| reachable_in_order(w, |i, _, q| i > 0 || !checker.collides(q)))
        .unwrap_or(&plans[fallback])
        .clone()
}

/// Index of the first of `poses` the arm can take from where it stands now (for a
/// refined waypoint, chosen as its turn comes): IK from the current joints, or from the
/// executor's other seeds, with the solution clear of the scene when `collisions`
/// count. 0 when none is.
pub fn first_solvable_now(scene: &Scene, poses: &[Isometry3<f64>], collisions: bool) -> usize {
    let q = scene.robot.joint_positions(&scene.world);
    let checker = crate::planner::CollisionChecker::new(scene);
    let ik = crate::motion::Executor::default().ik;
    poses
        .iter()
        .position(|pose| {
            panda::inverse_kinematics_where(pose, &q, &ik, |s| !collisions || !checker.collides(s))
                .is_ok_and(|s| !collisions || !checker.collides(&s))
        })
        .unwrap_or(0)
}

/// How far the finger tips reach beyond the TCP along the approach (m).
pub const FINGER_TIP_BEYOND_TCP: f64 = 0.026;

/// RLBench's colour names and values (rlbench/const.py), the first 18 of which
/// name push_button's variations.
pub const COLORS: [(&str, [u8; 3]); 18] = [
    ("red", [255, 0, 0]),
    ("maroon", [128, 0, 0]),
    ("lime", [0, 255, 0]),
    ("green", [0, 128, 0]),
    ("blue", [0, 0, 255]),
    ("navy", [0, 0, 128]),
    ("yellow", [255, 255, 0]),
    ("cyan", [0, 255, 255]),
    ("magenta", [255, 0, 255]),
    ("silver", [192, 192, 192]),
    ("gray", [128, 128, 128]),
    ("orange", [255, 128, 0]),
    ("olive", [128, 128, 0]),
    ("purple", [128, 0, 128]),
    ("teal", [0, 128, 128]),
    ("azure", [0, 128, 255]),
    ("violet", [128, 0, 255]),
    ("rose", [255, 0, 128]),
];
