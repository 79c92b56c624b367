//! Running episodes: spawn (task, variation, seed) into a fresh scene, execute a list
//! of actions (the expert's, or a policy's, or a recording's), and read success from
//! the physics. Every random choice flows from the seed: the same triple always gives
//! the same scene, the same frames and the same outcome.

use thiserror::Error;

use crate::keyframes::keypoint_discovery;
use crate::motion::{keyframe_inputs, Action, Executor, Frame, Run};
use crate::panda::FINGER_TRAVEL;
use crate::planner::CollisionChecker;
use crate::rng::Rng;
use crate::scene::Scene;
use crate::task::{Task, TaskEpisode, Waypoint};
use crate::tasks;

/// Placements drawn before giving up on one that clears the arm.
pub const SPAWN_ATTEMPTS: usize = 50;
/// Physics steps a freshly spawned scene settles for before the episode starts.
pub const SETTLE_STEPS: usize = 30;
/// Control ticks the world may run on after the last action, until the task is solved
/// (a pushed lid falls shut, a released object lands), before success is read.
pub const FINAL_TICKS: usize = 40;
/// RLBench's 25-action limit for a policy episode.
pub const MAX_ACTIONS: usize = 25;

#[derive(Debug, Error, PartialEq)]
pub enum SpawnError {
    #[error("unknown task '{name}' (tasks: {known})")]
    UnknownTask { name: String, known: String },
    #[error("task '{task}' has no variation {variation} (it has {count}: 0..{count})")]
    UnknownVariation {
        task: String,
        variation: usize,
        count: usize,
    },
}

/// The task called `name`, or an error listing the known ones.
pub fn task(name: &str) -> Result<&'static dyn Task, SpawnError> {
    tasks::by_name(name).ok_or_else(|| SpawnError::UnknownTask {
        name: name.to_string(),
        known: tasks::names().join(", "),
    })
}

/// Checks that `task_name` exists and has `variation`.
pub fn validate(task_name: &str, variation: usize) -> Result<&'static dyn Task, SpawnError> {
    let task = task(task_name)?;
    if variation >= task.variations() {
        return Err(SpawnError::UnknownVariation {
            task: task_name.to_string(),
            variation,
            count: task.variations(),
        });
    }
    Ok(task)
}

/// A spawned episode, ready to execute actions.
pub struct LiveEpisode {
    pub task: &'static dyn Task,
    pub variation: usize,
    pub seed: u64,
    pub scene: Scene,
    pub state: Box<dyn TaskEpisode>,
}

impl LiveEpisode {
    pub fn spawn(task_name: &str, variation: usize, seed: u64) -> Result<LiveEpisode, SpawnError> {
        let task = validate(task_name, variation)?;
        // Like RLBench's spawn boundaries, a placement that overlaps the arm at home is
        // drawn again (from the same seeded stream, so the result is still a function of
        // the seed).
        let mut rng = Rng::derive(seed, 0x0053_5041_574E);
        let mut attempt = 0;
        let (mut scene, state) = loop {
            let mut scene = Scene::new();
            let state = task.spawn(&mut scene, variation, &mut rng);
            let q = scene.robot.joint_positions(&scene.world);
            attempt += 1;
            if attempt >= SPAWN_ATTEMPTS || CollisionChecker::new(&scene).contacts_exhaustive(&q).is_empty() {
                break (scene, state);
            }
        };
        scene.settle(SETTLE_STEPS);
        Ok(LiveEpisode {
            task,
            variation,
            seed,
            scene,
            state,
        })
    }

    /// The expert's waypoints for this episode.
    pub fn expert(&self) -> Vec<Waypoint> {
        self.state.expert(&self.scene)
    }
}

/// What executing a list of actions did.
#[derive(Clone, Debug)]
pub struct Outcome {
    pub frames: Vec<Frame>,
    /// The last frame of each executed action.
    pub action_ends: Vec<usize>,
    pub success: bool,
    /// Why the episode failed: an invalid action, or the unmet success condition.
    pub failure: Option<String>,
    /// How the success quantity ended ("top drawer open 0.21 m ...").
    pub progress: String,
}

impl Outcome {
    /// PerAct's keyframes of the recorded frames.
    pub fn keyframes(&self) -> Vec<usize> {
        keypoint_discovery(&keyframe_inputs(&self.frames))
    }
}

/// Executes `actions` in order. With `stop_on_success`, stops as soon as the task is
/// solved (policy evaluation); a demo runs every action. `on_tick` sees every tick.
pub fn execute(
    episode: &mut LiveEpisode,
    actions: &[Action],
    executor: &Executor,
    stop_on_success: bool,
    on_tick: &mut dyn FnMut(&Scene, &crate::motion::Frame),
) -> Outcome {
    execute_with(
        episode,
        actions.len(),
        &mut |i, _, _, _| Some(actions[i].clone()),
        executor,
        stop_on_success,
        on_tick,
    )
}

