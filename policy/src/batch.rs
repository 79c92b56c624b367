//! Training batches. Samples are drawn i.i.d. over every (episode, step) of the split,
//! balanced across tasks (a task uniformly, then one of its samples uniformly), all from
//! `(seed, step)`, so a resumed run draws the same batches. Each drawn sample gets a
//! fresh subset of its stored points and a jittered scene (a turn about the robot's
//! vertical axis and a shift, as PerAct augments); each sample's texts come from the
//! frozen encoder's features, computed once per run.

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use nalgebra::{UnitQuaternion, Vector3};
use nrvlm_core::Rng;
use nrvlm_sim::dataset::reader::RecordedEpisode;
use serde::{Deserialize, Serialize};

use crate::data::{generic_goal, InstructionSource, StepSample};
use crate::error::{PolicyError, Result};
use nrvlm_nn::text::TextEncoder;

/// Sample indices grouped by task.
pub struct Sampler {
    by_task: Vec<Vec<usize>>,
}

impl Sampler {
    pub fn new(samples: &[StepSample], episodes: &[RecordedEpisode]) -> Result<Sampler> {
        let of: Vec<usize> = samples.iter().map(|s| s.episode).collect();
        Self::by_episode(&of, episodes)
    }

    /// Over samples whose episodes (indices into `episodes`) are `sample_episodes`.
    pub fn by_episode(sample_episodes: &[usize], episodes: &[RecordedEpisode]) -> Result<Sampler> {
        let mut tasks: Vec<&str> = episodes.iter().map(|e| e.meta.task.as_str()).collect();
        tasks.sort_unstable();
        tasks.dedup();
        let mut by_task = vec![Vec::new(); tasks.len()];
        for (i, &e) in sample_episodes.iter().enumerate() {
            let t = tasks
                .binary_search(&episodes[e].meta.task.as_str())
                .expect("every task listed");
            by_task[t].push(i);
        }
        by_task.retain(|v| !v.is_empty());
        if by_task.is_empty() {
            return Err(PolicyError::Invalid("no training samples".into()));
        }
        Ok(Sampler { by_task })
    }

    /// `n` sample indices: each a task drawn uniformly, then one of its samples.
    pub fn draw(&self, rng: &mut Rng, n: usize) -> Vec<usize> {
        (0..n)
            .map(|_| {
                let task = &self.by_task[rng.below(self.by_task.len())];
                task[rng.below(task.len())]
            })
            .collect()
    }
}

/// The scene jitter of a drawn sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Augmentation {
    /// Up to this shift (m) along each axis, uniform.
    pub translation: f32,
    /// Up to this turn (degrees) about the robot base's vertical axis, uniform.
    pub rotation_degrees: f32,
}

impl Default for Augmentation {
    fn default() -> Self {
        Augmentation {
            translation: 0.05,
            rotation_degrees: 10.0,
        }
    }
}

/// A drawn copy of `s`: `points` of its stored points (without replacement when it has
/// enough), every position of the scene, the state and the targets moved by one rigid
/// motion (`jitter`: false keeps them as recorded).
pub fn draw_sample(
    s: &StepSample,
    points: usize,
    aug: &Augmentation,
    jitter: bool,
    rng: &mut Rng,
) -> StepSample {
    let pool = &s.observation.cloud;
    let chosen = rng.sample_indices(pool.len(), points);
    let (turn, shift) = if jitter {
        let a = f64::from(aug.rotation_degrees).to_radians();
        let t = f64::from(aug.translation);
        (
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), rng.uniform(-a, a)),
            Vector3::new(rng.uniform(-t, t), rng.uniform(-t, t), rng.uniform(-t, t)),
        )
    } else {
        (UnitQuaternion::identity(), Vector3::zeros())
    };
    let moved = |p: [f32; 3]| -> [f32; 3] {
        let v = turn * Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])) + shift;
        [v.x as f32, v.y as f32, v.z as f32]
    };
    let mut out = s.clone();
    out.observation.cloud = chosen
        .iter()
        .map(|&i| {
            let p = pool[i];
            let m = moved([p[0], p[1], p[2]]);
            [m[0], m[1], m[2], p[3], p[4], p[5]]
        })
        .collect();
    let st = s.observation.state;
    let m = moved([st[1], st[2], st[3]]);
    out.observation.state = [st[0], m[0], m[1], m[2]];
    out.contact = moved(s.contact);
    out.position = moved(s.position);
    out.quaternion = crate::rotation::to_xyzw(&(turn * crate::rotation::unit(s.quaternion)));
    out
}

