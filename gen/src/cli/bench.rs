//! `nrvlm-gen bench`: instructions per second of a backend on this CPU, on a dataset split.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::backend;
use crate::caption::{caption, CaptionOptions};
use crate::query::{Decoding, Mode};

#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Dataset folder (made by `nrvlm-sim dataset`).
    #[arg(long, value_name = "DS")]
    pub data: PathBuf,
    /// Split whose episodes are captioned: train, val or test.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Backends to time, each as NAME or NAME=MODEL (comma-separated).
    #[arg(long, value_delimiter = ',', required = true)]
    pub backend: Vec<String>,
    /// image: one query per episode; video: one query per step (as `caption --mode`).
    #[arg(long, value_enum, default_value_t = Mode::Video)]
    pub mode: Mode,
    /// Question template file.
    #[arg(long)]
    pub template: PathBuf,
    /// Tasks to caption (default: every task).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// Most tokens generated per query.
    #[arg(long, default_value_t = 32)]
    pub max_new_tokens: usize,
}

pub fn bench(a: &BenchArgs) -> Result<String> {
    let dir = tempfile_dir()?;
    let mut table = nrvlm_core::Table::new(["backend", "instructions", "instructions/s", "ms/query"]);
    for spec in &a.backend {
        let (name, model) = match spec.split_once('=') {
            Some((n, m)) => (n, Some(m)),
            None => (spec.as_str(), None),
        };
        let mut b = backend::open(name, model, &a.data, &nrvlm_nn::Placement::default())?;
        let out = dir.join(format!("{name}.jsonl"));
        let _ = std::fs::remove_file(&out);
        let meta = caption(
            &CaptionOptions {
                data: a.data.clone(),
                split: a.split.clone(),
                tasks: a.tasks.clone(),
                episodes: Vec::new(),
                mode: a.mode,
                template: a.template.clone(),
                out: out.clone(),
                frames: 8,
                camera: nrvlm_sim::dataset::reader::AUTO_CAMERA.into(),
                decoding: Decoding {
                    max_new_tokens: a.max_new_tokens,
                    temperature: 0.0,
                    top_p: None,
                },
                seed: 0,
                shard: None,
            },
            b.as_mut(),
            &|_, _| {},
        )?;
        table.row([
            spec.clone(),
            meta.steps.to_string(),
            format!("{:.1}", meta.instructions_per_s),
            format!("{:.1}", meta.mean_query_ms),
        ]);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    Ok(format!(
        "{}({} mode, greedy, at most {} new tokens, {threads} CPU threads; model loading and frame reading excluded)\n",
        table.render(),
        a.mode.name(),
        a.max_new_tokens
    ))
}

fn tempfile_dir() -> Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("nrvlm-gen-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
