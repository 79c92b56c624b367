//! `nrvlm-sim dataset` and `nrvlm-sim stats`.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

use super::{commands::progress, Format, FormatArgs};
use crate::dataset::{build, stats, DatasetConfig, SPLITS};
use crate::references::annotators::ANNOTATORS;
use crate::references::DEFAULT_REFS_PER_STEP;
use crate::rollout;
use crate::tasks;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Preset {
    /// 12 episodes per task (10 / 1 / 1): demos and tests.
    Small,
    /// 300 episodes per task (250 / 25 / 25), the paper's size.
    Full,
}

#[derive(Debug, Clone, Args)]
pub struct DatasetArgs {
    /// Output folder (created; an existing dataset there is resumed).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Episodes per task, split 10:1:1 into train / val / test (default: the preset's).
    #[arg(long)]
    pub episodes_per_task: Option<usize>,
    /// Size preset when --episodes-per-task is not given.
    #[arg(long, value_enum, default_value_t = Preset::Full)]
    pub preset: Preset,
    /// Comma-separated task names (default: every task).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// Base seed of every episode's seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Comma-separated splits to make (an evaluation or ablation needs only `test`); a later
    /// run into the same folder may add splits.
    #[arg(long, value_delimiter = ',', default_value = "train,val,test")]
    pub splits: Vec<String>,
    /// Worker threads (default: every core).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Make only episodes i, i + n, i + 2n, ... of the plan (`i/n`, 0-based).
    #[arg(long, value_parser = nrvlm_core::cli::parse_shard)]
    pub shard: Option<(usize, usize)>,
    /// Reference instructions per step (distinct synthetic annotators).
    #[arg(long, default_value_t = DEFAULT_REFS_PER_STEP)]
    pub refs_per_step: usize,
    /// Which frames get images: keyframes (four cameras at frame 0 and each keyframe, the
    /// front and right-shoulder cameras at 10 Hz; what training needs) or all (every camera at
    /// every tick, ~5x the disk; what `export` needs).
    #[arg(long, value_enum, default_value_t = super::commands::Record::Keyframes)]
    pub record: super::commands::Record,
    #[command(flatten)]
    pub format: FormatArgs,
}

