//! Training and evaluation data: a dataset split's episodes as step samples
//! (observation at the step's first frame, the demo's action and contact point, the
//! step's verb and object), and instruction sources (the dataset's references or any
//! instruction JSONL).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use nrvlm_core::records::{read_records, InstructionRecord};
use nrvlm_core::rng::derive_seed;
use nrvlm_sim::camera::PointCloud;
use nrvlm_sim::dataset::reader::{list_split, RecordedEpisode};
use nrvlm_sim::episode::StepRecord;
use rayon::prelude::*;

use crate::error::{PolicyError, Result};
use crate::observe::Observation;
use crate::observe::{read_low_dim, recorded_cloud, sample_cloud};

/// One step of a recorded episode, ready for training or offline scoring.
#[derive(Clone, Debug)]
pub struct StepSample {
    /// Index into the episode list it was loaded with.
    pub episode: usize,
    pub step: usize,
    pub observation: Observation,
    /// Where the affordance should peak and the offset is measured from.
    pub contact: [f32; 3],
    pub position: [f32; 3],
    /// `[x, y, z, w]`, `w >= 0`.
    pub quaternion: [f32; 4],
    pub gripper_open: bool,
    pub ignore_collisions: bool,
    pub verb: String,
    pub noun: String,
}

/// Where step `k`'s affordance should peak: a point on the object the step acts on.
///
/// The recorded contact point is where the step's motion ends (a pull's contact lies
/// ~20 cm in front of the drawer's handle, in free space at the observation), so:
/// - a touching step whose previous step ended in contact (pull, slide, lift, turn,
///   twist, a push after a reach) starts on the object: the gripper's position there
///   (the previous action's);
/// - another touching step (grasp, press, reach, a push from free space): the point of
///   the touched part nearest to the recorded contact (`part_nearest`, None where the
///   part is not seen: then the recorded contact itself);
/// - a step that touches nothing (approach, release, retreat): the next touching step's
///   target, else where the last touching step left the gripper, else its own position.
pub fn contact_target(
    steps: &[StepRecord],
    k: usize,
    part_nearest: &dyn Fn(usize, [f32; 3]) -> Option<[f32; 3]>,
) -> [f32; 3] {
    let to32 = |p: [f64; 3]| [p[0] as f32, p[1] as f32, p[2] as f32];
    let touching = |j: usize| -> Option<[f32; 3]> {
        let c = to32(steps[j].contact_point?);
        if j > 0 && steps[j - 1].contact_point.is_some() {
            return Some(to32(steps[j - 1].action.pose.position));
        }
        Some(part_nearest(j, c).unwrap_or(c))
    };
    if let Some(c) = touching(k) {
        return c;
    }
    if let Some(c) = (k + 1..steps.len()).find_map(touching) {
        return c;
    }
    if let Some(j) = (0..k).rev().find(|&j| steps[j].contact_point.is_some()) {
        return to32(steps[j].action.pose.position);
    }
    to32(steps[k].action.pose.position)
}

/// The point of `cloud` labelled `label` nearest to `p` (None if none is).
pub fn nearest_labelled(cloud: &PointCloud, label: u16, p: [f32; 3]) -> Option<[f32; 3]> {
    let mut best: Option<([f32; 3], f32)> = None;
    for (q, &l) in cloud.points.iter().zip(&cloud.labels) {
        if l != label {
            continue;
        }
        let d = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2);
        if best.is_none_or(|(_, bd)| d < bd) {
            best = Some((*q, d));
        }
    }
    best.map(|(q, _)| q)
}

/// The frame a step is observed at: 0 for the first step, else the previous keyframe.
pub fn observation_frame(steps: &[StepRecord], k: usize) -> usize {
    if k == 0 {
        0
    } else {
        steps[k - 1].keyframe
    }
}

/// The seed of a sample's point subset.
pub fn cloud_seed(seed: u64, episode_id: &str, step: usize) -> u64 {
    derive_seed(seed, &format!("{episode_id}#{step}"))
}

