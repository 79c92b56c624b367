//! One optimizer step of the NaturalVLM trainer: the data a step reads, the batch of step
//! `step` (a function of `(seed, step)` only, so a resumed run draws the same), and its
//! gradients over data-parallel shards, with the shards' log lines summed by share.

use candle_core::backprop::GradStore;
use candle_core::Device;
use nrvlm_core::Rng;
use nrvlm_sim::dataset::reader::RecordedEpisode;
use rayon::prelude::*;

use crate::batch::{batch_texts, draw_sample, Sampler, TextCache};
use crate::config::PolicyConfig;
use crate::data::{InstructionSource, StepSample};
use crate::error::Result;
use crate::model::{BatchInput, Observation, Policy, Teacher};
use crate::train::{LogLine, Schedule};

/// Everything a training step reads: the samples, their episodes and references, the
/// text cache.
pub struct TrainData {
    pub episodes: Vec<RecordedEpisode>,
    pub refs: InstructionSource,
    pub samples: Vec<StepSample>,
    pub sampler: Sampler,
    pub cache: Option<TextCache>,
}

impl TrainData {
    pub fn new(
        episodes: Vec<RecordedEpisode>,
        refs: InstructionSource,
        samples: Vec<StepSample>,
        cache: Option<TextCache>,
    ) -> Result<TrainData> {
        let sampler = Sampler::new(&samples, &episodes)?;
        Ok(TrainData {
            episodes,
            refs,
            samples,
            sampler,
            cache,
        })
    }
}

/// A prepared batch: drawn samples, texts, prompts' teacher flags.
pub struct Batch {
    pub samples: Vec<StepSample>,
    pub texts: crate::model::TextTable,
    pub goal: Vec<usize>,
    pub instructions: Vec<Vec<usize>>,
    pub encoded: Option<candle_core::Tensor>,
    pub true_prompt: Vec<bool>,
}

/// The batch of optimizer step `step`, a function of `(seed, step)` only.
pub fn make_batch(
    data: &TrainData,
    cfg: &PolicyConfig,
    schedule: &Schedule,
    batch: usize,
    seed: u64,
    step: u64,
    steps: u64,
) -> Result<Batch> {
    let mut rng = Rng::named(seed, &format!("batch{step}"));
    let chosen = data.sampler.draw(&mut rng, batch);
    let samples: Vec<StepSample> = chosen
        .par_iter()
        .enumerate()
        .map(|(slot, &i)| {
            let mut r = Rng::named(seed, &format!("draw{step}/{slot}"));
            draw_sample(
                &data.samples[i],
                cfg.pointnet.points,
                &schedule.augmentation,
                true,
                &mut r,
            )
        })
        .collect();
    let refs: Vec<&StepSample> = samples.iter().collect();
    let (texts, goal, instructions) =
        batch_texts(&refs, &data.episodes, &data.refs, schedule.generic_goal, &mut rng)?;
    let encoded = match &data.cache {
        Some(c) => Some(c.tensor(&texts.texts, schedule.text_noise, &mut rng, &Device::Cpu)?),
        None => None,
    };
    let p = schedule.teacher_forcing(step, steps);
    let true_prompt = (0..samples.len()).map(|_| rng.unit() < p).collect();
    Ok(Batch {
        samples,
        texts,
        goal,
        instructions,
        encoded,
        true_prompt,
    })
}

/// Forward, losses and gradients of a batch, split into `shards` contiguous parts run on
/// their own threads; each part's loss is scaled by its share, so the gradients sum to
/// the batch mean's.
pub fn batch_gradients(policy: &Policy, b: &Batch, shards: usize) -> Result<(Vec<GradStore>, LogLine)> {
    let n = b.samples.len();
    let shards = shards.clamp(1, n);
    let ranges: Vec<(usize, usize)> = (0..shards)
        .map(|i| (i * n / shards, (i + 1) * n / shards))
        .collect();
    let parts: Vec<Result<(GradStore, LogLine, usize)>> = ranges
        .par_iter()
        .map(|&(lo, hi)| {
            let samples: Vec<&StepSample> = b.samples[lo..hi].iter().collect();
            let observations: Vec<&Observation> = samples.iter().map(|s| &s.observation).collect();
            let steps: Vec<usize> = samples.iter().map(|s| s.step).collect();
            let contacts: Vec<[f32; 3]> = samples.iter().map(|s| s.contact).collect();
            let fwd = policy.forward(&BatchInput {
                observations: &observations,
                texts: &b.texts.texts,
                goal: &b.goal[lo..hi],
                instructions: &b.instructions[lo..hi],
                progress: &steps,
                encoded: b.encoded.as_ref(),
                teacher: Some(Teacher {
                    step: &steps,
                    contact: &contacts,
                    true_prompt: &b.true_prompt[lo..hi],
                }),
            })?;
            let l = policy.loss(&fwd, &samples)?;
            let share = (hi - lo) as f64 / n as f64;
            let grads = (l.total * share)?.backward()?;
            Ok((grads, l.line, hi - lo))
        })
        .collect();
    let mut grads = Vec::with_capacity(shards);
    let mut line: Option<LogLine> = None;
    for p in parts {
        let (g, l, size) = p?;
        grads.push(g);
        let w = size as f64 / n as f64;
        let scaled = scale_line(l, w);
        line = Some(match line {
            None => scaled,
            Some(s) => add_lines(&s, &scaled),
        });
    }
    Ok((grads, line.expect("at least one shard")))
}

pub(crate) fn add_lines(a: &LogLine, b: &LogLine) -> LogLine {
    LogLine {
        step: 0,
        loss: a.loss + b.loss,
        selection: a.selection + b.selection,
        affordance: a.affordance + b.affordance,
        offset: a.offset + b.offset,
        rotation: a.rotation + b.rotation,
        gripper: a.gripper + b.gripper,
        collision: a.collision + b.collision,
        alignment: a.alignment + b.alignment,
        consistency: a.consistency + b.consistency,
        selection_accuracy: a.selection_accuracy + b.selection_accuracy,
        samples_per_s: 0.0,
        learning_rate: 0.0,
        val: None,
    }
}

pub(crate) fn scale_line(a: LogLine, k: f64) -> LogLine {
    LogLine {
        step: 0,
        loss: a.loss * k,
        selection: a.selection * k,
        affordance: a.affordance * k,
        offset: a.offset * k,
        rotation: a.rotation * k,
        gripper: a.gripper * k,
        collision: a.collision * k,
        alignment: a.alignment * k,
        consistency: a.consistency * k,
        selection_accuracy: a.selection_accuracy * k,
        samples_per_s: 0.0,
        learning_rate: 0.0,
        val: None,
    }
}
