//! The `nrvlm-gen` command line, in the library so the umbrella `nrvlm` binary mounts the same
//! subcommands (`nrvlm gen ...`). Every command prints its output only when it has succeeded;
//! errors are one line on stderr with exit code 2.

mod bench;

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Args, Parser, Subcommand};
pub use nrvlm_core::cli::{progress_bar, Format};

use crate::backend;
use crate::caption::{caption, CaptionOptions};
use crate::captioner::train::{train, TrainOptions};
use crate::conversation::FAMILIES;
use crate::query::{Decoding, Mode};
use crate::template::{list_templates, PLACEHOLDERS};

#[derive(Debug, Parser)]
#[command(
    name = "nrvlm-gen",
    version,
    about = "Step instructions from episode frames: prompt templates, candle VLM backends, a trainable captioner, baselines"
)]
pub struct GenCli {
    #[command(subcommand)]
    pub command: GenCommand,
}

#[derive(Debug, Subcommand)]
pub enum GenCommand {
    /// List the question templates, their placeholders and the conversation wrappers.
    Prompts(PromptsArgs),
    /// Write instructions for a dataset split with one backend.
    Caption(CaptionArgs),
    /// Join the outputs of `caption --shard i/n` into the unsharded run's output.
    Merge(MergeArgs),
    /// Train the `nrvlm` captioner on a dataset's train split (resumes from --out).
    Train(TrainArgs),
    /// Write a tiny random model of an architecture (for tests and users without weights).
    TinyModel(TinyArgs),
    /// Instructions per second for a backend on this CPU.
    Bench(bench::BenchArgs),
}

