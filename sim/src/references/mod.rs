//! Synthetic reference instructions: the stand-in for human annotation until real
//! annotations exist, and labelled as such everywhere (`source: "reference"`, an
//! `annotator` id starting with `synth-`, `synthetic_references: true` in a dataset
//! manifest).
//!
//! Each step of a recorded episode is described from its own semantics (the action
//! verb, object and part of the expert waypoint, whether the gripper opens or closes
//! during the step, and which way and how far the gripper moves), never from a fixed
//! sentence per task. Twenty annotator styles ([`annotators::ANNOTATORS`]) phrase it
//! independently: their own verbs and nouns, sentence shapes (imperative, polite,
//! first person, descriptive, terse, sequential, goal-first), levels of detail and
//! habits such as chaining two sub-actions, and tendencies the way people vary
//! (pronouns for the object in hand, obvious parts left out, places relative to the
//! robot, the slips of a careless annotator). Whatever the style, the verb phrase comes
//! from the step's verb, so every reference names what the step does. Every step gets
//! references from a few distinct annotators chosen deterministically from the episode
//! seed.
//!
//! Real annotations drop in as instruction JSONL with the same `(episode, step)` keys
//! and `source: "reference"`, each record with its annotator's id.

pub mod annotators;
pub mod lexicon;
mod noise;
mod roster;

use nalgebra::Vector3;
use nrvlm_core::records::InstructionRecord;

use crate::episode::{EpisodeMeta, LowDimRecord};
use crate::rng::Rng;
use annotators::{Annotator, ANNOTATORS};

/// References per step unless asked otherwise.
pub const DEFAULT_REFS_PER_STEP: usize = 3;

/// What a step does, as the references describe it.
#[derive(Clone, Debug, PartialEq)]
pub struct StepFacts {
    /// The expert waypoint's verb ("approach", "grasp", "pull", ...).
    pub verb: String,
    pub object: String,
    pub part: String,
    /// The gripper's open state at the step's first and last frame.
    pub open_before: bool,
    pub open_after: bool,
    /// Gripper displacement over the step (world frame: x forward, y left, z up; m).
    pub motion: Vector3<f64>,
    /// Where the step acts: its contact point, else the gripper at the keyframe.
    pub target: Option<Vector3<f64>>,
    /// How many steps right before this one have the same verb (the third of five twists: 2).
    pub repeat: usize,
    /// Whether the gripper holds what an earlier grasp step closed on.
    pub holding: bool,
    /// The episode's goal ("open the top drawer") and the step's place in it.
    pub goal: String,
    pub index: usize,
    pub count: usize,
}

/// The facts of every step of an episode.
pub fn step_facts(meta: &EpisodeMeta, low_dim: &[LowDimRecord]) -> Vec<StepFacts> {
    let mut repeat = 0;
    let mut grasped = false;
    meta.steps
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let at = |f: usize| {
                let p = low_dim[f.min(low_dim.len() - 1)].gripper_pose.position;
                Vector3::new(p[0], p[1], p[2])
            };
            repeat = if i > 0 && meta.steps[i - 1].verb == s.verb {
                repeat + 1
            } else {
                0
            };
            let open_before = low_dim[s.start_frame.min(low_dim.len() - 1)].gripper_open;
            if open_before {
                grasped = false;
            }
            let holding = grasped && !open_before;
            if s.verb == "grasp" && !s.action.gripper_open {
                grasped = true;
            }
            StepFacts {
                verb: s.verb.clone(),
                object: s.object.clone(),
                part: s.part.clone(),
                open_before,
                open_after: s.action.gripper_open,
                motion: at(s.keyframe) - at(s.start_frame),
                target: Some(s.contact_point.map_or_else(|| at(s.keyframe), Vector3::from)),
                repeat,
                holding,
                goal: meta.description.clone(),
                index: s.index as usize,
                count: meta.steps.len(),
            }
        })
        .collect()
}

/// The facts grounded step accuracy asks of each step (`nrvlm-step-facts/1` records),
/// from the same [`step_facts`] the references are written from.
pub fn grounded_facts(meta: &EpisodeMeta, low_dim: &[LowDimRecord]) -> Vec<nrvlm_metrics::StepFacts> {
    let episode = episode_id(meta);
    step_facts(meta, low_dim)
        .into_iter()
        .map(|f| nrvlm_metrics::StepFacts {
            episode: episode.clone(),
            step: f.index as u32,
            verb: f.verb,
            object: f.object,
            part: f.part,
            open_before: f.open_before,
            open_after: f.open_after,
            holding: f.holding,
        })
        .collect()
}

/// The id an episode's records carry: its path under the dataset root.
pub fn episode_id(meta: &EpisodeMeta) -> String {
    crate::episode::episode_path(&meta.task, meta.variation, &meta.split, meta.index)
}

/// `n` distinct annotators for step `step` of the episode with `seed`.
pub fn choose_annotators(seed: u64, step: usize, n: usize) -> Vec<&'static Annotator> {
    let mut rng = Rng::derive(seed, 0x0052_4546_0000 + step as u64);
    let mut pool: Vec<&'static Annotator> = ANNOTATORS.iter().collect();
    let mut chosen = Vec::new();
    while chosen.len() < n.min(ANNOTATORS.len()) {
        let i = rng.below_scaled(pool.len());
        chosen.push(pool.remove(i));
    }
    chosen
}

