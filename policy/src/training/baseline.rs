//! Training the keyframe baselines (I-BC, PerAct, each with or without + F) under the
//! NaturalVLM policy's rules and [`super::fit`]'s loop: the train split of the training
//! tasks, task-balanced batches drawn from `(seed, step)` ([`crate::batch::Sampler`]),
//! the frozen MiniLM features of the goal and (+ F) of one of each step's references,
//! drawn per sample; validation on the val split's first episodes. What differs per
//! model (its observation, its batch tensors, its heads' decoding) is a [`Baseline`].

use std::path::PathBuf;
use std::time::Instant;

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use nrvlm_core::Rng;
use nrvlm_nn::init::init_varmap;
use nrvlm_nn::text::{TextEncoder, TokenCache};
use nrvlm_nn::{AdamW, RunFolder};
use serde::{Deserialize, Serialize};

use super::{
    data_fingerprint, fit, start_or_resume, train_tasks, LogLine, LoopOptions, Phases, ReportCommon, Stepped,
    Terms, TrainReport, TrainState, Trainee, Validation,
};
use super::{Baseline, BaselineConfig, Data, KeyframeSample};
use crate::batch::{Sampler, TextCache};
use crate::data::{choose_episodes, episodes, InstructionSource, PerTask};
use crate::error::{PolicyError, Result};
use crate::rotation::{to_xyzw, unit, EulerBins};

#[derive(Clone, Debug)]
pub struct BaselineTrainOptions<C> {
    pub data: PathBuf,
    pub out: PathBuf,
    pub config: C,
    pub steps: u64,
    pub batch: usize,
    pub seed: u64,
    pub learning_rate: f64,
    pub warmup: u64,
    pub text_encoder: PathBuf,
    pub tasks: Vec<String>,
    pub checkpoint_every: u64,
    pub log_every: u64,
    pub stop_after: Option<u64>,
    /// Validation every this many steps (and at the run's end), on the val split's first
    /// `val_episodes_per_task` episodes of each training task.
    pub val_every: u64,
    pub val_episodes_per_task: usize,
    pub device: Device,
    /// What it computes in (`--dtype`): f32, or bf16 / f16 with f32 weights and moments.
    pub dtype: DType,
    /// Only the first N train episodes of each task (`bench`); None: all.
    pub episodes_per_task: Option<usize>,
    /// Data-parallel shards per batch (`--shards`), each on its own thread: candle's CPU
    /// kernels use a second core for little (PerAct: 11.7 samples/s on one thread, 14.7
    /// on two), two halves of the batch run side by side use it fully.
    pub shards: usize,
}

impl<C> BaselineTrainOptions<C> {
    /// The options `train` asks for, with the model's configuration.
    pub fn from_request(req: &super::TrainRequest, config: C) -> BaselineTrainOptions<C> {
        BaselineTrainOptions {
            data: req.data.clone(),
            out: req.out.clone(),
            config,
            steps: req.steps,
            batch: req.batch,
            seed: req.seed,
            learning_rate: req.learning_rate,
            warmup: req.warmup,
            text_encoder: req.text_encoder.clone(),
            tasks: req.tasks.clone(),
            checkpoint_every: req.checkpoint_every,
            log_every: req.log_every,
            stop_after: req.stop_after,
            val_every: req.val_every,
            val_episodes_per_task: req.val_episodes_per_task,
            device: req.device.clone(),
            dtype: req.dtype,
            episodes_per_task: req.episodes_per_task,
            shards: req.shards,
        }
    }
}

/// `checkpoint/state.json` of a baseline run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BaselineTrainState {
    pub format: String,
    pub steps_done: u64,
    pub steps: u64,
    pub seed: u64,
    pub batch: usize,
    pub learning_rate: f64,
    pub warmup: u64,
    pub data_fingerprint: String,
    pub tasks: Vec<String>,
    /// Runs before `--shards` reached the baselines trained in one.
    #[serde(default = "one")]
    pub shards: usize,
}

fn one() -> usize {
    1
}

