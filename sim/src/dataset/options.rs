//! `build-options.json`: the options of a dataset build that change its bytes, written by
//! the first run into a folder and checked by every later one (resumes and shards), so a
//! run with another `--seed`, another task list or size, or another reference count is
//! refused instead of silently overwriting or orphaning what is there. A run may add
//! splits (`--splits test`, later `--splits train,val,test`), never drop one.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{DatasetConfig, DatasetError, Manifest};
use crate::record::RecordMode;

/// The file's format tag.
pub const FORMAT: &str = "nrvlm-dataset-options/1";
/// Its name at the dataset's root.
pub const FILE: &str = "build-options.json";

#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
struct BuildOptions {
    format: String,
    seed: u64,
    episodes_per_task: usize,
    tasks: Vec<String>,
    refs_per_step: usize,
    images: String,
    /// Files written before `--splits` existed made every split.
    #[serde(default = "every_split")]
    splits: Vec<String>,
}

fn every_split() -> Vec<String> {
    super::SPLITS.iter().map(|s| s.to_string()).collect()
}

impl BuildOptions {
    fn of(cfg: &DatasetConfig) -> Self {
        BuildOptions {
            format: FORMAT.to_string(),
            seed: cfg.seed,
            episodes_per_task: cfg.episodes_per_task,
            tasks: cfg.tasks.iter().map(|t| t.name().to_string()).collect(),
            refs_per_step: cfg.refs_per_step,
            images: match cfg.record {
                RecordMode::Keyframes => "keyframes",
                RecordMode::All => "all",
                RecordMode::None => "none",
            }
            .to_string(),
            splits: cfg.splits.iter().map(|s| s.to_string()).collect(),
        }
    }

    /// What a dataset built before this file existed says of its options.
    fn of_manifest(m: &Manifest, images: &str) -> Self {
        BuildOptions {
            format: FORMAT.to_string(),
            seed: m.seed,
            episodes_per_task: m.episodes_per_task,
            tasks: m.tasks.iter().map(|t| t.name.clone()).collect(),
            refs_per_step: m.refs_per_step,
            images: images.to_string(),
            splits: super::SPLITS
                .iter()
                .filter(|s| m.splits.get(s) > 0)
                .map(|s| s.to_string())
                .collect(),
        }
    }

    /// The first option where `self` (what is there) and `run` differ, as the message.
    fn difference(&self, run: &BuildOptions) -> Option<String> {
        let tasks = |t: &[String]| t.join(",");
        let pairs = [
            ("--seed", self.seed.to_string(), run.seed.to_string()),
            (
                "--episodes-per-task",
                self.episodes_per_task.to_string(),
                run.episodes_per_task.to_string(),
            ),
            ("--tasks", tasks(&self.tasks), tasks(&run.tasks)),
            (
                "--refs-per-step",
                self.refs_per_step.to_string(),
                run.refs_per_step.to_string(),
            ),
            ("images", self.images.clone(), run.images.clone()),
            // Adding splits is a resume that makes more (every episode's seed is its own);
            // dropping one would leave its episodes out of the manifest.
            (
                "--splits",
                self.splits.join(","),
                if self.splits.iter().all(|s| run.splits.contains(s)) {
                    self.splits.join(",")
                } else {
                    run.splits.join(",")
                },
            ),
        ];
        pairs
            .into_iter()
            .find(|(_, a, b)| a != b)
            .map(|(flag, there, asked)| {
                format!(
                    "was built with {flag} {there}, this run has {flag} {asked}: resuming would mix or \
                 orphan episodes (give another --out, or the same options to resume)"
                )
            })
    }
}

/// Refuses a run whose options differ from those of the dataset in `cfg.out`, or
/// records them when the folder holds none yet.
pub fn check_or_record(cfg: &DatasetConfig) -> Result<(), DatasetError> {
    let run = BuildOptions::of(cfg);
    let path = cfg.out.join(FILE);
    let there = if path.is_file() {
        let text = std::fs::read_to_string(&path).map_err(nrvlm_core::error::io(&path))?;
        let o: BuildOptions = serde_json::from_str(&text).map_err(|e| DatasetError::Invalid {
            path: path.clone(),
            message: format!("line {}: {e}", e.line()),
        })?;
        if o.format != FORMAT {
            return Err(DatasetError::Invalid {
                path,
                message: format!("format is not '{FORMAT}'"),
            });
        }
        Some(o)
    } else if cfg.out.join("dataset.json").is_file() {
        Some(BuildOptions::of_manifest(&Manifest::read(&cfg.out)?, &run.images))
    } else {
        None
    };
    if let Some(there) = &there {
        if let Some(message) = there.difference(&run) {
            return Err(DatasetError::Invalid {
                path: cfg.out.clone(),
                message,
            });
        }
    }
    if !path.is_file() || there.is_some_and(|t| t.splits != run.splits) {
        write(&path, &run)?;
    }
    Ok(())
}

fn write(path: &Path, o: &BuildOptions) -> Result<(), DatasetError> {
    nrvlm_core::fs::write_atomic(path, nrvlm_core::cli::json_pretty(o).as_bytes())?;
    Ok(())
}
