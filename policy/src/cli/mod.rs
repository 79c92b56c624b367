//! The `nrvlm-policy` command line, in the library so the umbrella `nrvlm` binary mounts
//! the same subcommands (`nrvlm policy ...`). Output is printed only on success; errors
//! are one line on stderr with exit code 2.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use nrvlm_core::cli::progress_bar;

use nrvlm_core::records::write_records;

use crate::controls::{control_records, Control};

use crate::config::{HeadsInstruction, PolicyConfig};
use crate::eval::{evaluate_shard, EpisodeResult, EvalOptions, EvalReport, Method};
use crate::train::{to_json, train, TrainOptions};

pub mod bench;
mod bench_baseline;

#[derive(Debug, Parser)]
#[command(
    name = "nrvlm-policy",
    version,
    about = "The NaturalVLM policy: train on a dataset's demos, evaluate by rollouts with any instruction source"
)]
pub struct PolicyCli {
    #[command(subcommand)]
    pub command: PolicyCommand,
}

#[derive(Debug, Subcommand)]
pub enum PolicyCommand {
    /// Train on the train split of the training tasks (resumes from --out).
    Train(TrainArgs),
    /// Roll the policy (or the expert replay) out on a split's episodes.
    Eval(EvalArgs),
    /// The paper's Table I layout from eval JSON files.
    Table(TableArgs),
    /// Join the reports of `eval --shard` runs into the report of the whole evaluation.
    Merge(MergeArgs),
    /// Write a control instruction file: references shuffled within episodes, from another
    /// task or variation, empty, or in an unseen spoken style.
    Perturb(PerturbArgs),
    /// Write a tiny random BERT in the MiniLM layout (tests, users without the weights).
    TinyEncoder(TinyArgs),
    /// Inference latency per step, training samples per second, peak memory.
    Bench(bench::BenchArgs),
}

/// Where `train` and `eval` run the policy.
#[derive(Debug, Clone, Args)]
pub struct DeviceArgs {
    /// cpu, cuda[:I] or metal[:I] (the latter two in builds with `--features cuda` /
    /// `metal`); weights and checkpoints made on one device load on any other.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// f32, bf16 or f16: what the layers compute in. The weights, AdamW moments, point
    /// coordinates (and the first layer that subtracts them), LayerNorm statistics,
    /// losses and outputs stay f32 (mixed precision); a run trained in one loads in any.
    #[arg(long, default_value = "f32")]
    pub dtype: String,
}

impl Default for DeviceArgs {
    fn default() -> Self {
        DeviceArgs {
            device: "cpu".into(),
            dtype: "f32".into(),
        }
    }
}

impl DeviceArgs {
    pub fn device(&self) -> Result<candle_core::Device> {
        Ok(nrvlm_nn::device::parse_device(&self.device)?)
    }

    pub fn dtype(&self) -> Result<candle_core::DType> {
        Ok(nrvlm_nn::device::parse_dtype(&self.dtype)?)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Text,
    Json,
    Markdown,
}

/// Which model `train` trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TrainMethod {
    /// The NaturalVLM policy (point clouds, Instruction Selection, affordance, prompts).
    Naturalvlm,
    /// I-BC, the BC-Z-like baseline: a FiLM CNN over the four RGB-D images and the goal.
    Ibc,
    /// I-BC + F: I-BC with the step instructions through Instruction Selection.
    IbcF,
    /// PerAct: a Perceiver over the voxelised fused cloud and the goal's tokens.
    Peract,
    /// PerAct + F: PerAct with the selected step instruction's tokens joining the goal's.
    PeractF,
}

