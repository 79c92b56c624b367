//! A trained PerAct run ([`super::PerAct`]) loaded for evaluation as an [`Agent`]: `config.json` (format
//! `nrvlm-peract/1`) and `model.safetensors`, the frozen sentence encoder for the goal's
//! and the step instructions' tokens and features, and the decision at a rollout step
//! (the fused cloud, the agent state and the progress in, the keyframe action out).

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use nalgebra::{Isometry3, Translation3};
use nrvlm_nn::text::TextEncoder;
use nrvlm_sim::dataset::reader::RecordedEpisode;
use nrvlm_sim::motion::{Action, Frame};
use nrvlm_sim::scene::Scene;

use super::{state_input, voxel_batch, PerAct, PerActConfig, PerActInput, PerActSteps};
use crate::data::cloud_seed;
use crate::decode::{arg_max_bins, arg_max_flags};
use crate::error::Result;
use crate::models::{recorded_selection, Agent, AgentDecision, EpisodeAgent};
use crate::observe::{observe_recorded, observe_scene};
use crate::rotation::EulerBins;
use crate::runs::{load_frozen_encoder, load_run_weights, read_run_config};
use crate::training::BaselineConfig;

pub struct PerActRun {
    pub model: PerAct,
    encoder: TextEncoder,
    device: Device,
    _varmap: VarMap,
}

/// An episode's texts as the model reads them, encoded once: the goal's feature `(1, L)`,
/// tokens `(1, T, L)` and mask `(1, T)`; the step instructions' features `(1, S, L)`,
/// padding `(1, S)`, and each one's tokens `(S, T, L)` and mask `(S, T)`.
pub struct PerActTexts {
    goal: Tensor,
    goal_tokens: Tensor,
    goal_mask: Tensor,
    instructions: Tensor,
    pad: Tensor,
    step_tokens: Tensor,
    step_mask: Tensor,
}

/// What the model decided at one step.
pub struct PerActDecision {
    pub action: Action,
    /// + F: the step instruction it was conditioned on.
    pub selected: Option<usize>,
}

/// Loads a run for the registry ([`super::MODEL`]).
pub fn open(
    run: &Path,
    text_encoder: Option<&Path>,
    device: &Device,
    dtype: DType,
) -> Result<Box<dyn Agent>> {
    let encoder = nrvlm_nn::text::locate(text_encoder)?;
    let mut peract = PerActRun::load(run, &encoder, device)?;
    peract.set_compute_dtype(dtype);
    Ok(Box::new(peract))
}

impl Agent for PerActRun {
    fn method(&self) -> &'static str {
        BaselineConfig::method(self.config())
    }

    fn episode<'a>(&'a self, goal: &str, instructions: &[String]) -> Result<Box<dyn EpisodeAgent + 'a>> {
        Ok(Box::new(PerActEpisode {
            run: self,
            texts: self.encode(goal, instructions)?,
        }))
    }
}

struct PerActEpisode<'a> {
    run: &'a PerActRun,
    texts: PerActTexts,
}

impl EpisodeAgent for PerActEpisode<'_> {
    /// Plain PerAct selects nothing: (0, 0).
    fn selection_accuracy(&self, ep: &RecordedEpisode, seed: u64) -> Result<(usize, usize)> {
        let cfg = self.run.config();
        if !cfg.fine_grained {
            return Ok((0, 0));
        }
        recorded_selection(ep, |k, frame, low_dim| {
            let seed = cloud_seed(seed, &ep.id, k);
            let obs = observe_recorded(ep, low_dim, frame, cfg.points, cfg.min_height, seed)?;
            Ok(self.run.decide(&self.texts, &obs.cloud, obs.state, k)?.selected)
        })
    }

    fn decide(
        &self,
        scene: &Scene,
        frame: &Frame,
        i: usize,
        rollout_seed: (u64, &str),
    ) -> Result<AgentDecision> {
        let seed = cloud_seed(rollout_seed.0, &format!("{}#rollout", rollout_seed.1), i);
        let cfg = self.run.config();
        let obs = observe_scene(scene, frame.gripper_open, cfg.points, cfg.min_height, seed)?;
        let d = self.run.decide(&self.texts, &obs.cloud, obs.state, i)?;
        Ok(AgentDecision {
            action: d.action,
            selected: d.selected,
            contact: None,
        })
    }
}

