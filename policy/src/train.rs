//! Training: step samples of the train split; batches drawn i.i.d. and balanced across
//! tasks from `(seed, step)` ([`crate::batch`]), so a resumed run sees the same batches;
//! data-parallel shards on both cores; AdamW with saveable moments under warmup and
//! cosine decay; scheduled sampling of the prompts' key; a JSONL log with periodic
//! validation ([`crate::validation`]); safetensors checkpoints, and resume that
//! continues exactly where the run stopped (`--stop-after` ends a sitting early).

use std::path::PathBuf;
use std::time::Instant;

use candle_core::Device;
use candle_nn::VarMap;
use nrvlm_nn::init::init_varmap;
use nrvlm_nn::{AdamW, RunFolder};
use nrvlm_sim::dataset::reader::RecordedEpisode;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::batch::{Augmentation, TextCache};
use crate::config::PolicyConfig;
use crate::data::{episodes, generic_goal, load_samples, InstructionSource, StepSample};
use crate::error::{read_json, PolicyError, Result};
use crate::model::Policy;
use crate::prompt::Lexicon;
use crate::validation::{ValSet, Validation};

use crate::train_batch::{add_lines, scale_line};
pub use crate::train_batch::{batch_gradients, make_batch, Batch, TrainData};

/// How a run trains besides the model: the schedule and the augmentations. Saved in the
/// checkpoint's state; a resume must use the same.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    /// Linear warmup from 0 to the learning rate over these steps, then cosine decay.
    pub warmup: u64,
    /// The cosine decay ends at this fraction of the learning rate.
    pub final_lr_fraction: f64,
    /// Points stored per sample; each draw takes the model's point count from them.
    pub stored_points: usize,
    pub augmentation: Augmentation,
    /// Standard deviation of the noise on each text feature element.
    pub text_noise: f32,
    /// Probability of the generic task name as the high-level instruction.
    pub generic_goal: f64,
    /// Scheduled sampling: the prompts are keyed by the true step's instruction with a
    /// probability falling linearly from 1 to 0 over this fraction of the run, then by
    /// the selected instruction, as at inference.
    pub teacher_forcing_until: f64,
    /// Validation every this many steps (and at the end).
    pub val_every: u64,
    /// Validation episodes per training task (the first of the val split).
    pub val_episodes_per_task: usize,
}

impl Default for Schedule {
    fn default() -> Self {
        Schedule {
            warmup: 300,
            final_lr_fraction: 0.02,
            stored_points: 2048,
            augmentation: Augmentation::default(),
            text_noise: 0.01,
            generic_goal: 0.25,
            teacher_forcing_until: 0.5,
            val_every: 500,
            val_episodes_per_task: 10,
        }
    }
}

impl Schedule {
    /// The learning rate of optimizer step `step` (0-based) of `steps`.
    pub fn learning_rate(&self, lr: f64, step: u64, steps: u64) -> f64 {
        nrvlm_nn::optim::warmup_cosine(lr, step, steps, self.warmup, self.final_lr_fraction)
    }

    /// The probability that a sample's prompts are keyed by its true step.
    pub fn teacher_forcing(&self, step: u64, steps: u64) -> f64 {
        let until = self.teacher_forcing_until * steps as f64;
        if until <= 0.0 {
            return 0.0;
        }
        (1.0 - step as f64 / until).clamp(0.0, 1.0)
    }
}

#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub data: PathBuf,
    pub out: PathBuf,
    pub config: PolicyConfig,
    pub schedule: Schedule,
    pub steps: u64,
    pub batch: usize,
    pub seed: u64,
    pub learning_rate: f64,
    pub text_encoder: PathBuf,
    pub tasks: Vec<String>,
    pub checkpoint_every: u64,
    pub log_every: u64,
    /// Data-parallel shards per batch (each on its own thread; 1: none).
    pub shards: usize,
    /// Stop (with a checkpoint) once this many steps of the run are done; a later call
    /// without it resumes. `steps` stays the run's length (the schedule spans it).
    pub stop_after: Option<u64>,
    /// Where the policy trains (`--device`); a checkpoint resumes on any device.
    pub device: Device,
    /// What it computes in (`--dtype`): f32, or bf16 / f16 with f32 weights and moments.
    pub dtype: candle_core::DType,
}

