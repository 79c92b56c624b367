//! The `nrvlm-metrics` command line, in the library so the umbrella `nrvlm`
//! binary can mount the same subcommands (`nrvlm metrics bleu ...`).
//!
//! Every command computes its whole output before printing it, so a failure
//! leaves nothing on stdout; errors are one line on stderr with exit code 2.

mod bench;
mod commands;
pub use score::{render_rows, score_all, MetricRow};
mod compare;
pub mod grounded;
mod score;
pub mod source_table;

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};
pub use nrvlm_core::cli::{exit_for_clap_error, finish, Format, FormatArgs};

use crate::input::LoadedCorpus;
use crate::significance::{DEFAULT_BOOTSTRAP_SAMPLES, DEFAULT_SEED};

#[derive(Debug, Parser)]
#[command(
    name = "nrvlm-metrics",
    version,
    about = "BLEU, ROUGE, chrF, TER and CIDEr-D exactly as sacrebleu 2.6.0, nltk 3.10, rouge-score 0.1.2 and \
             pycocoevalcap 1.2 compute them",
    long_about = "BLEU, ROUGE, chrF, TER and CIDEr-D exactly as sacrebleu 2.6.0, nltk 3.10, rouge-score 0.1.2 and \
                  pycocoevalcap 1.2 compute them, each with a signature that says how it was computed.\n\n\
                  HYP and REF are plain text (one segment per line, all files the same number of lines, `-` \
                  reads stdin) or instruction JSONL (by the .jsonl extension; records joined on (episode, \
                  step), several reference records per step allowed). Scores are on the 0-100 scale."
)]
pub struct MetricsCli {
    #[command(subcommand)]
    pub command: MetricsCommand,
}

#[derive(Debug, Subcommand)]
pub enum MetricsCommand {
    /// Corpus BLEU (sacrebleu by default, or nltk), optionally per segment.
    Bleu(commands::BleuArgs),
    /// ROUGE-1, ROUGE-2, ROUGE-L and ROUGE-Lsum as rouge-score (means over segments).
    Rouge(commands::RougeArgs),
    /// chrF (or chrF++ with --word-order 2) as sacrebleu.
    Chrf(commands::ChrfArgs),
    /// TER as sacrebleu.
    Ter(commands::TerArgs),
    /// BLEU-1..4 and CIDEr-D as pycocoevalcap, on whitespace tokens as given.
    Coco(score::CocoArgs),
    /// Every metric in one table.
    Score(score::ScoreArgs),
    /// Paired significance test of one or more systems against a baseline.
    Compare(compare::CompareArgs),
    /// Time our metrics against the Python libraries on a generated corpus.
    Bench(bench::BenchArgs),
    /// The generator-vs-reference table (paper Table II): BLEU, nltk BLEU, ROUGE-L F per source,
    /// train and novel tasks, with bootstrap 95% intervals.
    Table(source_table::TableArgs),
    /// Grounded step accuracy: does each instruction name its step's action, object, part
    /// and gripper change (against `nrvlm-sim facts`, not reference text)?
    Grounded(grounded::GroundedArgs),
}

/// Hypothesis and reference files.
#[derive(Debug, Clone, Args)]
pub struct InputArgs {
    /// Hypotheses: plain text (one per line, `-` for stdin) or instruction JSONL.
    #[arg(long, value_name = "HYP")]
    pub hyp: PathBuf,
    /// References (repeat for several reference streams / files).
    #[arg(long = "ref", value_name = "REF", required = true)]
    pub refs: Vec<PathBuf>,
    /// Refuse segments of more words than this (TER and ROUGE-L take time and memory
    /// quadratic in a segment's length).
    #[arg(long, value_name = "N", default_value_t = crate::input::DEFAULT_MAX_SEGMENT_WORDS)]
    pub max_segment_words: usize,
}

/// Bootstrap confidence intervals, as sacrebleu's `--confidence`.
#[derive(Debug, Clone, Args)]
pub struct ConfidenceArgs {
    /// Report a 95% bootstrap confidence interval.
    #[arg(long)]
    pub confidence: bool,
    /// Bootstrap resamples (at most 1,000,000).
    #[arg(long, value_name = "N", default_value_t = DEFAULT_BOOTSTRAP_SAMPLES,
          value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=MAX_RESAMPLES as u64))]
    pub confidence_n: usize,
    /// Seed of the resampling (numpy `default_rng`, as sacrebleu's SACREBLEU_SEED).
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
}

/// The most bootstrap resamples or randomization trials a command runs (each costs a
/// pass over the corpus' statistics).
pub const MAX_RESAMPLES: usize = 1_000_000;

/// Runs a parsed command and returns what it prints on stdout.
pub fn run(cli: &MetricsCli) -> anyhow::Result<String> {
    match &cli.command {
        MetricsCommand::Bleu(a) => commands::bleu(a),
        MetricsCommand::Rouge(a) => commands::rouge(a),
        MetricsCommand::Chrf(a) => commands::chrf(a),
        MetricsCommand::Ter(a) => commands::ter(a),
        MetricsCommand::Coco(a) => score::coco(a),
        MetricsCommand::Score(a) => score::score(a),
        MetricsCommand::Compare(a) => compare::compare(a),
        MetricsCommand::Bench(a) => bench::bench(a),
        MetricsCommand::Table(a) => source_table::table(a),
        MetricsCommand::Grounded(a) => grounded::grounded(a),
    }
}

/// Parses `args` (clap errors become one line), runs, prints; returns the exit code.
pub fn main_with_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    nrvlm_core::cli::main_with(args, run)
}

/// How to name segment `i` in messages: its (episode, step) or its line.
pub(crate) fn segment_label(loaded: &LoadedCorpus, i: usize) -> String {
    match &loaded.keys {
        Some(keys) => format!("episode '{}' step {}", keys[i].0, keys[i].1),
        None => format!("line {}", i + 1),
    }
}

pub(crate) fn to_json(v: &serde_json::Value) -> String {
    nrvlm_core::cli::json_pretty(v)
}
