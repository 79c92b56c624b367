//! `nrvlm-sim stats`: the figures of a built dataset (counts, steps, instruction
//! lengths, vocabulary, self-BLEU between a step's annotators, what each camera sees).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nrvlm_core::records::read_records;
use rayon::prelude::*;
use serde::Serialize;

use super::{DatasetError, Manifest, SPLITS};
use crate::episode::{read_episode, verify_images};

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

/// The episodes the manifest plans that are missing or damaged (unreadable metadata or
/// low-dim records, a failed demo, an image missing or not a whole PNG), with why.
pub fn damaged_episodes(dir: &Path, manifest: &Manifest) -> Result<Vec<(PathBuf, String)>, DatasetError> {
    let tasks = manifest
        .tasks
        .iter()
        .map(|t| {
            crate::rollout::task(&t.name).map_err(|e| DatasetError::Invalid {
                path: dir.join("dataset.json"),
                message: e.to_string(),
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let planned: Vec<super::Planned> = super::plan(&tasks, manifest.episodes_per_task)
        .into_iter()
        .filter(|p| manifest.splits.get(p.split) > 0)
        .collect();
    let mut damaged: Vec<(PathBuf, String)> = planned
        .par_iter()
        .filter_map(|p| {
            let ep = p.dir(dir);
            let why = match read_episode(&ep) {
                Err(e) => e.to_string(),
                Ok((meta, _)) if !meta.success => "the recorded demo failed".to_string(),
                Ok((meta, _)) => verify_images(&ep, &meta).err()?.to_string(),
            };
            Some((ep, why))
        })
        .collect();
    damaged.sort();
    Ok(damaged)
}

/// Reads `dir/dataset.json`, checks every episode it plans ([`damaged_episodes`]) and
/// the reference files, and computes the figures. A damaged dataset is an error: its
/// figures would describe episodes that are not there.
pub fn stats(dir: &Path) -> Result<Stats, DatasetError> {
    let manifest = Manifest::read(dir)?;
    let damaged = damaged_episodes(dir, &manifest)?;
    if let Some((first, why)) = damaged.first() {
        return Err(DatasetError::Invalid {
            path: dir.to_path_buf(),
            message: format!(
                "{} of {} episodes are missing or damaged (first: {}: {why}); run `nrvlm-sim dataset` \
                 with the dataset's options again to repair them",
                damaged.len(),
                manifest.episodes,
                first.display()
            ),
        });
    }
    let mut episodes: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    let mut steps = Vec::new();
    let mut variations = 0;
    for t in &manifest.tasks {
        variations += t.variations;
        for split in SPLITS {
            episodes
                .entry(split.to_string())
                .or_default()
                .insert(t.name.clone(), t.episodes.get(split));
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
        synthetic_references: manifest.synthetic_references,
        visibility: crate::visibility::visibility(dir)?,
    })
}