#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    /// Dataset folder (made by `nrvlm-sim dataset`); training reads its train split, validation its val split.
    #[arg(long)]
    pub data: PathBuf,
    /// The model: naturalvlm, or the paper's baselines ibc / ibc-f (the cameras' RGB-D
    /// images at --image-size) and peract / peract-f (the fused cloud in --voxels^3
    /// voxels); the NaturalVLM-only options do not apply to the baselines.
    #[arg(long, value_enum, default_value_t = TrainMethod::Naturalvlm)]
    pub method: TrainMethod,
    /// I-BC: the side the 128 x 128 camera images are resampled to.
    #[arg(long, default_value_t = 128)]
    pub image_size: usize,
    /// PerAct: voxels per axis over its ~1 m box (PerAct's own: 100; a multiple of 4, the
    /// patch side).
    #[arg(long, default_value_t = 32)]
    pub voxels: usize,
    /// Run folder: config.json, model.safetensors, train-log.jsonl, checkpoint/ (resumed if it holds one).
    #[arg(long)]
    pub out: PathBuf,
    /// Without the prompt module (the paper's "w/o Pr").
    #[arg(long)]
    pub no_prompt: bool,
    /// Optimizer steps of the whole run (the learning-rate schedule spans them).
    #[arg(long, default_value_t = 8000)]
    pub steps: u64,
    /// Samples (steps of demos, drawn i.i.d., balanced across tasks) per optimizer step.
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    /// Seed of the initial weights, the batch draws, the augmentation and the point subsets.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Peak learning rate (after the warmup; cosine decay to 2% of it at the end).
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Linear warmup steps.
    #[arg(long, default_value_t = 300)]
    pub warmup: u64,
    /// Data-parallel shards per batch, each on its own thread (2 uses both cores of
    /// the reference machine).
    #[arg(long, default_value_t = 2)]
    pub shards: usize,
    /// Stop with a checkpoint after this many steps of the run (run the same command
    /// without it, or with a larger one, to resume).
    #[arg(long)]
    pub stop_after: Option<u64>,
    /// Validation (the val split's first episodes) every this many steps.
    #[arg(long, default_value_t = 500)]
    pub val_every: u64,
    /// The sentence encoder folder (default: $NRVLM_MINILM_DIR, then the HF cache / hub).
    #[arg(long)]
    pub text_encoder: Option<PathBuf>,
    /// Training tasks (default: the eight train tasks).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    #[command(flatten)]
    pub place: DeviceArgs,
    /// Input points per cloud.
    #[arg(long, default_value_t = 1024)]
    pub points: usize,
    /// Instruction positions Selection's learnt position key tells apart (later ones share
    /// the last); 1 gives every instruction the same key, so Selection must tell steps
    /// apart by their text and the agent state.
    #[arg(long, default_value_t = PolicyConfig::default().max_instructions)]
    pub instruction_positions: usize,
    /// What the affordance and actor nets read of the instructions: the one Selection
    /// picks, or (as runs before this option) Selection's softmax-weighted mix.
    #[arg(long, value_enum, default_value_t = HeadsArg::Selected)]
    pub heads: HeadsArg,
    /// The affordance and actor nets also read the high-level goal (as runs before this
    /// option); by default only the step instruction tells them the object and part.
    #[arg(long)]
    pub heads_read_goal: bool,
    /// Selection does not read how many actions the agent has taken (as runs before
    /// this option; the paper's 4-d state only).
    #[arg(long)]
    pub no_progress_input: bool,
    /// Probability that a training sample's high-level goal is the task's generic name.
    #[arg(long, default_value_t = crate::train::Schedule::default().generic_goal)]
    pub generic_goal: f64,
    /// Write checkpoint/ (weights, optimizer moments, state) every this many steps.
    #[arg(long, default_value_t = 100)]
    pub checkpoint_every: u64,
    /// Append a line to train-log.jsonl every this many steps.
    #[arg(long, default_value_t = 20)]
    pub log_every: u64,
}

