//! `dataset.json`, the manifest at a dataset's root (schema in ARCHITECTURE.md): one
//! typed struct, written by the builder and read back by `stats` and the readers.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{split_counts, DatasetConfig, DatasetError, FORMAT};
use crate::task::TaskGroup;

/// Episodes per dataset split.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitCounts {
    pub train: usize,
    pub val: usize,
    pub test: usize,
}

impl SplitCounts {
    fn of(counts: [usize; 3]) -> Self {
        SplitCounts {
            train: counts[0],
            val: counts[1],
            test: counts[2],
        }
    }

    /// The count of split `name` (0 for an unknown name).
    pub fn get(&self, name: &str) -> usize {
        match name {
            "train" => self.train,
            "val" => self.val,
            "test" => self.test,
            _ => 0,
        }
    }
}

/// The reference file of each split, relative to the root.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SplitFiles {
    pub train: String,
    pub val: String,
    pub test: String,
}

/// What the paper's evaluation reads.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Evaluation {
    pub split: String,
    pub episodes_per_task: usize,
}

/// One task of the dataset.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskEntry {
    pub name: String,
    /// The task group: "train" (the eight training tasks) or "novel".
    pub split: String,
    pub never_for_training: bool,
    pub variations: usize,
    /// Each variation's task descriptions.
    pub descriptions: Vec<Vec<String>>,
    pub episodes: SplitCounts,
}

/// `dataset.json`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    /// The nrvlm version that built it.
    pub version: String,
    pub command: String,
    pub seed: u64,
    pub episodes_per_task: usize,
    pub splits: SplitCounts,
    pub episodes: usize,
    pub variations: usize,
    pub train_task_variations: usize,
    pub refs_per_step: usize,
    pub synthetic_references: bool,
    pub references: SplitFiles,
    pub evaluation: Evaluation,
    pub expert_failures_resampled: u64,
    pub tasks: Vec<TaskEntry>,
}

impl Manifest {
    /// The manifest of a dataset built with `cfg` of `episodes` episodes.
    pub fn new(cfg: &DatasetConfig, episodes: usize, failed_attempts: u64) -> Manifest {
        // A split the build did not make counts 0 episodes (its reference file is empty).
        let mut counts = split_counts(cfg.episodes_per_task);
        for (count, split) in counts.iter_mut().zip(super::SPLITS) {
            if !cfg.splits.contains(&split) {
                *count = 0;
            }
        }
        let tasks = cfg
            .tasks
            .iter()
            .map(|t| TaskEntry {
                name: t.name().to_string(),
                split: t.group().as_str().to_string(),
                never_for_training: t.group() == TaskGroup::Novel,
                variations: t.variations(),
                descriptions: (0..t.variations()).map(|v| t.descriptions(v)).collect(),
                episodes: SplitCounts::of(counts),
            })
            .collect();
        Manifest {
            format: FORMAT.to_string(),
            version: env!("CARGO_PKG_VERSION").to_string(),
            command: cfg.command.clone(),
            seed: cfg.seed,
            episodes_per_task: cfg.episodes_per_task,
            splits: SplitCounts::of(counts),
            episodes,
            variations: cfg.tasks.iter().map(|t| t.variations()).sum(),
            train_task_variations: cfg
                .tasks
                .iter()
                .filter(|t| t.group() == TaskGroup::Train)
                .map(|t| t.variations())
                .sum(),
            refs_per_step: cfg.refs_per_step,
            synthetic_references: true,
            references: SplitFiles {
                train: "references/train.jsonl".into(),
                val: "references/val.jsonl".into(),
                test: "references/test.jsonl".into(),
            },
            evaluation: Evaluation {
                split: "test".into(),
                episodes_per_task: counts[2],
            },
            expert_failures_resampled: failed_attempts,
            tasks,
        }
    }

    /// Reads `dir/dataset.json`, checking its format.
    pub fn read(dir: &Path) -> Result<Manifest, DatasetError> {
        let path = dir.join("dataset.json");
        let text = std::fs::read_to_string(&path).map_err(nrvlm_core::error::io(&path))?;
        let manifest: Manifest = serde_json::from_str(&text).map_err(|e| DatasetError::Invalid {
            path: path.clone(),
            message: format!("line {}: {e}", e.line()),
        })?;
        if manifest.format != FORMAT {
            return Err(DatasetError::Invalid {
                path,
                message: format!("format is not '{FORMAT}'"),
            });
        }
        // Readers plan every episode from this count: a corrupt one must not allocate.
        if manifest.episodes_per_task == 0 || manifest.episodes_per_task > super::MAX_EPISODES_PER_TASK {
            return Err(DatasetError::Invalid {
                path,
                message: format!(
                    "episodes_per_task {} is outside 1..={}",
                    manifest.episodes_per_task,
                    super::MAX_EPISODES_PER_TASK
                ),
            });
        }
        Ok(manifest)
    }
}
