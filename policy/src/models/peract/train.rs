//! Training PerAct and PerAct + F ([`super::PerAct`]) with the keyframe baselines'
//! trainer ([`crate::training::baseline`]): its samples are the NaturalVLM policy's (the fused cloud
//! when each step began, [`crate::data::load_samples`]); each drawn sample is moved by
//! the NaturalVLM policy's scene jitter in training ([`crate::batch::draw_sample`]: the
//! same translation and z-rotation of cloud, state and targets, PerAct's augmentation at
//! this project's amplitudes), voxelised, and its goal's tokens read from the frozen
//! encoder.

use candle_core::{DType, Tensor};
use candle_nn::VarBuilder;
use nrvlm_core::Rng;
use nrvlm_sim::dataset::reader::RecordedEpisode;

use super::{state_input, voxel_batch, PerAct, PerActConfig, PerActInput, PerActSteps, PerActTargets};
use crate::batch::{draw_sample, Augmentation};
use crate::data::{load_samples, StepSample};
use crate::decode::{arg_max_bins, arg_max_flags};
use crate::error::{PolicyError, Result};
use crate::rotation::unit;
use crate::training::baseline::{train_baseline, BaselineTrainOptions};
use crate::training::{
    baseline_config, keyframe_sample, Baseline, Data, Decoded, Outcome, TrainReport, TrainRequest,
};

pub type PerActTrainOptions = BaselineTrainOptions<PerActConfig>;

/// Trains PerAct or PerAct + F (`opts.config.fine_grained`).
pub fn train_peract(
    opts: &PerActTrainOptions,
    progress: &(dyn Fn(&str, u64, u64) + Sync),
) -> Result<TrainReport> {
    train_baseline::<PerAct>(opts, progress)
}

/// `train --method peract|peract-f`: the configuration from the request's flags, then
/// [`train_peract`].
pub fn train_request(
    req: &TrainRequest,
    method: &str,
    progress: &(dyn Fn(&str, u64, u64) + Sync),
) -> Result<TrainReport> {
    let config = PerActConfig {
        grid: req.flags.voxels,
        fine_grained: method == "peract-f",
        max_instructions: req.flags.instruction_positions,
        ..PerActConfig::default()
    };
    config
        .validate()
        .map_err(|e| PolicyError::Invalid(format!("--voxels {}: {e}", req.flags.voxels)))?;
    train_peract(&BaselineTrainOptions::from_request(req, config), progress)
}

keyframe_sample!(StepSample);
baseline_config!(PerActConfig, "peract", "peract-f", super::FORMAT);

/// The frozen encoder's token states and mask of `texts` on the batch's device, each
/// distinct text encoded once per run ([`nrvlm_nn::text::TokenCache`]: a batch repeats
/// its episodes' goals and steps, and a run its few thousand texts).
fn encode_tokens_once(d: &Data<'_, PerActConfig, StepSample>, texts: &[String]) -> Result<(Tensor, Tensor)> {
    let (tokens, mask) = d.tokens.encode(d.encoder, texts, d.cfg.tokens)?;
    Ok((tokens.to_device(d.device)?, mask.to_device(d.device)?))
}

impl Baseline for PerAct {
    type Config = PerActConfig;
    type Sample = StepSample;
    const STREAM: &'static str = "peract";

    fn build(cfg: &PerActConfig, vb: VarBuilder) -> Result<PerAct> {
        PerAct::new(cfg, vb.pp("peract"))
    }

    fn set_compute_dtype(&mut self, dtype: DType) {
        PerAct::set_compute_dtype(self, dtype);
    }

    fn load_samples(
        episodes: &[RecordedEpisode],
        cfg: &PerActConfig,
        seed: u64,
        progress: &(dyn Fn() + Sync),
    ) -> Result<Vec<StepSample>> {
        load_samples(episodes, cfg.points, cfg.min_height, seed, progress)
    }

