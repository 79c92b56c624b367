//! What a rollout runs: a trained NaturalVLM policy, an I-BC (+ F) or a PerAct (+ F) run,
//! told apart by the run folder's `config.json`; each encodes an episode's texts once, scores offline
//! Instruction Selection over the recorded steps, and decides from a live scene.

use std::path::Path;

use candle_core::{DType, Device};
use nrvlm_sim::dataset::reader::RecordedEpisode;
use nrvlm_sim::episode::read_episode;
use nrvlm_sim::motion::{Action, Frame};
use nrvlm_sim::scene::Scene;

use super::{decide, encode_episode, selection_accuracy, EpisodeTexts};
use crate::data::{cloud_seed, observation_frame};
use crate::error::{PolicyError, Result};
use crate::ibc_run::{is_ibc_run, IbcRun, IbcTexts};
use crate::images::RgbdImages;
use crate::model::Policy;
use crate::observe::{observe_recorded, observe_scene};
use crate::peract_run::{is_peract_run, PerActRun, PerActTexts};

pub enum Agent {
    NaturalVlm(Box<Policy>),
    Ibc(Box<IbcRun>),
    PerAct(Box<PerActRun>),
}

/// An episode's texts, encoded for its agent.
pub enum AgentTexts {
    NaturalVlm(EpisodeTexts),
    Ibc(IbcTexts),
    PerAct(PerActTexts),
}

/// One decision and what the log keeps of it.
pub struct AgentDecision {
    pub action: Action,
    pub selected: Option<usize>,
    pub contact: Option<[f32; 3]>,
}

impl Agent {
    /// The run in `run`: I-BC when its `config.json` says so, else the NaturalVLM policy.
    /// `dtype`: what its layers compute in (weights and outputs stay f32).
    pub fn load(run: &Path, text_encoder: Option<&Path>, device: &Device, dtype: DType) -> Result<Agent> {
        if is_ibc_run(run) {
            let encoder = nrvlm_nn::text::locate(text_encoder)?;
            let mut ibc = IbcRun::load(run, &encoder, device)?;
            ibc.set_compute_dtype(dtype);
            return Ok(Agent::Ibc(Box::new(ibc)));
        }
        if is_peract_run(run) {
            let encoder = nrvlm_nn::text::locate(text_encoder)?;
            let mut peract = PerActRun::load(run, &encoder, device)?;
            peract.set_compute_dtype(dtype);
            return Ok(Agent::PerAct(Box::new(peract)));
        }
        let mut policy = Policy::load(run, text_encoder, device)?;
        policy.set_compute_dtype(dtype);
        Ok(Agent::NaturalVlm(Box::new(policy)))
    }

    /// Whether the run has the prompt module (only the NaturalVLM policy has one).
    pub fn prompt_module(&self) -> bool {
        match self {
            Agent::NaturalVlm(p) => p.config.prompt_module,
            Agent::Ibc(_) | Agent::PerAct(_) => false,
        }
    }

