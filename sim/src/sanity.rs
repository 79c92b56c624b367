//! Random episodes for robustness checks: a random task and variation, the expert's
//! actions with every target position jittered by up to 5 cm and, in half of the
//! episodes, gripper commands flipped at random; every tick is checked for non-finite
//! state, bodies leaving the scene and the deepest interpenetration.

use nalgebra::Vector3;

use crate::motion::{Action, Executor, Frame};
use crate::rng::Rng;
use crate::rollout::{execute, LiveEpisode};
use crate::scene::Scene;
use crate::tasks;

/// What one random episode showed.
#[derive(Clone, Debug, PartialEq)]
pub struct SanityReport {
    pub task: String,
    pub variation: usize,
    pub seed: u64,
    /// Deepest contact penetration seen at any tick (m), and between which parts.
    pub deepest_penetration: f64,
    pub deepest_pair: String,
    /// The first non-finite state or escaped body, if any.
    pub problem: Option<String>,
}

/// Random episode number `index` of the stream `seed`.
pub fn random_episode(index: u64, seed: u64) -> SanityReport {
    let mut rng = Rng::derive(seed, index);
    let task = tasks::ALL[rng.below_scaled(tasks::ALL.len())];
    let variation = rng.below_scaled(task.variations());
    let episode_seed = rng.next_u64();
    let mut episode = LiveEpisode::spawn(task.name(), variation, episode_seed).expect("registry tasks spawn");
    let flip = rng.unit() < 0.5;
    let actions: Vec<Action> = episode
        .expert()
        .into_iter()
        .map(|w| {
            let mut a = w.action;
            a.pose.translation.vector += Vector3::from_fn(|_, _| rng.uniform(-0.05, 0.05));
            if flip && rng.unit() < 0.3 {
                a.gripper_open = !a.gripper_open;
            }
            a
        })
        .collect();
    let mut deepest = (0.0f64, String::new());
    let mut problem = None;
    let mut watch = |scene: &Scene, frame: &Frame| {
        let d = scene.deepest_penetration();
        if d.0 > deepest.0 {
            deepest = d;
        }
        if problem.is_none() {
            if let Err(e) = scene.sane() {
                problem = Some(e);
            } else if !frame.joint_positions.iter().all(|v| v.is_finite()) {
                problem = Some("joint positions are not finite".to_string());
            }
        }
    };
    execute(&mut episode, &actions, &Executor::default(), false, &mut watch);
    SanityReport {
        task: task.name().to_string(),
        variation,
        seed: episode_seed,
        deepest_penetration: deepest.0,
        deepest_pair: deepest.1,
        problem,
    }
}
