//! The `retrieval` baseline: the reference of the training step (image mode: training episode)
//! whose frames look most alike, by cosine similarity of [`crate::features::retrieval_key`]. The
//! index is the train split of the training tasks, built for the `auto` camera, 8 frames and video
//! mode when the backend opens, and rebuilt on the first query that asks for another setting.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::Backend;
use crate::error::{GenError, Result};
use crate::features::retrieval_key;
use crate::query::{Decoding, Mode, Query};
use nrvlm_sim::dataset::reader::{self as episodes, RecordedEpisode, AUTO_CAMERA};

struct Index {
    camera: String,
    frames: usize,
    mode: Mode,
    keys: Vec<Vec<f32>>,
    /// The answer of each key: one instruction (video) or a numbered list (image).
    answers: Vec<String>,
}

pub struct Retrieval {
    data: PathBuf,
    episodes: Vec<RecordedEpisode>,
    /// First reference of each (episode, step), in file order.
    references: HashMap<(String, u32), String>,
    index: Option<Index>,
}

impl Retrieval {
    pub fn build(data: &Path) -> Result<Retrieval> {
        let episodes: Vec<RecordedEpisode> = episodes::list_split(data, "train", &[])?
            .into_iter()
            .filter(RecordedEpisode::is_train_task)
            .collect();
        let refs_path = data.join("references").join("train.jsonl");
        let mut references = HashMap::new();
        for (_, r) in nrvlm_core::records::read_records(&refs_path)? {
            references.entry((r.episode, r.step)).or_insert(r.text);
        }
        let mut r = Retrieval {
            data: data.to_path_buf(),
            episodes,
            references,
            index: None,
        };
        // Built for the default camera, frame count and video mode now, so that query timings
        // measure search only; another setting rebuilds it on its first query.
        r.index = Some(r.build_index(AUTO_CAMERA, 8, Mode::Video)?);
        Ok(r)
    }

    fn reference(&self, ep: &RecordedEpisode, step: usize) -> Result<String> {
        self.references
            .get(&(ep.id.clone(), step as u32))
            .cloned()
            .ok_or_else(|| {
                GenError::Invalid(format!(
                    "{}: no train reference for {} step {step}",
                    self.data.display(),
                    ep.id
                ))
            })
    }

    fn build_index(&self, camera: &str, frames: usize, mode: Mode) -> Result<Index> {
        let items: Vec<(usize, Option<usize>)> = match mode {
            Mode::Image => (0..self.episodes.len()).map(|e| (e, None)).collect(),
            Mode::Video => self
                .episodes
                .iter()
                .enumerate()
                .flat_map(|(e, ep)| (0..ep.steps()).map(move |s| (e, Some(s))))
                .collect(),
        };
        let built: Vec<(Vec<f32>, String)> = items
            .par_iter()
            .map(|&(e, step)| {
                let ep = &self.episodes[e];
                let numbers = match step {
                    Some(s) => {
                        let n = episodes::step_frame_numbers(ep, camera, s, frames.max(1))?;
                        vec![n[0], n[n.len() - 1]]
                    }
                    None => vec![episodes::first_frame_number(ep, camera)?],
                };
                let imgs = numbers
                    .iter()
                    .map(|&f| crate::features::read_rgb(ep, camera, f))
                    .collect::<Result<Vec<_>>>()?;
                let answer = match step {
                    Some(s) => self.reference(ep, s)?,
                    None => (0..ep.steps())
                        .map(|s| Ok(format!("{}. {}", s + 1, self.reference(ep, s)?)))
                        .collect::<Result<Vec<_>>>()?
                        .join("\n"),
                };
                Ok((retrieval_key(&imgs), answer))
            })
            .collect::<Result<_>>()?;
        let (keys, answers) = built.into_iter().unzip();
        Ok(Index {
            camera: camera.to_string(),
            frames,
            mode,
            keys,
            answers,
        })
    }
}

impl Backend for Retrieval {
    fn name(&self) -> &'static str {
        "retrieval"
    }

    fn source(&self) -> String {
        format!("retrieval:{}/train", self.data.display())
    }

    fn generate(&mut self, q: &Query, _decoding: &Decoding) -> Result<String> {
        let stale = self
            .index
            .as_ref()
            .is_none_or(|i| i.camera != q.camera || i.frames != q.frames.len() || i.mode != q.mode);
        if stale {
            self.index = Some(self.build_index(q.camera, q.frames.len(), q.mode)?);
        }
        let index = self.index.as_ref().expect("built above");
        let key = match q.mode {
            Mode::Video => retrieval_key(&[q.frames[0].clone(), q.frames[q.frames.len() - 1].clone()]),
            Mode::Image => retrieval_key(&q.frames[..1]),
        };
        let mut best = (f32::NEG_INFINITY, 0);
        for (i, k) in index.keys.iter().enumerate() {
            let sim: f32 = k.iter().zip(&key).map(|(a, b)| a * b).sum();
            if sim > best.0 {
                best = (sim, i);
            }
        }
        Ok(index.answers.get(best.1).cloned().unwrap_or_default())
    }
}
