//! Training the keyframe baselines (I-BC [`crate::ibc`], PerAct [`crate::peract`], each
//! with or without + F) under the NaturalVLM policy's rules: the train split of the
//! training tasks, task-balanced batches drawn from `(seed, step)`
//! ([`crate::batch::Sampler`]), AdamW under warmup and cosine decay
//! ([`crate::train::Schedule::learning_rate`]), the frozen MiniLM features of the goal
//! and (+ F) of one of each step's references, drawn per sample; validation every
//! `val_every` steps; a JSONL log and checkpoints in a [`RunFolder`], and resume that
//! continues exactly where a run stopped. What differs per model (its observation, its
//! batch tensors, its heads' decoding) is a [`Baseline`].

use std::path::PathBuf;
use std::time::Instant;

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use nrvlm_core::Rng;
use nrvlm_nn::init::init_varmap;
use nrvlm_nn::text::{TextEncoder, TokenCache};
use nrvlm_nn::{AdamW, RunFolder};
use serde::{Deserialize, Serialize};

use crate::batch::{Sampler, TextCache};
use crate::data::{episodes, InstructionSource};
use crate::error::{PolicyError, Result};
use crate::rotation::{to_xyzw, unit, EulerBins};
use crate::train::{data_fingerprint, train_tasks, Schedule};

mod interface;
pub(crate) use interface::{baseline_config, keyframe_sample};
pub use interface::{Baseline, BaselineConfig, BatchTexts, Data, Decoded, KeyframeSample, Outcome};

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

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// One line of `train-log.jsonl` (means over the line's steps).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BaselineLogLine {
    pub step: u64,
    pub loss: f64,
    /// I-BC: L1 of the normalised position; PerAct: cross-entropy over the voxels.
    pub position: f64,
    pub rotation: f64,
    pub gripper: f64,
    pub collision: f64,
    pub selection: f64,
    pub learning_rate: f64,
    pub samples_per_s: f64,
    /// PerAct: L1 of the offset within the voxel (voxel units); I-BC has none.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub offset: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val: Option<BaselineValidation>,
}

impl BaselineLogLine {
    /// Adds `o`'s losses (loss and each head's) to this line's.
    fn add_losses(&mut self, o: &BaselineLogLine) {
        self.loss += o.loss;
        self.position += o.position;
        self.offset += o.offset;
        self.rotation += o.rotation;
        self.gripper += o.gripper;
        self.collision += o.collision;
        self.selection += o.selection;
    }

    /// This line's losses times `k` (its other fields default).
    fn losses_scaled(&self, k: f64) -> BaselineLogLine {
        BaselineLogLine {
            loss: self.loss * k,
            position: self.position * k,
            offset: self.offset * k,
            rotation: self.rotation * k,
            gripper: self.gripper * k,
            collision: self.collision * k,
            selection: self.selection * k,
            ..BaselineLogLine::default()
        }
    }
}

/// The validation figures logged every `val_every` steps: the val split's first episodes
/// of each training task, texts drawn once, the model as at inference (+ F: the arg-max
/// instruction).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BaselineValidation {
    pub samples: usize,
    pub loss: f64,
    pub selection_accuracy: f64,
    pub position_error_m: f64,
    pub rotation_error_deg: f64,
    pub gripper_accuracy: f64,
    pub collision_accuracy: f64,
}

/// What `train --method ibc|ibc-f|peract|peract-f` prints and writes as `train.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BaselineTrainReport {
    pub method: String,
    pub data: String,
    pub tasks: Vec<String>,
    pub episodes: usize,
    pub samples: usize,
    pub steps: u64,
    pub batch: usize,
    pub seed: u64,
    pub trainable_parameters: usize,
    pub load_seconds: f64,
    /// The steps already done when the invocation that finished the run began (0: trained
    /// in one go; absent in reports before it was recorded). `train_seconds`,
    /// `samples_per_s` and `phases_ms` cover the steps after it; the log covers them all.
    #[serde(default)]
    pub resumed_from: u64,
    pub train_seconds: f64,
    pub samples_per_s: f64,
    pub final_loss: f64,
    /// `--dtype` when not f32 (bf16 / f16 compute, f32 weights).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compute_dtype: Option<String>,
    /// Mean wall time per training step, phase by phase (reports before it read None).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phases_ms: Option<BaselinePhases>,
    /// What wrote this report: tool, version, commit, command line (absent in reports
    /// written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<nrvlm_core::Provenance>,
}

/// Where a training step's time goes (mean milliseconds per step of this invocation).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BaselinePhases {
    /// The batch's inputs: texts and their features, images or augmented clouds and
    /// voxels, the frozen encoder's goal tokens, targets.
    pub assemble: f64,
    /// The model's forward pass and losses (+ F: the chosen steps' tokens too).
    pub forward: f64,
    pub backward: f64,
    /// AdamW's update of every weight.
    pub optimizer: f64,
}

