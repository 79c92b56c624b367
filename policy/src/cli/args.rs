//! The arguments of `nrvlm-policy`'s subcommands (clap derive); [`super::run`] carries them out.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, Parser, Subcommand, ValueEnum};

use super::bench;
use crate::models::naturalvlm::config::PolicyConfig;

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

/// `train --method` / `bench --method`: the registry's methods ([`crate::models::MODELS`]).
pub(crate) fn method_parser() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(
        crate::models::methods().map(|(name, help)| clap::builder::PossibleValue::new(name).help(help)),
    )
}

#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    /// Dataset folder (made by `nrvlm-sim dataset`); training reads its train split, validation its val split.
    #[arg(long)]
    pub data: PathBuf,
    /// The model: naturalvlm, or the paper's baselines ibc / ibc-f (the cameras' RGB-D
    /// images at --image-size) and peract / peract-f (the fused cloud in --voxels^3
    /// voxels); the NaturalVLM-only options do not apply to the baselines.
    #[arg(long, default_value = "naturalvlm", value_parser = method_parser())]
    pub method: String,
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
    #[arg(long, default_value_t = crate::models::naturalvlm::train::Schedule::default().generic_goal)]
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
    /// Eval reports (`eval --out`); each is paired with the first, episode by episode (the
    /// same episode and scene seed), for the sign test.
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
    /// The spoken phrasings with each step's object and part named in place of "it"
    /// ("grab onto the handle of the top drawer"): new words, the references' information.
    SpokenNamed,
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
