//! `nrvlm ablate`: one command that swaps instruction sources under one trained policy
//! and measures how instruction quality changes task success.
//!
//! The work is a grid of units, (source x episode), each one rollout. A run first builds
//! every source's fed instructions (`sources.rs`), then rolls the pending units out
//! (a finished unit is a file, written atomically, so a killed run resumes and
//! `--shard i/n` splits the grid), and once every unit is there writes the report
//! (`report.rs`: quality, success, paired tests, the relation) and the figures
//! (`plot.rs`). `nrvlm ablate merge` gathers shards' units.
//!
//! Layout of `--out DIR`: `ablation.json`, `ablation.md`, `*.png` / `*.svg`, and
//! `work/` (`plan.json`, `instructions/<source>.jsonl`, `generated/<source>.jsonl`,
//! `rollouts/<source>/<episode id>.json`).

mod markdown;
mod plan;
mod plot;
mod report;
mod sources;
mod spec;

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use nrvlm_core::cli::{json_pretty, progress_bar, Format};
use nrvlm_core::fs::{portable_path, write_atomic};
use nrvlm_core::records::write_records;
use nrvlm_policy::data::{InstructionSource, PerTask};
use nrvlm_policy::eval::{evaluate_episode, EpisodeResult, EvalOptions, Method};
use nrvlm_sim::dataset::reader::RecordedEpisode;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use plan::{Plan, PlanSource, PLAN_FORMAT};
pub use report::AblationReport;
use sources::{instructions_path, Inputs};
use spec::{Source, SourceSpec};

#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct AblateCli {
    #[command(subcommand)]
    pub command: Option<AblateCommand>,
    #[command(flatten)]
    pub args: AblateArgs,
}

#[derive(Debug, Subcommand)]
pub enum AblateCommand {
    /// Gather the units of `--shard` runs into one folder and write the report.
    Merge(MergeArgs),
}

/// The rollout protocol: RLBench's (an invalid action ends the episode) or PerAct's
/// (an action with no collision-free path is retried ignoring collisions).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Protocol {
    Rlbench,
    Peract,
}

#[derive(Debug, Args)]
pub struct AblateArgs {
    /// Dataset folder (or `data` in the config).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// Trained policy run folder (or `run` in the config).
    #[arg(long, value_name = "RUN")]
    pub run: Option<PathBuf>,
    /// Output folder: ablation.json, ablation.md, the figures, work/ (resumed if it holds this ablation).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Dataset split rolled out [default: test].
    #[arg(long)]
    pub split: Option<String>,
    /// The first N episodes of each task in the split [default: all].
    #[arg(long, value_name = "N")]
    pub episodes_per_task: Option<usize>,
    /// TOML or JSON config (format nrvlm-ablation-config/1, in ARCHITECTURE.md); flags win, --source adds.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// An instruction source, NAME=SPEC: SPEC is file:PATH, references, references:ANNOTATOR,
    /// template, retrieval, captioner:DIR, vlm:BACKEND:MODEL,
    /// control:shuffle|wrong-variation|wrong-task|empty|spoken|spoken-named, or
    /// degrade:word-dropout|noun-swap|verb-swap|order-swap|paraphrase:LEVEL (LEVEL in [0, 1]).
    /// Repeat for each row; the first `references` source (else the first) is the baseline.
    #[arg(long = "source", value_name = "NAME=SPEC")]
    pub sources: Vec<String>,
    /// Rollout protocol [default: rlbench].
    #[arg(long, value_enum)]
    pub protocol: Option<Protocol>,
    /// Seed of every choice (which reference is fed, controls, degradations, point subsets, bootstrap) [default: 0].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Most actions per episode [default: the simulator's MAX_ACTIONS].
    #[arg(long)]
    pub max_steps: Option<usize>,
    /// Bootstrap resamples for the metric intervals and paired tests [default: 1000].
    #[arg(long)]
    pub confidence_n: Option<usize>,
    /// Units (source x episode) rolled out at once [default: the number of cores].
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Roll out only units i, i+n, i+2n, ... of the grid (0-based i/n), e.g. a Slurm array task;
    /// `nrvlm ablate merge` writes the report.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// MiniLM folder for the policy and the embedding metric (else NRVLM_MINILM_DIR, the HF
    /// cache, the hub).
    #[arg(long, value_name = "DIR")]
    pub text_encoder: Option<PathBuf>,
    #[command(flatten)]
    pub place: nrvlm_policy::cli::DeviceArgs,
    /// text: the ablation table; json: ablation.json's contents.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The folder the report is written to; it receives the shards' units.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Shard output folders to gather (none: they all wrote to --out).
    #[arg(value_name = "SHARD_DIR")]
    pub shards: Vec<PathBuf>,
    /// Dataset folder, when it is not where the plan says.
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// MiniLM folder for the embedding metric, the one the shards' policy read (else
    /// NRVLM_MINILM_DIR, the HF cache, the hub).
    #[arg(long, value_name = "DIR")]
    pub text_encoder: Option<PathBuf>,
    /// text: the ablation table; json: ablation.json's contents.
    #[arg(long, value_enum, default_value_t = Format::Text)]
    pub format: Format,
}