impl TrainState for BaselineTrainState {
    fn steps_done(&self) -> u64 {
        self.steps_done
    }
    fn set_steps_done(&mut self, steps_done: u64) {
        self.steps_done = steps_done;
    }
    fn resumes(&self, saved: &Self) -> bool {
        &BaselineTrainState {
            steps_done: self.steps_done,
            ..saved.clone()
        } == self
    }
    const OPTIONS: &'static str = "model, steps, seed, batch, learning rate, warmup, data, tasks or shards";
}

fn validate<M: Baseline>(model: &M, d: &Data<'_, M::Config, M::Sample>, seed: u64) -> Result<Validation> {
    let mut v = Validation::default();
    let mut loss_sum = 0.0;
    for (c, chunk) in d.samples.chunks(32).enumerate() {
        let chosen: Vec<&M::Sample> = chunk.iter().collect();
        let mut rng = Rng::named(seed, &format!("{}-validation{c}", M::STREAM));
        let out = model.run(d, &chosen, &mut rng, false)?;
        loss_sum += f64::from(out.total.to_scalar::<f32>()?) * chosen.len() as f64;
        let dec = out
            .decoded
            .ok_or_else(|| PolicyError::Invalid("validation needs the decoded heads".into()))?;
        for (i, s) in chosen.iter().enumerate() {
            let (p, t) = (dec.position[i], s.position());
            let err: f32 = (0..3).map(|j| (p[j] - t[j]).powi(2)).sum();
            v.position_error_m += f64::from(err.sqrt());
            let q = d.euler.decode(dec.rotation[i]);
            v.rotation_error_deg += q.angle_to(&unit(s.quaternion())).to_degrees();
            v.gripper_accuracy += f64::from(u8::from(dec.gripper_open[i] == s.gripper_open()));
            v.collision_accuracy += f64::from(u8::from(dec.ignore_collisions[i] == s.ignore_collisions()));
            if let Some(sel) = &dec.selection {
                v.selection_accuracy += f64::from(u8::from(sel[i] == s.step()));
            }
        }
        v.samples += chosen.len();
    }
    let n = v.samples.max(1) as f64;
    v.loss = loss_sum / n;
    v.position_error_m /= n;
    v.rotation_error_deg /= n;
    v.gripper_accuracy /= n;
    v.collision_accuracy /= n;
    v.selection_accuracy /= n;
    Ok(v)
}

/// A baseline being trained: the model, its train and val data, and how a step draws.
struct BaselineTrainee<'a, M: Baseline> {
    model: &'a M,
    data: &'a Data<'a, M::Config, M::Sample>,
    val: &'a Data<'a, M::Config, M::Sample>,
    sampler: &'a Sampler,
    batch: usize,
    seed: u64,
    shards: usize,
}