    fn run(
        &self,
        d: &Data<'_, PerActConfig, StepSample>,
        chosen: &[&StepSample],
        rng: &mut Rng,
        training: bool,
    ) -> Result<Outcome> {
        let start = std::time::Instant::now();
        let cfg = d.cfg;
        let b = chosen.len();
        let texts = d.texts(chosen, rng)?;
        let aug = Augmentation::default();
        let drawn: Vec<StepSample> = chosen
            .iter()
            .map(|s| draw_sample(s, s.observation.cloud.len(), &aug, training, rng))
            .collect();
        let clouds: Vec<&[[f32; 6]]> = drawn.iter().map(|s| s.observation.cloud.as_slice()).collect();
        let voxels = voxel_batch(cfg, &clouds, d.device)?;
        let (goal_tokens, goal_mask) = encode_tokens_once(d, &d.goals(chosen))?;
        let state: Vec<f32> = drawn
            .iter()
            .flat_map(|s| state_input(cfg, s.observation.state))
            .collect();
        let state = Tensor::from_vec(state, (b, 4), d.device)?;
        // The target voxel and where in it (an augmented target is kept in the box).
        let cells: Vec<(usize, [f32; 3])> = drawn
            .iter()
            .map(|s| {
                cfg.voxel_of(cfg.clamp(s.position))
                    .expect("a clamped point is inside")
            })
            .collect();
        let voxel: Vec<usize> = cells.iter().map(|c| c.0).collect();
        let teacher: Vec<usize> = chosen.iter().map(|s| s.step).collect();
        let tokens_of = |steps: &[usize]| -> Result<(Tensor, Tensor)> {
            let picked: Vec<String> = steps
                .iter()
                .zip(&texts.step_texts)
                .map(|(&k, own)| own[k.min(own.len().saturating_sub(1))].clone())
                .collect();
            encode_tokens_once(d, &picked)
        };
        let steps = texts.steps.as_ref().map(|(features, pad, progress)| PerActSteps {
            features,
            pad,
            progress,
            teacher: training.then_some(teacher.as_slice()),
            tokens_of: &tokens_of,
        });
        let assemble_seconds = start.elapsed().as_secs_f64();
        let fwd = self.forward(&PerActInput {
            voxels: &voxels,
            goal_tokens: &goal_tokens,
            goal_mask: &goal_mask,
            goal: &texts.goal,
            state: &state,
            steps,
            teacher_voxel: training.then_some(voxel.as_slice()),
        })?;
        let target_voxel: Vec<u32> = voxel.iter().map(|&v| v as u32).collect();
        let offset: Vec<f32> = cells.iter().flat_map(|c| c.1).collect();
        let rotation: Vec<[u32; 3]> = drawn
            .iter()
            .map(|s| d.euler.encode(&unit(s.quaternion)))
            .collect();
        let gripper: Vec<u32> = drawn.iter().map(|s| u32::from(s.gripper_open)).collect();
        let collision: Vec<u32> = drawn.iter().map(|s| u32::from(s.ignore_collisions)).collect();
        let step: Vec<u32> = chosen.iter().map(|s| s.step as u32).collect();
        let losses = self.loss(
            &fwd,
            &PerActTargets {
                voxel: &target_voxel,
                offset: &Tensor::from_vec(offset, (b, 3), d.device)?,
                rotation: &rotation,
                gripper_open: &gripper,
                ignore_collisions: &collision,
                step: &step,
            },
        )?;
        let decoded = if training {
            None
        } else {
            Some(Decoded {
                position: self.positions(&fwd)?,
                rotation: arg_max_bins(&fwd.rotation)?,
                gripper_open: arg_max_flags(&fwd.gripper)?,
                ignore_collisions: arg_max_flags(&fwd.collision)?,
                selection: fwd.selection.map(|(_, chosen)| chosen),
            })
        };
        Ok(Outcome {
            total: losses.total,
            position: losses.translation,
            offset: Some(losses.offset),
            rotation: losses.rotation,
            gripper: losses.gripper,
            collision: losses.collision,
            selection: losses.selection,
            decoded,
            assemble_seconds,
        })
    }
}
