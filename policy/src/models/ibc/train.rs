//! Training the I-BC baseline ([`super::Ibc`]): its samples (the four cameras' RGB-D
//! images when each step began), its batch tensors and the decoding of its heads; the
//! rest is the keyframe baselines' trainer ([`crate::training::baseline`]), shared with
//! PerAct.

use candle_core::{DType, Tensor};
use candle_nn::VarBuilder;
use nrvlm_core::Rng;
use nrvlm_sim::dataset::reader::RecordedEpisode;
use rayon::prelude::*;

use super::config::state_input;
use super::images::RgbdImages;
use super::{Ibc, IbcConfig, IbcInput, IbcTargets};
use crate::data::observation_frame;
use crate::decode::{arg_max_bins, arg_max_flags};
use crate::error::{PolicyError, Result};
use crate::observe::{low_dim_at, read_low_dim};
use crate::training::baseline::{train_baseline, BaselineTrainOptions};
use crate::training::{
    baseline_config, keyframe_sample, Baseline, Data, Decoded, Outcome, TrainReport, TrainRequest,
};

pub type IbcTrainOptions = BaselineTrainOptions<IbcConfig>;

/// Trains I-BC or I-BC + F (`opts.config.fine_grained`).
pub fn train_ibc(opts: &IbcTrainOptions, progress: &(dyn Fn(&str, u64, u64) + Sync)) -> Result<TrainReport> {
    train_baseline::<Ibc>(opts, progress)
}

/// `train --method ibc|ibc-f`: the configuration from the request's flags, then [`train_ibc`].
pub fn train_request(
    req: &TrainRequest,
    method: &str,
    progress: &(dyn Fn(&str, u64, u64) + Sync),
) -> Result<TrainReport> {
    let config = IbcConfig {
        image_size: req.flags.image_size,
        fine_grained: method == "ibc-f",
        max_instructions: req.flags.instruction_positions,
        ..IbcConfig::default()
    };
    config
        .validate()
        .map_err(|e| PolicyError::Invalid(format!("--image-size {}: {e}", req.flags.image_size)))?;
    train_ibc(&BaselineTrainOptions::from_request(req, config), progress)
}

/// One step of one training episode: what the cameras saw when the step began and the
/// keyframe action that ends it.
pub struct IbcSample {
    pub episode: usize,
    pub step: usize,
    pub images: RgbdImages,
    /// Gripper open, then its position (metres).
    pub state: [f32; 4],
    pub position: [f32; 3],
    pub quaternion: [f32; 4],
    pub gripper_open: bool,
    pub ignore_collisions: bool,
}

/// Every step of `episodes` (in parallel, order kept).
pub fn load_ibc_samples(
    episodes: &[RecordedEpisode],
    cfg: &IbcConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<IbcSample>> {
    let per: Vec<Result<Vec<IbcSample>>> = episodes
        .par_iter()
        .enumerate()
        .map(|(e, ep)| {
            let low_dim = read_low_dim(ep)?;
            let steps = &ep.meta.steps;
            let mut out = Vec::with_capacity(steps.len());
            for (k, s) in steps.iter().enumerate() {
                let frame = observation_frame(steps, k);
                let rec = low_dim_at(ep, &low_dim, frame)?;
                let (p, q) = (s.action.pose.position, s.action.pose.quaternion);
                out.push(IbcSample {
                    episode: e,
                    step: k,
                    images: RgbdImages::recorded(ep, frame, &cfg.cameras, cfg.image_size)?,
                    state: crate::observe::state(rec.gripper_open, &(&rec.gripper_pose).into()),
                    position: [p[0] as f32, p[1] as f32, p[2] as f32],
                    quaternion: [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32],
                    gripper_open: s.action.gripper_open,
                    ignore_collisions: s.action.ignore_collisions,
                });
            }
            progress();
            Ok(out)
        })
        .collect();
    let mut all = Vec::new();
    for p in per {
        all.extend(p?);
    }
    Ok(all)
}

keyframe_sample!(IbcSample);
baseline_config!(IbcConfig, "ibc", "ibc-f", super::FORMAT);

impl Baseline for Ibc {
    type Config = IbcConfig;
    type Sample = IbcSample;
    const STREAM: &'static str = "ibc";

    fn build(cfg: &IbcConfig, vb: VarBuilder) -> Result<Ibc> {
        Ibc::new(cfg, vb.pp("ibc"))
    }

    fn set_compute_dtype(&mut self, dtype: DType) {
        Ibc::set_compute_dtype(self, dtype);
    }

    fn load_samples(
        episodes: &[RecordedEpisode],
        cfg: &IbcConfig,
        _seed: u64,
        progress: &(dyn Fn() + Sync),
    ) -> Result<Vec<IbcSample>> {
        load_ibc_samples(episodes, cfg, progress)
    }

    /// + F conditions on the true steps in training, on its own selection otherwise.
    fn run(
        &self,
        d: &Data<'_, IbcConfig, IbcSample>,
        chosen: &[&IbcSample],
        rng: &mut Rng,
        training: bool,
    ) -> Result<Outcome> {
        let start = std::time::Instant::now();
        let b = chosen.len();
        let images = RgbdImages::batch(&chosen.iter().map(|s| &s.images).collect::<Vec<_>>(), d.device)?;
        let texts = d.texts(chosen, rng)?;
        let state: Vec<f32> = chosen.iter().flat_map(|s| state_input(d.cfg, s.state)).collect();
        let state = Tensor::from_vec(state, (b, 4), d.device)?;
        let teacher: Vec<usize> = chosen.iter().map(|s| s.step).collect();
        let assemble_seconds = start.elapsed().as_secs_f64();
        let fwd = self.forward(&IbcInput {
            images: &images,
            goal: &texts.goal,
            state: &state,
            instructions: texts.steps.as_ref().map(|(i, p, g)| (i, p, g)),
            teacher: training.then_some(teacher.as_slice()),
        })?;
        let position: Vec<f32> = chosen.iter().flat_map(|s| d.cfg.normalise(s.position)).collect();
        let gripper: Vec<u32> = chosen.iter().map(|s| u32::from(s.gripper_open)).collect();
        let collision: Vec<u32> = chosen.iter().map(|s| u32::from(s.ignore_collisions)).collect();
        let step: Vec<u32> = chosen.iter().map(|s| s.step as u32).collect();
        let losses = self.loss(
            &fwd,
            &IbcTargets {
                position: &Tensor::from_vec(position, (b, 3), d.device)?,
                rotation: &d.rotation_targets(chosen),
                gripper_open: &gripper,
                ignore_collisions: &collision,
                step: &step,
            },
        )?;
        let decoded = if training {
            None
        } else {
            let position = fwd
                .position
                .to_vec2::<f32>()?
                .into_iter()
                .map(|p| d.cfg.denormalise([p[0], p[1], p[2]]))
                .collect();
            Some(Decoded {
                position,
                rotation: arg_max_bins(&fwd.rotation)?,
                gripper_open: arg_max_flags(&fwd.gripper)?,
                ignore_collisions: arg_max_flags(&fwd.collision)?,
                selection: fwd.selection.map(|(_, chosen)| chosen),
            })
        };
        Ok(Outcome {
            total: losses.total,
            position: losses.position,
            offset: None,
            rotation: losses.rotation,
            gripper: losses.gripper,
            collision: losses.collision,
            selection: losses.selection,
            decoded,
            assemble_seconds,
        })
    }
}