impl<M: Baseline + Sync> Trainee for BaselineTrainee<'_, M>
where
    M::Config: Sync,
{
    /// Forward, losses and gradients of the step's batch, split into `shards` contiguous
    /// parts run on their own threads, each loss scaled by its part's share so the
    /// gradients sum to the batch mean's. One shard draws its texts and augmentation from
    /// the batch's stream; with more, each part draws from its own stream
    /// (`{STREAM}-batch{step}-shard{i}`), so a run's bytes depend on its shard count (kept
    /// in its state) but not on threads. Phases are the slowest shard's.
    fn step(&self, step: u64) -> Result<Stepped> {
        use rayon::prelude::*;
        let mut rng = Rng::named(self.seed, &format!("{}-batch{step}", M::STREAM));
        let chosen: Vec<&M::Sample> = self
            .sampler
            .draw(&mut rng, self.batch)
            .into_iter()
            .map(|i| &self.data.samples[i])
            .collect();
        let n = chosen.len();
        let shards = self.shards.clamp(1, n.max(1));
        let mut rngs: Vec<Rng> = if shards == 1 {
            vec![rng]
        } else {
            (0..shards)
                .map(|i| Rng::named(self.seed, &format!("{}-batch{step}-shard{i}", M::STREAM)))
                .collect()
        };
        let parts: Vec<Result<(candle_core::backprop::GradStore, LogLine, Phases)>> = rngs
            .par_iter_mut()
            .enumerate()
            .map(|(i, rng)| {
                let part = &chosen[i * n / shards..(i + 1) * n / shards];
                let t = Instant::now();
                let out = self.model.run(self.data, part, rng, true)?;
                let share = part.len() as f64 / n as f64;
                let loss = f64::from(out.total.to_scalar::<f32>()?);
                let run_s = t.elapsed().as_secs_f64();
                let t = Instant::now();
                let grads = (out.total * share)?.backward()?;
                let mut terms = vec![("position", f64::from(out.position))];
                terms.extend(out.offset.map(|o| ("offset", f64::from(o))));
                terms.extend([
                    ("rotation", f64::from(out.rotation)),
                    ("gripper", f64::from(out.gripper)),
                    ("collision", f64::from(out.collision)),
                    ("selection", f64::from(out.selection)),
                ]);
                let line = LogLine::losses(loss, Terms::new(&terms)).scaled(share);
                let phases = Phases {
                    assemble: out.assemble_seconds,
                    forward: run_s - out.assemble_seconds,
                    backward: t.elapsed().as_secs_f64(),
                    optimizer: 0.0,
                };
                Ok((grads, line, phases))
            })
            .collect();
        let mut stepped = Stepped {
            grads: Vec::with_capacity(shards),
            line: LogLine::default(),
            samples: n,
            phases: Phases::default(),
        };
        for part in parts {
            let (g, l, p) = part?;
            stepped.grads.push(g);
            stepped.line = stepped.line.add(&l);
            stepped.phases = stepped.phases.max(&p);
        }
        Ok(stepped)
    }

    fn validate(&self) -> Result<Validation> {
        validate(self.model, self.val, self.seed)
    }
}

