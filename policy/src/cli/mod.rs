//! The `nrvlm-policy` command line, in the library so the umbrella `nrvlm` binary mounts
//! the same subcommands (`nrvlm policy ...`). Output is printed only on success; errors
//! are one line on stderr with exit code 2.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use nrvlm_core::cli::progress_bar;

use nrvlm_core::records::{write_records, InstructionRecord};

use crate::config::PolicyConfig;
use crate::eval::{evaluate, EvalOptions, Method};
use crate::train::{to_json, train, TrainOptions};

pub mod bench;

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
    /// Write a control instruction file: references shuffled within episodes, or from another task.
    Perturb(PerturbArgs),
    /// Write a tiny random BERT in the MiniLM layout (tests, users without the weights).
    TinyEncoder(TinyArgs),
    /// Inference latency per step, training samples per second, peak memory.
    Bench(bench::BenchArgs),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    Text,
    Json,
    Markdown,
}

#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Without the prompt module (the paper's "w/o Pr").
    #[arg(long)]
    pub no_prompt: bool,
    #[arg(long, default_value_t = 2000)]
    pub steps: u64,
    /// Samples (steps of demos) per optimizer step.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 5e-4)]
    pub lr: f64,
    /// The sentence encoder folder (default: $NRVLM_MINILM_DIR, then the HF cache / hub).
    #[arg(long)]
    pub text_encoder: Option<PathBuf>,
    /// Training tasks (default: the eight train tasks).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// Input points per cloud.
    #[arg(long, default_value_t = 2048)]
    pub points: usize,
    #[arg(long, default_value_t = 100)]
    pub checkpoint_every: u64,
    #[arg(long, default_value_t = 10)]
    pub log_every: u64,
}

#[derive(Debug, Clone, Args)]
pub struct EvalArgs {
    /// The trained run folder (not needed with --method expert).
    #[arg(long)]
    pub run: Option<PathBuf>,
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long, default_value = "test")]
    pub split: String,
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    #[arg(long, default_value_t = 25)]
    pub episodes_per_task: usize,
    #[arg(long, default_value_t = 25)]
    pub max_steps: usize,
    /// Instruction JSONL (default: the split's references, one annotator per episode).
    #[arg(long)]
    pub instructions: Option<PathBuf>,
    /// Use an empty instruction where the file has none (else an error).
    #[arg(long)]
    pub allow_missing: bool,
    #[arg(long, value_enum, default_value_t = MethodArg::Policy)]
    pub method: MethodArg,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub text_encoder: Option<PathBuf>,
    /// Only the instruction-following accuracy on the recorded steps.
    #[arg(long)]
    pub no_rollouts: bool,
    /// Retry a collision-checked action that has no collision-free path with collisions
    /// ignored (as `nrvlm-sim replay` does, after PerAct's evaluation).
    #[arg(long)]
    pub retry_ignoring_collisions: bool,
    /// The column name in `table` (default: the run folder's name).
    #[arg(long)]
    pub label: Option<String>,
    /// Write the report here and one line per episode to <stem>.episodes.jsonl.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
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
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PerturbMode {
    /// Each episode's step instructions in another order (no step keeps its own).
    Shuffle,
    /// Each episode reads the instructions of an episode of another task.
    WrongTask,
}

#[derive(Debug, Clone, Args)]
pub struct PerturbArgs {
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long, default_value = "test")]
    pub split: String,
    #[arg(long, value_enum)]
    pub mode: PerturbMode,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Clone, Args)]
pub struct TinyArgs {
    #[arg(long)]
    pub out: PathBuf,
    /// The dataset whose references give the vocabulary.
    #[arg(long)]
    pub data: PathBuf,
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
        PolicyCommand::Perturb(a) => perturb_cmd(a),
        PolicyCommand::TinyEncoder(a) => tiny_cmd(a),
        PolicyCommand::Bench(a) => bench::run(a),
    }
}