    /// The model, for reports: `naturalvlm`, `ibc` or `ibc-f`.
    pub fn model_name(&self) -> &'static str {
        match self {
            Agent::NaturalVlm(_) => "naturalvlm",
            Agent::Ibc(r) if r.config().fine_grained => "ibc-f",
            Agent::Ibc(_) => "ibc",
            Agent::PerAct(r) if r.config().fine_grained => "peract-f",
            Agent::PerAct(_) => "peract",
        }
    }

    pub fn encode(&self, goal: &str, instructions: &[String]) -> Result<AgentTexts> {
        Ok(match self {
            Agent::NaturalVlm(p) => AgentTexts::NaturalVlm(encode_episode(p, goal, instructions)?),
            Agent::Ibc(r) => AgentTexts::Ibc(r.encode(goal, instructions)?),
            Agent::PerAct(r) => AgentTexts::PerAct(r.encode(goal, instructions)?),
        })
    }

    /// Offline Instruction Selection over the episode's recorded steps: (steps, correct);
    /// (0, 0) for plain I-BC, which selects nothing.
    pub fn selection_accuracy(
        &self,
        ep: &RecordedEpisode,
        texts: &AgentTexts,
        seed: u64,
    ) -> Result<(usize, usize)> {
        match (self, texts) {
            (Agent::NaturalVlm(p), AgentTexts::NaturalVlm(t)) => selection_accuracy(p, ep, t, seed),
            (Agent::Ibc(r), AgentTexts::Ibc(t)) if r.config().fine_grained => {
                let (_, low_dim) = read_episode(&ep.dir).map_err(|e| PolicyError::File {
                    path: ep.dir.clone(),
                    message: e.to_string(),
                })?;
                let steps = &ep.meta.steps;
                let mut correct = 0;
                for k in 0..steps.len() {
                    let frame = observation_frame(steps, k);
                    let rec = low_dim.get(frame).ok_or_else(|| PolicyError::File {
                        path: ep.dir.join("low_dim.jsonl"),
                        message: format!("no line for frame {frame}"),
                    })?;
                    let images = RgbdImages::recorded(ep, frame, &r.config().cameras, r.config().image_size)?;
                    let state = crate::observe::state(rec.gripper_open, &(&rec.gripper_pose).into());
                    if r.decide(t, &images, state, k)?.selected == Some(k) {
                        correct += 1;
                    }
                }
                Ok((steps.len(), correct))
            }
            (Agent::Ibc(_), AgentTexts::Ibc(_)) => Ok((0, 0)),
            (Agent::PerAct(r), AgentTexts::PerAct(t)) if r.config().fine_grained => {
                let (_, low_dim) = read_episode(&ep.dir).map_err(|e| PolicyError::File {
                    path: ep.dir.clone(),
                    message: e.to_string(),
                })?;
                let (cfg, steps) = (r.config(), &ep.meta.steps);
                let mut correct = 0;
                for k in 0..steps.len() {
                    let frame = observation_frame(steps, k);
                    let seed = cloud_seed(seed, &ep.id, k);
                    let obs = observe_recorded(ep, &low_dim, frame, cfg.points, cfg.min_height, seed)?;
                    if r.decide(t, &obs.cloud, obs.state, k)?.selected == Some(k) {
                        correct += 1;
                    }
                }
                Ok((steps.len(), correct))
            }
            (Agent::PerAct(_), AgentTexts::PerAct(_)) => Ok((0, 0)),
            _ => Err(PolicyError::Invalid("texts encoded for another agent".into())),
        }
    }

    /// The action at rollout step `i` (the actions taken before it) from the live scene.
    pub fn decide_live(
        &self,
        texts: &AgentTexts,
        scene: &Scene,
        frame: &Frame,
        i: usize,
        rollout_seed: (u64, &str),
    ) -> Result<AgentDecision> {
        match (self, texts) {
            (Agent::NaturalVlm(p), AgentTexts::NaturalVlm(t)) => {
                let seed = cloud_seed(rollout_seed.0, &format!("{}#rollout", rollout_seed.1), i);
                let obs = observe_scene(
                    scene,
                    frame.gripper_open,
                    p.config.pointnet.points,
                    p.config.min_height,
                    seed,
                )?;
                let d = decide(p, t, &[&obs], &[i])?.remove(0);
                Ok(AgentDecision {
                    action: d.action,
                    selected: Some(d.selected),
                    contact: Some(d.contact),
                })
            }
            (Agent::Ibc(r), AgentTexts::Ibc(t)) => {
                let images = RgbdImages::live(scene, &r.config().cameras, r.config().image_size)?;
                let state = crate::observe::state(frame.gripper_open, &scene.robot.tcp(&scene.world));
                let d = r.decide(t, &images, state, i)?;
                Ok(AgentDecision {
                    action: d.action,
                    selected: d.selected,
                    contact: None,
                })
            }
            (Agent::PerAct(r), AgentTexts::PerAct(t)) => {
                let seed = cloud_seed(rollout_seed.0, &format!("{}#rollout", rollout_seed.1), i);
                let cfg = r.config();
                let obs = observe_scene(scene, frame.gripper_open, cfg.points, cfg.min_height, seed)?;
                let d = r.decide(t, &obs.cloud, obs.state, i)?;
                Ok(AgentDecision {
                    action: d.action,
                    selected: d.selected,
                    contact: None,
                })
            }
            _ => Err(PolicyError::Invalid("texts encoded for another agent".into())),
        }
    }
}
