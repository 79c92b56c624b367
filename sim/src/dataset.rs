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

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nrvlm_metrics::records::{read_records, write_atomic, write_records, InstructionRecord};
use rayon::prelude::*;
use serde::Serialize;
use thiserror::Error;

use crate::episode::{read_episode, EpisodeIoError};
use crate::record::{record_demo, Destination, RecordError, RecordMode};
use crate::references::references;
use crate::rng::Rng;
use crate::task::{Split, Task};

/// The manifest's format tag.
pub const FORMAT: &str = "nrvlm-dataset/1";
/// The split folders, in order.
pub const SPLITS: [&str; 3] = ["train", "val", "test"];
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
    Records(#[from] nrvlm_metrics::MetricsError),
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
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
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
        root.join(self.task)
            .join(format!("variation{}", self.variation))
            .join(self.split)
            .join(format!("episode{:04}", self.index))
    }

    /// The episode's seed at `attempt`.
    pub fn seed(&self, base: u64, attempt: u64) -> u64 {
        // FNV-1a of the task name keeps seeds stable when tasks are added or reordered.
        let mut h: u64 = 0xCBF2_9CE4_8422_2325;
        for b in self.task.bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01B3);
        }
        let split = SPLITS.iter().position(|s| *s == self.split).unwrap_or(0) as u64;
        let key = h ^ (split << 56) ^ ((self.variation as u64) << 40) ^ ((self.index as u64) << 8) ^ attempt;
        Rng::derive(base, key).next_u64()
    }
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

/// Whether a successful recording of the episode is at `dir`, and with which attempt
/// it was made.
fn completed_attempt(p: &Planned, base: u64, dir: &Path) -> Option<u64> {
    let (meta, _) = read_episode(dir).ok()?;
    if !meta.success || meta.task != p.task || meta.variation != p.variation {
        return None;
    }
    (0..MAX_ATTEMPTS).find(|&a| p.seed(base, a) == meta.seed)
}

/// What making (or finding) one episode did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Made {
    pub skipped: bool,
    /// Failed expert attempts before the recorded one.
    pub failed_attempts: u64,
}

/// Makes one planned episode (or finds it complete).
pub fn make_episode(cfg: &DatasetConfig, p: &Planned) -> Result<Made, DatasetError> {
    let dir = p.dir(&cfg.out);
    if let Some(attempt) = completed_attempt(p, cfg.seed, &dir) {
        // A run killed between the recording and its references only lacks the latter.
        if !dir.join(EPISODE_REFERENCES).is_file() {
            let (meta, low_dim) = read_episode(&dir)?;
            write_records(
                &dir.join(EPISODE_REFERENCES),
                &references(&meta, &low_dim, cfg.refs_per_step),
            )?;
        }
        return Ok(Made {
            skipped: true,
            failed_attempts: attempt,
        });
    }
    let dest = Destination {
        root: cfg.out.clone(),
        split: p.split.to_string(),
        index: p.index,
    };
    let mut last_reason = String::new();
    for attempt in 0..MAX_ATTEMPTS {
        let rec = record_demo(p.task, p.variation, p.seed(cfg.seed, attempt), cfg.record, &dest)?;
        if rec.meta.success {
            let (meta, low_dim) = read_episode(&rec.dir)?;
            write_records(
                &rec.dir.join(EPISODE_REFERENCES),
                &references(&meta, &low_dim, cfg.refs_per_step),
            )?;
            return Ok(Made {
                skipped: false,
                failed_attempts: attempt,
            });
        }
        last_reason = rec.meta.failure.unwrap_or_default();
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
    /// Whether the manifest and reference files were written (runs without a shard).
    pub assembled: bool,
}

/// Builds (or resumes) the dataset; `progress` is called after each episode.
pub fn build(cfg: &DatasetConfig, progress: &(dyn Fn() + Sync)) -> Result<BuildReport, DatasetError> {
    std::fs::create_dir_all(&cfg.out).map_err(|source| DatasetError::Io {
        path: cfg.out.clone(),
        source,
    })?;
    let all = plan(&cfg.tasks, cfg.episodes_per_task);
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
        assembled: false,
    };
    if cfg.shard.is_none() {
        assemble(cfg, &all, report.failed_attempts_resampled)?;
        report.assembled = true;
    }
    Ok(report)
}

