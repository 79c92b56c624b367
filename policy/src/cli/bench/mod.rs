//! `nrvlm-policy bench`: a model's speed and memory. NaturalVLM's figures phase by phase
//! ([`naturalvlm`]), the baselines' from a short run from scratch ([`baseline`]); what
//! both report the same way is here.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;

mod baseline;
mod naturalvlm;

pub use baseline::BaselineBenchReport;
pub use naturalvlm::{BenchReport, Phases, Stats};

#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// The model timed: naturalvlm, or the baselines (ibc, ibc-f, peract, peract-f: a short
    /// run from scratch at the default configuration; --run, --shards and --no-prompt do
    /// not apply).
    #[arg(long, default_value = "naturalvlm", value_parser = super::method_parser())]
    pub method: String,
    /// A trained run (default: a freshly initialised policy of the default configuration).
    #[arg(long)]
    pub run: Option<PathBuf>,
    /// The dataset whose test episodes give observations and whose train episodes the
    /// training steps.
    #[arg(long)]
    pub data: PathBuf,
    /// The sentence encoder folder (default: $NRVLM_MINILM_DIR, then the HF cache / hub).
    #[arg(long)]
    pub text_encoder: Option<PathBuf>,
    /// Timed inference calls.
    #[arg(long, default_value_t = 30)]
    pub repeats: usize,
    /// Timed training steps, after three untimed ones that warm caches and memory.
    #[arg(long, default_value_t = 10)]
    pub train_steps: usize,
    /// Samples per timed training step.
    #[arg(long, default_value_t = 32)]
    pub batch: usize,
    /// Data-parallel shards of a training batch (as `train --shards`).
    #[arg(long, default_value_t = 2)]
    pub shards: usize,
    /// Train episodes to draw from (per task, the first of the split).
    #[arg(long, default_value_t = 4)]
    pub episodes_per_task: usize,
    /// Time the policy without the prompt module.
    #[arg(long)]
    pub no_prompt: bool,
    /// text: a table of phases; json: the report.
    #[arg(long, value_enum, default_value_t = crate::cli::Format::Text)]
    pub format: crate::cli::Format,
}

/// Training steps run before the timed ones: the first steps of a process fault in the
/// allocator's memory (the kernel zeroing fresh pages was a third of the first steps'
/// time, perf), which a real run pays once in thousands of steps.
const WARMUP_STEPS: usize = 3;

pub fn run(a: &BenchArgs) -> Result<String> {
    if a.repeats == 0 || a.batch == 0 || a.train_steps == 0 || a.shards == 0 {
        bail!("--repeats, --batch, --train-steps and --shards must be positive");
    }
    match a.method.as_str() {
        "naturalvlm" => naturalvlm::run(a),
        _ => baseline::run(a),
    }
}

/// Peak resident memory (Linux `VmHWM`), in MB.
pub fn peak_rss_mb() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}
