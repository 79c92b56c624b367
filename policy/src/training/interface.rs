//! What the trainer asks of a model ([`Baseline`]), of its configuration
//! ([`BaselineConfig`]) and of its samples ([`KeyframeSample`]), with the macros that
//! implement the last two from fields, and the data a batch is assembled from ([`Data`]).

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use nrvlm_core::Rng;
use nrvlm_nn::text::{TextEncoder, TokenCache};
use nrvlm_sim::dataset::reader::RecordedEpisode;
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::batch::TextCache;
use crate::data::InstructionSource;
use crate::error::Result;
use crate::rotation::{unit, EulerBins};

/// What the trainer needs of a model's `config.json`.
pub trait BaselineConfig: Clone + PartialEq + Serialize + DeserializeOwned {
    fn validate(&self) -> std::result::Result<(), String>;
    /// `ibc`, `ibc-f`, `peract` or `peract-f`.
    fn method(&self) -> &'static str;
    fn format(&self) -> &'static str;
    fn fine_grained(&self) -> bool;
    fn max_instructions(&self) -> usize;
    /// Where targets must lie (metres).
    fn bounds(&self) -> ([f32; 3], [f32; 3]);
    fn rotation_bins(&self) -> usize;
    /// The fitted Euler frame and the sentence encoder's width, set before training.
    fn fit(&mut self, rotation_frame: [f32; 4], language: usize);
    fn rotation_frame(&self) -> [f32; 4];
}

/// What the trainer needs of a sample: where it comes from and its targets.
pub trait KeyframeSample: Send + Sync {
    fn episode(&self) -> usize;
    fn step(&self) -> usize;
    fn position(&self) -> [f32; 3];
    fn quaternion(&self) -> [f32; 4];
    fn gripper_open(&self) -> bool;
    fn ignore_collisions(&self) -> bool;
}

/// Implements [`KeyframeSample`] for a sample struct with fields of those names.
macro_rules! keyframe_sample {
    ($t:ty) => {
        impl $crate::training::KeyframeSample for $t {
            fn episode(&self) -> usize {
                self.episode
            }
            fn step(&self) -> usize {
                self.step
            }
            fn position(&self) -> [f32; 3] {
                self.position
            }
            fn quaternion(&self) -> [f32; 4] {
                self.quaternion
            }
            fn gripper_open(&self) -> bool {
                self.gripper_open
            }
            fn ignore_collisions(&self) -> bool {
                self.ignore_collisions
            }
        }
    };
}
pub(crate) use keyframe_sample;

/// Implements [`BaselineConfig`] for a model configuration with the fields `fine_grained`,
/// `max_instructions`, `bounds_min`, `bounds_max`, `rotation_bins`, `rotation_frame`,
/// `language` and an inherent `validate`; `$method` names the plain variant (+ F adds `-f`).
macro_rules! baseline_config {
    ($t:ty, $method:literal, $method_f:literal, $format:expr) => {
        impl $crate::training::BaselineConfig for $t {
            fn validate(&self) -> std::result::Result<(), String> {
                <$t>::validate(self)
            }
            fn method(&self) -> &'static str {
                if self.fine_grained {
                    $method_f
                } else {
                    $method
                }
            }
            fn format(&self) -> &'static str {
                $format
            }
            fn fine_grained(&self) -> bool {
                self.fine_grained
            }
            fn max_instructions(&self) -> usize {
                self.max_instructions
            }
            fn bounds(&self) -> ([f32; 3], [f32; 3]) {
                (self.bounds_min, self.bounds_max)
            }
            fn rotation_bins(&self) -> usize {
                self.rotation_bins
            }
            fn fit(&mut self, rotation_frame: [f32; 4], language: usize) {
                self.rotation_frame = rotation_frame;
                self.language = language;
            }
            fn rotation_frame(&self) -> [f32; 4] {
                self.rotation_frame
            }
        }
    };
}
pub(crate) use baseline_config;

/// The losses of a batch and, outside training, what the heads decided.
pub struct Outcome {
    pub total: Tensor,
    pub position: f32,
    /// PerAct: L1 of the offset within the voxel (voxel units); I-BC has none.
    pub offset: Option<f32>,
    pub rotation: f32,
    pub gripper: f32,
    pub collision: f32,
    pub selection: f32,
    pub decoded: Option<Decoded>,
    /// Seconds of [`Baseline::run`] spent assembling the inputs before the forward pass.
    pub assemble_seconds: f64,
}