/// `checkpoint/state.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    pub steps_done: u64,
    pub steps: u64,
    pub seed: u64,
    pub batch: usize,
    pub learning_rate: f64,
    /// Where the data was read (informative: a resume may read a rebuilt copy elsewhere).
    pub data: String,
    /// What the data is: a hash of the training episodes' metadata and references
    /// ([`data_fingerprint`]); a resume must read the same. Empty in checkpoints made
    /// before it was recorded: those resume unchecked.
    #[serde(default)]
    pub data_fingerprint: String,
    pub tasks: Vec<String>,
    pub schedule: Schedule,
    /// Shards change the order gradients are summed in, so the bytes: part of the run.
    pub shards: usize,
}

/// One line of `train-log.jsonl`: the means over the steps since the last line, and on
/// validation steps the validation figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LogLine {
    pub step: u64,
    pub loss: f64,
    pub selection: f64,
    pub affordance: f64,
    pub offset: f64,
    pub rotation: f64,
    pub gripper: f64,
    pub collision: f64,
    pub alignment: f64,
    pub consistency: f64,
    pub selection_accuracy: f64,
    pub samples_per_s: f64,
    #[serde(default)]
    pub learning_rate: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val: Option<Validation>,
}

/// `train.json`, written when training ends.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainReport {
    pub data: String,
    pub tasks: Vec<String>,
    pub episodes: usize,
    pub samples: usize,
    pub steps: u64,
    pub batch: usize,
    pub seed: u64,
    pub prompt_module: bool,
    pub text_encoder: String,
    pub trainable_parameters: usize,
    pub load_seconds: f64,
    /// The steps already done when the invocation that finished the run began (0: trained
    /// in one go; absent in reports before it was recorded). `train_seconds` and
    /// `samples_per_s` cover the steps after it; the log covers them all.
    #[serde(default)]
    pub resumed_from: u64,
    pub train_seconds: f64,
    pub samples_per_s: f64,
    /// Median distance (m) of a sample's contact target from its nearest stored point.
    pub contact_target_median_distance_m: f64,
    pub schedule: Schedule,
    /// `--dtype` when not f32 (bf16 / f16 compute, f32 weights).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compute_dtype: Option<String>,
    /// What wrote this report: tool, version, commit, command line (absent in reports
    /// written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<nrvlm_core::Provenance>,
}

/// The training tasks: `--tasks` or every task of the registry's train split.
pub fn train_tasks(tasks: &[String]) -> Vec<String> {
    if !tasks.is_empty() {
        return tasks.to_vec();
    }
    nrvlm_sim::tasks::ALL
        .iter()
        .filter(|t| t.group() == nrvlm_sim::task::TaskGroup::Train)
        .map(|t| t.name().to_string())
        .collect()
}

/// What [`load_data`] reads: a split's episodes of some tasks (the first
/// `episodes_per_task` of each, or all), each step's cloud with `points` points.
pub struct LoadSpec<'a> {
    pub data: &'a std::path::Path,
    pub split: &'a str,
    pub tasks: &'a [String],
    pub episodes_per_task: Option<usize>,
    pub points: usize,
    pub min_height: f32,
    pub seed: u64,
}

/// Loads the split's samples and references.
pub fn load_data(
    spec: &LoadSpec<'_>,
    progress: &(dyn Fn(&str, u64, u64) + Sync),
) -> Result<(Vec<RecordedEpisode>, InstructionSource, Vec<StepSample>)> {
    let mut eps = episodes(spec.data, spec.split, spec.tasks)?;
    if let Some(k) = spec.episodes_per_task {
        let mut kept = Vec::new();
        for t in spec.tasks {
            kept.extend(eps.iter().filter(|e| &e.meta.task == t).take(k).cloned());
        }
        eps = kept;
    }
    let refs = InstructionSource::references(&eps)?;
    let total = eps.len() as u64;
    let done = std::sync::atomic::AtomicU64::new(0);
    let samples = load_samples(&eps, spec.points, spec.min_height, spec.seed, &|| {
        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress(&format!("loading {}", spec.split), d, total);
    })?;
    Ok((eps, refs, samples))
}

