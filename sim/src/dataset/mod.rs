//! The NrVLM-style dataset: for every task, episodes split 10:1:1 into train / val /
//! test (300 per task = 250 / 25 / 25), variations cycled within each split, each
//! episode an expert demo recorded with images plus its synthetic reference
//! instructions; a manifest and per-split reference files at the root.
//!
//! Every episode's seed is derived from (seed, task, variation, split, index, attempt),
//! so the bytes do not depend on how many threads or machines made them. A complete
//! episode (its folder, renamed into place atomically) is skipped when the command runs
//! again (only its `references.jsonl` is written if that is missing), so a killed run
//! resumes where it stopped. An
//! expert failure is re-recorded with the next attempt's seed and counted.
//! `--shard i/n` runs make only their share of the episodes; one run without a shard
//! afterwards (every episode then skipped) writes the manifest and the reference files.

use std::path::{Path, PathBuf};

use nrvlm_core::fs::write_atomic;
use nrvlm_core::records::{read_records, write_records, InstructionRecord};
use rayon::prelude::*;
use serde::Serialize;
use thiserror::Error;

use crate::episode::{read_episode, verify_images, EpisodeIoError};
use crate::record::{record_demo, Destination, RecordError, RecordMode};
use crate::references::references;
use crate::rng::Rng;
use crate::task::Task;

mod manifest;
mod options;
pub mod reader;
mod stats;

pub use manifest::{Manifest, SplitCounts, TaskEntry};
pub use stats::{damaged_episodes, stats, MinMeanMax, Stats};

/// The manifest's format tag.
pub const FORMAT: &str = "nrvlm-dataset/1";
/// The split folders, in order.
pub const SPLITS: [&str; 3] = ["train", "val", "test"];
/// The most episodes per task a dataset plans (the paper's size is 300).
pub const MAX_EPISODES_PER_TASK: usize = 100_000;
/// Attempts (seeds) per episode before giving up on it.
pub const MAX_ATTEMPTS: u64 = 10;
/// The per-episode reference file.
pub const EPISODE_REFERENCES: &str = "references.jsonl";

#[derive(Debug, Error)]
pub enum DatasetError {
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error(transparent)]
    Episode(#[from] EpisodeIoError),
    #[error(transparent)]
    /// Files and instruction records.
    Core(#[from] nrvlm_core::CoreError),
    #[error("{task} variation {variation} {split} episode {index}: the expert failed {MAX_ATTEMPTS} seeds in a row (last: {reason})")]
    Unsolvable {
        task: String,
        variation: usize,
        split: String,
        index: usize,
        reason: String,
    },
    #[error("{}: {message}", path.display())]
    Invalid { path: PathBuf, message: String },
}

/// What to build.
#[derive(Clone)]
pub struct DatasetConfig {
    pub out: PathBuf,
    pub tasks: Vec<&'static dyn Task>,
    pub episodes_per_task: usize,
    pub seed: u64,
    pub refs_per_step: usize,
    pub record: RecordMode,
    /// Which of [`SPLITS`] to make, in that order (an evaluation needs only the test split;
    /// every episode's seed is its own, so a split's episodes are the same bytes either way).
    pub splits: Vec<&'static str>,
    /// (i, n): make episodes whose plan position is i modulo n.
    pub shard: Option<(usize, usize)>,
    /// The command line, for the manifest.
    pub command: String,
}

/// Episodes per split for `n` per task, 10:1:1 (300 -> 250 / 25 / 25; 3 -> 1 / 1 / 1).
pub fn split_counts(n: usize) -> [usize; 3] {
    // At least one validation and one test episode once there are three.
    let held_out = (((n as f64) / 12.0).round() as usize)
        .max(usize::from(n >= 3))
        .min(n / 3);
    [n - 2 * held_out, held_out, held_out]
}

/// One planned episode.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Planned {
    pub task: &'static str,
    pub variation: usize,
    pub split: &'static str,
    pub index: usize,
}

impl Planned {
    pub fn dir(&self, root: &Path) -> PathBuf {
        root.join(crate::episode::episode_path(
            self.task,
            self.variation,
            self.split,
            self.index,
        ))
    }

    /// The episode's seed at `attempt`.
    pub fn seed(&self, base: u64, attempt: u64) -> u64 {
        // FNV-1a of the task name keeps seeds stable when tasks are added or reordered.
        let h = crate::rng::fnv1a(self.task);
        let split = SPLITS.iter().position(|s| *s == self.split).unwrap_or(0) as u64;
        let key = h ^ (split << 56) ^ ((self.variation as u64) << 40) ^ ((self.index as u64) << 8) ^ attempt;
        Rng::derive(base, key).next_u64()
    }
}

