//! The subcommands other than `bench`.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use rayon::prelude::*;
use serde_json::json;

use super::{EpisodeArgs, Format, FormatArgs, OutArgs};
use crate::episode::{image_path, read_episode, write_rgb_png};
use crate::motion::{Action, Executor};
use crate::record::{self, Destination, RecordMode, VIDEO_EVERY};
use crate::rollout::{self, execute, LiveEpisode};
use crate::scene::CAMERAS;
use crate::tasks;

pub fn tasks(a: &FormatArgs) -> Result<String> {
    let list: Vec<_> = tasks::ALL
        .iter()
        .map(|t| {
            json!({
                "name": t.name(),
                "split": t.group().as_str(),
                "variations": t.variations(),
                "view": t.view(),
                "descriptions": (0..t.variations()).map(|v| t.descriptions(v)[0].clone()).collect::<Vec<_>>(),
            })
        })
        .collect();
    Ok(match a.format {
        Format::Json => serde_json::to_string_pretty(&list)? + "\n",
        Format::Text => {
            let rows: Vec<Vec<String>> = tasks::ALL
                .iter()
                .map(|t| {
                    vec![
                        t.name().to_string(),
                        t.group().as_str().to_string(),
                        t.variations().to_string(),
                        t.view().to_string(),
                        t.descriptions(0)[0].clone(),
                    ]
                })
                .collect();
            super::render_table(
                &["task", "split", "variations", "view", "first description"],
                &rows,
            )
        }
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Record {
    /// Four cameras at frame 0 and every keyframe, the front camera at 10 Hz.
    Keyframes,
    /// Every camera at every control tick.
    All,
    /// Low-dim state only.
    None,
}

impl Record {
    pub fn mode(self) -> RecordMode {
        match self {
            Record::Keyframes => RecordMode::Keyframes,
            Record::All => RecordMode::All,
            Record::None => RecordMode::None,
        }
    }
}

#[derive(Debug, Clone, Args)]
pub struct DemoArgs {
    #[command(flatten)]
    pub episode: EpisodeArgs,
    #[command(flatten)]
    pub out: OutArgs,
    /// Split folder name under the variation.
    #[arg(long, default_value = "train")]
    pub split: String,
    /// Episode number in the folder name (episode<nnnn>).
    #[arg(long, default_value_t = 0)]
    pub index: usize,
    /// Which frames get images.
    #[arg(long, value_enum, default_value_t = Record::Keyframes)]
    pub record: Record,
    /// Also write front.gif (the front video) into the episode folder.
    #[arg(long)]
    pub gif: bool,
    #[command(flatten)]
    pub format: FormatArgs,
}

fn episode_json(meta: &crate::episode::EpisodeMeta, dir: &std::path::Path) -> serde_json::Value {
    json!({
        "task": meta.task,
        "variation": meta.variation,
        "seed": meta.seed,
        "success": meta.success,
        "failure": meta.failure,
        "frames": meta.frames,
        "steps": meta.steps.len(),
        "keyframes": meta.keyframes,
        "episode_dir": dir.display().to_string(),
    })
}

pub fn demo(a: &DemoArgs) -> Result<String> {
    let mode = a.record.mode();
    if a.gif && mode == RecordMode::None {
        bail!("--gif needs images: use --record keyframes or all");
    }
    rollout::validate(&a.episode.task, a.episode.variation)?;
    record::ensure_writable(&a.out.out)?;
    let dest = Destination {
        root: a.out.out.clone(),
        split: a.split.clone(),
        index: a.index,
    };
    let rec = record::record_demo(&a.episode.task, a.episode.variation, a.episode.seed, mode, &dest)?;
    if a.gif {
        gif_of(&rec.dir, &rec.dir.join("front.gif"))?;
    }
    Ok(match a.format.format {
        Format::Json => serde_json::to_string(&episode_json(&rec.meta, &rec.dir))? + "\n",
        Format::Text => {
            let mut out = format!(
                "{} variation {} seed {}: {} in {} frames, {} steps (keyframes {:?})\n",
                rec.meta.task,
                rec.meta.variation,
                rec.meta.seed,
                if rec.meta.success { "success" } else { "FAILURE" },
                rec.meta.frames,
                rec.meta.steps.len(),
                rec.meta.keyframes
            );
            if let Some(f) = &rec.meta.failure {
                out.push_str(&format!("failure: {f}\n"));
            }
            out.push_str(&format!("episode: {}\n", rec.dir.display()));
            out
        }
    })
}

#[derive(Debug, Clone, Args)]
pub struct CheckArgs {
    /// Task name.
    #[arg(long)]
    pub task: String,
    /// Only this variation (default: every variation).
    #[arg(long)]
    pub variation: Option<usize>,
    /// Episodes per variation.
    #[arg(long, default_value_t = 50)]
    pub episodes: u64,
    /// First seed; episode i uses seed + i.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also replay each demo's keyframe actions and count the replays that succeed.
    #[arg(long)]
    pub replay: bool,
    #[command(flatten)]
    pub format: FormatArgs,
}

/// The most episodes `check` runs per variation and `sanity` in all: a day of work on
/// a few cores, with every result held for the report.
pub const MAX_CHECK_EPISODES: u64 = 100_000;

/// A progress bar over episodes (on a terminal only).
pub(super) fn progress(len: u64) -> indicatif::ProgressBar {
    nrvlm_core::cli::progress_bar(len, "episodes")
}

pub fn check(a: &CheckArgs) -> Result<String> {
    let task = rollout::task(&a.task)?;
    let variations: Vec<usize> = match a.variation {
        Some(v) => {
            rollout::validate(&a.task, v)?;
            vec![v]
        }
        None => (0..task.variations()).collect(),
    };
    nrvlm_core::cli::check_count(
        "--episodes",
        a.episodes,
        MAX_CHECK_EPISODES,
        "episodes per variation; each is a simulated demo of about a second",
    )?;
    let jobs: Vec<(usize, u64)> = variations
        .iter()
        .flat_map(|&v| (0..a.episodes).map(move |i| (v, a.seed + i)))
        .collect();
    let bar = progress(jobs.len() as u64);
    // (variation, seed, success, failure, replay succeeded)
    type Checked = (usize, u64, bool, Option<String>, Option<bool>);
    let results: Vec<Checked> = jobs
        .par_iter()
        .map(|&(v, seed)| {
            let (_, waypoints, out) =
                rollout::run_expert(&a.task, v, seed).expect("task and variation were checked");
            let replayed = (a.replay && out.success).then(|| {
                let steps = record::step_records(&out.frames, &out.keyframes(), &out.action_ends, &waypoints);
                record::replay_steps(&a.task, v, seed, &steps, true).is_ok_and(|r| r.success)
            });
            bar.inc(1);
            (v, seed, out.success, out.failure, replayed)
        })
        .collect();
    bar.finish_and_clear();
    let per_variation: Vec<serde_json::Value> = variations
        .iter()
        .map(|&v| {
            let mine: Vec<_> = results.iter().filter(|r| r.0 == v).collect();
            let ok = mine.iter().filter(|r| r.2).count();
            json!({"variation": v, "episodes": mine.len(), "successes": ok, "rate": ok as f64 / mine.len() as f64})
        })
        .collect();
    let successes = results.iter().filter(|r| r.2).count();
    let replays: Option<(usize, usize)> = a.replay.then(|| {
        let tried = results.iter().filter(|r| r.4.is_some()).count();
        (tried, results.iter().filter(|r| r.4 == Some(true)).count())
    });
    let failures: Vec<serde_json::Value> = results
        .iter()
        .filter(|r| !r.2)
        .map(|r| json!({"variation": r.0, "seed": r.1, "reason": r.3}))
        .collect();
    let report = json!({
        "task": a.task,
        "episodes": results.len(),
        "successes": successes,
        "rate": successes as f64 / results.len() as f64,
        "variations": per_variation,
        "failures": failures,
    });
    let mut report = report;
    if let Some((tried, ok)) = replays {
        report["replays"] = tried.into();
        report["replay_successes"] = ok.into();
    }
    Ok(match a.format.format {
        Format::Json => serde_json::to_string(&report)? + "\n",
        Format::Text => {
            let rows: Vec<Vec<String>> = per_variation
                .iter()
                .map(|v| {
                    vec![
                        format!("{} v{}", a.task, v["variation"]),
                        v["episodes"].to_string(),
                        v["successes"].to_string(),
                        format!("{:.1}%", 100.0 * v["rate"].as_f64().unwrap_or(0.0)),
                    ]
                })
                .collect();
            let mut out = super::render_table(&["task", "episodes", "successes", "rate"], &rows);
            if let Some((tried, ok)) = replays {
                out.push_str(&format!(
                    "replays of the successful demos' keyframe actions: {ok}/{tried} succeed\n"
                ));
            }
            for f in &failures {
                out.push_str(&format!(
                    "failed: variation {} seed {}: {}\n",
                    f["variation"],
                    f["seed"],
                    f["reason"].as_str().unwrap_or("")
                ));
            }
            out
        }
    })
}

#[derive(Debug, Clone, Args)]
pub struct RenderArgs {
    #[command(flatten)]
    pub episode: EpisodeArgs,
    #[command(flatten)]
    pub out: OutArgs,
    /// Render after running the expert instead of right after spawning.
    #[arg(long)]
    pub after_expert: bool,
}

pub fn render(a: &RenderArgs) -> Result<String> {
    let mut episode = LiveEpisode::spawn(&a.episode.task, a.episode.variation, a.episode.seed)?;
    if a.after_expert {
        let actions: Vec<Action> = episode.expert().into_iter().map(|w| w.action).collect();
        execute(
            &mut episode,
            &actions,
            &Executor::default(),
            false,
            &mut |_, _| {},
        );
    }
    std::fs::create_dir_all(&a.out.out).with_context(|| a.out.out.display().to_string())?;
    let mut written = Vec::new();
    for cam in episode.scene.cameras() {
        let img = episode.scene.render(&cam);
        let path = a.out.out.join(format!("{}.png", cam.name));
        write_rgb_png(&path, &img.rgb)?;
        written.push(path.display().to_string());
    }
    Ok(written.join("\n") + "\n")
}

#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// An episode folder (with episode.json), or a folder of episodes (a dataset, a
    /// task): then every episode under it is replayed.
    pub episode_dir: PathBuf,
    #[command(flatten)]
    pub format: FormatArgs,
}

/// Every episode folder under `root` (folders holding an episode.json), sorted.
fn episode_dirs(root: &std::path::Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).with_context(|| d.display().to_string())? {
            let p = entry.with_context(|| d.display().to_string())?.path();
            if p.is_dir()
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
            {
                if p.join("episode.json").is_file() {
                    out.push(p);
                } else {
                    stack.push(p);
                }
            }
        }
    }
    out.sort();
    Ok(out)
}