#[derive(Debug, Clone, Args)]
pub struct EvalArgs {
    /// The trained run folder (not needed with --method expert).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// Dataset folder (made by `nrvlm-sim dataset`).
    #[arg(long)]
    pub data: PathBuf,
    /// Split whose episodes are rolled out: train, val or test.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Comma-separated task names (default: every task of the split).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// The first N test episodes of each task (default: 25, or all a task has if fewer;
    /// given explicitly, a task with fewer is an error).
    #[arg(long)]
    pub episodes_per_task: Option<usize>,
    /// Actions per rollout (RLBench and the paper: 25).
    #[arg(long, default_value_t = 25)]
    pub max_steps: usize,
    /// Instruction JSONL (default: the split's references, one annotator per episode).
    #[arg(long)]
    pub instructions: Option<PathBuf>,
    /// Use an empty instruction where the file has none (else an error).
    #[arg(long)]
    pub allow_missing: bool,
    /// policy: the trained run; expert: the recorded demo's actions replayed (an upper bound).
    #[arg(long, value_enum, default_value_t = MethodArg::Policy)]
    pub method: MethodArg,
    /// Seed of the point subsets the policy sees and of which annotator gives each episode's references.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The sentence encoder folder (default: $NRVLM_MINILM_DIR, then the HF cache / hub).
    #[arg(long)]
    pub text_encoder: Option<PathBuf>,
    /// Only the instruction-following accuracy on the recorded steps.
    #[arg(long)]
    pub no_rollouts: bool,
    /// Retry a collision-checked action that has no collision-free path with collisions
    /// ignored (as `nrvlm-sim replay` does, after PerAct's evaluation).
    #[arg(long)]
    pub retry_ignoring_collisions: bool,
    /// Feed the task's generic name ("open drawer") as the high-level instruction, so
    /// the variation must come from the step instructions (a control).
    #[arg(long)]
    pub generic_goal: bool,
    /// The column name in `table` (default: the run folder's name).
    #[arg(long)]
    pub label: Option<String>,
    /// Write the report here and one line per episode to <stem>.episodes.jsonl.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run only episodes I, I+N, ... of the evaluation (0 <= I < N), e.g. one task of a
    /// Slurm array; `merge` joins the N reports into the whole run's.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Also film the rollouts of the first N episodes of each task: the front and wrist
    /// cameras side by side, 10 Hz, one GIF per episode in <out stem>.videos/ (needs --out).
    #[arg(long, value_name = "N")]
    pub videos: Option<usize>,
    #[command(flatten)]
    pub place: DeviceArgs,
    /// text: a summary table; json: the report; markdown: the table for a README.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum HeadsArg {
    Selected,
    Weighted,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    Policy,
    Expert,
}

#[derive(Debug, Clone, Args)]
pub struct TableArgs {
    /// Eval reports (`eval --out`).
    #[arg(required = true)]
    pub reports: Vec<PathBuf>,
    /// Also each report's outcomes by task: failure kinds and the failing action's index.
    #[arg(long)]
    pub failures: bool,
    /// Also the paper's Table I: its six methods in its order, each report of a method
    /// (told by its run: NaturalVLM with or without the prompt module, I-BC, PerAct, each
    /// + F) with its average over its tasks beside the paper's.
    #[arg(long)]
    pub paper: bool,
    /// Also, per report, where its rollouts leave the demos of dataset DIR: per task and
    /// demo step, the rollouts that reached it (an action selected for it), the median
    /// distance of the first such action from the demo's, its gripper state against the
    /// demo's.
    #[arg(long, value_name = "DIR")]
    pub steps: Option<PathBuf>,
    /// With --steps: these tasks only (comma-separated; default every task reported).
    #[arg(long, value_delimiter = ',', requires = "steps")]
    pub tasks: Vec<String>,
    /// text: an aligned table; json: every row with its intervals and tests; markdown.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Debug, Clone, Args)]
pub struct MergeArgs {
    /// The shards' reports (`eval --shard I/N --out FILE`), each with its episodes JSONL beside it.
    #[arg(required = true, value_name = "REPORT")]
    pub reports: Vec<PathBuf>,
    /// Write the merged report here and its episodes to <stem>.episodes.jsonl.
    #[arg(long)]
    pub out: PathBuf,
    /// text: a summary table; json: the report; markdown: the table for a README.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PerturbMode {
    /// Each episode's step instructions in another order (no step keeps its own).
    Shuffle,
    /// Each episode reads the instructions of an episode of another task.
    WrongTask,
    /// Each episode reads the instructions of an episode of another variation of its task.
    WrongVariation,
    /// Every step instruction empty (only the high-level goal is left).
    Empty,
    /// A phrasing no synthetic annotator uses: plain spoken English with pronouns, from
    /// each step's verb ("grab onto it", "drag it back toward yourself").
    Spoken,
    /// Degradation (needs --level): each word dropped with probability LEVEL.
    WordDropout,
    /// Degradation (needs --level): each object or part word replaced by another of the task's.
    NounSwap,
    /// Degradation (needs --level): each action word replaced by another action's verb.
    VerbSwap,
    /// Degradation (needs --level): each step trades its instructions with the next one's.
    OrderSwap,
    /// Degradation (needs --level): each word with synonyms in the grounding lexicon replaced by one.
    Paraphrase,
}

#[derive(Debug, Clone, Args)]
pub struct PerturbArgs {
    /// Dataset folder whose references are perturbed.
    #[arg(long)]
    pub data: PathBuf,
    /// Split whose episodes get instructions: train, val or test.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// What is done to the references.
    #[arg(long, value_enum)]
    pub mode: PerturbMode,
    /// The degradation level in [0, 1] (the degradation modes only).
    #[arg(long)]
    pub level: Option<f64>,
    /// Seed of every random choice of the perturbation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Instruction JSONL to write (for `eval --instructions`).
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Clone, Args)]
pub struct TinyArgs {
    /// Folder to write (config.json, model.safetensors, tokenizer.json).
    #[arg(long)]
    pub out: PathBuf,
    /// The dataset whose references give the vocabulary.
    #[arg(long)]
    pub data: PathBuf,
    /// Seed of the random weights.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn main_with_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    nrvlm_core::cli::main_with(args, run)
}