fn train_cmd(a: &TrainArgs) -> Result<String> {
    if a.batch == 0 || a.steps == 0 || a.points < 64 || a.checkpoint_every == 0 || a.log_every == 0 {
        bail!(
            "--batch, --steps, --checkpoint-every and --log-every must be positive and --points at least 64"
        );
    }
    let mut config = PolicyConfig {
        prompt_module: !a.no_prompt,
        ..PolicyConfig::default()
    };
    config.pointnet.points = a.points;
    let mut level = a.points;
    for l in &mut config.pointnet.levels {
        // Keep the levels' centroid counts below the points they sample from.
        l.centroids = l.centroids.min(level / 2).max(1);
        level = l.centroids;
    }
    let text_encoder = crate::text_encoder::locate(a.text_encoder.as_deref())?;
    let opts = TrainOptions {
        data: a.data.clone(),
        out: a.out.clone(),
        config,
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
        if stage == "training" {
            bar.set_length(total);
            bar.set_position(done);
        } else {
            bar.set_message(format!("{stage} {done}/{total}"));
        }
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
        episodes_per_task: a.episodes_per_task,
        max_steps: a.max_steps,
        instructions: a.instructions.clone(),
        allow_missing: a.allow_missing,
        seed: a.seed,
        text_encoder: a.text_encoder.clone(),
        no_rollouts: a.no_rollouts,
        label: a.label.clone(),
        retry_ignoring_collisions: a.retry_ignoring_collisions,
    };
    if opts.method == Method::Policy && opts.run.is_none() {
        bail!("--run is required unless --method expert");
    }
    let bar = progress_bar(0, "episodes");
    let (report, episodes) = evaluate(&opts, &|done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })?;
    bar.finish_and_clear();
    if let Some(out) = &a.out {
        let stem = out.with_extension("");
        let lines: String = episodes
            .iter()
            .map(|e| format!("{}\n", serde_json::to_string(e).expect("serialises")))
            .collect();
        nrvlm_core::fs::write_atomic(
            &PathBuf::from(format!("{}.episodes.jsonl", stem.display())),
            lines.as_bytes(),
        )?;
        nrvlm_core::fs::write_atomic(out, &to_json(&report)?)?;
    }
    Ok(match a.format {
        Format::Json => String::from_utf8(to_json(&report)?)?,
        Format::Markdown => crate::table::markdown(std::slice::from_ref(&report)),
        Format::Text => crate::table::text(std::slice::from_ref(&report)),
    })
}

fn table_cmd(a: &TableArgs) -> Result<String> {
    let reports = crate::table::load_reports(&a.reports)?;
    Ok(match a.format {
        Format::Json => String::from_utf8(to_json(&reports)?)?,
        Format::Markdown => crate::table::markdown(&reports),
        Format::Text => crate::table::text(&reports),
    })
}

fn perturb_cmd(a: &PerturbArgs) -> Result<String> {
    let eps = crate::data::episodes(&a.data, &a.split, &[])?;
    let refs = crate::data::InstructionSource::references(&eps)?;
    let source = match a.mode {
        PerturbMode::Shuffle => "reference-shuffled",
        PerturbMode::WrongTask => "reference-wrong-task",
    };
    let mut records = Vec::new();
    for (i, ep) in eps.iter().enumerate() {
        let mut rng = nrvlm_core::Rng::named(a.seed, &ep.id);
        let n = ep.steps();
        // Where step k's instructions come from: (episode, step).
        let from: Vec<(usize, usize)> = match a.mode {
            PerturbMode::Shuffle => {
                // A random cyclic shift by 1..n-1 moves every step (n > 1).
                let shift = if n > 1 { 1 + rng.below(n - 1) } else { 0 };
                (0..n).map(|k| (i, (k + shift) % n)).collect()
            }
            PerturbMode::WrongTask => {
                let others: Vec<usize> = (0..eps.len())
                    .filter(|&j| eps[j].meta.task != ep.meta.task)
                    .collect();
                if others.is_empty() {
                    bail!("--mode wrong-task needs episodes of at least two tasks");
                }
                let j = others[rng.below(others.len())];
                let m = eps[j].steps();
                (0..n).map(|k| (j, k % m)).collect()
            }
        };
        for (k, (e, s)) in from.into_iter().enumerate() {
            for text in refs.all(&eps[e], s)? {
                records.push(InstructionRecord {
                    episode: ep.id.clone(),
                    step: k as u32,
                    text: text.clone(),
                    source: source.into(),
                    annotator: None,
                });
            }
        }
    }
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
    crate::tiny::write_tiny_bert(&a.out, &w, a.seed)?;
    Ok(format!(
        "tiny BERT ({} words) written to {}\n",
        w.len(),
        a.out.display()
    ))
}