fn replay_dataset(a: &ReplayArgs) -> Result<String> {
    let dirs = episode_dirs(&a.episode_dir)?;
    if dirs.is_empty() {
        bail!("{}: no episodes", a.episode_dir.display());
    }
    let bar = progress(dirs.len() as u64);
    let reports: Vec<(PathBuf, Result<record::ReplayReport, String>)> = dirs
        .par_iter()
        .map(|d| {
            let r = record::replay(d).map_err(|e| e.to_string());
            bar.inc(1);
            (d.clone(), r)
        })
        .collect();
    bar.finish_and_clear();
    let ok = reports
        .iter()
        .filter(|(_, r)| r.as_ref().is_ok_and(|r| r.success))
        .count();
    let matches = reports
        .iter()
        .filter(|(_, r)| r.as_ref().is_ok_and(|r| r.matches_recording))
        .count();
    let failures: Vec<serde_json::Value> = reports
        .iter()
        .filter(|(_, r)| !r.as_ref().is_ok_and(|r| r.success))
        .map(|(d, r)| {
            let reason = match r {
                Ok(r) => r.failure.clone().unwrap_or_default(),
                Err(e) => e.clone(),
            };
            json!({"episode_dir": d.display().to_string(), "reason": reason})
        })
        .collect();
    let report = json!({"episodes": reports.len(), "successes": ok, "matches_recording": matches, "failures": failures});
    let text = match a.format.format {
        Format::Json => serde_json::to_string(&report)? + "\n",
        Format::Text => {
            let mut out = format!(
                "{} episodes replayed: {ok} succeed, {matches} match their recording\n",
                reports.len()
            );
            for f in &failures {
                out.push_str(&format!(
                    "  {}: {}\n",
                    f["episode_dir"].as_str().unwrap_or(""),
                    f["reason"].as_str().unwrap_or("")
                ));
            }
            out
        }
    };
    // A dataset whose episodes do not all replay is not a clean result.
    if !failures.is_empty() {
        print!("{text}");
        bail!(
            "{} of {} episodes did not replay successfully",
            failures.len(),
            reports.len()
        );
    }
    Ok(text)
}