pub fn run(cli: &PolicyCli) -> Result<String> {
    match &cli.command {
        PolicyCommand::Train(a) => train_cmd(a),
        PolicyCommand::Eval(a) => eval_cmd(a),
        PolicyCommand::Table(a) => table_cmd(a),
        PolicyCommand::Merge(a) => merge_cmd(a),
        PolicyCommand::Perturb(a) => perturb_cmd(a),
        PolicyCommand::TinyEncoder(a) => tiny_cmd(a),
        PolicyCommand::Bench(a) => bench::run(a),
    }
}

/// A trainer's progress on the bar: the steps of training, a message for the stages before.
fn show_training(bar: &indicatif::ProgressBar, stage: &str, done: u64, total: u64) {
    if stage == "training" {
        bar.set_length(total);
        bar.set_position(done);
    } else {
        bar.set_message(format!("{stage} {done}/{total}"));
    }
}

/// Trains one of the paper's baselines (I-BC, PerAct, each with or without + F).
fn train_baseline_cmd(a: &TrainArgs) -> Result<String> {
    let fine_grained = matches!(a.method, TrainMethod::IbcF | TrainMethod::PeractF);
    let report = if matches!(a.method, TrainMethod::Ibc | TrainMethod::IbcF) {
        let config = crate::ibc::IbcConfig {
            image_size: a.image_size,
            fine_grained,
            max_instructions: a.instruction_positions,
            ..crate::ibc::IbcConfig::default()
        };
        config
            .validate()
            .map_err(|e| anyhow::anyhow!("--image-size {}: {e}", a.image_size))?;
        let bar = progress_bar(a.steps, "steps");
        let report = crate::ibc_train::train_ibc(&baseline_options(a, config)?, &|stage, done, total| {
            show_training(&bar, stage, done, total)
        })?;
        bar.finish_and_clear();
        report
    } else {
        let config = crate::peract::PerActConfig {
            grid: a.voxels,
            fine_grained,
            max_instructions: a.instruction_positions,
            ..crate::peract::PerActConfig::default()
        };
        config
            .validate()
            .map_err(|e| anyhow::anyhow!("--voxels {}: {e}", a.voxels))?;
        let bar = progress_bar(a.steps, "steps");
        let report =
            crate::peract_train::train_peract(&baseline_options(a, config)?, &|stage, done, total| {
                show_training(&bar, stage, done, total)
            })?;
        bar.finish_and_clear();
        report
    };
    Ok(String::from_utf8(to_json(&report)?)?)
}

fn baseline_options<C>(a: &TrainArgs, config: C) -> Result<crate::baseline_train::BaselineTrainOptions<C>> {
    Ok(crate::baseline_train::BaselineTrainOptions {
        data: a.data.clone(),
        out: a.out.clone(),
        config,
        steps: a.steps,
        batch: a.batch,
        seed: a.seed,
        learning_rate: a.lr,
        warmup: a.warmup,
        text_encoder: nrvlm_nn::text::locate(a.text_encoder.as_deref())?,
        tasks: a.tasks.clone(),
        checkpoint_every: a.checkpoint_every,
        log_every: a.log_every,
        stop_after: a.stop_after,
        val_every: a.val_every,
        val_episodes_per_task: crate::train::Schedule::default().val_episodes_per_task,
        device: a.place.device()?,
        dtype: a.place.dtype()?,
        shards: a.shards,
        episodes_per_task: None,
    })
}

