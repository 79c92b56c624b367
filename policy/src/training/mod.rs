//! The one trainer loop every model trains under: batches drawn from `(seed, step)` by
//! the model ([`Trainee::step`]), so a resumed run sees the same; AdamW with saveable
//! moments under warmup and cosine decay; a [`LogLine`] every `log_every` steps with
//! validation every `val_every` ([`Trainee::validate`]); checkpoints in a [`RunFolder`]
//! and resume that continues exactly where a run stopped ([`start_or_resume`];
//! `--stop-after` ends a sitting early); one [`TrainReport`].
//!
//! What a model adds (its samples, batches, losses and validation) is its `train.rs`
//! under `models/`; the keyframe baselines share theirs ([`baseline`]).

use std::time::Instant;

use candle_core::backprop::GradStore;
use candle_nn::VarMap;
use nrvlm_nn::{AdamW, RunFolder};
use nrvlm_sim::dataset::reader::RecordedEpisode;
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::data::InstructionSource;
use crate::error::{read_json, PolicyError, Result};

pub mod baseline;
mod interface;
mod log;
mod report;

pub(crate) use interface::{baseline_config, keyframe_sample};
pub use interface::{Baseline, BaselineConfig, BatchTexts, Data, Decoded, KeyframeSample, Outcome};
pub use log::{LogLine, Terms, Validation};
pub use report::{dtype_name, Phases, TrainReport};

/// What `train` is asked, for any model: the run's options and the flags that shape a
/// model (each model reads its own; the command line checks the common ones).
#[derive(Clone, Debug)]
pub struct TrainRequest {
    pub data: std::path::PathBuf,
    pub out: std::path::PathBuf,
    pub steps: u64,
    pub batch: usize,
    pub seed: u64,
    pub learning_rate: f64,
    pub warmup: u64,
    /// The sentence encoder folder (located).
    pub text_encoder: std::path::PathBuf,
    /// Training tasks (empty: the registry's train group).
    pub tasks: Vec<String>,
    pub checkpoint_every: u64,
    pub log_every: u64,
    pub stop_after: Option<u64>,
    pub val_every: u64,
    pub val_episodes_per_task: usize,
    /// Only the first N train episodes of each task (`bench`); None: all.
    pub episodes_per_task: Option<usize>,
    /// Data-parallel shards per batch, each on its own thread.
    pub shards: usize,
    pub device: candle_core::Device,
    /// What it computes in: f32, or bf16 / f16 with f32 weights and moments.
    pub dtype: candle_core::DType,
    pub flags: ModelFlags,
}

/// `train`'s flags that shape one model or another.
#[derive(Clone, Debug)]
pub struct ModelFlags {
    /// I-BC: the side the camera images are resampled to.
    pub image_size: usize,
    /// PerAct: voxels per axis.
    pub voxels: usize,
    /// NaturalVLM: input points per cloud.
    pub points: usize,
    /// NaturalVLM: with the prompt module.
    pub prompt_module: bool,
    /// Instruction positions Selection's position key tells apart.
    pub instruction_positions: usize,
    /// NaturalVLM: the heads read Selection's softmax-weighted mix, not its pick.
    pub heads_weighted: bool,
    /// NaturalVLM: the heads also read the goal.
    pub heads_read_goal: bool,
    /// NaturalVLM: Selection reads the actions taken so far.
    pub progress_input: bool,
    /// NaturalVLM: probability of the generic task name as the goal.
    pub generic_goal: f64,
}

/// Validation episodes per training task (the first of the val split), every model's.
pub const VAL_EPISODES_PER_TASK: usize = 10;

/// The training tasks: `--tasks` or every task of the registry's train group.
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

/// One optimizer step's work: the gradients (one store per data-parallel shard), the
/// batch's mean losses, how many samples it held and where its time went (seconds).
pub struct Stepped {
    pub grads: Vec<GradStore>,
    pub line: LogLine,
    pub samples: usize,
    pub phases: Phases,
}