pub fn replay(a: &ReplayArgs) -> Result<String> {
    if a.episode_dir.join("dataset.json").is_file()
        || (a.episode_dir.is_dir() && !a.episode_dir.join("episode.json").exists())
    {
        return replay_dataset(a);
    }
    let report = record::replay(&a.episode_dir)?;
    Ok(match a.format.format {
        Format::Json => serde_json::to_string(&report)? + "\n",
        Format::Text => format!(
            "success: {} (recorded {}), matches recording: {}, largest keyframe error {:.4} m over {} actions{}\n",
            report.success,
            report.recorded_success,
            report.matches_recording,
            report.max_position_error,
            report.actions,
            report.failure.as_deref().map(|f| format!("; {f}")).unwrap_or_default()
        ),
    })
}

#[derive(Debug, Clone, Args)]
pub struct GifArgs {
    /// An episode folder recorded with images.
    pub episode_dir: PathBuf,
    /// Output file (default: <episode_dir>/front.gif).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub(super) fn gif_of(dir: &std::path::Path, out: &std::path::Path) -> Result<()> {
    let (meta, _) = read_episode(dir)?;
    let frames: Vec<PathBuf> = meta
        .image_frames
        .get(CAMERAS[0])
        .map(|f| {
            f.iter()
                .filter(|&&i| i.is_multiple_of(VIDEO_EVERY))
                .map(|&i| image_path(dir, CAMERAS[0], "rgb", i))
                .collect()
        })
        .unwrap_or_default();
    super::gif_writer::write_gif(
        &frames,
        out,
        (100.0 * meta.control_dt * VIDEO_EVERY as f64).round() as u16,
    )
}