/// Writes `references/{split}.jsonl` and `dataset.json` from the complete episodes.
fn assemble(cfg: &DatasetConfig, all: &[Planned], failed_attempts: u64) -> Result<(), DatasetError> {
    let ref_dir = cfg.out.join("references");
    std::fs::create_dir_all(&ref_dir).map_err(|source| DatasetError::Io {
        path: ref_dir.clone(),
        source,
    })?;
    for split in SPLITS {
        let mut records: Vec<InstructionRecord> = Vec::new();
        for p in all.iter().filter(|p| p.split == split) {
            let path = p.dir(&cfg.out).join(EPISODE_REFERENCES);
            records.extend(read_records(&path)?.into_iter().map(|(_, r)| r));
        }
        write_records(&ref_dir.join(format!("{split}.jsonl")), &records)?;
    }
    let counts = split_counts(cfg.episodes_per_task);
    let tasks: Vec<serde_json::Value> = cfg
        .tasks
        .iter()
        .map(|t| {
            serde_json::json!({
                "name": t.name(),
                "split": t.split().as_str(),
                "never_for_training": t.split() == Split::Novel,
                "variations": t.variations(),
                "descriptions": (0..t.variations()).map(|v| t.descriptions(v)).collect::<Vec<_>>(),
                "episodes": {"train": counts[0], "val": counts[1], "test": counts[2]},
            })
        })
        .collect();
    let variations: usize = cfg.tasks.iter().map(|t| t.variations()).sum();
    let train_variations: usize = cfg
        .tasks
        .iter()
        .filter(|t| t.split() == Split::Train)
        .map(|t| t.variations())
        .sum();
    let manifest = serde_json::json!({
        "format": FORMAT,
        "version": env!("CARGO_PKG_VERSION"),
        "command": cfg.command,
        "seed": cfg.seed,
        "episodes_per_task": cfg.episodes_per_task,
        "splits": {"train": counts[0], "val": counts[1], "test": counts[2]},
        "episodes": all.len(),
        "variations": variations,
        "train_task_variations": train_variations,
        "refs_per_step": cfg.refs_per_step,
        "synthetic_references": true,
        "references": {"train": "references/train.jsonl", "val": "references/val.jsonl", "test": "references/test.jsonl"},
        "evaluation": {"split": "test", "episodes_per_task": counts[2]},
        "expert_failures_resampled": failed_attempts,
        "tasks": tasks,
    });
    let mut text = serde_json::to_string_pretty(&manifest).expect("the manifest serialises");
    text.push('\n');
    write_atomic(&cfg.out.join("dataset.json"), text.as_bytes())?;
    Ok(())
}

/// Summary figures of a built dataset.
#[derive(Clone, Debug, Serialize)]
pub struct Stats {
    pub episodes: BTreeMap<String, BTreeMap<String, usize>>,
    pub variations: usize,
    pub steps_per_episode: MinMeanMax,
    pub words_per_instruction: MinMeanMax,
    pub instructions: usize,
    pub distinct_unigrams: usize,
    pub distinct_bigrams: usize,
    pub annotators: usize,
    /// sacrebleu BLEU of each reference against the other references of its step.
    pub self_bleu: f64,
    pub synthetic_references: bool,
    /// Task -> camera -> what the camera sees of the steps' target parts at their
    /// keyframes (empty for datasets recorded without images).
    pub visibility: BTreeMap<String, BTreeMap<String, crate::visibility::CameraVisibility>>,
}

#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct MinMeanMax {
    pub min: f64,
    pub mean: f64,
    pub max: f64,
}

fn min_mean_max(values: &[f64]) -> MinMeanMax {
    if values.is_empty() {
        return MinMeanMax {
            min: 0.0,
            mean: 0.0,
            max: 0.0,
        };
    }
    MinMeanMax {
        min: values.iter().copied().fold(f64::INFINITY, f64::min),
        mean: values.iter().sum::<f64>() / values.len() as f64,
        max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    }
}