/// A report's `compute_dtype`: None for f32 (reports before `--dtype` read the same).
pub(crate) fn dtype_name(dtype: DType) -> Option<String> {
    (dtype != DType::F32).then(|| dtype.as_str().to_string())
}

fn validate<M: Baseline>(
    model: &M,
    d: &Data<'_, M::Config, M::Sample>,
    seed: u64,
) -> Result<BaselineValidation> {
    let mut v = BaselineValidation::default();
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

/// One training step's gradients (one store per shard), its losses (the batch means,
/// in the log line's fields) and its phases (seconds; with shards, the slowest shard's).
struct Stepped {
    grads: Vec<candle_core::backprop::GradStore>,
    line: BaselineLogLine,
    phases: BaselinePhases,
}

/// Forward, losses and gradients of `chosen`, split into `shards` contiguous parts run on
/// their own threads, each loss scaled by its part's share so the gradients sum to the
/// batch mean's. One shard draws its texts and augmentation from the batch's stream
/// `rng`; with more, each part draws from its own stream (`{STREAM}-batch{step}-shard{i}`),
/// so a run's bytes depend on its shard count (kept in its state) but not on threads.
fn train_step<M: Baseline + Sync>(
    model: &M,
    d: &Data<'_, M::Config, M::Sample>,
    chosen: &[&M::Sample],
    rng: Rng,
    shards: usize,
    seed: u64,
    step: u64,
) -> Result<Stepped>
where
    M::Config: Sync,
{
    use rayon::prelude::*;
    let n = chosen.len();
    let shards = shards.clamp(1, n.max(1));
    let mut rngs: Vec<Rng> = if shards == 1 {
        vec![rng]
    } else {
        (0..shards)
            .map(|i| Rng::named(seed, &format!("{}-batch{step}-shard{i}", M::STREAM)))
            .collect()
    };
    let parts: Vec<Result<(candle_core::backprop::GradStore, BaselineLogLine, BaselinePhases)>> = rngs
        .par_iter_mut()
        .enumerate()
        .map(|(i, rng)| {
            let part = &chosen[i * n / shards..(i + 1) * n / shards];
            let t = Instant::now();
            let out = model.run(d, part, rng, true)?;
            let share = part.len() as f64 / n as f64;
            let loss = f64::from(out.total.to_scalar::<f32>()?);
            let run_s = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let grads = (out.total * share)?.backward()?;
            let line = BaselineLogLine {
                loss,
                position: f64::from(out.position),
                offset: f64::from(out.offset),
                rotation: f64::from(out.rotation),
                gripper: f64::from(out.gripper),
                collision: f64::from(out.collision),
                selection: f64::from(out.selection),
                ..BaselineLogLine::default()
            }
            .losses_scaled(share);
            let phases = BaselinePhases {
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
        line: BaselineLogLine::default(),
        phases: BaselinePhases::default(),
    };
    for part in parts {
        let (g, l, p) = part?;
        stepped.grads.push(g);
        stepped.line.add_losses(&l);
        let q = &mut stepped.phases;
        q.assemble = q.assemble.max(p.assemble);
        q.forward = q.forward.max(p.forward);
        q.backward = q.backward.max(p.backward);
    }
    Ok(stepped)
}

/// Trains model `M` as `opts` says (resuming a stopped run in `opts.out`).
pub fn train_baseline<M: Baseline + Sync>(
    opts: &BaselineTrainOptions<M::Config>,
    progress: &(dyn Fn(&str, u64, u64) + Sync),
) -> Result<BaselineTrainReport>
where
    M::Config: Sync,
{
    let start = Instant::now();
    let tasks = train_tasks(&opts.tasks);
    let mut cfg = opts.config.clone();
    cfg.validate().map_err(PolicyError::Invalid)?;
    let mut eps = episodes(&opts.data, "train", &tasks)?;
    if let Some(n) = opts.episodes_per_task {
        let mut kept = Vec::new();
        for t in &tasks {
            kept.extend(eps.iter().filter(|e| &e.meta.task == t).take(n).cloned());
        }
        eps = kept;
    }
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
    let mut val_eps = Vec::new();
    for t in &tasks {
        let all = episodes(&opts.data, "val", std::slice::from_ref(t))?;
        val_eps.extend(all.into_iter().take(opts.val_episodes_per_task));
    }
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
    let mut steps_done = 0;
    if let Some(saved) = run.saved_state::<BaselineTrainState>()? {
        let mut cmp = saved.clone();
        cmp.steps_done = 0;
        if cmp != state {
            return Err(PolicyError::Invalid(format!(
                "{}: the checkpoint was made with other options (model, steps, seed, batch, \
                 learning rate, warmup, data, tasks or shards); use another --out or the same options",
                run.state_path().display()
            )));
        }
        let saved_cfg: M::Config = crate::error::read_json(&opts.out.join("config.json"))?;
        if saved_cfg != cfg {
            return Err(PolicyError::Invalid(format!(
                "{}: the run was made with another model configuration",
                opts.out.join("config.json").display()
            )));
        }
        run.load_checkpoint(&mut varmap, &mut optim, saved.steps_done)?;
        steps_done = saved.steps_done;
        run.keep_log_lines(|l| {
            serde_json::from_str::<BaselineLogLine>(l).is_ok_and(|x| x.step <= steps_done)
        })?;
    } else {
        run.write_log::<BaselineLogLine>(&[])?;
    }
    run.write_json("config.json", &cfg)?;

    let tokens = TokenCache::new();
    let data = Data {
        cfg: &cfg,
        episodes: &eps,
        refs: &refs,
        samples: &samples,
        sampler: Some(&sampler),
        texts: &cache,
        encoder: &encoder,
        tokens: &tokens,
        euler: &euler,
        device: &opts.device,
    };
    let val_data = Data {
        cfg: &cfg,
        episodes: &val_eps,
        refs: &val_refs,
        samples: &val_samples,
        sampler: None,
        texts: &cache,
        encoder: &encoder,
        tokens: &tokens,
        euler: &euler,
        device: &opts.device,
    };
    let schedule = Schedule {
        warmup: opts.warmup,
        ..Schedule::default()
    };
    let train_start = Instant::now();
    let mut trained = 0usize;
    let mut sums = BaselineLogLine::default();
    let mut in_window = 0u64;
    let mut window = Instant::now();
    let mut last_loss = f64::NAN;
    let mut phases = BaselinePhases::default();
    let end = opts.stop_after.map_or(opts.steps, |s| s.min(opts.steps));
    for step in steps_done..end {
        let mut rng = Rng::named(opts.seed, &format!("{}-batch{step}", M::STREAM));
        let sampler = data
            .sampler
            .ok_or_else(|| PolicyError::Invalid("no sampler for this data".into()))?;
        let chosen: Vec<&M::Sample> = sampler
            .draw(&mut rng, opts.batch)
            .into_iter()
            .map(|i| &data.samples[i])
            .collect();
        let stepped = train_step(&model, &data, &chosen, rng, state.shards, opts.seed, step)?;
        let loss = stepped.line.loss;
        if !loss.is_finite() {
            return Err(PolicyError::Invalid(format!(
                "step {step}: the loss is not finite"
            )));
        }
        optim.lr = schedule.learning_rate(opts.learning_rate, step, opts.steps);
        let t = Instant::now();
        optim.step_sum(&stepped.grads)?;
        drop(stepped.grads);
        phases.assemble += stepped.phases.assemble;
        phases.forward += stepped.phases.forward;
        phases.backward += stepped.phases.backward;
        phases.optimizer += t.elapsed().as_secs_f64();
        trained += chosen.len();
        in_window += 1;
        sums.add_losses(&stepped.line);
        last_loss = loss;
        let now = step + 1;
        if now % opts.log_every == 0 || now == end || now % opts.val_every == 0 {
            let k = 1.0 / in_window as f64;
            let line = BaselineLogLine {
                step: now,
                learning_rate: optim.lr,
                samples_per_s: (in_window as usize * opts.batch) as f64
                    / window.elapsed().as_secs_f64().max(1e-9),
                val: if now % opts.val_every == 0 || now == opts.steps {
                    progress("validating", now, opts.steps);
                    Some(validate(&model, &val_data, opts.seed)?)
                } else {
                    None
                },
                ..sums.losses_scaled(k)
            };
            run.append_log(&line)?;
            sums = BaselineLogLine::default();
            in_window = 0;
            window = Instant::now();
        }
        if now % opts.checkpoint_every == 0 || now == end {
            let mut st = state.clone();
            st.steps_done = now;
            run.save_checkpoint(&varmap, &optim, &st)?;
        }
        progress("training", now, opts.steps);
    }
    let train_seconds = train_start.elapsed().as_secs_f64();
    let report = BaselineTrainReport {
        method: cfg.method().into(),
        data: nrvlm_core::fs::portable_path(&opts.data),
        tasks,
        episodes: eps.len(),
        samples: samples.len(),
        steps: opts.steps,
        batch: opts.batch,
        seed: opts.seed,
        trainable_parameters: varmap.all_vars().iter().map(|v| v.elem_count()).sum(),
        load_seconds,
        resumed_from: steps_done,
        train_seconds,
        samples_per_s: trained as f64 / train_seconds.max(1e-9),
        final_loss: last_loss,
        compute_dtype: dtype_name(opts.dtype),
        phases_ms: (end > steps_done).then(|| {
            let k = 1e3 / (end - steps_done) as f64;
            BaselinePhases {
                assemble: phases.assemble * k,
                forward: phases.forward * k,
                backward: phases.backward * k,
                optimizer: phases.optimizer * k,
            }
        }),
        provenance: Some(nrvlm_core::Provenance::current(
            env!("CARGO_PKG_NAME"),
            env!("CARGO_PKG_VERSION"),
        )),
    };
    if end == opts.steps {
        run.write_json("train.json", &report)?;
    }
    Ok(report)
}