/// Everything a run needs, checked.
struct Settings {
    data: PathBuf,
    run: PathBuf,
    out: PathBuf,
    split: String,
    episodes_per_task: Option<usize>,
    seed: u64,
    protocol: Protocol,
    max_steps: usize,
    confidence_n: usize,
    sources: Vec<Source>,
    /// Where the policy runs (not part of the plan: a resume may use another device).
    device: nrvlm_nn::Device,
    dtype: nrvlm_nn::DType,
}

fn settings(a: &AblateArgs) -> Result<Settings> {
    let (cfg, mut sources) = match &a.config {
        Some(path) => spec::read_config(path)?,
        None => (spec::ConfigFile::default(), Vec::new()),
    };
    for s in &a.sources {
        sources.push(spec::parse_flag(s)?);
    }
    spec::check_sources(&sources)?;
    let protocol = match (a.protocol, cfg.protocol.as_deref()) {
        (Some(p), _) => p,
        (None, None | Some("rlbench")) => Protocol::Rlbench,
        (None, Some("peract")) => Protocol::Peract,
        (None, Some(other)) => bail!("config: protocol '{other}' is not rlbench or peract"),
    };
    let out = a.out.clone().context("--out is required")?;
    let data = a
        .data
        .clone()
        .or(cfg.data)
        .context("--data is required (or data in the config)")?;
    let run = a
        .run
        .clone()
        .or(cfg.run)
        .context("--run is required (or run in the config)")?;
    let episodes_per_task = a.episodes_per_task.or(cfg.episodes_per_task);
    let confidence_n = a.confidence_n.or(cfg.confidence_n).unwrap_or(1000);
    if confidence_n == 0 {
        bail!("--confidence-n must be at least 1");
    }
    let max_steps = a
        .max_steps
        .or(cfg.max_steps)
        .unwrap_or(nrvlm_sim::rollout::MAX_ACTIONS);
    if max_steps == 0 {
        bail!("--max-steps must be at least 1");
    }
    Ok(Settings {
        data,
        run,
        out,
        split: a.split.clone().or(cfg.split).unwrap_or_else(|| "test".into()),
        episodes_per_task,
        seed: a.seed.or(cfg.seed).unwrap_or(0),
        protocol,
        max_steps,
        confidence_n,
        sources,
        device: a.place.device()?,
        dtype: a.place.dtype()?,
    })
}

/// The first `per_task` episodes of each task of the split by episode index (the
/// dataset cycles variations over the index, so a few episodes cover the variations),
/// tasks in the registry's order.
fn choose_episodes(data: &Path, split: &str, per_task: Option<usize>) -> Result<Vec<RecordedEpisode>> {
    let mut all = nrvlm_sim::dataset::reader::list_split(data, split, &[])?;
    all.sort_by_key(|e| (e.meta.index, e.id.clone()));
    let per_task = per_task.map_or(PerTask::ALL, PerTask::at_most);
    let chosen = nrvlm_policy::data::choose_episodes(&all, &[], per_task, split)?;
    if chosen.is_empty() {
        bail!("{}: no episodes in the {split} split", data.display());
    }
    Ok(chosen)
}