fn train_cmd(a: &TrainArgs) -> Result<String> {
    if a.batch == 0
        || a.steps == 0
        || a.points < 64
        || a.checkpoint_every == 0
        || a.log_every == 0
        || a.shards == 0
        || a.val_every == 0
        || a.instruction_positions == 0
        || !(0.0..=1.0).contains(&a.generic_goal)
    {
        bail!(
            "--batch, --steps, --shards, --val-every, --checkpoint-every, --log-every and \
             --instruction-positions must be positive, --points at least 64 and \
             --generic-goal in [0, 1]"
        );
    }
    if a.method != TrainMethod::Naturalvlm {
        return train_baseline_cmd(a);
    }
    let mut config = PolicyConfig {
        prompt_module: !a.no_prompt,
        max_instructions: a.instruction_positions,
        heads_instruction: match a.heads {
            HeadsArg::Selected => HeadsInstruction::Selected,
            HeadsArg::Weighted => HeadsInstruction::Weighted,
        },
        heads_read_goal: a.heads_read_goal,
        progress_input: !a.no_progress_input,
        ..PolicyConfig::default()
    };
    config.pointnet.points = a.points;
    let mut level = a.points;
    for l in &mut config.pointnet.levels {
        // Keep the levels' centroid counts below the points they sample from.
        l.centroids = l.centroids.min(level / 2).max(1);
        level = l.centroids;
    }
    let text_encoder = nrvlm_nn::text::locate(a.text_encoder.as_deref())?;
    let opts = TrainOptions {
        data: a.data.clone(),
        out: a.out.clone(),
        config,
        schedule: crate::train::Schedule {
            warmup: a.warmup,
            val_every: a.val_every,
            generic_goal: a.generic_goal,
            stored_points: (2 * a.points).max(crate::train::Schedule::default().stored_points),
            ..crate::train::Schedule::default()
        },
        shards: a.shards,
        stop_after: a.stop_after,
        device: a.place.device()?,
        dtype: a.place.dtype()?,
        steps: a.steps,
        batch: a.batch,
        seed: a.seed,
        learning_rate: a.lr,
        text_encoder,
        tasks: a.tasks.clone(),
        checkpoint_every: a.checkpoint_every,
        log_every: a.log_every,
    };
    let bar = progress_bar(a.steps, "steps");
    let report = train(&opts, &|stage, done, total| {
        show_training(&bar, stage, done, total)
    })?;
    bar.finish_and_clear();
    Ok(String::from_utf8(to_json(&report)?)?)
}

fn eval_cmd(a: &EvalArgs) -> Result<String> {
    let opts = EvalOptions {
        method: match a.method {
            MethodArg::Policy => Method::Policy,
            MethodArg::Expert => Method::Expert,
        },
        run: a.run.clone(),
        data: a.data.clone(),
        split: a.split.clone(),
        tasks: a.tasks.clone(),
        episodes_per_task: a.episodes_per_task.unwrap_or(25),
        max_steps: a.max_steps,
        instructions: a.instructions.clone(),
        allow_missing: a.allow_missing,
        seed: a.seed,
        text_encoder: a.text_encoder.clone(),
        no_rollouts: a.no_rollouts,
        label: a.label.clone(),
        retry_ignoring_collisions: a.retry_ignoring_collisions,
        generic_goal: a.generic_goal,
        videos: match (a.videos, &a.out) {
            (None, _) => None,
            (Some(0), _) => bail!("--videos must be at least 1"),
            (Some(_), None) => bail!("--videos needs --out (the videos go to <out stem>.videos/)"),
            (Some(n), Some(out)) => Some(crate::video::Videos {
                per_task: n,
                dir: PathBuf::from(format!("{}.videos", out.with_extension("").display())),
            }),
        },
        device: a.place.device()?,
        dtype: a.place.dtype()?,
    };
    if opts.method == Method::Policy && opts.run.is_none() {
        bail!("--run is required unless --method expert");
    }
    if let Some(n) = a.episodes_per_task {
        // Asked for explicitly: a report of fewer would not be the experiment asked for.
        let all = crate::data::episodes(&opts.data, &opts.split, &opts.tasks)?;
        for task in nrvlm_sim::tasks::ALL {
            let held = all.iter().filter(|e| e.meta.task == task.name()).count();
            if held > 0 && held < n {
                bail!(
                    "--episodes-per-task {n}, but the {} split holds {held} episode{} of {} (leave the \
                     flag out to take all there are)",
                    opts.split,
                    if held == 1 { "" } else { "s" },
                    task.name()
                );
            }
        }
    }
    let shard = a.shard.as_deref().map(nrvlm_core::cli::parse_shard).transpose()?;
    let bar = progress_bar(0, "episodes");
    let (report, episodes) = evaluate_shard(&opts, shard, &|done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })?;
    bar.finish_and_clear();
    if let Some(out) = &a.out {
        write_report(out, &report, &episodes)?;
    }
    print_report(&report, a.format)
}