/// Reads `dir/dataset.json` and the reference files and computes the figures.
pub fn stats(dir: &Path) -> Result<Stats, DatasetError> {
    let manifest_path = dir.join("dataset.json");
    let text = std::fs::read_to_string(&manifest_path).map_err(|source| DatasetError::Io {
        path: manifest_path.clone(),
        source,
    })?;
    let manifest: serde_json::Value = serde_json::from_str(&text).map_err(|e| DatasetError::Invalid {
        path: manifest_path.clone(),
        message: format!("line {}: {e}", e.line()),
    })?;
    if manifest["format"] != FORMAT {
        return Err(DatasetError::Invalid {
            path: manifest_path,
            message: format!("format is not '{FORMAT}'"),
        });
    }
    let invalid = |m: &str| DatasetError::Invalid {
        path: dir.join("dataset.json"),
        message: m.to_string(),
    };
    let tasks = manifest["tasks"]
        .as_array()
        .ok_or_else(|| invalid("no 'tasks' array"))?;
    let mut episodes: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    let mut steps = Vec::new();
    let mut variations = 0;
    for t in tasks {
        let name = t["name"]
            .as_str()
            .ok_or_else(|| invalid("a task without a name"))?;
        variations += t["variations"].as_u64().unwrap_or(0) as usize;
        for split in SPLITS {
            let n = t["episodes"][split].as_u64().unwrap_or(0) as usize;
            episodes
                .entry(split.to_string())
                .or_default()
                .insert(name.to_string(), n);
        }
    }
    let mut by_step: BTreeMap<(String, u32), Vec<String>> = BTreeMap::new();
    let mut annotators = std::collections::BTreeSet::new();
    for split in SPLITS {
        for (_, r) in read_records(&dir.join("references").join(format!("{split}.jsonl")))? {
            if let Some(a) = &r.annotator {
                annotators.insert(a.clone());
            }
            by_step.entry((r.episode, r.step)).or_default().push(r.text);
        }
    }
    let mut per_episode: BTreeMap<&str, u32> = BTreeMap::new();
    for (episode, step) in by_step.keys() {
        let e = per_episode.entry(episode.as_str()).or_default();
        *e = (*e).max(step + 1);
    }
    steps.extend(per_episode.values().map(|&n| f64::from(n)));
    let mut words = Vec::new();
    let mut unigrams = std::collections::HashSet::new();
    let mut bigrams = std::collections::HashSet::new();
    let mut hypotheses = Vec::new();
    let mut refs = Vec::new();
    for texts in by_step.values() {
        for (i, t) in texts.iter().enumerate() {
            let tokens: Vec<String> = t.to_lowercase().split_whitespace().map(str::to_string).collect();
            words.push(tokens.len() as f64);
            for w in tokens.windows(2) {
                bigrams.insert((w[0].clone(), w[1].clone()));
            }
            unigrams.extend(tokens);
            if texts.len() > 1 {
                hypotheses.push(t.clone());
                refs.push(
                    texts
                        .iter()
                        .enumerate()
                        .filter(|(j, _)| *j != i)
                        .map(|(_, o)| o.clone())
                        .collect(),
                );
            }
        }
    }
    let corpus = nrvlm_metrics::Corpus {
        hypotheses,
        references: refs,
    };
    let self_bleu = if corpus.hypotheses.is_empty() {
        0.0
    } else {
        nrvlm_metrics::corpus_score(&nrvlm_metrics::Bleu::default(), &corpus)
    };
    Ok(Stats {
        episodes,
        variations,
        steps_per_episode: min_mean_max(&steps),
        words_per_instruction: min_mean_max(&words),
        instructions: words.len(),
        distinct_unigrams: unigrams.len(),
        distinct_bigrams: bigrams.len(),
        annotators: annotators.len(),
        self_bleu,
        synthetic_references: manifest["synthetic_references"].as_bool().unwrap_or(false),
        visibility: crate::visibility::visibility(dir)?,
    })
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