/// Refuses a run trained on tasks the dataset does not have (a run for another dataset).
fn check_run_matches(run: &Path, data: &Path) -> Result<()> {
    #[derive(Deserialize)]
    struct Trained {
        tasks: Vec<String>,
    }
    let state = run.join("checkpoint").join("state.json");
    let Ok(trained) = nrvlm_core::fs::read_json::<Trained>(&state) else {
        return Ok(()); // a bare run folder (config, lexicon, weights) records no tasks
    };
    let manifest =
        nrvlm_sim::dataset::Manifest::read(data).map_err(|e| anyhow::anyhow!("{}: {e}", data.display()))?;
    let have: Vec<&str> = manifest.tasks.iter().map(|t| t.name.as_str()).collect();
    let missing: Vec<&str> = trained
        .tasks
        .iter()
        .map(String::as_str)
        .filter(|t| !have.contains(t))
        .collect();
    if !missing.is_empty() {
        bail!(
            "run {} was trained on tasks the dataset {} does not have ({}): not a run for this dataset",
            run.display(),
            data.display(),
            missing.join(", ")
        );
    }
    Ok(())
}

fn weights_hash(run: &Path) -> Result<String> {
    let path = run.join("model.safetensors");
    let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    Ok(format!("{:016x}", nrvlm_core::rng::fnv1a_bytes(&bytes)))
}

fn unit_path(work: &Path, source: &str, episode: &str) -> PathBuf {
    work.join("rollouts").join(source).join(format!("{episode}.json"))
}

/// The options the units were rolled out with, as far as a report reads them.
fn eval_options_for_report(plan: &Plan) -> EvalOptions {
    EvalOptions {
        method: Method::Policy,
        run: Some(PathBuf::from(&plan.run)),
        data: PathBuf::from(&plan.data),
        split: plan.split.clone(),
        tasks: Vec::new(),
        episodes_per_task: plan.episodes_per_task.map_or(PerTask::ALL, PerTask::at_most),
        max_steps: plan.max_steps,
        instructions: None,
        allow_missing: false,
        seed: plan.seed,
        text_encoder: None,
        no_rollouts: false,
        label: None,
        retry_ignoring_collisions: plan.protocol == Protocol::Peract,
        generic_goal: false,
        videos: None,
        device: nrvlm_nn::Device::Cpu,
        dtype: nrvlm_nn::DType::F32,
    }
}

fn eval_options(s: &Settings, instructions: &Path, encoder: &Path) -> EvalOptions {
    EvalOptions {
        method: Method::Policy,
        run: Some(s.run.clone()),
        data: s.data.clone(),
        split: s.split.clone(),
        tasks: Vec::new(),
        episodes_per_task: s.episodes_per_task.map_or(PerTask::ALL, PerTask::at_most),
        max_steps: s.max_steps,
        instructions: Some(instructions.to_path_buf()),
        allow_missing: false,
        seed: s.seed,
        text_encoder: Some(encoder.to_path_buf()),
        no_rollouts: false,
        label: None,
        retry_ignoring_collisions: s.protocol == Protocol::Peract,
        generic_goal: false,
        videos: None,
        device: s.device.clone(),
        dtype: s.dtype,
    }
}

pub fn ablate(cli: &AblateCli) -> Result<String> {
    match &cli.command {
        Some(AblateCommand::Merge(m)) => merge(m),
        None => run(&cli.args),
    }
}

fn run(a: &AblateArgs) -> Result<String> {
    Ok(run_ablation(a)?.1)
}