/// Runs a closed-loop policy: before each action `next(i, scene, last_frame)` sees the
/// world and gives the action, or None to stop. Stops on success, on an invalid action,
/// or after `max_actions` (RLBench's evaluation loop).
pub fn execute_policy(
    episode: &mut LiveEpisode,
    max_actions: usize,
    executor: &Executor,
    next: &mut dyn FnMut(usize, &Scene, &Frame) -> Option<Action>,
) -> Outcome {
    execute_policy_watched(episode, max_actions, executor, next, &mut |_, _| {})
}

/// [`execute_policy`] with `on_tick(scene, frame)` after every control tick (a video of
/// the rollout renders from it).
pub fn execute_policy_watched(
    episode: &mut LiveEpisode,
    max_actions: usize,
    executor: &Executor,
    next: &mut dyn FnMut(usize, &Scene, &Frame) -> Option<Action>,
    on_tick: &mut dyn FnMut(&Scene, &Frame),
) -> Outcome {
    execute_with(
        episode,
        max_actions,
        &mut |i, scene, _, frame| next(i, scene, frame),
        executor,
        true,
        on_tick,
    )
}

/// Runs the expert: each waypoint is refined against the scene as it is when its turn
/// comes (an item that slid in its drawer is grasped where it is). Returns the
/// waypoints as executed.
pub fn execute_expert(
    episode: &mut LiveEpisode,
    executor: &Executor,
    on_tick: &mut dyn FnMut(&Scene, &crate::motion::Frame),
) -> (Vec<Waypoint>, Outcome) {
    let planned = episode.expert();
    let mut executed = Vec::with_capacity(planned.len());
    let outcome = execute_with(
        episode,
        planned.len(),
        &mut |i, scene, state, _| {
            let w = state.refine(scene, i, &planned[i]);
            let action = w.action.clone();
            executed.push(w);
            Some(action)
        },
        executor,
        false,
        on_tick,
    );
    // Waypoints never reached keep their plan.
    let done = executed.len();
    executed.extend(planned.into_iter().skip(done));
    (executed, outcome)
}

/// Gives action i from the scene, the task state and the last frame, or None to stop.
type NextAction<'a> = dyn FnMut(usize, &Scene, &dyn TaskEpisode, &Frame) -> Option<Action> + 'a;

/// The loop behind [`execute`], [`execute_expert`] and [`execute_policy`]:
/// `next(i, scene, task, last frame)` gives action i, or None to stop.
fn execute_with(
    episode: &mut LiveEpisode,
    count: usize,
    next: &mut NextAction<'_>,
    executor: &Executor,
    stop_on_success: bool,
    on_tick: &mut dyn FnMut(&Scene, &crate::motion::Frame),
) -> Outcome {
    let LiveEpisode {
        scene, state, seed, ..
    } = episode;
    let mut run = Run::start(scene, FINGER_TRAVEL, *seed);
    state.update(scene);
    on_tick(scene, run.frames.last().expect("the run records its start"));
    let mut action_ends = Vec::new();
    let mut failure = None;
    for i in 0..count {
        let last = run.frames.last().expect("the run records its start").clone();
        let Some(action) = next(i, scene, state.as_ref(), &last) else {
            break;
        };
        let action = &action;
        let mut hook = |s: &mut Scene, f: &Frame| {
            state.update(s);
            on_tick(s, f);
        };
        if let Err(e) = executor.execute(scene, &mut run, action, &mut hook) {
            failure = Some(format!("action {}: {e}", action_ends.len()));
            break;
        }
        action_ends.push(run.frames.len() - 1);
        if let Err(e) = scene.sane() {
            failure = Some(format!("physics: {e}"));
            break;
        }
        if stop_on_success && state.success(scene) {
            break;
        }
    }
    if failure.is_none() {
        for _ in 0..FINAL_TICKS {
            if state.success(scene) {
                break;
            }
            let mut hook = |s: &mut Scene, f: &Frame| {
                state.update(s);
                on_tick(s, f);
            };
            executor.hold(scene, &mut run, 1, &mut hook);
        }
    }
    let success = failure.is_none() && state.success(scene);
    let progress = state.progress(scene);
    if failure.is_none() && !success {
        failure = Some(format!("not solved: {progress}"));
    }
    Outcome {
        frames: run.frames,
        action_ends,
        success,
        failure,
        progress,
    }
}

/// Spawns the episode and runs its expert.
pub fn run_expert(
    task_name: &str,
    variation: usize,
    seed: u64,
) -> Result<(LiveEpisode, Vec<Waypoint>, Outcome), SpawnError> {
    let mut episode = LiveEpisode::spawn(task_name, variation, seed)?;
    let (waypoints, outcome) = execute_expert(&mut episode, &Executor::default(), &mut |_, _| {});
    Ok((episode, waypoints, outcome))
}