/// Loads every step of `episodes` (in parallel; order kept), each observation with
/// `points` points (training draws its subsets from them).
pub fn load_samples(
    episodes: &[RecordedEpisode],
    points: usize,
    min_height: f32,
    seed: u64,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<StepSample>> {
    let per: Vec<Result<Vec<StepSample>>> = episodes
        .par_iter()
        .enumerate()
        .map(|(e, ep)| {
            let low_dim = read_low_dim(ep)?;
            let steps = &ep.meta.steps;
            let mut out = Vec::with_capacity(steps.len());
            // Part labels: mask value i + 1 is parts[i].
            let label_of = |j: usize| {
                ep.meta
                    .parts
                    .iter()
                    .position(|p| p.object == steps[j].object && p.part == steps[j].part)
                    .map(|i| (i + 1) as u16)
            };
            for k in 0..steps.len() {
                let frame = observation_frame(steps, k);
                let (cloud, state) = recorded_cloud(ep, &low_dim, frame, true)?;
                let contact = contact_target(steps, k, &|j, c| nearest_labelled(&cloud, label_of(j)?, c));
                let observation = Observation {
                    cloud: sample_cloud(&cloud, min_height, points, cloud_seed(seed, &ep.id, k))?,
                    state,
                };
                let a = &steps[k].action;
                let q = a.pose.quaternion;
                let p = a.pose.position;
                out.push(StepSample {
                    episode: e,
                    step: k,
                    observation,
                    contact,
                    position: [p[0] as f32, p[1] as f32, p[2] as f32],
                    quaternion: [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32],
                    gripper_open: a.gripper_open,
                    ignore_collisions: a.ignore_collisions,
                    verb: steps[k].verb.clone(),
                    noun: steps[k].object.clone(),
                });
            }
            progress();
            Ok(out)
        })
        .collect();
    let mut all = Vec::new();
    for p in per {
        all.extend(p?);
    }
    Ok(all)
}

/// The episodes of a split whose task is in `tasks` (empty: every task); none is an
/// error naming the folder.
pub fn episodes(data: &Path, split: &str, tasks: &[String]) -> Result<Vec<RecordedEpisode>> {
    Ok(list_split(data, split, tasks)?)
}

/// How many episodes of each task a command takes: the first `n` of each, in the order
/// they are given.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PerTask {
    pub n: usize,
    /// Asked for explicitly: a task with fewer is an error (a report of fewer would not
    /// be the experiment asked for); else a task with fewer gives all it has.
    pub exact: bool,
}

impl PerTask {
    pub const ALL: PerTask = PerTask {
        n: usize::MAX,
        exact: false,
    };

    pub fn at_most(n: usize) -> PerTask {
        PerTask { n, exact: false }
    }

    pub fn exactly(n: usize) -> PerTask {
        PerTask { n, exact: true }
    }
}

/// The first `per_task.n` episodes of each task of `all` (a `split`'s, in the order
/// given), tasks in the order of `tasks` (empty: the registry's). The one place
/// `--episodes-per-task` is checked.
pub fn choose_episodes(
    all: &[RecordedEpisode],
    tasks: &[String],
    per_task: PerTask,
    split: &str,
) -> Result<Vec<RecordedEpisode>> {
    let n = per_task.n;
    if n == 0 {
        return Err(PolicyError::Invalid(
            "--episodes-per-task must be at least 1".into(),
        ));
    }
    let registry: Vec<String>;
    let order = if tasks.is_empty() {
        registry = nrvlm_sim::tasks::ALL
            .iter()
            .map(|t| t.name().to_string())
            .collect();
        &registry
    } else {
        tasks
    };
    let mut chosen = Vec::new();
    for task in order {
        let of_task: Vec<&RecordedEpisode> = all.iter().filter(|e| &e.meta.task == task).collect();
        let held = of_task.len();
        if per_task.exact && held > 0 && held < n {
            return Err(PolicyError::Invalid(format!(
                "--episodes-per-task {n}, but the {split} split holds {held} episode{} of {task} (leave the \
                 flag out to take all there are)",
                if held == 1 { "" } else { "s" },
            )));
        }
        chosen.extend(of_task.into_iter().take(n).cloned());
    }
    Ok(chosen)
}