/// What the loop asks of a model being trained.
pub trait Trainee: Sync {
    /// The gradients and losses of optimizer step `step`'s batch, a function of the
    /// run's seed and `step` only.
    fn step(&self, step: u64) -> Result<Stepped>;
    /// The validation figures of the model as it is now.
    fn validate(&self) -> Result<Validation>;
}

/// A run's `checkpoint/state.json`: the options a resume must repeat, and how far it got.
pub trait TrainState: Serialize + DeserializeOwned + Clone {
    fn steps_done(&self) -> u64;
    fn set_steps_done(&mut self, steps_done: u64);
    /// Whether `saved` was made with the options of this fresh state.
    fn resumes(&self, saved: &Self) -> bool;
    /// The options a state holds, in words (for the error when they differ).
    const OPTIONS: &'static str;
}

/// Resumes the checkpoint in `run` when there is one made with `fresh`'s options and the
/// same model configuration `config` (then drops the log lines past it: they will be
/// made again), else starts an empty log. Returns the steps already done.
pub fn start_or_resume<S: TrainState, C: PartialEq + DeserializeOwned>(
    run: &RunFolder,
    varmap: &mut VarMap,
    optim: &mut AdamW,
    fresh: &S,
    config: &C,
) -> Result<u64> {
    let Some(saved) = run.saved_state::<S>()? else {
        run.write_log::<LogLine>(&[])?;
        return Ok(0);
    };
    if !fresh.resumes(&saved) {
        return Err(PolicyError::Invalid(format!(
            "{}: the checkpoint was made with other options ({}); use another --out or the same options",
            run.state_path().display(),
            S::OPTIONS
        )));
    }
    let config_path = run.dir().join("config.json");
    let saved_config: C = read_json(&config_path)?;
    if &saved_config != config {
        return Err(PolicyError::Invalid(format!(
            "{}: the run was made with another model configuration",
            config_path.display()
        )));
    }
    let steps_done = saved.steps_done();
    run.load_checkpoint(varmap, optim, steps_done)?;
    run.keep_log_lines(|l| serde_json::from_str::<LogLine>(l).is_ok_and(|x| x.step <= steps_done))?;
    Ok(steps_done)
}

/// How the loop runs: the run's length, where this invocation starts and stops, the
/// learning-rate schedule and how often it logs, validates and saves.
pub struct LoopOptions {
    pub steps: u64,
    pub steps_done: u64,
    /// `--stop-after`, if any.
    pub stop_after: Option<u64>,
    pub learning_rate: f64,
    /// Linear warmup from 0 over these steps, then cosine decay to `final_lr_fraction`.
    pub warmup: u64,
    pub final_lr_fraction: f64,
    pub log_every: u64,
    pub val_every: u64,
    pub checkpoint_every: u64,
}

/// What the loop did in this invocation.
pub struct Fitted {
    /// The step it stopped after (`steps`, or `--stop-after`).
    pub end: u64,
    pub samples: usize,
    pub train_seconds: f64,
    /// The last step's loss (NaN when no step ran).
    pub last_loss: f64,
    /// Mean wall time per step, phase by phase (ms); None when no step ran.
    pub phases_ms: Option<Phases>,
}

