//! Training the NaturalVLM policy under [`crate::training::fit`]'s loop: step samples of
//! the train split (the fused cloud when each step began); batches drawn i.i.d. and
//! balanced across tasks from `(seed, step)` ([`crate::batch`]) with a fresh point subset
//! and scene jitter per sample; data-parallel shards on both cores; scheduled sampling
//! of the prompts' key; validation on the val split ([`super::ValSet`]).

use std::path::PathBuf;
use std::time::Instant;

use candle_core::backprop::GradStore;
use candle_core::Device;
use candle_nn::VarMap;
use nrvlm_core::Rng;
use nrvlm_nn::init::init_varmap;
use nrvlm_nn::{AdamW, RunFolder};
use nrvlm_sim::dataset::reader::RecordedEpisode;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::config::{HeadsInstruction, PolicyConfig};
use super::prompt::Lexicon;
use super::{BatchInput, Observation, Policy, Teacher, ValSet};
use crate::batch::{batch_texts, draw_sample, Augmentation, Sampler, TextCache, TextTable};
use crate::data::{
    choose_episodes, episodes, generic_goal, load_samples, InstructionSource, PerTask, StepSample,
};
use crate::error::Result;
use crate::training::{
    data_fingerprint, fit, start_or_resume, train_tasks, LogLine, LoopOptions, Phases, ReportCommon, Stepped,
    TrainReport, TrainRequest, Trainee, Validation, VAL_EPISODES_PER_TASK,
};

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
            val_episodes_per_task: VAL_EPISODES_PER_TASK,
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

impl crate::training::TrainState for TrainState {
    fn steps_done(&self) -> u64 {
        self.steps_done
    }
    fn set_steps_done(&mut self, steps_done: u64) {
        self.steps_done = steps_done;
    }
    /// The data may be read from a rebuilt copy elsewhere, and checkpoints made before
    /// the fingerprint was recorded resume unchecked.
    fn resumes(&self, saved: &Self) -> bool {
        let mut cmp = saved.clone();
        cmp.steps_done = self.steps_done;
        cmp.data = self.data.clone();
        if cmp.data_fingerprint.is_empty() {
            cmp.data_fingerprint = self.data_fingerprint.clone();
        }
        &cmp == self
    }
    const OPTIONS: &'static str = "steps, seed, batch, learning rate, data, tasks, schedule or shards";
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
    let all = episodes(spec.data, spec.split, spec.tasks)?;
    let eps = match spec.episodes_per_task {
        Some(k) => choose_episodes(&all, spec.tasks, PerTask::at_most(k), spec.split)?,
        None => all,
    };
    let refs = InstructionSource::references(&eps)?;
    let total = eps.len() as u64;
    let done = std::sync::atomic::AtomicU64::new(0);
    let samples = load_samples(&eps, spec.points, spec.min_height, spec.seed, &|| {
        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress(&format!("loading {}", spec.split), d, total);
    })?;
    Ok((eps, refs, samples))
}

/// `train --method naturalvlm`: the configuration from the request's flags, then [`train`].
pub fn train_request(
    req: &TrainRequest,
    _method: &str,
    progress: &(dyn Fn(&str, u64, u64) + Sync),
) -> Result<TrainReport> {
    let f = &req.flags;
    let mut config = PolicyConfig {
        prompt_module: f.prompt_module,
        max_instructions: f.instruction_positions,
        heads_instruction: if f.heads_weighted {
            HeadsInstruction::Weighted
        } else {
            HeadsInstruction::Selected
        },
        heads_read_goal: f.heads_read_goal,
        progress_input: f.progress_input,
        ..PolicyConfig::default()
    };
    config.pointnet.points = f.points;
    let mut level = f.points;
    for l in &mut config.pointnet.levels {
        // Keep the levels' centroid counts below the points they sample from.
        l.centroids = l.centroids.min(level / 2).max(1);
        level = l.centroids;
    }
    let opts = TrainOptions {
        data: req.data.clone(),
        out: req.out.clone(),
        config,
        schedule: Schedule {
            warmup: req.warmup,
            val_every: req.val_every,
            generic_goal: f.generic_goal,
            stored_points: (2 * f.points).max(Schedule::default().stored_points),
            val_episodes_per_task: req.val_episodes_per_task,
            ..Schedule::default()
        },
        shards: req.shards,
        stop_after: req.stop_after,
        device: req.device.clone(),
        dtype: req.dtype,
        steps: req.steps,
        batch: req.batch,
        seed: req.seed,
        learning_rate: req.learning_rate,
        text_encoder: req.text_encoder.clone(),
        tasks: req.tasks.clone(),
        checkpoint_every: req.checkpoint_every,
        log_every: req.log_every,
    };
    train(&opts, progress)
}