/// Instructions per (episode, step), several when a file holds several references.
#[derive(Clone, Debug, Default)]
pub struct InstructionSource {
    pub name: String,
    /// (episode id, step) -> texts, sorted by annotator then text.
    pub texts: HashMap<(String, u32), Vec<String>>,
}

impl InstructionSource {
    /// Reads an instruction JSONL (records of `nrvlm_core::InstructionRecord`).
    pub fn from_file(path: &Path) -> Result<Self> {
        let records: Vec<InstructionRecord> = read_records(path)?.into_iter().map(|(_, r)| r).collect();
        Ok(Self::from_records(&records))
    }

    /// Groups records per (episode, step), each step's texts sorted by annotator then text.
    pub fn from_records(records: &[InstructionRecord]) -> Self {
        let mut grouped: BTreeMap<(String, u32), Vec<(String, String)>> = BTreeMap::new();
        let mut sources: Vec<String> = Vec::new();
        for r in records {
            if !sources.contains(&r.source) {
                sources.push(r.source.clone());
            }
            grouped
                .entry((r.episode.clone(), r.step))
                .or_default()
                .push((r.annotator.clone().unwrap_or_default(), r.text.clone()));
        }
        let texts = grouped
            .into_iter()
            .map(|(k, mut v)| {
                v.sort();
                (k, v.into_iter().map(|(_, t)| t).collect())
            })
            .collect();
        InstructionSource {
            name: sources.join("+"),
            texts,
        }
    }

    /// The references of a split: every episode's `references.jsonl`.
    pub fn references(episodes: &[RecordedEpisode]) -> Result<Self> {
        let mut all = InstructionSource {
            name: "reference".into(),
            texts: HashMap::new(),
        };
        for ep in episodes {
            let one = Self::from_file(&ep.dir.join("references.jsonl"))?;
            all.texts.extend(one.texts);
        }
        Ok(all)
    }

    /// The fine-grained instructions fed for an episode, one per step: with several
    /// texts for a step, the one at a position fixed per episode (`seed` and the id),
    /// so an episode reads one annotator's hand where the file has them in order.
    /// A missing step is an error unless `allow_missing` (then an empty string).
    pub fn for_episode(
        &self,
        ep: &RecordedEpisode,
        seed: u64,
        allow_missing: bool,
        file: &str,
    ) -> Result<Vec<String>> {
        (0..ep.steps())
            .map(|k| match self.texts.get(&(ep.id.clone(), k as u32)) {
                Some(v) if !v.is_empty() => Ok(v[pick_index(seed, &ep.id, v.len())].clone()),
                _ if allow_missing => Ok(String::new()),
                _ => Err(PolicyError::Invalid(format!(
                    "{file}: no instruction for {} step {k} (pass --allow-missing to use an empty one)",
                    ep.id
                ))),
            })
            .collect()
    }

    /// How many of the episode's steps have no instruction.
    pub fn missing(&self, ep: &RecordedEpisode) -> usize {
        (0..ep.steps())
            .filter(|&k| {
                self.texts
                    .get(&(ep.id.clone(), k as u32))
                    .is_none_or(|v| v.is_empty())
            })
            .count()
    }

    /// Every text of a step (training draws one per batch).
    pub fn all(&self, ep: &RecordedEpisode, k: usize) -> Result<&[String]> {
        self.texts
            .get(&(ep.id.clone(), k as u32))
            .map(Vec::as_slice)
            .filter(|v| !v.is_empty())
            .ok_or_else(|| PolicyError::Invalid(format!("{}: no reference for step {k}", ep.dir.display())))
    }
}

/// Which of a step's `n` texts (sorted by annotator, then text) an episode is fed: one
/// position per episode, from the seed and the episode id.
pub fn pick_index(seed: u64, episode: &str, n: usize) -> usize {
    derive_seed(seed, episode) as usize % n.max(1)
}

/// A task's generic name as a high-level instruction ("open_drawer" -> "open drawer"):
/// what is left of the goal when the variation must come from the step instructions.
pub fn generic_goal(task: &str) -> String {
    task.replace('_', " ")
}