/// The report and, beside it, one line per episode (each written atomically).
fn write_report(out: &std::path::Path, report: &EvalReport, episodes: &[EpisodeResult]) -> Result<()> {
    let lines: String = episodes
        .iter()
        .map(|e| format!("{}\n", serde_json::to_string(e).expect("serialises")))
        .collect();
    nrvlm_core::fs::write_atomic(&crate::table::episodes_path(out), lines.as_bytes())?;
    nrvlm_core::fs::write_atomic(out, &to_json(report)?)?;
    Ok(())
}

fn merge_cmd(a: &MergeArgs) -> Result<String> {
    let mut shards = Vec::new();
    let mut lines = Vec::new();
    for path in &a.reports {
        let report: EvalReport = nrvlm_core::fs::read_json(path)?;
        let Some(rows) = crate::table::load_episode_lines(path)? else {
            bail!(
                "{}: no per-episode results beside it ({})",
                path.display(),
                crate::table::episodes_path(path).display()
            );
        };
        let (episodes, written): (Vec<_>, Vec<_>) = rows.into_iter().unzip();
        lines.push(written);
        shards.push((report, episodes));
    }
    let (report, order) = crate::eval::merge(shards)?;
    let merged: String = order.iter().map(|&(s, i)| format!("{}\n", lines[s][i])).collect();
    nrvlm_core::fs::write_atomic(&crate::table::episodes_path(&a.out), merged.as_bytes())?;
    nrvlm_core::fs::write_atomic(&a.out, &to_json(&report)?)?;
    print_report(&report, a.format)
}

fn print_report(report: &EvalReport, format: Format) -> Result<String> {
    Ok(match format {
        Format::Json => String::from_utf8(to_json(report)?)?,
        Format::Markdown => crate::table::markdown(std::slice::from_ref(report), &[]),
        Format::Text => crate::table::text(std::slice::from_ref(report), &[]),
    })
}

fn table_cmd(a: &TableArgs) -> Result<String> {
    let reports = crate::table::load_reports(&a.reports)?;
    let episodes = a
        .reports
        .iter()
        .map(|p| crate::table::load_episodes(p))
        .collect::<crate::Result<Vec<_>>>()?;
    let paired = crate::table::paired(&reports, &episodes);
    let mut out = match a.format {
        Format::Json => {
            let mut v = serde_json::json!({
                "format": "nrvlm-policy-table/1",
                "reports": reports,
                "paired_with_first": paired,
            });
            if a.paper {
                let (header, rows) = crate::table::paper_rows(&reports);
                v["table_i"] = serde_json::json!({"header": header, "rows": rows});
            }
            if let Some(data) = &a.steps {
                let mut by_report = serde_json::Map::new();
                for (r, eps) in reports.iter().zip(&episodes) {
                    if let Some(eps) = eps {
                        let rows = crate::step_errors::step_errors(eps, data, &a.tasks)?;
                        by_report.insert(r.label.clone(), serde_json::to_value(rows)?);
                    }
                }
                v["steps"] = serde_json::Value::Object(by_report);
            }
            String::from_utf8(to_json(&v)?)?
        }
        Format::Markdown => crate::table::markdown(&reports, &paired),
        Format::Text => crate::table::text(&reports, &paired),
    };
    if a.paper && a.format != Format::Json {
        let (h, rows) = crate::table::paper_rows(&reports);
        out.push_str(
            "\nTable I, average over each report's tasks beside the paper's (15 tasks, 25 episodes each):\n",
        );
        out.push_str(&match a.format {
            Format::Markdown => crate::table::markdown_table(&h, &rows),
            _ => nrvlm_core::Table::new(h).with_rows(rows).render(),
        });
    }
    if a.failures && a.format != Format::Json {
        for (r, eps) in reports.iter().zip(&episodes) {
            let Some(eps) = eps else { continue };
            let (h, rows) = crate::table::failure_rows(eps);
            out.push_str(&format!("\noutcomes of {}:\n", r.label));
            out.push_str(&match a.format {
                Format::Markdown => crate::table::markdown_table(&h, &rows),
                _ => nrvlm_core::Table::new(h).right_aligned().with_rows(rows).render(),
            });
        }
    }
    if let (Some(data), true) = (&a.steps, a.format != Format::Json) {
        for (r, eps) in reports.iter().zip(&episodes) {
            let Some(eps) = eps else { continue };
            let rows = crate::step_errors::step_errors(eps, data, &a.tasks)?;
            let (h, rows) = crate::step_errors::step_error_rows(&rows);
            out.push_str(&format!("\nsteps of {} against the demos:\n", r.label));
            out.push_str(&match a.format {
                Format::Markdown => crate::table::markdown_table(&h, &rows),
                _ => nrvlm_core::Table::new(h).with_rows(rows).render(),
            });
        }
    }
    Ok(out)
}

