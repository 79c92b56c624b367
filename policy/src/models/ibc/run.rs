//! A trained I-BC run ([`super::Ibc`]) loaded for evaluation as an [`Agent`]: `config.json` (format
//! `nrvlm-ibc/1`) and `model.safetensors`, the frozen sentence encoder for the goal and
//! the step instructions, and the decision at a rollout step (the live cameras' RGB-D
//! images, the agent state and the progress in, the keyframe action out).

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use nalgebra::{Isometry3, Translation3};
use nrvlm_nn::text::TextEncoder;
use nrvlm_sim::dataset::reader::RecordedEpisode;
use nrvlm_sim::motion::{Action, Frame};
use nrvlm_sim::scene::Scene;

use super::config::state_input;
use super::images::RgbdImages;
use super::{Ibc, IbcConfig, IbcForward, IbcInput};
use crate::decode::{arg_max_bins, arg_max_flags};
use crate::error::Result;
use crate::models::{recorded_selection, Agent, AgentDecision, EpisodeAgent};
use crate::observe::low_dim_at;
use crate::rotation::EulerBins;
use crate::runs::{load_frozen_encoder, load_run_weights, read_run_config};
use crate::training::BaselineConfig;

pub struct IbcRun {
    pub model: Ibc,
    encoder: TextEncoder,
    device: Device,
    _varmap: VarMap,
}

/// An episode's texts as the model reads them: the goal `(1, L)` and the step
/// instructions `(1, S, L)` with their padding `(1, S)`.
pub struct IbcTexts {
    goal: Tensor,
    instructions: Tensor,
    pad: Tensor,
}

/// What the model decided at one step.
pub struct IbcDecision {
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
    let mut ibc = IbcRun::load(run, &encoder, device)?;
    ibc.set_compute_dtype(dtype);
    Ok(Box::new(ibc))
}

impl Agent for IbcRun {
    fn method(&self) -> &'static str {
        BaselineConfig::method(self.config())
    }

    fn episode<'a>(&'a self, goal: &str, instructions: &[String]) -> Result<Box<dyn EpisodeAgent + 'a>> {
        Ok(Box::new(IbcEpisode {
            run: self,
            texts: self.encode(goal, instructions)?,
        }))
    }
}

struct IbcEpisode<'a> {
    run: &'a IbcRun,
    texts: IbcTexts,
}

impl EpisodeAgent for IbcEpisode<'_> {
    /// Plain I-BC selects nothing: (0, 0).
    fn selection_accuracy(&self, ep: &RecordedEpisode, _seed: u64) -> Result<(usize, usize)> {
        let cfg = self.run.config();
        if !cfg.fine_grained {
            return Ok((0, 0));
        }
        recorded_selection(ep, |k, frame, low_dim| {
            let rec = low_dim_at(ep, low_dim, frame)?;
            let images = RgbdImages::recorded(ep, frame, &cfg.cameras, cfg.image_size)?;
            let state = crate::observe::state(rec.gripper_open, &(&rec.gripper_pose).into());
            Ok(self.run.decide(&self.texts, &images, state, k)?.selected)
        })
    }

    fn decide(
        &self,
        scene: &Scene,
        frame: &Frame,
        i: usize,
        _rollout_seed: (u64, &str),
    ) -> Result<AgentDecision> {
        let cfg = self.run.config();
        let images = RgbdImages::live(scene, &cfg.cameras, cfg.image_size)?;
        let state = crate::observe::state(frame.gripper_open, &scene.robot.tcp(&scene.world));
        let d = self.run.decide(&self.texts, &images, state, i)?;
        Ok(AgentDecision {
            action: d.action,
            selected: d.selected,
            contact: None,
        })
    }
}

impl IbcRun {
    pub fn load(run: &Path, text_encoder: &Path, device: &Device) -> Result<IbcRun> {
        let cfg: IbcConfig = read_run_config(run, IbcConfig::validate)?;
        let mut varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, candle_core::DType::F32, device);
        let model = Ibc::new(&cfg, vb.pp("ibc"))?;
        load_run_weights(&mut varmap, run)?;
        let encoder = load_frozen_encoder(run, text_encoder, cfg.language)?;
        Ok(IbcRun {
            model,
            encoder,
            device: device.clone(),
            _varmap: varmap,
        })
    }

    /// Computes in `dtype` from now on (weights and outputs stay f32).
    pub fn set_compute_dtype(&mut self, dtype: candle_core::DType) {
        self.model.set_compute_dtype(dtype);
    }

    pub fn config(&self) -> &IbcConfig {
        &self.model.config
    }

    /// The goal's and the step instructions' features, encoded once per episode.
    pub fn encode(&self, goal: &str, instructions: &[String]) -> Result<IbcTexts> {
        let goal = self
            .encoder
            .encode_plain(&[goal.to_string()])?
            .to_device(&self.device)?;
        let s = instructions.len().max(1);
        let (texts, pad): (Vec<String>, Vec<f32>) = if instructions.is_empty() {
            (vec![String::new()], vec![-1e4])
        } else {
            (instructions.to_vec(), vec![0.0; s])
        };
        let features = self.encoder.encode_plain(&texts)?.to_device(&self.device)?;
        let width = features.dim(1)?;
        Ok(IbcTexts {
            goal,
            instructions: features.reshape((1, s, width))?,
            pad: Tensor::from_vec(pad, (1, s), &self.device)?,
        })
    }

    /// The forward pass on one observation: `state` is gripper open then its position
    /// (metres), `progress` the actions taken before it.
    pub fn forward(
        &self,
        texts: &IbcTexts,
        images: &RgbdImages,
        state: [f32; 4],
        progress: usize,
    ) -> Result<IbcForward> {
        let cfg = self.config();
        let images = RgbdImages::batch(&[images], &self.device)?;
        let state = state_input(cfg, state);
        let state = Tensor::from_vec(state.to_vec(), (1, 4), &self.device)?;
        let progress = Tensor::from_vec(
            vec![progress as f32 / cfg.max_instructions as f32],
            (1, 1),
            &self.device,
        )?;
        self.model.forward(&IbcInput {
            images: &images,
            goal: &texts.goal,
            state: &state,
            instructions: Some((&texts.instructions, &texts.pad, &progress)),
            teacher: None,
        })
    }

    /// The keyframe action the model predicts.
    pub fn decide(
        &self,
        texts: &IbcTexts,
        images: &RgbdImages,
        state: [f32; 4],
        progress: usize,
    ) -> Result<IbcDecision> {
        let cfg = self.config();
        let fwd = self.forward(texts, images, state, progress)?;
        let p = fwd.position.to_vec2::<f32>()?[0].clone();
        let p = cfg.denormalise([p[0], p[1], p[2]]);
        let bins = arg_max_bins(&fwd.rotation)?[0];
        let rot = EulerBins::new(cfg.rotation_bins, cfg.rotation_frame).decode(bins);
        Ok(IbcDecision {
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