/// Trains (or resumes) the NaturalVLM policy as `opts` says.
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
    let steps_done = start_or_resume(&run, &mut varmap, &mut optim, &state, cfg)?;
    policy.save_config(&run)?;

    let trainee = PolicyTrainee {
        policy: &policy,
        data: &data,
        val: &val,
        cfg,
        schedule,
        batch: opts.batch,
        seed: opts.seed,
        steps: opts.steps,
        shards: opts.shards,
    };
    let loop_options = LoopOptions {
        steps: opts.steps,
        steps_done,
        stop_after: opts.stop_after,
        learning_rate: opts.learning_rate,
        warmup: schedule.warmup,
        final_lr_fraction: schedule.final_lr_fraction,
        log_every: opts.log_every,
        val_every: schedule.val_every,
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
    own.insert("prompt_module".into(), cfg.prompt_module.into());
    own.insert(
        "text_encoder".into(),
        nrvlm_core::fs::portable_path(&opts.text_encoder).into(),
    );
    own.insert("contact_target_median_distance_m".into(), contact_distance.into());
    own.insert(
        "schedule".into(),
        // Through its text, so its f32 fields keep their short form ("0.01", not the
        // f64 widening to_value would give).
        serde_json::from_str(&serde_json::to_string(schedule).expect("the schedule serialises"))
            .expect("JSON reads back"),
    );
    fitted.report(
        &run,
        &loop_options,
        ReportCommon {
            data: nrvlm_core::fs::portable_path(&opts.data),
            tasks,
            episodes: data.episodes.len(),
            samples: data.samples.len(),
            batch: opts.batch,
            seed: opts.seed,
            trainable_parameters: varmap.all_vars().iter().map(|v| v.elem_count()).sum(),
            load_seconds,
            dtype: opts.dtype,
        },
        own,
    )
}

/// The policy being trained: what a step reads and how it draws.
struct PolicyTrainee<'a> {
    policy: &'a Policy,
    data: &'a TrainData,
    val: &'a ValSet,
    cfg: &'a PolicyConfig,
    schedule: &'a Schedule,
    batch: usize,
    seed: u64,
    steps: u64,
    shards: usize,
}

impl Trainee for PolicyTrainee<'_> {
    fn step(&self, step: u64) -> Result<Stepped> {
        let t = std::time::Instant::now();
        let batch = make_batch(
            self.data,
            self.cfg,
            self.schedule,
            self.batch,
            self.seed,
            step,
            self.steps,
        )?;
        let assemble = t.elapsed().as_secs_f64();
        let (grads, line, phases) = timed_batch_gradients(self.policy, &batch, self.shards)?;
        Ok(Stepped {
            grads,
            line,
            samples: batch.samples.len(),
            phases: Phases { assemble, ..phases },
        })
    }

    fn validate(&self) -> Result<Validation> {
        self.val.run(self.policy)
    }
}

fn median_contact_distance(samples: &[StepSample]) -> f64 {
    let mut d: Vec<f64> = samples
        .par_iter()
        .map(|s| {
            let k = crate::observe::nearest_point(&s.observation.cloud, &s.contact);
            let p = s.observation.cloud[k];
            let c = s.contact;
            f64::from(((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt())
        })
        .collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 2).copied().unwrap_or(f64::NAN)
}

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
    pub texts: TextTable,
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
    let (grads, line, _) = timed_batch_gradients(policy, b, shards)?;
    Ok((grads, line))
}

/// [`batch_gradients`] and where its time went (forward with losses, backward; the
/// slowest shard's).
fn timed_batch_gradients(
    policy: &Policy,
    b: &Batch,
    shards: usize,
) -> Result<(Vec<GradStore>, LogLine, Phases)> {
    let n = b.samples.len();
    let shards = shards.clamp(1, n);
    let ranges: Vec<(usize, usize)> = (0..shards)
        .map(|i| (i * n / shards, (i + 1) * n / shards))
        .collect();
    let parts: Vec<Result<(GradStore, LogLine, usize, Phases)>> = ranges
        .par_iter()
        .map(|&(lo, hi)| {
            let t = std::time::Instant::now();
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
            let forward = t.elapsed().as_secs_f64();
            let t = std::time::Instant::now();
            let grads = (l.total * share)?.backward()?;
            let phases = Phases {
                forward,
                backward: t.elapsed().as_secs_f64(),
                ..Phases::default()
            };
            Ok((grads, l.line, hi - lo, phases))
        })
        .collect();
    let mut grads = Vec::with_capacity(shards);
    let mut line = LogLine::default();
    let mut phases = Phases::default();
    for p in parts {
        let (g, l, size, ph) = p?;
        grads.push(g);
        line = line.add(&l.scaled(size as f64 / n as f64));
        phases = phases.max(&ph);
    }
    Ok((grads, line, phases))
}