/// The reference records of a recorded episode: `refs_per_step` per step.
pub fn references(
    meta: &EpisodeMeta,
    low_dim: &[LowDimRecord],
    refs_per_step: usize,
) -> Vec<InstructionRecord> {
    let id = episode_id(meta);
    let facts = step_facts(meta, low_dim);
    let mut out = Vec::new();
    for f in &facts {
        for annotator in choose_annotators(meta.seed, f.index, refs_per_step) {
            out.push(describe_step(meta, &id, f, annotator));
        }
    }
    out
}

/// One synthetic annotator's reference of every step of a recorded episode, the text it
/// writes where the dataset chose it for a step (None for an unknown annotator id), so
/// one annotator's hand can be read over a whole split.
pub fn annotator_references(
    meta: &EpisodeMeta,
    low_dim: &[LowDimRecord],
    annotator: &str,
) -> Option<Vec<InstructionRecord>> {
    let annotator = ANNOTATORS.iter().find(|a| a.id == annotator)?;
    let id = episode_id(meta);
    Some(
        step_facts(meta, low_dim)
            .iter()
            .map(|f| describe_step(meta, &id, f, annotator))
            .collect(),
    )
}

fn describe_step(meta: &EpisodeMeta, id: &str, f: &StepFacts, annotator: &Annotator) -> InstructionRecord {
    let mut rng = Rng::derive(meta.seed ^ annotator.salt, f.index as u64);
    InstructionRecord {
        episode: id.to_string(),
        step: f.index as u32,
        text: annotator.describe(f, &mut rng),
        source: "reference".to_string(),
        annotator: Some(annotator.id.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts(verb: &str, object: &str, part: &str, before: bool, after: bool, motion: [f64; 3]) -> StepFacts {
        StepFacts {
            verb: verb.into(),
            object: object.into(),
            part: part.into(),
            open_before: before,
            open_after: after,
            motion: Vector3::from(motion),
            target: Some(Vector3::new(0.5, 0.2, 0.1)),
            repeat: 0,
            holding: !before,
            goal: "open the top drawer".into(),
            index: 1,
            count: 3,
        }
    }

    #[test]
    fn annotators_are_distinct_and_follow_the_seed() {
        let a = choose_annotators(5, 2, 3);
        let b = choose_annotators(5, 2, 3);
        assert_eq!(
            a.iter().map(|x| x.id).collect::<Vec<_>>(),
            b.iter().map(|x| x.id).collect::<Vec<_>>()
        );
        let mut ids: Vec<_> = a.iter().map(|x| x.id).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), 3);
        assert_eq!(choose_annotators(5, 2, 50).len(), ANNOTATORS.len());
    }

    #[test]
    fn every_annotator_names_the_action_and_the_object_of_a_grasp() {
        let grasp = facts("grasp", "top drawer", "handle", true, false, [0.08, 0.0, -0.02]);
        let mut texts = Vec::new();
        for a in ANNOTATORS {
            for seed in 0..20 {
                let t = a.describe(&grasp, &mut Rng::new(seed));
                let lower = t.to_lowercase();
                assert!(
                    ["grasp", "grab", "grip", "hold", "close", "clamp", "seize", "pinch"]
                        .iter()
                        .any(|v| lower.contains(v)),
                    "{}: {t}",
                    a.id
                );
                assert!(
                    ["drawer", "handle", "grip", "bar", "knob", "pull"]
                        .iter()
                        .any(|n| lower.contains(n)),
                    "{}: {t}",
                    a.id
                );
                texts.push(t);
            }
        }
        texts.sort();
        texts.dedup();
        assert!(
            texts.len() >= 100,
            "annotators write alike: {} distinct",
            texts.len()
        );
    }

    #[test]
    fn a_part_named_like_its_object_is_not_said_twice() {
        let pull = facts("pull", "grey door", "door", false, false, [-0.2, 0.0, 0.0]);
        for a in ANNOTATORS {
            for seed in 0..20 {
                let t = a.describe(&pull, &mut Rng::new(seed)).to_lowercase();
                assert!(
                    !t.contains("door of the") && !t.contains("door door") && !t.contains("door's door"),
                    "{t}"
                );
            }
        }
    }

    #[test]
    fn a_step_without_motion_still_says_its_action() {
        // A twist turns the hand in place: no displacement, the gripper stays closed.
        let twist = facts("twist", "green bottle", "cap", false, false, [0.0, 0.0, 0.0]);
        for a in ANNOTATORS {
            for seed in 0..20 {
                let t = a.describe(&twist, &mut Rng::new(seed)).to_lowercase();
                assert!(
                    ["twist", "turn", "rotate", "unscrew", "screw"]
                        .iter()
                        .any(|v| t.contains(v)),
                    "{}: {t}",
                    a.id
                );
                assert!(!t.contains("keep holding"), "{t}");
            }
        }
    }

    #[test]
    fn moves_describe_their_direction_for_detailed_annotators() {
        let pull = facts("pull", "top drawer", "handle", false, false, [-0.2, 0.0, 0.0]);
        for a in ANNOTATORS.iter().filter(|a| a.detail >= 2) {
            let with_direction = (0..20)
                .map(|seed| a.describe(&pull, &mut Rng::new(seed)).to_lowercase())
                .filter(|t| t.contains("back") || t.contains("toward") || t.contains("you"))
                .count();
            assert!(with_direction >= 8, "{}: {with_direction} of 20", a.id);
        }
    }
}