#[derive(Debug, Clone, Args)]
pub struct PromptsArgs {
    /// Template folder.
    #[arg(long, default_value = "prompts")]
    pub dir: PathBuf,
    /// text: a table of templates and placeholders; json: the same as records.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Debug, Clone, Args)]
pub struct CaptionArgs {
    /// Dataset folder (made by `nrvlm-sim dataset`).
    #[arg(long, value_name = "DS")]
    pub data: PathBuf,
    /// Split to caption: train, val or test.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Comma-separated task names (default: every task in the split).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// template | retrieval | nrvlm | llava | moondream | qwen3-vl
    #[arg(long)]
    pub backend: String,
    /// hub:ORG/NAME[@REVISION] or a local folder (retrieval: the dataset to search, default --data).
    #[arg(long)]
    pub model: Option<String>,
    /// image: one query per episode on its first frame, answers split into steps; video: one query per step on its frames.
    #[arg(long, value_enum)]
    pub mode: Mode,
    /// Question template file.
    #[arg(long)]
    pub template: PathBuf,
    /// Output instruction JSONL (resumed if it exists); the meta file goes beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Frames per step in video mode (default: what an `nrvlm` model was trained on, else 8).
    #[arg(long)]
    pub frames: Option<usize>,
    /// Camera whose RGB frames are shown: front, left_shoulder, right_shoulder, wrist, or
    /// auto (each task's own view, the fixed camera that sees its manipulated parts best;
    /// `nrvlm-sim tasks` lists them). Give a trained `nrvlm` model the camera it was
    /// trained on (its config.json `camera`).
    #[arg(long, default_value = "auto")]
    pub camera: String,
    /// Most tokens generated per query.
    #[arg(long, default_value_t = 64)]
    pub max_new_tokens: usize,
    /// Sampling temperature; 0 decodes greedily.
    #[arg(long, default_value_t = 0.0)]
    pub temperature: f64,
    /// Nucleus sampling threshold (with a temperature above 0).
    #[arg(long)]
    pub top_p: Option<f64>,
    /// Seed of the sampling (each query's seed derives from it, the episode and the step).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Where the model runs: cpu, cuda[:I] or metal[:I] (the latter two in builds with
    /// `--features cuda` / `metal`; llava and moondream).
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// Weights and activations: f32, bf16 or f16 (llava and moondream; the others run in
    /// f32). bf16 halves a 7B LLaVA's ~28 GB.
    #[arg(long, default_value = "f32")]
    pub dtype: String,
    /// Caption only episodes i, i + n, ... of the chosen ones (`i/n`, 0-based), for a
    /// batch array; `nrvlm-gen merge` joins the shards.
    #[arg(long, value_parser = nrvlm_core::cli::parse_shard)]
    pub shard: Option<(usize, usize)>,
    /// text: a summary line; json: the meta file's contents.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The shards' outputs (`caption --shard i/n --out FILE` for every i), meta files beside them.
    #[arg(required = true, value_name = "SHARD_JSONL")]
    pub shards: Vec<PathBuf>,
    /// The merged instruction JSONL (the unsharded run's bytes); its meta file goes beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// text: a summary line; json: the merged meta file.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    /// Dataset folder; training uses the train split of the training tasks (val for the val loss).
    #[arg(long, value_name = "DS")]
    pub data: PathBuf,
    /// Model folder: config.json, model.safetensors, tokenizer.json, train-log.jsonl, checkpoint/.
    #[arg(long, value_name = "MODEL_DIR")]
    pub out: PathBuf,
    /// What the model reads: each step's frames (video) or the first frame (image).
    #[arg(long, value_enum, default_value_t = Mode::Video)]
    pub mode: Mode,
    /// Total epochs (a resumed run continues up to this many).
    #[arg(long, default_value_t = 20)]
    pub epochs: usize,
    /// Seed of the initial weights and of every epoch's shuffle and reference draw.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Samples per optimizer step.
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    /// AdamW learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Frames per step (video mode).
    #[arg(long, default_value_t = 8)]
    pub frames: usize,
    /// Thumbnail side in pixels (a multiple of 8).
    #[arg(long, default_value_t = 16)]
    pub frame_size: usize,
    /// Add the depth image as a fourth channel.
    #[arg(long)]
    pub depth: bool,
    /// Transformer width (the MLP is 4x).
    #[arg(long, default_value_t = 128)]
    pub hidden: usize,
    /// Transformer layers.
    #[arg(long, default_value_t = 2)]
    pub layers: usize,
    /// Camera whose frames the model reads (auto: each task's own view, as for caption).
    #[arg(long, default_value = "auto")]
    pub camera: String,
    /// text: a summary; json: the training report.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Debug, Clone, Args)]
pub struct TinyArgs {
    /// llava | moondream | qwen3-vl | nrvlm
    #[arg(long)]
    pub arch: String,
    /// Model folder to write (config.json, model.safetensors, tokenizer.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the random weights.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// For nrvlm: the mode the model reads.
    #[arg(long, value_enum, default_value_t = Mode::Video)]
    pub mode: Mode,
}

fn json(v: &impl serde::Serialize) -> String {
    nrvlm_core::cli::json_pretty(v)
}

fn prompts(a: &PromptsArgs) -> Result<String> {
    let templates = list_templates(&a.dir)?;
    if a.format == Format::Json {
        let v = serde_json::json!({
            "templates": templates.iter().map(|t| serde_json::json!({
                "path": t.path.display().to_string(),
                "per_step": t.is_per_step(),
                "placeholders": t.placeholders,
                "text": t.text,
            })).collect::<Vec<_>>(),
            "placeholders": PLACEHOLDERS.iter().map(|(n, d)| serde_json::json!({"name": n, "meaning": d})).collect::<Vec<_>>(),
            "conversations": FAMILIES.iter().map(|f| serde_json::json!({"family": f.name(), "wrapper": f.wrap("{question}", false)})).collect::<Vec<_>>(),
        });
        return Ok(json(&v));
    }
    let mut t = nrvlm_core::Table::new(["template", "mode", "placeholders"]);
    for tpl in &templates {
        t.row([
            tpl.path.display().to_string(),
            if tpl.is_per_step() {
                "video (per step)"
            } else {
                "image (per episode)"
            }
            .to_string(),
            tpl.placeholders
                .iter()
                .map(|p| format!("{{{p}}}"))
                .collect::<Vec<_>>()
                .join(" "),
        ]);
    }
    let mut out = t.render();
    out.push_str("\nplaceholders:\n");
    for (n, d) in PLACEHOLDERS {
        out.push_str(&format!("  {{{n}}}  {d}\n"));
    }
    out.push_str("\nconversation wrappers (the question goes in {question}, the visual input at <image>):\n");
    for f in FAMILIES {
        out.push_str(&format!("  {}: {:?}\n", f.name(), f.wrap("{question}", false)));
    }
    Ok(out)
}

fn caption_cmd(a: &CaptionArgs) -> Result<String> {
    if !a.temperature.is_finite() || a.temperature < 0.0 {
        bail!("--temperature must be a finite number >= 0");
    }
    if let Some(p) = a.top_p {
        if !(p > 0.0 && p <= 1.0) {
            bail!("--top-p must be in (0, 1], not {p}");
        }
    }
    if let Some(f) = a.frames {
        nrvlm_core::cli::check_count(
            "--frames",
            f as u64,
            crate::query::MAX_FRAMES as u64,
            "frames per step shown to the model; a step spans a few dozen recorded frames",
        )?;
    }
    nrvlm_core::cli::check_count(
        "--max-new-tokens",
        a.max_new_tokens as u64,
        crate::query::MAX_NEW_TOKENS as u64,
        "tokens per instruction",
    )?;
    // Check the cheap things before loading a model.
    crate::template::Template::load(&a.template)?;
    nrvlm_sim::dataset::reader::check_tasks(&a.tasks)?;
    let place = nrvlm_nn::Placement::parse(&a.device, &a.dtype)?;
    let mut b = backend::open(&a.backend, a.model.as_deref(), &a.data, &place)?;
    let opts = CaptionOptions {
        data: a.data.clone(),
        split: a.split.clone(),
        tasks: a.tasks.clone(),
        episodes: Vec::new(),
        mode: a.mode,
        template: a.template.clone(),
        out: a.out.clone(),
        frames: a
            .frames
            .or_else(|| b.trained_frames())
            .unwrap_or(crate::query::DEFAULT_FRAMES),
        camera: a.camera.clone(),
        decoding: Decoding {
            max_new_tokens: a.max_new_tokens,
            temperature: a.temperature,
            top_p: a.top_p,
        },
        seed: a.seed,
        shard: a.shard,
    };
    let bar = progress_bar(0, "episodes");
    let meta = caption(&opts, b.as_mut(), &|done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })?;
    bar.finish_and_clear();
    if a.format == Format::Json {
        return Ok(json(&meta));
    }
    Ok(format!(
        "{} instructions for {} episodes ({} resumed) by {} -> {}\nmissing steps {}, extra items {}, empty {}; {:.1} instructions/s\n",
        meta.steps,
        meta.episodes,
        meta.resumed_episodes,
        meta.source,
        a.out.display(),
        meta.missing_steps,
        meta.extra_items,
        meta.empty_instructions,
        meta.instructions_per_s
    ))
}

fn merge_cmd(a: &MergeArgs) -> Result<String> {
    let meta = crate::caption::merge(&a.shards, &a.out)?;
    if a.format == Format::Json {
        return Ok(json(&meta));
    }
    Ok(format!(
        "{} shards -> {} instructions for {} episodes -> {}\n",
        a.shards.len(),
        meta["steps"],
        meta["episodes"],
        a.out.display()
    ))
}

fn train_cmd(a: &TrainArgs) -> Result<String> {
    if a.epochs == 0 || a.batch == 0 {
        bail!("--epochs and --batch must be at least 1");
    }
    if !(a.lr.is_finite() && a.lr > 0.0 && a.lr <= 1.0) {
        bail!("--lr must be a number in (0, 1], not {}", a.lr);
    }
    nrvlm_core::cli::check_count(
        "--frames",
        a.frames as u64,
        crate::query::MAX_FRAMES as u64,
        "frames per step; each one is a thumbnail in every training sample",
    )?;
    let opts = TrainOptions {
        data: a.data.clone(),
        out: a.out.clone(),
        mode: a.mode,
        epochs: a.epochs,
        seed: a.seed,
        batch_size: a.batch,
        learning_rate: a.lr,
        frames: a.frames,
        frame_size: a.frame_size,
        use_depth: a.depth,
        hidden_size: a.hidden,
        layers: a.layers,
        camera: a.camera.clone(),
    };
    let bar = progress_bar(0, "batches");
    let report = train(&opts, &|done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })?;
    bar.finish_and_clear();
    if a.format == Format::Json {
        return Ok(json(&report));
    }
    Ok(format!(
        "trained {} epochs (resumed at {}) on {} steps / {} samples per epoch, {} parameters, {:.0} s\n\
         final train loss {}, val loss {}, {} samples/s -> {}\n",
        report.epochs,
        report.resumed_from_epoch,
        report.examples,
        report.samples_per_epoch,
        report.parameters,
        report.seconds,
        report.final_train_loss.map_or("-".into(), |l| format!("{l:.3}")),
        report.final_val_loss.map_or("-".into(), |l| format!("{l:.3}")),
        report.samples_per_s.map_or("-".into(), |s| format!("{s:.0}")),
        report.out
    ))
}

fn tiny_cmd(a: &TinyArgs) -> Result<String> {
    crate::tiny::write_tiny_model(&a.arch, &a.out, a.seed, a.mode)?;
    Ok(format!(
        "wrote a tiny random {} model to {}\n",
        a.arch,
        a.out.display()
    ))
}

pub fn run(cli: &GenCli) -> Result<String> {
    match &cli.command {
        GenCommand::Prompts(a) => prompts(a),
        GenCommand::Caption(a) => caption_cmd(a),
        GenCommand::Merge(a) => merge_cmd(a),
        GenCommand::Train(a) => train_cmd(a),
        GenCommand::TinyModel(a) => tiny_cmd(a),
        GenCommand::Bench(a) => bench::bench(a),
    }
}

pub fn main_with_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    nrvlm_core::cli::main_with(args, run)
}