/// The splits named in `names` (each one of [`SPLITS`]), in [`SPLITS`] order and each once.
pub fn parse_splits(names: &[String]) -> Result<Vec<&'static str>, String> {
    for n in names {
        if !SPLITS.contains(&n.as_str()) {
            return Err(format!("unknown split '{n}' (splits: {})", SPLITS.join(", ")));
        }
    }
    let chosen: Vec<&'static str> = SPLITS
        .into_iter()
        .filter(|s| names.iter().any(|n| n == s))
        .collect();
    if chosen.is_empty() {
        return Err("no split chosen".to_string());
    }
    Ok(chosen)
}

/// Every episode of the dataset, in a fixed order (task, split, index).
pub fn plan(tasks: &[&'static dyn Task], episodes_per_task: usize) -> Vec<Planned> {
    let counts = split_counts(episodes_per_task);
    let mut out = Vec::new();
    for task in tasks {
        for (split, &count) in SPLITS.iter().zip(&counts) {
            for index in 0..count {
                out.push(Planned {
                    task: task.name(),
                    variation: index % task.variations(),
                    split,
                    index,
                });
            }
        }
    }
    out
}

/// What is at an episode's place.
enum Found {
    Nothing,
    /// A complete, verified recording, made with this attempt.
    Complete(u64),
    /// Something that is not a complete recording of this episode (a corrupt file, a
    /// missing or damaged image, a failed demo): it is recorded again.
    Broken,
}

/// Whether a successful, whole recording of the episode is at `dir` (its metadata,
/// low-dim records and every listed image, [`verify_images`]), and with which attempt
/// it was made.
fn find_episode(p: &Planned, base: u64, dir: &Path) -> Found {
    if !dir.exists() {
        return Found::Nothing;
    }
    let Ok((meta, _)) = read_episode(dir) else {
        return Found::Broken;
    };
    if !meta.success || meta.task != p.task || meta.variation != p.variation {
        return Found::Broken;
    }
    if verify_images(dir, &meta).is_err() {
        return Found::Broken;
    }
    match (0..MAX_ATTEMPTS).find(|&a| p.seed(base, a) == meta.seed) {
        Some(a) => Found::Complete(a),
        None => Found::Broken,
    }
}

/// What making (or finding) one episode did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Made {
    pub skipped: bool,
    /// Something incomplete or damaged was at its place and was recorded again.
    pub repaired: bool,
    /// Failed expert attempts before the recorded one.
    pub failed_attempts: u64,
}

/// Makes one planned episode (or finds it complete).
pub fn make_episode(cfg: &DatasetConfig, p: &Planned) -> Result<Made, DatasetError> {
    let dir = p.dir(&cfg.out);
    let found = find_episode(p, cfg.seed, &dir);
    if let Found::Complete(attempt) = found {
        // A run killed between the recording and its references only lacks the latter
        // (and a damaged reference file is written again).
        if read_records(&dir.join(EPISODE_REFERENCES)).is_err() {
            let (meta, low_dim) = read_episode(&dir)?;
            write_records(
                &dir.join(EPISODE_REFERENCES),
                &references(&meta, &low_dim, cfg.refs_per_step),
            )?;
        }
        tracing::debug!(episode = %dir.display(), "complete; skipped");
        return Ok(Made {
            skipped: true,
            repaired: false,
            failed_attempts: attempt,
        });
    }
    let repaired = matches!(found, Found::Broken);
    let dest = Destination {
        root: cfg.out.clone(),
        split: p.split.to_string(),
        index: p.index,
    };
    let mut last_reason = String::new();
    for attempt in 0..MAX_ATTEMPTS {
        let rec = record_demo(p.task, p.variation, p.seed(cfg.seed, attempt), cfg.record, &dest)?;
        if rec.meta.success {
            tracing::debug!(episode = %rec.dir.display(), attempt, repaired, "recorded");
            let (meta, low_dim) = read_episode(&rec.dir)?;
            write_records(
                &rec.dir.join(EPISODE_REFERENCES),
                &references(&meta, &low_dim, cfg.refs_per_step),
            )?;
            return Ok(Made {
                skipped: false,
                repaired,
                failed_attempts: attempt,
            });
        }
        last_reason = rec.meta.failure.unwrap_or_default();
        tracing::info!(task = p.task, variation = p.variation, attempt, reason = %last_reason, "expert demo failed; re-sampling its seed");
    }
    let _ = std::fs::remove_dir_all(&dir);
    Err(DatasetError::Unsolvable {
        task: p.task.to_string(),
        variation: p.variation,
        split: p.split.to_string(),
        index: p.index,
        reason: last_reason,
    })
}

/// The result of a dataset run.
#[derive(Clone, Debug, Serialize)]
pub struct BuildReport {
    pub planned: usize,
    /// Episodes this run was responsible for (its shard).
    pub in_shard: usize,
    pub made: usize,
    pub skipped: usize,
    pub failed_attempts_resampled: u64,
    /// Kept episodes found incomplete or damaged (an image missing or not a whole PNG, an
    /// unreadable episode.json) and recorded again.
    pub repaired: usize,
    /// Temporary files and folders of killed runs removed.
    pub stale_temps_removed: usize,
    /// Whether the manifest and reference files were written (runs without a shard).
    pub assembled: bool,
}