/// Trains `trainee` from `o.steps_done` on: the optimizer step, a log line every
/// `log_every` steps, on validation steps and at the stop; validation every `val_every`
/// steps and at the run's end; a checkpoint (`state` at the steps done) every
/// `checkpoint_every` steps and at the stop.
pub fn fit<S: TrainState>(
    trainee: &dyn Trainee,
    run: &RunFolder,
    varmap: &VarMap,
    optim: &mut AdamW,
    state: &S,
    o: &LoopOptions,
    progress: &(dyn Fn(&str, u64, u64) + Sync),
) -> Result<Fitted> {
    let start = Instant::now();
    let end = o.stop_after.map_or(o.steps, |s| s.min(o.steps));
    let mut trained = 0usize;
    let mut sums = LogLine::default();
    let (mut in_window, mut window_samples) = (0u64, 0usize);
    let mut window = Instant::now();
    let mut last_loss = f64::NAN;
    let mut phases = Phases::default();
    for step in o.steps_done..end {
        let stepped = trainee.step(step)?;
        let loss = stepped.line.loss;
        if !loss.is_finite() {
            return Err(PolicyError::Invalid(format!(
                "step {step}: the loss is not finite"
            )));
        }
        optim.lr =
            nrvlm_nn::optim::warmup_cosine(o.learning_rate, step, o.steps, o.warmup, o.final_lr_fraction);
        let t = Instant::now();
        optim.step_sum(&stepped.grads)?;
        drop(stepped.grads);
        phases.add(&Phases {
            optimizer: t.elapsed().as_secs_f64(),
            ..stepped.phases
        });
        trained += stepped.samples;
        window_samples += stepped.samples;
        in_window += 1;
        sums = sums.add(&stepped.line);
        last_loss = loss;
        let now = step + 1;
        let validate = now % o.val_every == 0 || now == o.steps;
        if now % o.log_every == 0 || now == end || validate {
            let mut line = sums.scaled(1.0 / in_window as f64);
            line.step = now;
            line.samples_per_s = window_samples as f64 / window.elapsed().as_secs_f64().max(1e-9);
            line.learning_rate = optim.lr;
            if validate {
                progress("validating", now, o.steps);
                line.val = Some(trainee.validate()?);
            }
            run.append_log(&line)?;
            sums = LogLine::default();
            (in_window, window_samples) = (0, 0);
            window = Instant::now();
        }
        if now % o.checkpoint_every == 0 || now == end {
            let mut st = state.clone();
            st.set_steps_done(now);
            run.save_checkpoint(varmap, optim, &st)?;
        }
        progress("training", now, o.steps);
    }
    let ran = end.saturating_sub(o.steps_done);
    Ok(Fitted {
        end,
        samples: trained,
        train_seconds: start.elapsed().as_secs_f64(),
        last_loss,
        phases_ms: (ran > 0).then(|| phases.scaled(1e3 / ran as f64)),
    })
}

impl Fitted {
    /// The run's report from what every model has and `model`'s own fields; written as
    /// `train.json` when the run has finished (a stopped one resumes).
    pub fn report(
        &self,
        run: &RunFolder,
        o: &LoopOptions,
        common: ReportCommon,
        model: serde_json::Map<String, serde_json::Value>,
    ) -> Result<TrainReport> {
        let report = TrainReport {
            data: common.data,
            tasks: common.tasks,
            episodes: common.episodes,
            samples: common.samples,
            steps: o.steps,
            batch: common.batch,
            seed: common.seed,
            trainable_parameters: common.trainable_parameters,
            load_seconds: common.load_seconds,
            resumed_from: o.steps_done,
            train_seconds: self.train_seconds,
            samples_per_s: self.samples as f64 / self.train_seconds.max(1e-9),
            compute_dtype: dtype_name(common.dtype),
            phases_ms: self.phases_ms.clone(),
            model,
            provenance: Some(nrvlm_core::Provenance::current(
                env!("CARGO_PKG_NAME"),
                env!("CARGO_PKG_VERSION"),
            )),
        };
        if self.end == o.steps {
            run.write_json("train.json", &report)?;
        }
        Ok(report)
    }
}

/// The report's fields that the loop does not know.
pub struct ReportCommon {
    pub data: String,
    pub tasks: Vec<String>,
    pub episodes: usize,
    pub samples: usize,
    pub batch: usize,
    pub seed: u64,
    pub trainable_parameters: usize,
    pub load_seconds: f64,
    pub dtype: candle_core::DType,
}
