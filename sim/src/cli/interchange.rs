//! `nrvlm-sim export` and `nrvlm-sim import`: the dataset in LeRobot's and RLBench's
//! formats, and real annotations into the instruction schema (`crate::export`).

use std::path::PathBuf;

use anyhow::Result;
use clap::{Args, ValueEnum};
use nrvlm_core::cli::{json_pretty, progress_bar, Format, FormatArgs};

use crate::export::{self, import, ExportFormat, ExportOptions};

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ExportTo {
    /// LeRobot v3.0 (parquet frames with images, meta/info.json, tasks, subtasks = step instructions).
    Lerobot,
    /// RLBench / PerAct episode folders (low_dim_obs.pkl, RGB-coded depth and masks).
    Rlbench,
}

#[derive(Debug, Clone, Args)]
pub struct ExportArgs {
    /// The dataset folder (`nrvlm-sim dataset --out`).
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
    /// The format to write.
    #[arg(long, value_enum)]
    pub format: ExportTo,
    /// Output folder (must not exist; written whole or not at all).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Comma-separated splits, in this order (default: train,val,test).
    #[arg(long, value_delimiter = ',', default_value = "train,val,test")]
    pub split: Vec<String>,
    /// Comma-separated task names (default: every task).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// Step instructions from this instruction JSONL (default: the episodes' references).
    #[arg(long, value_name = "FILE")]
    pub instructions: Option<PathBuf>,
    /// Take each step's instruction by this annotator (default: the step's first record).
    #[arg(long)]
    pub annotator: Option<String>,
    /// LeRobot only: leave the camera images out (low-dim, actions and instructions only;
    /// works on datasets recorded with images at keyframes only).
    #[arg(long)]
    pub no_images: bool,
    /// Summary format on stdout.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub summary: Format,
}

pub fn export_command(a: &ExportArgs) -> Result<String> {
    if a.no_images && matches!(a.format, ExportTo::Rlbench) {
        anyhow::bail!("--no-images is for --format lerobot: RLBench's loader needs every camera's images");
    }
    let opts = ExportOptions {
        data: a.data.clone(),
        out: a.out.clone(),
        format: match a.format {
            ExportTo::Lerobot => ExportFormat::Lerobot,
            ExportTo::Rlbench => ExportFormat::Rlbench,
        },
        splits: a.split.clone(),
        tasks: a.tasks.clone(),
        instructions: a.instructions.clone(),
        annotator: a.annotator.clone(),
        images: !a.no_images,
    };
    // The bar's length is known once export has listed the episodes.
    let bar = std::sync::Mutex::new(None::<indicatif::ProgressBar>);
    let progress = |done: u64, total: u64| {
        if let Ok(mut b) = bar.lock() {
            b.get_or_insert_with(|| progress_bar(total, "episodes exported"))
                .set_position(done);
        }
    };
    let summary = export::export(&opts, &progress)?;
    if let Some(b) = bar.lock().expect("not poisoned").take() {
        b.finish_and_clear();
    }
    Ok(match a.summary {
        Format::Json => json_pretty(&summary),
        Format::Text => format!(
            "{}: {} episodes, {} frames, {} steps ({}), cameras: {} -> {}\n",
            summary.format,
            summary.episodes,
            summary.frames,
            summary.steps,
            summary
                .splits
                .iter()
                .map(|(s, n)| format!("{s} {n}"))
                .collect::<Vec<_>>()
                .join(", "),
            if summary.cameras.is_empty() {
                "none".to_string()
            } else {
                summary.cameras.join(", ")
            },
            summary.out
        ),
    })
}

#[derive(Debug, Clone, Args)]
pub struct ImportArgs {
    /// Annotations: a .csv / .tsv / .jsonl file, or a LeRobot dataset folder.
    #[arg(value_name = "ANNOTATIONS")]
    pub input: PathBuf,
    /// The dataset the annotations describe (episode ids, step frames).
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
    /// The instruction JSONL to write (atomically).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// The records' `source` field.
    #[arg(long, default_value = "human")]
    pub source: String,
    /// Annotator of rows that name none.
    #[arg(long, default_value = "import")]
    pub annotator: String,
    #[command(flatten)]
    pub format: FormatArgs,
}

pub fn import_command(a: &ImportArgs) -> Result<String> {
    let annotations = import::read_annotations(&a.input)?;
    if annotations.is_empty() {
        anyhow::bail!("{}: no annotations", a.input.display());
    }
    let episodes = import::dataset_episodes(&a.data)?;
    let records = import::to_records(&annotations, &episodes, &a.source, &a.annotator)?;
    nrvlm_core::records::write_records(&a.out, &records)?;
    let eps: std::collections::BTreeSet<&str> = records.iter().map(|r| r.episode.as_str()).collect();
    let who: std::collections::BTreeSet<&str> =
        records.iter().filter_map(|r| r.annotator.as_deref()).collect();
    Ok(match a.format.format {
        Format::Json => json_pretty(&serde_json::json!({
            "annotations": annotations.len(),
            "records": records.len(),
            "episodes": eps.len(),
            "annotators": who,
            "out": a.out.display().to_string(),
        })),
        Format::Text => format!(
            "{} annotations -> {} step records on {} episodes by {} annotator(s) -> {}\n",
            annotations.len(),
            records.len(),
            eps.len(),
            who.len(),
            a.out.display()
        ),
    })
}