/// Trains model `M` as `opts` says (resuming a stopped run in `opts.out`).
pub fn train_baseline<M: Baseline + Sync>(
    opts: &BaselineTrainOptions<M::Config>,
    progress: &(dyn Fn(&str, u64, u64) + Sync),
) -> Result<TrainReport>
where
    M::Config: Sync,
{
    let start = Instant::now();
    let tasks = train_tasks(&opts.tasks);
    let mut cfg = opts.config.clone();
    cfg.validate().map_err(PolicyError::Invalid)?;
    let all = episodes(&opts.data, "train", &tasks)?;
    let eps = match opts.episodes_per_task {
        Some(n) => choose_episodes(&all, &tasks, PerTask::at_most(n), "train")?,
        None => all,
    };
    let refs = InstructionSource::references(&eps)?;
    let done = std::sync::atomic::AtomicU64::new(0);
    let total = eps.len() as u64;
    let samples = M::load_samples(&eps, &cfg, opts.seed, &|| {
        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress("loading train", d, total);
    })?;
    if let Some(s) = samples.iter().find(|s| s.step() >= cfg.max_instructions()) {
        return Err(PolicyError::Invalid(format!(
            "{}: step {} is past the model's {} instruction positions",
            eps[s.episode()].id,
            s.step(),
            cfg.max_instructions()
        )));
    }
    let val_all = episodes(&opts.data, "val", &tasks)?;
    let val_eps = choose_episodes(
        &val_all,
        &tasks,
        PerTask::at_most(opts.val_episodes_per_task),
        "val",
    )?;
    let val_refs = InstructionSource::references(&val_eps)?;
    let val_samples = M::load_samples(&val_eps, &cfg, opts.seed, &|| {})?;
    // I-BC's position head ends in tanh and PerAct's heatmap covers the box: a target
    // outside the bounds could never be reached.
    let (lo, hi) = cfg.bounds();
    if let Some(s) = samples
        .iter()
        .find(|s| (0..3).any(|i| !(lo[i]..=hi[i]).contains(&s.position()[i])))
    {
        return Err(PolicyError::Invalid(format!(
            "{} step {}: the target position {:?} is outside the model's bounds {lo:?}..{hi:?}",
            eps[s.episode()].id,
            s.step(),
            s.position()
        )));
    }
    let rotations: Vec<_> = samples.iter().map(|s| unit(s.quaternion())).collect();
    let frame = to_xyzw(&EulerBins::fit(&rotations));

    let run = RunFolder::open(&opts.out)?;
    let encoder = TextEncoder::load_frozen(&opts.text_encoder)?;
    cfg.fit(frame, encoder.hidden_size());
    let euler = EulerBins::new(cfg.rotation_bins(), cfg.rotation_frame());
    let mut texts: Vec<String> = eps
        .iter()
        .chain(&val_eps)
        .map(|e| e.meta.description.clone())
        .collect();
    if cfg.fine_grained() {
        for (e, source) in eps
            .iter()
            .map(|e| (e, &refs))
            .chain(val_eps.iter().map(|e| (e, &val_refs)))
        {
            for k in 0..e.steps() {
                texts.extend(source.all(e, k)?.iter().cloned());
            }
        }
    }
    let cache = TextCache::load_or_build(
        run.dir(),
        &opts.text_encoder.display().to_string(),
        &encoder,
        texts,
        &|d, t| progress("encoding texts", d as u64, t as u64),
    )?;
    let sample_episodes: Vec<usize> = samples.iter().map(|s| s.episode()).collect();
    let sampler = Sampler::by_episode(&sample_episodes, &eps)?;
    let load_seconds = start.elapsed().as_secs_f64();

    let mut varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &opts.device);
    let mut model = M::build(&cfg, vb)?;
    model.set_compute_dtype(opts.dtype);
    init_varmap(&varmap, opts.seed)?;
    let mut optim = AdamW::new(&varmap, opts.learning_rate)?;
    let state = BaselineTrainState {
        format: cfg.format().into(),
        steps_done: 0,
        steps: opts.steps,
        seed: opts.seed,
        batch: opts.batch,
        learning_rate: opts.learning_rate,
        warmup: opts.warmup,
        data_fingerprint: data_fingerprint(&eps, &refs),
        tasks: tasks.clone(),
        shards: opts.shards.clamp(1, opts.batch.max(1)),
    };
    let steps_done = start_or_resume(&run, &mut varmap, &mut optim, &state, &cfg)?;
    run.write_json("config.json", &cfg)?;

    let tokens = TokenCache::new();
    let data = Data {
        cfg: &cfg,
        episodes: &eps,
        refs: &refs,
        samples: &samples,
        texts: &cache,
        encoder: &encoder,
        tokens: &tokens,
        euler: &euler,
        device: &opts.device,
    };
    let val_data = Data {
        episodes: &val_eps,
        refs: &val_refs,
        samples: &val_samples,
        ..data
    };
    let trainee = BaselineTrainee {
        model: &model,
        data: &data,
        val: &val_data,
        sampler: &sampler,
        batch: opts.batch,
        seed: opts.seed,
        shards: state.shards,
    };
    let loop_options = LoopOptions {
        steps: opts.steps,
        steps_done,
        stop_after: opts.stop_after,
        learning_rate: opts.learning_rate,
        warmup: opts.warmup,
        final_lr_fraction: FINAL_LR_FRACTION,
        log_every: opts.log_every,
        val_every: opts.val_every,
        checkpoint_every: opts.checkpoint_every,
    };
    let fitted = fit(
        &trainee,
        &run,
        &varmap,
        &mut optim,
        &state,
        &loop_options,
        progress,
    )?;
    let mut own = serde_json::Map::new();
    own.insert("method".into(), cfg.method().into());
    own.insert("final_loss".into(), fitted.last_loss.into());
    fitted.report(
        &run,
        &loop_options,
        ReportCommon {
            data: nrvlm_core::fs::portable_path(&opts.data),
            tasks,
            episodes: eps.len(),
            samples: samples.len(),
            batch: opts.batch,
            seed: opts.seed,
            trainable_parameters: varmap.all_vars().iter().map(|v| v.elem_count()).sum(),
            load_seconds,
            dtype: opts.dtype,
        },
        own,
    )
}

/// The cosine decay ends at this fraction of the learning rate (as NaturalVLM's).
pub const FINAL_LR_FRACTION: f64 = 0.02;
