//! `nrvlm-sim stats`: the figures of a built dataset (counts, steps, instruction
//! lengths, vocabulary, self-BLEU between a step's annotators, what each camera sees,
//! how far the gripper moves in each verb's steps by task).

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
    /// Verb -> task -> the gripper's motion over the verb's steps (every split): what a
    /// policy trained on some tasks has seen a verb do.
    pub motions: BTreeMap<String, BTreeMap<String, StepMotion>>,
}

/// The gripper's displacement over a step, from its first frame to its keyframe, in the
/// world frame (metres).
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct StepMotion {
    pub steps: usize,
    /// Mean displacement `[dx, dy, dz]`.
    pub mean: [f64; 3],
    /// Mean length of the displacement.
    pub mean_length: f64,
    /// Longest displacement.
    pub max_length: f64,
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
    let planned = planned_dirs(dir, manifest)?;
    let mut damaged: Vec<(PathBuf, String)> = planned
        .par_iter()
        .filter_map(|ep| {
            let why = match read_episode(ep) {
                Err(e) => e.to_string(),
                Ok((meta, _)) if !meta.success => "the recorded demo failed".to_string(),
                Ok((meta, _)) => verify_images(ep, &meta).err()?.to_string(),
            };
            Some((ep.clone(), why))
        })
        .collect();
    damaged.sort();
    Ok(damaged)
}

/// The planned episodes' folders (the manifest's tasks and splits).
fn planned_dirs(dir: &Path, manifest: &Manifest) -> Result<Vec<PathBuf>, DatasetError> {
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
    Ok(super::plan(&tasks, manifest.episodes_per_task)
        .into_iter()
        .filter(|p| manifest.splits.get(p.split) > 0)
        .map(|p| p.dir(dir))
        .collect())
}

/// Every step's gripper displacement, grouped by verb and task.
fn step_motions(
    episodes: &[PathBuf],
) -> Result<BTreeMap<String, BTreeMap<String, StepMotion>>, DatasetError> {
    let per_episode = episodes
        .par_iter()
        .map(|ep| {
            let (meta, low) = read_episode(ep)?;
            let mut out = Vec::new();
            for s in &meta.steps {
                let frame = |f: usize| {
                    low.get(f)
                        .map(|r| r.gripper_pose.position)
                        .ok_or_else(|| DatasetError::Invalid {
                            path: ep.join("episode.json"),
                            message: format!(
                                "step {} names frame {f}, past the {} low-dim records",
                                s.index,
                                low.len()
                            ),
                        })
                };
                let (a, b) = (frame(s.start_frame)?, frame(s.keyframe)?);
                out.push((
                    s.verb.clone(),
                    meta.task.clone(),
                    [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
                ));
            }
            Ok(out)
        })
        .collect::<Result<Vec<_>, DatasetError>>()?;
    // Sums first, then each sum divided by its count.
    let mut motions: BTreeMap<String, BTreeMap<String, StepMotion>> = BTreeMap::new();
    for (verb, task, d) in per_episode.into_iter().flatten() {
        let m = motions
            .entry(verb)
            .or_default()
            .entry(task)
            .or_insert(StepMotion {
                steps: 0,
                mean: [0.0; 3],
                mean_length: 0.0,
                max_length: 0.0,
            });
        let length = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        m.steps += 1;
        for (sum, v) in m.mean.iter_mut().zip(d) {
            *sum += v;
        }
        m.mean_length += length;
        m.max_length = m.max_length.max(length);
    }
    for m in motions.values_mut().flat_map(|t| t.values_mut()) {
        let n = m.steps as f64;
        m.mean = m.mean.map(|v| v / n);
        m.mean_length /= n;
    }
    Ok(motions)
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
        motions: step_motions(&planned_dirs(dir, &manifest)?)?,
    })
}