pub fn gif(a: &GifArgs) -> Result<String> {
    let out = a.out.clone().unwrap_or_else(|| a.episode_dir.join("front.gif"));
    gif_of(&a.episode_dir, &out)?;
    Ok(format!("{}\n", out.display()))
}

#[derive(Debug, Clone, Args)]
pub struct SanityArgs {
    /// Random episodes to run (tasks and variations drawn at random).
    #[arg(long, default_value_t = 1000)]
    pub episodes: u64,
    /// Seed of the drawn tasks, variations and episode seeds.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Largest penetration allowed between two colliders (m).
    #[arg(long, default_value_t = 0.03)]
    pub tolerance: f64,
    #[command(flatten)]
    pub format: FormatArgs,
}

pub fn sanity(a: &SanityArgs) -> Result<String> {
    nrvlm_core::cli::check_count(
        "--episodes",
        a.episodes,
        MAX_CHECK_EPISODES,
        "each is a simulated episode of about a second",
    )?;
    let bar = progress(a.episodes);
    let results: Vec<crate::sanity::SanityReport> = (0..a.episodes)
        .into_par_iter()
        .map(|i| {
            let r = crate::sanity::random_episode(i, a.seed);
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    let deepest = results.iter().map(|r| r.deepest_penetration).fold(0.0, f64::max);
    let problems: Vec<serde_json::Value> = results
        .iter()
        .enumerate()
        .filter_map(|(i, r)| {
            let reason = r.problem.clone().or_else(|| {
                (r.deepest_penetration > a.tolerance).then(|| format!("penetration {:.4} m between {}", r.deepest_penetration, r.deepest_pair))
            })?;
            Some(json!({"episode": i, "task": r.task, "variation": r.variation, "seed": r.seed, "reason": reason}))
        })
        .collect();
    let report = json!({
        "episodes": results.len(),
        "seed": a.seed,
        "max_penetration_m": deepest,
        "tolerance_m": a.tolerance,
        "problems": problems,
        "ok": problems.is_empty(),
    });
    let text = match a.format.format {
        Format::Json => serde_json::to_string(&report)? + "\n",
        Format::Text => {
            let mut out = format!(
                "{} random episodes: {} problems, deepest penetration {:.4} m (tolerance {})\n",
                results.len(),
                problems.len(),
                deepest,
                a.tolerance
            );
            for p in &problems {
                out.push_str(&format!(
                    "  episode {} ({}): {}\n",
                    p["episode"],
                    p["task"].as_str().unwrap_or(""),
                    p["reason"].as_str().unwrap_or("")
                ));
            }
            out
        }
    };
    if !problems.is_empty() {
        print!("{text}");
        bail!("{} of {} episodes had problems", problems.len(), results.len());
    }
    Ok(text)
}