/// The heads' decisions per sample.
pub struct Decoded {
    /// Metres.
    pub position: Vec<[f32; 3]>,
    pub rotation: Vec<[usize; 3]>,
    pub gripper_open: Vec<bool>,
    pub ignore_collisions: Vec<bool>,
    /// + F: the step each sample was conditioned on.
    pub selection: Option<Vec<usize>>,
}

/// A model the trainer drives.
pub trait Baseline: Sized {
    type Config: BaselineConfig;
    type Sample: KeyframeSample;
    /// Names the batch and validation random streams (`{STREAM}-batch{step}`).
    const STREAM: &'static str;
    fn build(cfg: &Self::Config, vb: VarBuilder) -> Result<Self>;
    fn set_compute_dtype(&mut self, dtype: DType);
    /// Every step of `episodes` (order kept).
    fn load_samples(
        episodes: &[RecordedEpisode],
        cfg: &Self::Config,
        seed: u64,
        progress: &(dyn Fn() + Sync),
    ) -> Result<Vec<Self::Sample>>;
    /// The forward pass and losses of `chosen`; `training`: teacher forcing (and the
    /// model's augmentation), no decoding.
    fn run(
        &self,
        d: &Data<'_, Self::Config, Self::Sample>,
        chosen: &[&Self::Sample],
        rng: &mut Rng,
        training: bool,
    ) -> Result<Outcome>;
}

/// What a batch is assembled from.
pub struct Data<'a, C, S> {
    pub cfg: &'a C,
    pub episodes: &'a [RecordedEpisode],
    pub refs: &'a InstructionSource,
    pub samples: &'a [S],
    pub texts: &'a TextCache,
    pub encoder: &'a TextEncoder,
    /// The frozen encoder's token states of the texts asked for so far (PerAct's).
    pub tokens: &'a TokenCache,
    pub euler: &'a EulerBins,
    pub device: &'a Device,
}

/// A batch's texts: the goals' features `(B, L)` and (+ F) one reference of each of the
/// episode's steps, drawn per sample: features `(B, S, L)`, padding `(B, S)` and
/// progress `(B, 1)`, and the drawn texts themselves.
pub struct BatchTexts {
    pub goal: Tensor,
    pub steps: Option<(Tensor, Tensor, Tensor)>,
    pub step_texts: Vec<Vec<String>>,
}

impl<C: BaselineConfig, S: KeyframeSample> Data<'_, C, S> {
    /// The goals' texts of `chosen`.
    pub fn goals(&self, chosen: &[&S]) -> Vec<String> {
        chosen
            .iter()
            .map(|s| self.episodes[s.episode()].meta.description.clone())
            .collect()
    }

    pub fn texts(&self, chosen: &[&S], rng: &mut Rng) -> Result<BatchTexts> {
        let b = chosen.len();
        let goal = self.texts.tensor(&self.goals(chosen), 0.0, rng, self.device)?;
        if !self.cfg.fine_grained() {
            return Ok(BatchTexts {
                goal,
                steps: None,
                step_texts: Vec::new(),
            });
        }
        let most = chosen
            .iter()
            .map(|s| self.episodes[s.episode()].steps())
            .max()
            .unwrap_or(1);
        let mut texts = Vec::with_capacity(b * most);
        let mut pad = Vec::with_capacity(b * most);
        let mut step_texts = Vec::with_capacity(b);
        for s in chosen {
            let ep = &self.episodes[s.episode()];
            let mut own = Vec::with_capacity(ep.steps());
            for k in 0..most {
                if k < ep.steps() {
                    let all = self.refs.all(ep, k)?;
                    let t = all[rng.below(all.len())].clone();
                    own.push(t.clone());
                    texts.push(t);
                    pad.push(0f32);
                } else {
                    texts.push(ep.meta.description.clone());
                    pad.push(-1e4);
                }
            }
            step_texts.push(own);
        }
        let features = self.texts.tensor(&texts, 0.0, rng, self.device)?;
        let width = features.dim(1)?;
        let progress: Vec<f32> = chosen
            .iter()
            .map(|s| s.step() as f32 / self.cfg.max_instructions() as f32)
            .collect();
        Ok(BatchTexts {
            goal,
            steps: Some((
                features.reshape((b, most, width))?,
                Tensor::from_vec(pad, (b, most), self.device)?,
                Tensor::from_vec(progress, (b, 1), self.device)?,
            )),
            step_texts,
        })
    }

    /// The Euler bins of each sample's rotation target.
    pub fn rotation_targets(&self, chosen: &[&S]) -> Vec<[u32; 3]> {
        chosen
            .iter()
            .map(|s| self.euler.encode(&unit(s.quaternion())))
            .collect()
    }
}