impl PerActRun {
    pub fn load(run: &Path, text_encoder: &Path, device: &Device) -> Result<PerActRun> {
        let cfg: PerActConfig = read_run_config(run, PerActConfig::validate)?;
        let mut varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
        let model = PerAct::new(&cfg, vb.pp("peract"))?;
        load_run_weights(&mut varmap, run)?;
        let encoder = load_frozen_encoder(run, text_encoder, cfg.language)?;
        Ok(PerActRun {
            model,
            encoder,
            device: device.clone(),
            _varmap: varmap,
        })
    }

    /// Computes in `dtype` from now on (weights and outputs stay f32).
    pub fn set_compute_dtype(&mut self, dtype: DType) {
        self.model.set_compute_dtype(dtype);
    }

    pub fn config(&self) -> &PerActConfig {
        &self.model.config
    }

    pub fn encode(&self, goal: &str, instructions: &[String]) -> Result<PerActTexts> {
        let tokens = self.config().tokens;
        let goal_text = [goal.to_string()];
        let to = |t: Tensor| t.to_device(&self.device);
        let (goal_tokens, goal_mask) = self.encoder.encode_tokens(&goal_text, tokens)?;
        let s = instructions.len().max(1);
        let (texts, pad): (Vec<String>, Vec<f32>) = if instructions.is_empty() {
            (vec![String::new()], vec![-1e4])
        } else {
            (instructions.to_vec(), vec![0.0; s])
        };
        let features = self.encoder.encode_plain(&texts)?;
        let width = features.dim(1)?;
        let (step_tokens, step_mask) = self.encoder.encode_tokens(&texts, tokens)?;
        Ok(PerActTexts {
            goal: to(self.encoder.encode_plain(&goal_text)?)?,
            goal_tokens: to(goal_tokens)?,
            goal_mask: to(goal_mask)?,
            instructions: to(features.reshape((1, s, width))?)?,
            pad: Tensor::from_vec(pad, (1, s), &self.device)?,
            step_tokens: to(step_tokens)?,
            step_mask: to(step_mask)?,
        })
    }

    /// The keyframe action for one observation: `cloud` rows `[x, y, z, r, g, b]`,
    /// `state` gripper open then its position (metres), `progress` the actions taken.
    pub fn decide(
        &self,
        texts: &PerActTexts,
        cloud: &[[f32; 6]],
        state: [f32; 4],
        progress: usize,
    ) -> Result<PerActDecision> {
        let cfg = self.config();
        let voxels = voxel_batch(cfg, &[cloud], &self.device)?;
        let state = Tensor::from_vec(state_input(cfg, state).to_vec(), (1, 4), &self.device)?;
        let progress = Tensor::from_vec(
            vec![progress as f32 / cfg.max_instructions as f32],
            (1, 1),
            &self.device,
        )?;
        let tokens_of = |chosen: &[usize]| -> Result<(Tensor, Tensor)> {
            let k = chosen[0].min(texts.step_tokens.dim(0)? - 1);
            Ok((
                texts.step_tokens.narrow(0, k, 1)?,
                texts.step_mask.narrow(0, k, 1)?,
            ))
        };
        let fwd = self.model.forward(&PerActInput {
            voxels: &voxels,
            goal_tokens: &texts.goal_tokens,
            goal_mask: &texts.goal_mask,
            goal: &texts.goal,
            state: &state,
            steps: cfg.fine_grained.then_some(PerActSteps {
                features: &texts.instructions,
                pad: &texts.pad,
                progress: &progress,
                teacher: None,
                tokens_of: &tokens_of,
            }),
            teacher_voxel: None,
        })?;
        let p = self.model.positions(&fwd)?[0];
        let bins = arg_max_bins(&fwd.rotation)?[0];
        let rot = EulerBins::new(cfg.rotation_bins, cfg.rotation_frame).decode(bins);
        Ok(PerActDecision {
            action: Action {
                pose: Isometry3::from_parts(
                    Translation3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])),
                    rot,
                ),
                gripper_open: arg_max_flags(&fwd.gripper)?[0],
                ignore_collisions: arg_max_flags(&fwd.collision)?[0],
            },
            selected: fwd.selection.map(|(_, chosen)| chosen[0]),
        })
    }
}