fn perturb_cmd(a: &PerturbArgs) -> Result<String> {
    use crate::degrade::{check_level, degraded_records, Degradation};
    let name = a
        .mode
        .to_possible_value()
        .map(|v| v.get_name().to_string())
        .unwrap_or_default();
    let degradation = match a.mode {
        PerturbMode::WordDropout => Some(Degradation::WordDropout),
        PerturbMode::NounSwap => Some(Degradation::NounSwap),
        PerturbMode::VerbSwap => Some(Degradation::VerbSwap),
        PerturbMode::OrderSwap => Some(Degradation::OrderSwap),
        PerturbMode::Paraphrase => Some(Degradation::Paraphrase),
        _ => None,
    };
    // The flags are checked before the dataset is read.
    let degradation = match (degradation, a.level) {
        (Some(d), Some(level)) => Some((d, check_level(level)?)),
        (Some(_), None) => bail!("--mode {name} needs --level (in [0, 1])"),
        (None, Some(_)) => bail!("--level applies to the degradation modes only, not to --mode {name}"),
        (None, None) => None,
    };
    let eps = crate::data::episodes(&a.data, &a.split, &[])?;
    let refs = crate::data::InstructionSource::references(&eps)?;
    let records = match degradation {
        Some((d, level)) => {
            let grounding = nrvlm_metrics::Grounding::bundled();
            degraded_records(d, level, grounding.lexicon(), &eps, &refs, a.seed)?
        }
        None => {
            let control = match a.mode {
                PerturbMode::Shuffle => Control::Shuffle,
                PerturbMode::WrongTask => Control::WrongTask,
                PerturbMode::WrongVariation => Control::WrongVariation,
                PerturbMode::Empty => Control::Empty,
                _ => Control::Spoken,
            };
            control_records(control, &eps, &refs, a.seed)?
        }
    };
    write_records(&a.out, &records)?;
    Ok(format!(
        "{} instructions for {} episodes written to {}\n",
        records.len(),
        eps.len(),
        a.out.display()
    ))
}

fn tiny_cmd(a: &TinyArgs) -> Result<String> {
    let eps = crate::data::episodes(&a.data, "train", &[])?;
    let refs = crate::data::InstructionSource::references(&eps)?;
    let mut words: Vec<String> = Vec::new();
    for v in refs.texts.values() {
        for t in v {
            words.extend(crate::prompt::words(t));
        }
    }
    for ep in &eps {
        words.extend(crate::prompt::words(&ep.meta.description));
    }
    words.sort();
    words.dedup();
    let w: Vec<&str> = words.iter().map(String::as_str).collect();
    nrvlm_nn::text::tiny::write_tiny_bert(&a.out, &w, a.seed)?;
    Ok(format!(
        "tiny BERT ({} words) written to {}\n",
        w.len(),
        a.out.display()
    ))
}