pub fn train(opts: &TrainOptions, progress: &(dyn Fn(&str, u64, u64) + Sync)) -> Result<TrainReport> {
    let start = Instant::now();
    let device = opts.device.clone();
    let tasks = train_tasks(&opts.tasks);
    let mut config = opts.config.clone();
    let cfg = &mut config;
    let schedule = &opts.schedule;
    let spec = LoadSpec {
        data: &opts.data,
        split: "train",
        tasks: &tasks,
        episodes_per_task: None,
        points: schedule.stored_points,
        min_height: cfg.min_height,
        seed: opts.seed,
    };
    let (eps, refs, samples) = load_data(&spec, progress)?;
    let (val_eps, val_refs, val_samples) = load_data(
        &LoadSpec {
            split: "val",
            episodes_per_task: Some(schedule.val_episodes_per_task),
            points: cfg.pointnet.points,
            ..spec
        },
        progress,
    )?;
    let contact_distance = median_contact_distance(&samples);
    // The Euler frame is fitted to the training rotations (a function of the data).
    let rotations: Vec<_> = samples
        .iter()
        .map(|s| crate::rotation::unit(s.quaternion))
        .collect();
    cfg.rotation_frame = crate::rotation::to_xyzw(&crate::rotation::EulerBins::fit(&rotations));
    let cfg = &*cfg;

    // The lexicon: every training reference with its step's verb and object.
    let mut examples = Vec::new();
    for s in &samples {
        for t in refs.all(&eps[s.episode], s.step)? {
            examples.push((t.clone(), s.verb.clone(), s.noun.clone()));
        }
    }
    let lexicon = Lexicon::learn(&examples);

    let run = RunFolder::open(&opts.out)?;
    let mut varmap = VarMap::new();
    let mut policy = Policy::build(cfg, &opts.text_encoder, lexicon, &varmap, &device)?;
    policy.set_compute_dtype(opts.dtype);
    init_varmap(&varmap, opts.seed)?;
    // The soft prompt starts small (init_varmap treats it as a weight matrix).
    {
        let data = varmap.data().lock().expect("varmap lock");
        if let Some(p) = data.get("text.soft_prompt") {
            p.set(&(p.as_tensor() * 0.02)?)?;
        }
    }
    let cache = if cfg.soft_prompt == 0 {
        let mut texts: Vec<String> = refs.texts.values().flatten().cloned().collect();
        for e in &eps {
            texts.push(e.meta.description.clone());
            texts.push(generic_goal(&e.meta.task));
        }
        Some(TextCache::load_or_build(
            run.dir(),
            &opts.text_encoder.display().to_string(),
            &policy.text,
            texts,
            &|d, t| progress("encoding texts", d as u64, t as u64),
        )?)
    } else {
        None
    };
    let data = TrainData::new(eps, refs, samples, cache)?;
    let val = ValSet::new(&policy, &val_eps, &val_refs, val_samples, opts.seed)?;
    let load_seconds = start.elapsed().as_secs_f64();

    let mut optim = AdamW::new(&varmap, opts.learning_rate)?;
    let state = TrainState {
        steps_done: 0,
        steps: opts.steps,
        seed: opts.seed,
        batch: opts.batch,
        learning_rate: opts.learning_rate,
        data: nrvlm_core::fs::portable_path(&opts.data),
        data_fingerprint: data_fingerprint(&data.episodes, &data.refs),
        tasks: tasks.clone(),
        schedule: schedule.clone(),
        shards: opts.shards,
    };
    let mut steps_done = 0;
    if let Some(saved) = run.saved_state::<TrainState>()? {
        let mut cmp = saved.clone();
        cmp.steps_done = 0;
        cmp.data = state.data.clone();
        if cmp.data_fingerprint.is_empty() {
            cmp.data_fingerprint = state.data_fingerprint.clone();
        }
        if cmp != state {
            return Err(PolicyError::Invalid(format!(
                "{}: the checkpoint was made with other options (steps, seed, batch, learning rate, \
                 data, tasks, schedule or shards); use another --out or the same options",
                run.state_path().display()
            )));
        }
        let saved_cfg: PolicyConfig = read_json(&opts.out.join("config.json"))?;
        if &saved_cfg != cfg {
            return Err(PolicyError::Invalid(format!(
                "{}: the run was made with another model configuration",
                opts.out.join("config.json").display()
            )));
        }
        run.load_checkpoint(&mut varmap, &mut optim, saved.steps_done)?;
        steps_done = saved.steps_done;
        // Log lines past the checkpoint are dropped: they will be made again.
        run.keep_log_lines(|l| serde_json::from_str::<LogLine>(l).is_ok_and(|x| x.step <= steps_done))?;
    } else {
        run.write_log::<LogLine>(&[])?;
    }
    policy.save_config(&run)?;

    let train_start = Instant::now();
    let mut trained = 0usize;
    let mut window = (Instant::now(), 0usize);
    let mut sums: Option<LogLine> = None;
    let mut in_window = 0u64;
    let end = opts.stop_after.map_or(opts.steps, |s| s.min(opts.steps));
    for step in steps_done..end {
        let batch = make_batch(&data, cfg, schedule, opts.batch, opts.seed, step, opts.steps)?;
        let (grads, line) = batch_gradients(&policy, &batch, opts.shards)?;
        if !line.loss.is_finite() {
            return Err(PolicyError::Invalid(format!(
                "step {step}: the loss is not finite"
            )));
        }
        optim.lr = schedule.learning_rate(opts.learning_rate, step, opts.steps);
        optim.step_sum(&grads)?;
        trained += batch.samples.len();
        window.1 += batch.samples.len();
        in_window += 1;
        sums = Some(match sums {
            None => line,
            Some(s) => add_lines(&s, &line),
        });
        let now = step + 1;
        let validate = now % schedule.val_every == 0 || now == opts.steps;
        if now % opts.log_every == 0 || now == opts.steps || validate {
            let mut line = scale_line(sums.take().expect("summed"), 1.0 / in_window as f64);
            line.step = now;
            line.samples_per_s = window.1 as f64 / window.0.elapsed().as_secs_f64().max(1e-9);
            line.learning_rate = optim.lr;
            if validate {
                progress("validating", now, opts.steps);
                line.val = Some(val.run(&policy)?);
            }
            run.append_log(&line)?;
            window = (Instant::now(), 0);
            in_window = 0;
        }
        if now % opts.checkpoint_every == 0 || now == end {
            let mut st = state.clone();
            st.steps_done = now;
            run.save_checkpoint(&varmap, &optim, &st)?;
        }
        progress("training", now, opts.steps);
    }
    let train_seconds = train_start.elapsed().as_secs_f64();
    let trainable_parameters = varmap.all_vars().iter().map(|v| v.elem_count()).sum();
    let report = TrainReport {
        provenance: Some(nrvlm_core::Provenance::current(
            env!("CARGO_PKG_NAME"),
            env!("CARGO_PKG_VERSION"),
        )),
        data: nrvlm_core::fs::portable_path(&opts.data),
        tasks,
        episodes: data.episodes.len(),
        samples: data.samples.len(),
        steps: opts.steps,
        batch: opts.batch,
        seed: opts.seed,
        prompt_module: cfg.prompt_module,
        text_encoder: nrvlm_core::fs::portable_path(&opts.text_encoder),
        trainable_parameters,
        load_seconds,
        resumed_from: steps_done,
        train_seconds,
        samples_per_s: trained as f64 / train_seconds.max(1e-9),
        contact_target_median_distance_m: contact_distance,
        schedule: schedule.clone(),
        compute_dtype: crate::baseline_train::dtype_name(opts.dtype),
    };
    // Only a finished run has a report (a stopped one resumes).
    if end == opts.steps {
        run.write_json("train.json", &report)?;
    }
    Ok(report)
}

/// A hash (FNV-1a, hex) of what training reads besides the images: every episode's
/// metadata and its steps' references, in order.
pub fn data_fingerprint(episodes: &[RecordedEpisode], refs: &InstructionSource) -> String {
    let mut text = String::new();
    for ep in episodes {
        text.push_str(&serde_json::to_string(&ep.meta).expect("metadata serialises"));
        for k in 0..ep.steps() {
            if let Ok(all) = refs.all(ep, k) {
                for t in all {
                    text.push_str(t);
                    text.push('\n');
                }
            }
        }
    }
    format!("{:016x}", nrvlm_core::rng::fnv1a(&text))
}

fn median_contact_distance(samples: &[StepSample]) -> f64 {
    let mut d: Vec<f64> = samples
        .par_iter()
        .map(|s| {
            let k = crate::model::nearest_point(&s.observation.cloud, &s.contact);
            let p = s.observation.cloud[k];
            let c = s.contact;
            f64::from(((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt())
        })
        .collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 2).copied().unwrap_or(f64::NAN)
}