pub fn dataset(a: &DatasetArgs) -> Result<String> {
    let chosen = if a.tasks.is_empty() {
        tasks::ALL.to_vec()
    } else {
        a.tasks
            .iter()
            .map(|t| rollout::task(t))
            .collect::<Result<Vec<_>, _>>()?
    };
    let episodes_per_task = a.episodes_per_task.unwrap_or(match a.preset {
        Preset::Small => 12,
        Preset::Full => 300,
    });
    nrvlm_core::cli::check_count(
        "--episodes-per-task",
        episodes_per_task as u64,
        crate::dataset::MAX_EPISODES_PER_TASK as u64,
        "each episode is about 1 MB on disk and a second of simulation",
    )?;
    nrvlm_core::cli::check_count(
        "--refs-per-step",
        a.refs_per_step as u64,
        ANNOTATORS.len() as u64,
        "one reference per synthetic annotator style",
    )?;
    let cfg = DatasetConfig {
        out: a.out.clone(),
        tasks: chosen,
        episodes_per_task,
        seed: a.seed,
        refs_per_step: a.refs_per_step,
        record: a.record.mode(),
        splits: crate::dataset::parse_splits(&a.splits).map_err(|e| anyhow::anyhow!("--splits: {e}"))?,
        shard: a.shard,
        command: std::env::args().collect::<Vec<_>>().join(" "),
    };
    let total = crate::dataset::plan(&cfg.tasks, episodes_per_task)
        .iter()
        .filter(|p| cfg.splits.contains(&p.split))
        .count() as u64;
    let share = match a.shard {
        Some((i, n)) => (total + (n - 1 - i) as u64) / n as u64,
        None => total,
    };
    let bar = progress(share);
    let done = AtomicU64::new(0);
    let tick = || {
        done.fetch_add(1, Ordering::Relaxed);
        bar.inc(1);
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(a.jobs.unwrap_or(0))
        .build()
        .context("starting the worker threads")?;
    let started = std::time::Instant::now();
    let report = pool.install(|| build(&cfg, &tick))?;
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    Ok(match a.format.format {
        Format::Json => {
            let mut v = serde_json::to_value(&report)?;
            v["seconds"] = seconds.into();
            v["out"] = a.out.display().to_string().into();
            serde_json::to_string(&v)? + "\n"
        }
        Format::Text => format!(
            "{}: {} episodes planned, {} in this run: {} made ({} of them replacing a damaged one), {} already complete, {} expert failures re-sampled, {} stale temporaries removed, {:.1} s{}\n",
            a.out.display(),
            report.planned,
            report.in_shard,
            report.made,
            report.repaired,
            report.skipped,
            report.failed_attempts_resampled,
            report.stale_temps_removed,
            seconds,
            if report.assembled {
                "; wrote dataset.json and references/{train,val,test}.jsonl"
            } else {
                "; shard run: run once more without --shard to write the manifest and references"
            }
        ),
    })
}

#[derive(Debug, Clone, Args)]
pub struct StatsArgs {
    /// A dataset folder (with dataset.json).
    pub dir: PathBuf,
    #[command(flatten)]
    pub format: FormatArgs,
}

pub fn stats_command(a: &StatsArgs) -> Result<String> {
    let s = stats(&a.dir)?;
    Ok(match a.format.format {
        Format::Json => serde_json::to_string(&s)? + "\n",
        Format::Text => {
            let mut rows = Vec::new();
            let names: Vec<String> = s
                .episodes
                .get("train")
                .map(|m| m.keys().cloned().collect())
                .unwrap_or_default();
            for name in &names {
                let mut row = vec![name.clone()];
                for split in SPLITS {
                    row.push(
                        s.episodes
                            .get(split)
                            .and_then(|m| m.get(name))
                            .copied()
                            .unwrap_or(0)
                            .to_string(),
                    );
                }
                rows.push(row);
            }
            let mut out = super::render_table(&["task", "train", "val", "test"], &rows);
            out.push_str(&format!(
                "\nvariations {}, steps per episode {:.0}/{:.2}/{:.0} (min/mean/max), {} instructions from {} annotators{}\n\
                 words per instruction {:.0}/{:.2}/{:.0}, distinct unigrams {}, bigrams {}, self-BLEU between annotators of a step {:.2}\n",
                s.variations,
                s.steps_per_episode.min,
                s.steps_per_episode.mean,
                s.steps_per_episode.max,
                s.instructions,
                s.annotators,
                if s.synthetic_references { " (synthetic references)" } else { "" },
                s.words_per_instruction.min,
                s.words_per_instruction.mean,
                s.words_per_instruction.max,
                s.distinct_unigrams,
                s.distinct_bigrams,
                s.self_bleu
            ));
            if !s.visibility.is_empty() {
                let cameras: Vec<String> = crate::scene::CAMERAS.iter().map(|c| c.to_string()).collect();
                let mut rows = Vec::new();
                for (task, per_camera) in &s.visibility {
                    let mut row = vec![task.clone()];
                    for c in &cameras {
                        row.push(per_camera.get(c).map_or("-".to_string(), |v| {
                            format!("{:.0} px, {:.0}%", v.mean_pixels, 100.0 * v.visible_share)
                        }));
                    }
                    let view = crate::tasks::by_name(task).map_or("-", |t| t.view());
                    row.push(view.to_string());
                    rows.push(row);
                }
                let mut header: Vec<&str> = vec!["target part seen"];
                header.extend(cameras.iter().map(String::as_str));
                header.push("view");
                out.push_str(&format!(
                    "\n{}(mean target-part pixels per step of 128x128 at its first frame and keyframe, share of steps with >= {} px; view: the task's captioning camera)\n",
                    super::render_table(&header, &rows),
                    crate::visibility::VISIBLE_PIXELS
                ));
            }
            if !s.motions.is_empty() {
                let cm = |v: f64| format!("{:.1}", 100.0 * v);
                let mut rows = Vec::new();
                for (verb, by_task) in &s.motions {
                    for (task, m) in by_task {
                        let group = crate::tasks::by_name(task).map_or("-", |t| t.group().as_str());
                        rows.push(vec![
                            verb.clone(),
                            format!("{task} ({group})"),
                            m.steps.to_string(),
                            format!("{} {} {}", cm(m.mean[0]), cm(m.mean[1]), cm(m.mean[2])),
                            cm(m.mean_length),
                            cm(m.max_length),
                        ]);
                    }
                }
                out.push_str(&format!(
                    "\n{}(the gripper's displacement from a step's first frame to its keyframe, world frame, cm)\n",
                    super::render_table(
                        &["verb", "task", "steps", "mean dx dy dz", "mean length", "max length"],
                        &rows
                    )
                ));
            }
            out
        }
    })
}

#[derive(Debug, Clone, Args)]
pub struct FactsArgs {
    /// Dataset folder.
    #[arg(long, value_name = "DIR")]
    pub data: PathBuf,
    /// Split whose episodes are listed.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Comma-separated task names (default: every task).
    #[arg(long, value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// Output JSONL (written atomically; `-` prints to stdout).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// `nrvlm-sim facts`: the step facts of a split, in episode then step order.
pub fn facts_command(a: &FactsArgs) -> Result<String> {
    let episodes = crate::dataset::reader::list_split(&a.data, &a.split, &a.tasks)?;
    let mut buf = Vec::new();
    for ep in &episodes {
        let (meta, low_dim) = crate::episode::read_episode(&ep.dir)
            .with_context(|| format!("{}: episode", ep.dir.display()))?;
        for f in crate::references::grounded_facts(&meta, &low_dim) {
            serde_json::to_writer(&mut buf, &f)?;
            buf.push(b'\n');
        }
    }
    if a.out.as_os_str() == "-" {
        return Ok(String::from_utf8(buf)?);
    }
    nrvlm_core::fs::write_atomic(&a.out, &buf)?;
    Ok(String::new())
}