/// Builds (or resumes) the dataset; `progress` is called after each episode.
pub fn build(cfg: &DatasetConfig, progress: &(dyn Fn() + Sync)) -> Result<BuildReport, DatasetError> {
    std::fs::create_dir_all(&cfg.out).map_err(nrvlm_core::error::io(&cfg.out))?;
    options::check_or_record(cfg)?;
    let all: Vec<Planned> = plan(&cfg.tasks, cfg.episodes_per_task)
        .into_iter()
        .filter(|p| cfg.splits.contains(&p.split))
        .collect();
    let stale_temps_removed = remove_stale_temps(cfg, &all)?;
    let mine: Vec<&Planned> = all
        .iter()
        .enumerate()
        .filter(|(i, _)| cfg.shard.is_none_or(|(k, n)| i % n == k))
        .map(|(_, p)| p)
        .collect();
    let results: Vec<Result<Made, DatasetError>> = mine
        .par_iter()
        .map(|p| {
            let r = make_episode(cfg, p);
            progress();
            r
        })
        .collect();
    let mut made = Vec::with_capacity(results.len());
    for r in results {
        made.push(r?);
    }
    let mut report = BuildReport {
        planned: all.len(),
        in_shard: mine.len(),
        made: made.iter().filter(|m| !m.skipped).count(),
        skipped: made.iter().filter(|m| m.skipped).count(),
        failed_attempts_resampled: made.iter().map(|m| m.failed_attempts).sum(),
        repaired: made.iter().filter(|m| m.repaired).count(),
        stale_temps_removed,
        assembled: false,
    };
    if cfg.shard.is_none() {
        assemble(cfg, &all, report.failed_attempts_resampled)?;
        report.assembled = true;
    }
    Ok(report)
}

/// Removes what killed runs left: temporary episode folders beside the episodes,
/// temporary files inside them and at the root ([`nrvlm_core::fs::is_stale_temp`]).
fn remove_stale_temps(cfg: &DatasetConfig, all: &[Planned]) -> Result<usize, DatasetError> {
    let mut dirs: std::collections::BTreeSet<PathBuf> = [cfg.out.clone(), cfg.out.join("references")].into();
    for p in all {
        let dir = p.dir(&cfg.out);
        if let Some(parent) = dir.parent() {
            dirs.insert(parent.to_path_buf());
        }
        dirs.insert(dir);
    }
    let mut removed = 0;
    for d in &dirs {
        removed += nrvlm_core::fs::remove_stale_temps(d)?;
    }
    Ok(removed)
}

/// Writes `references/{split}.jsonl` and `dataset.json` from the complete episodes.
fn assemble(cfg: &DatasetConfig, all: &[Planned], failed_attempts: u64) -> Result<(), DatasetError> {
    let ref_dir = cfg.out.join("references");
    std::fs::create_dir_all(&ref_dir).map_err(nrvlm_core::error::io(&ref_dir))?;
    for split in SPLITS {
        let mut records: Vec<InstructionRecord> = Vec::new();
        for p in all.iter().filter(|p| p.split == split) {
            let path = p.dir(&cfg.out).join(EPISODE_REFERENCES);
            records.extend(read_records(&path)?.into_iter().map(|(_, r)| r));
        }
        write_records(&ref_dir.join(format!("{split}.jsonl")), &records)?;
    }
    let manifest = Manifest::new(cfg, all.len(), failed_attempts);
    write_atomic(
        &cfg.out.join("dataset.json"),
        nrvlm_core::cli::json_pretty(&manifest).as_bytes(),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_are_ten_to_one_to_one() {
        assert_eq!(split_counts(300), [250, 25, 25]);
        assert_eq!(split_counts(12), [10, 1, 1]);
        assert_eq!(split_counts(3), [1, 1, 1]);
        assert_eq!(split_counts(1), [1, 0, 0]);
    }

    #[test]
    fn seeds_differ_per_episode_and_attempt_and_are_stable() {
        let p = Planned {
            task: "open_drawer",
            variation: 1,
            split: "val",
            index: 4,
        };
        let q = Planned {
            index: 5,
            ..p.clone()
        };
        assert_eq!(p.seed(0, 0), p.seed(0, 0));
        assert_ne!(p.seed(0, 0), p.seed(0, 1));
        assert_ne!(p.seed(0, 0), q.seed(0, 0));
        assert_ne!(p.seed(0, 0), p.seed(1, 0));
    }

    #[test]
    fn the_plan_cycles_variations_within_each_split() {
        let tasks = [crate::tasks::by_name("open_drawer").unwrap()];
        let plan = plan(&tasks, 12);
        assert_eq!(plan.len(), 12);
        let train: Vec<usize> = plan
            .iter()
            .filter(|p| p.split == "train")
            .map(|p| p.variation)
            .collect();
        assert_eq!(train, [0, 1, 2, 3, 4, 5, 6, 7, 8, 0]);
    }
}