/// Runs (or resumes) an ablation: the report once every unit is done, and what to print.
pub fn run_ablation(a: &AblateArgs) -> Result<(Option<AblationReport>, String)> {
    // Every check first: nothing is written before the inputs are known good.
    let s = settings(a)?;
    let shard = a.shard.as_deref().map(nrvlm_core::cli::parse_shard).transpose()?;
    let jobs = match a.jobs {
        Some(0) => bail!("--jobs must be at least 1"),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let episodes = choose_episodes(&s.data, &s.split, s.episodes_per_task)?;
    let inputs = Inputs::new(&s.data, &s.split, &episodes, s.seed)?;
    let mut prepared = Vec::new();
    for source in &s.sources {
        sources::check_generator(source)?;
        prepared.push(sources::prepare(source, &inputs)?);
    }
    check_run_matches(&s.run, &s.data)?;
    let encoder = nrvlm_nn::text::locate(a.text_encoder.as_deref())?;
    let policy = nrvlm_policy::models::open(&s.run, Some(&encoder), &s.device, s.dtype)
        .with_context(|| format!("loading the run {}", s.run.display()))?;
    let baseline = s
        .sources
        .iter()
        .find(|x| x.spec == SourceSpec::References(None))
        .unwrap_or(&s.sources[0])
        .name
        .clone();
    let plan = Plan {
        format: PLAN_FORMAT.into(),
        data: portable_path(&s.data),
        run: portable_path(&s.run),
        run_weights: weights_hash(&s.run)?,
        prompt_module: policy.prompt_module(),
        split: s.split.clone(),
        episodes_per_task: s.episodes_per_task,
        seed: s.seed,
        protocol: s.protocol,
        max_steps: s.max_steps,
        confidence_n: s.confidence_n,
        sources: s
            .sources
            .iter()
            .map(|x| PlanSource {
                name: x.name.clone(),
                spec: x.spec.to_string(),
            })
            .collect(),
        baseline,
        episodes: episodes.iter().map(|e| e.id.clone()).collect(),
    };
    let work = s.out.join("work");
    let plan_path = work.join("plan.json");
    if plan_path.exists() {
        let earlier: Plan = nrvlm_core::fs::read_json(&plan_path)?;
        if let Some(field) = plan.differs_from(&earlier) {
            bail!(
                "{} holds another ablation ({field} differs); pass another --out or remove it",
                s.out.display()
            );
        }
    } else {
        std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
        write_atomic(&plan_path, json_pretty(&plan).as_bytes())?;
    }

    // The fed instructions of every source.
    std::fs::create_dir_all(work.join("instructions"))?;
    let template = work.join("question.txt");
    for (source, records) in s.sources.iter().zip(prepared) {
        let path = instructions_path(&work, &source.name);
        if path.exists() {
            continue;
        }
        let records = match records {
            Some(r) => r,
            None => {
                if !template.exists() {
                    write_atomic(&template, sources::VIDEO_TEMPLATE.as_bytes())?;
                }
                std::fs::create_dir_all(work.join("generated"))?;
                let raw = work.join("generated").join(format!("{}.jsonl", source.name));
                sources::generate(source, &inputs, &raw, &template)?
            }
        };
        write_records(&path, &records)?;
    }

    // The rollouts: every unit of this shard not already on disk.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .context("starting the worker threads")?;
    let mut rolled = 0usize;
    for (si, source) in s.sources.iter().enumerate() {
        let pending: Vec<&RecordedEpisode> = episodes
            .iter()
            .enumerate()
            .filter(|(ei, _)| shard.is_none_or(|(i, n)| (si * episodes.len() + ei) % n == i))
            .map(|(_, ep)| ep)
            .filter(|ep| !unit_path(&work, &source.name, &ep.id).exists())
            .collect();
        if pending.is_empty() {
            tracing::debug!(source = %source.name, "every unit already on disk");
            continue;
        }
        tracing::info!(source = %source.name, spec = ?source.spec, units = pending.len(), "rolling out");
        let file = instructions_path(&work, &source.name);
        let fed = InstructionSource::from_file(&file)?;
        let opts = eval_options(&s, &file, &encoder);
        let file_name = file.display().to_string();
        let bar = progress_bar(pending.len() as u64, &format!("episodes ({})", source.name));
        pool.install(|| {
            pending.par_iter().try_for_each(|ep| -> Result<()> {
                let result = evaluate_episode(&opts, Some(policy.as_ref()), &fed, &file_name, ep)
                    .with_context(|| format!("source {}: {}", source.name, ep.id))?;
                let path = unit_path(&work, &source.name, &ep.id);
                std::fs::create_dir_all(path.parent().expect("a unit has a folder"))?;
                write_atomic(&path, json_pretty(&result).as_bytes())?;
                bar.inc(1);
                Ok(())
            })
        })?;
        bar.finish_and_clear();
        rolled += pending.len();
    }
    Ok(
        match finish_report(&s.out, &plan, &inputs, Some(&encoder), a.format, rolled, shard)? {
            Finished::Written(report, text) => (Some(*report), text),
            Finished::Incomplete(text) => (None, text),
        },
    )
}

/// What `finish_report` did.
enum Finished {
    Written(Box<AblationReport>, String),
    Incomplete(String),
}

/// Writes the report if every unit is there; else says what is missing.
fn finish_report(
    out: &Path,
    plan: &Plan,
    inputs: &Inputs,
    text_encoder: Option<&Path>,
    format: Format,
    rolled: usize,
    shard: Option<(usize, usize)>,
) -> Result<Finished> {
    let work = out.join("work");
    let mut results: Vec<Vec<EpisodeResult>> = Vec::new();
    let mut missing = 0usize;
    for source in &plan.sources {
        let mut rs = Vec::new();
        for ep in &plan.episodes {
            let path = unit_path(&work, &source.name, ep);
            if path.exists() {
                rs.push(nrvlm_core::fs::read_json::<EpisodeResult>(&path)?);
            } else {
                missing += 1;
            }
        }
        results.push(rs);
    }
    if missing > 0 {
        let (i, n) = shard.unwrap_or((0, 1));
        return Ok(Finished::Incomplete(format!(
            "shard {i}/{n}: {rolled} units rolled out; {missing} of {} units are not done yet: \
             run the other shards, then `nrvlm ablate merge --out {}`\n",
            plan.sources.len() * plan.episodes.len(),
            out.display()
        )));
    }
    let mut fed = Vec::new();
    for source in &plan.sources {
        let path = instructions_path(&work, &source.name);
        fed.push(
            nrvlm_core::records::read_records(&path)?
                .into_iter()
                .map(|(_, r)| r)
                .collect(),
        );
    }
    // Located only now: an incomplete merge needs no model.
    let embedding = nrvlm_metrics::EmbeddingSimilarity::locate(text_encoder)?;
    let report = report::build(plan, inputs, &fed, &results, &embedding)?;
    write_atomic(&out.join("ablation.json"), json_pretty(&report).as_bytes())?;
    let markdown = markdown::markdown(&report);
    write_atomic(&out.join("ablation.md"), markdown.as_bytes())?;
    plot::figures(&report, out)?;
    let text = match format {
        Format::Json => json_pretty(&report),
        Format::Text => format!("{markdown}\nwritten to {}\n", out.display()),
    };
    Ok(Finished::Written(Box::new(report), text))
}

fn merge(m: &MergeArgs) -> Result<String> {
    let work = m.out.join("work");
    let plan_path = work.join("plan.json");
    let first_plan = match m.shards.first() {
        _ if plan_path.exists() => plan_path.clone(),
        Some(d) => d.join("work").join("plan.json"),
        None => bail!(
            "{}: no work/plan.json (is it an ablation's --out?)",
            m.out.display()
        ),
    };
    let plan: Plan = nrvlm_core::fs::read_json(&first_plan)?;
    for dir in &m.shards {
        let other: Plan = nrvlm_core::fs::read_json(&dir.join("work").join("plan.json"))?;
        if let Some(field) = plan.differs_from(&other) {
            bail!(
                "{}: another ablation than {} ({field} differs)",
                dir.display(),
                first_plan.display()
            );
        }
    }
    // Check every input before copying anything.
    let data = m.data.clone().unwrap_or_else(|| PathBuf::from(&plan.data));
    if !data.is_dir() {
        bail!(
            "the plan's dataset '{}' is not here (the plan records paths as given); pass --data DIR",
            data.display()
        );
    }
    let all = nrvlm_sim::dataset::reader::list_split(&data, &plan.split, &[])?;
    let mut episodes = Vec::new();
    for id in &plan.episodes {
        match all.iter().find(|e| &e.id == id) {
            Some(e) => episodes.push(e.clone()),
            None => bail!(
                "{}: episode {id} of the plan is not in the {} split",
                data.display(),
                plan.split
            ),
        }
    }
    std::fs::create_dir_all(&work)?;
    if !plan_path.exists() {
        write_atomic(&plan_path, json_pretty(&plan).as_bytes())?;
    }
    for dir in &m.shards {
        let from = dir.join("work");
        for source in &plan.sources {
            let fed = instructions_path(&from, &source.name);
            let to = instructions_path(&work, &source.name);
            if fed.exists() && !to.exists() {
                std::fs::create_dir_all(to.parent().expect("a folder"))?;
                write_atomic(&to, &std::fs::read(&fed)?)?;
            }
            for ep in &plan.episodes {
                let (f, t) = (
                    unit_path(&from, &source.name, ep),
                    unit_path(&work, &source.name, ep),
                );
                if f.exists() && !t.exists() {
                    std::fs::create_dir_all(t.parent().expect("a folder"))?;
                    write_atomic(&t, &std::fs::read(&f)?)?;
                }
            }
        }
    }
    let inputs = Inputs::new(&data, &plan.split, &episodes, plan.seed)?;
    match finish_report(
        &m.out,
        &plan,
        &inputs,
        m.text_encoder.as_deref(),
        m.format,
        0,
        None,
    )? {
        Finished::Written(_, text) => Ok(text),
        Finished::Incomplete(text) => bail!("{}", text.trim_end()),
    }
}
