//! Every policy, one folder each (`mod.rs` the network, `config.rs` its `config.json`,
//! `train.rs` its samples, batches and losses, `run.rs` a trained run loaded to act),
//! behind one interface: [`Agent`] (LeRobot's `PreTrainedPolicy`: load a run, encode an
//! episode's instructions, decide, score Instruction Selection) and the registry
//! [`MODELS`], keyed on the `format` of a run's `config.json` ([`open`]) and on
//! `train --method` ([`model_of_method`]).
//!
//! A new policy: `models/<name>/` with those files, a `MODEL` constant, and one line in
//! [`MODELS`].

use std::path::Path;

use candle_core::{DType, Device};
use nrvlm_sim::dataset::reader::RecordedEpisode;
use nrvlm_sim::motion::{Action, Frame};
use nrvlm_sim::scene::Scene;

use nrvlm_sim::episode::LowDimRecord;

use crate::data::observation_frame;
use crate::error::{PolicyError, Result};
use crate::observe::read_low_dim;
use crate::training::{TrainReport, TrainRequest};

pub mod ibc;
pub mod naturalvlm;
pub mod peract;

/// Every model this build knows; the first is `train`'s default and the model of a run
/// whose `config.json` names no known format.
pub const MODELS: &[Model] = &[naturalvlm::MODEL, ibc::MODEL, peract::MODEL];

/// One model of the registry.
pub struct Model {
    /// The `format` its runs' `config.json` names.
    pub format: &'static str,
    /// The `train --method` values that make it, each with its help line.
    pub methods: &'static [(&'static str, &'static str)],
    /// Loads a trained run; `dtype`: what its layers compute in (weights and outputs f32).
    pub open: OpenFn,
    /// Trains (or resumes) a run of `method`.
    pub train: TrainFn,
}

/// How a model loads a trained run.
pub type OpenFn =
    fn(run: &Path, text_encoder: Option<&Path>, device: &Device, dtype: DType) -> Result<Box<dyn Agent>>;

/// How a model trains a run of one of its methods (`progress(stage, done, total)`).
pub type TrainFn =
    fn(req: &TrainRequest, method: &str, progress: &(dyn Fn(&str, u64, u64) + Sync)) -> Result<TrainReport>;

/// One decision at a rollout step and what the log keeps of it.
pub struct AgentDecision {
    pub action: Action,
    /// The step instruction Instruction Selection picked (methods that select).
    pub selected: Option<usize>,
    /// The contact point the action was placed from (NaturalVLM's affordance).
    pub contact: Option<[f32; 3]>,
}

/// A trained policy loaded for evaluation.
pub trait Agent: Send + Sync {
    /// The method that trained it: `naturalvlm`, `ibc`, `ibc-f`, `peract` or `peract-f`.
    fn method(&self) -> &'static str;
    /// Whether it has the prompt module (NaturalVLM's; the others have none).
    fn prompt_module(&self) -> bool {
        false
    }
    /// The agent for one episode: its goal and step instructions encoded once.
    fn episode<'a>(&'a self, goal: &str, instructions: &[String]) -> Result<Box<dyn EpisodeAgent + 'a>>;
}

/// An [`Agent`] with one episode's instructions read.
pub trait EpisodeAgent {
    /// Offline Instruction Selection over the episode's recorded steps: (steps, correct);
    /// (0, 0) for a method that selects nothing.
    fn selection_accuracy(&self, ep: &RecordedEpisode, seed: u64) -> Result<(usize, usize)>;
    /// The action at rollout step `i` (the actions taken before it) from the live scene;
    /// `rollout_seed` is the evaluation's seed and the episode's id (the point subsets).
    fn decide(
        &self,
        scene: &Scene,
        frame: &Frame,
        i: usize,
        rollout_seed: (u64, &str),
    ) -> Result<AgentDecision>;
}

/// Offline Instruction Selection over `ep`'s recorded steps, one step at a time:
/// `select(k, frame, low_dim)` is the step the agent picks when step `k` begins (at
/// `frame`); (steps, correct).
pub fn recorded_selection(
    ep: &RecordedEpisode,
    mut select: impl FnMut(usize, usize, &[LowDimRecord]) -> Result<Option<usize>>,
) -> Result<(usize, usize)> {
    let low_dim = read_low_dim(ep)?;
    let steps = &ep.meta.steps;
    let mut correct = 0;
    for k in 0..steps.len() {
        if select(k, observation_frame(steps, k), &low_dim)? == Some(k) {
            correct += 1;
        }
    }
    Ok((steps.len(), correct))
}

/// The trained run in `run`, by the `format` its `config.json` names (a run of no known
/// format goes to the first model, whose loader says what is wrong with it).
pub fn open(
    run: &Path,
    text_encoder: Option<&Path>,
    device: &Device,
    dtype: DType,
) -> Result<Box<dyn Agent>> {
    let format = crate::runs::run_format(run);
    let model = MODELS
        .iter()
        .find(|m| Some(m.format) == format.as_deref())
        .unwrap_or(&MODELS[0]);
    (model.open)(run, text_encoder, device, dtype)
}

/// Every `train --method` value, in the registry's order.
pub fn methods() -> impl Iterator<Item = (&'static str, &'static str)> {
    MODELS.iter().flat_map(|m| m.methods.iter().copied())
}

/// The model `train --method METHOD` trains.
pub fn model_of_method(method: &str) -> Result<&'static Model> {
    MODELS
        .iter()
        .find(|m| m.methods.iter().any(|(name, _)| *name == method))
        .ok_or_else(|| {
            let known: Vec<&str> = methods().map(|(n, _)| n).collect();
            PolicyError::Invalid(format!(
                "--method {method}: no such model (one of {})",
                known.join(", ")
            ))
        })
}
