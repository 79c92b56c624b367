//! The demo's ablate stage: `nrvlm ablate` on the simulated episodes with the bundled
//! policy and a few sources (the synthetic references, empty step instructions, and
//! word dropout at two levels), so the demo ends with the dose-response and the
//! success-vs-BLEU figures. Runs only when the policy stage ran (it needs MiniLM).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nrvlm_core::cli::Format;

use crate::ablate::{run_ablation, AblateArgs, AblationReport};

pub const SOURCES: [&str; 4] = [
    "references=references",
    "empty=control:empty",
    "dropout-0.3=degrade:word-dropout:0.3",
    "dropout-0.6=degrade:word-dropout:0.6",
];

/// Runs the ablation into `out` with the policy run the policy stage wrote.
pub fn run(episodes: &Path, run: &Path, out: &Path, seed: u64) -> Result<AblationReport> {
    let encoder = nrvlm_nn::text::locate(None)?;
    let args = AblateArgs {
        data: Some(episodes.to_path_buf()),
        run: Some(run.to_path_buf()),
        out: Some(out.to_path_buf()),
        split: Some(super::DEMO_SPLIT.into()),
        episodes_per_task: None,
        config: None,
        sources: SOURCES.iter().map(|s| s.to_string()).collect(),
        protocol: None,
        seed: Some(seed),
        max_steps: None,
        confidence_n: Some(200),
        jobs: None,
        shard: None,
        text_encoder: Some(encoder),
        place: Default::default(),
        format: Format::Json,
    };
    let (report, _) = run_ablation(&args)?;
    report.context("the demo's ablation did not finish")
}

/// Where the figures are, relative to the demo's folder.
pub fn figure_paths(out: &Path) -> Vec<PathBuf> {
    ["success-vs-bleu", "dose-response", "task-heatmap"]
        .iter()
        .map(|f| out.join(format!("{f}.png")))
        .collect()
}