/// The frozen encoder's feature of every text a run uses, computed once.
pub struct TextCache {
    index: HashMap<String, usize>,
    rows: Vec<Vec<f32>>,
}

fn sorted_unique(mut texts: Vec<String>) -> Vec<String> {
    texts.sort_unstable();
    texts.dedup();
    texts
}

/// The on-disk form of a [`TextCache`]: the texts, sorted, and their features.
#[derive(Serialize, Deserialize)]
struct CacheFile {
    encoder: String,
    texts: Vec<String>,
}

impl TextCache {
    pub fn build(
        encoder: &TextEncoder,
        texts: Vec<String>,
        progress: &dyn Fn(usize, usize),
    ) -> Result<TextCache> {
        let texts = sorted_unique(texts);
        let total = texts.len();
        let rows = encoder.encode_plain_rows(&texts, &|done| progress(done, total))?;
        Ok(Self::from_rows(texts, rows))
    }

    fn from_rows(texts: Vec<String>, rows: Vec<Vec<f32>>) -> TextCache {
        let index = texts.into_iter().enumerate().map(|(i, t)| (t, i)).collect();
        TextCache { index, rows }
    }

    /// [`Self::build`], kept in `dir` (`text-cache.json` + `.safetensors`): a resumed
    /// run reads it instead of encoding every text again (minutes on two cores). A
    /// cache of other texts or another encoder (`encoder_id`) is rebuilt.
    pub fn load_or_build(
        dir: &std::path::Path,
        encoder_id: &str,
        encoder: &TextEncoder,
        texts: Vec<String>,
        progress: &dyn Fn(usize, usize),
    ) -> Result<TextCache> {
        let texts = sorted_unique(texts);
        let meta_path = dir.join("text-cache.json");
        let tensor_path = dir.join("text-cache.safetensors");
        if meta_path.is_file() && tensor_path.is_file() {
            let meta: CacheFile = crate::error::read_json(&meta_path)?;
            if meta.encoder == encoder_id && meta.texts == texts {
                let map = candle_core::safetensors::load(&tensor_path, &Device::Cpu).map_err(|e| {
                    PolicyError::File {
                        path: tensor_path.clone(),
                        message: nrvlm_nn::candle_message(&e),
                    }
                })?;
                if let Some(rows) = map.get("features").and_then(|t| t.to_vec2::<f32>().ok()) {
                    if rows.len() == texts.len() {
                        return Ok(Self::from_rows(texts, rows));
                    }
                }
            }
        }
        let cache = Self::build(encoder, texts.clone(), progress)?;
        let width = cache.rows.first().map_or(0, Vec::len);
        let flat: Vec<f32> = cache.rows.iter().flatten().copied().collect();
        let features = Tensor::from_vec(flat, (cache.rows.len(), width), &Device::Cpu)?;
        let map = HashMap::from([("features".to_string(), features)]);
        nrvlm_nn::run::save_tensors(&map, &tensor_path)?;
        let meta = CacheFile {
            encoder: encoder_id.to_string(),
            texts,
        };
        nrvlm_core::fs::write_atomic(&meta_path, nrvlm_core::cli::json_pretty(&meta).as_bytes())?;
        Ok(cache)
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// `(U, hidden)` features of `texts`, each element plus Gaussian noise of standard
    /// deviation `noise` (BC-Z's language noise; 0: none).
    pub fn tensor(&self, texts: &[String], noise: f32, rng: &mut Rng, device: &Device) -> Result<Tensor> {
        let width = self.rows.first().map_or(0, Vec::len);
        let mut flat = Vec::with_capacity(texts.len() * width);
        for t in texts {
            let i = self
                .index
                .get(t)
                .ok_or_else(|| PolicyError::Invalid(format!("text {t:?} is not in the run's text cache")))?;
            flat.extend(self.rows[*i].iter().map(|&v| {
                if noise > 0.0 {
                    v + noise * rng.normal() as f32
                } else {
                    v
                }
            }));
        }
        Ok(Tensor::from_vec(flat, (texts.len(), width), device)?)
    }
}

/// A batch's texts: each sample's episode instructions (one reference per step, drawn
/// from `rng`, the same for every sample of an episode) and its high-level instruction,
/// replaced by the task's generic name with probability `generic_goal` (so the
/// variation must also be read from the step instructions).
pub fn batch_texts(
    samples: &[&StepSample],
    episodes: &[RecordedEpisode],
    refs: &InstructionSource,
    generic_goal_rate: f64,
    rng: &mut Rng,
) -> Result<(TextTable, Vec<usize>, Vec<Vec<usize>>)> {
    let mut table = TextTable::default();
    let mut per_episode: HashMap<usize, Vec<usize>> = HashMap::new();
    let mut goal = Vec::with_capacity(samples.len());
    let mut instructions = Vec::with_capacity(samples.len());
    for s in samples {
        let ep = &episodes[s.episode];
        if let std::collections::hash_map::Entry::Vacant(slot) = per_episode.entry(s.episode) {
            let mut ids = Vec::with_capacity(ep.steps());
            for k in 0..ep.steps() {
                let all = refs.all(ep, k)?;
                ids.push(table.add(&all[rng.below(all.len())]));
            }
            slot.insert(ids);
        }
        let g = if generic_goal_rate > 0.0 && rng.unit() < generic_goal_rate {
            generic_goal(&ep.meta.task)
        } else {
            ep.meta.description.clone()
        };
        goal.push(table.add(&g));
        instructions.push(per_episode[&s.episode].clone());
    }
    Ok((table, goal, instructions))
}

/// Distinct texts of a batch and each one's index.
#[derive(Default)]
pub struct TextTable {
    pub texts: Vec<String>,
    index: HashMap<String, usize>,
}

impl TextTable {
    pub fn add(&mut self, text: &str) -> usize {
        if let Some(&i) = self.index.get(text) {
            return i;
        }
        self.texts.push(text.to_string());
        self.index.insert(text.to_string(), self.texts.len() - 1);
        self.texts.len() - 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::Observation;

    fn sample() -> StepSample {
        StepSample {
            episode: 0,
            step: 1,
            observation: Observation {
                cloud: (0..50)
                    .map(|i| [i as f32 * 0.01, 0.5, 0.1, 0.1, 0.2, 0.3])
                    .collect(),
                state: [1.0, 0.4, 0.0, 0.3],
            },
            contact: [0.2, 0.5, 0.1],
            position: [0.25, 0.5, 0.12],
            quaternion: [0.0, 0.0, 0.0, 1.0],
            gripper_open: true,
            ignore_collisions: false,
            verb: "grasp".into(),
            noun: "drawer".into(),
        }
    }

    #[test]
    fn a_drawn_sample_moves_scene_and_targets_together() {
        let s = sample();
        let aug = Augmentation {
            translation: 0.05,
            rotation_degrees: 30.0,
        };
        let d = draw_sample(&s, 20, &aug, true, &mut Rng::new(9));
        assert_eq!(d.observation.cloud.len(), 20);
        // Rigid: the contact's distance to the action position is kept.
        let dist = |a: [f32; 3], b: [f32; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        assert!((dist(d.contact, d.position) - dist(s.contact, s.position)).abs() < 1e-5);
        assert!(dist(d.contact, s.contact) > 1e-4, "the scene moved");
        // The target rotation turned with the scene, about z only.
        let q = crate::rotation::unit(d.quaternion);
        let axis = q.axis().unwrap();
        assert!(axis.z.abs() > 0.999 && q.angle() <= 30f64.to_radians() + 1e-6);
        // Colours stay; no jitter keeps every position.
        assert!(d.observation.cloud.iter().all(|p| p[3..] == [0.1, 0.2, 0.3]));
        let same = draw_sample(&s, 50, &aug, false, &mut Rng::new(9));
        assert_eq!(same.contact, s.contact);
        let mut xs: Vec<f32> = same.observation.cloud.iter().map(|p| p[0]).collect();
        xs.sort_by(f32::total_cmp);
        let mut orig: Vec<f32> = s.observation.cloud.iter().map(|p| p[0]).collect();
        orig.sort_by(f32::total_cmp);
        assert_eq!(xs, orig, "all 50 points drawn without replacement");
    }
}
