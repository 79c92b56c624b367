//! Synthetic reference instructions: the stand-in for human annotation until real
//! annotations exist, and labelled as such everywhere (`source: "reference"`, an
//! `annotator` id starting with `synth-`, `synthetic_references: true` in a dataset
//! manifest).
//!
//! Each step of a recorded episode is described from its own semantics (the action
//! verb, object and part of the expert waypoint, whether the gripper opens or closes
//! during the step, and which way and how far the gripper moves), never from a fixed
//! sentence per task. Twelve annotator styles ([`annotators::ANNOTATORS`]) phrase it
//! independently: their own verbs and nouns, sentence shapes (imperative, polite,
//! first person, descriptive, terse, sequential, goal-first), levels of detail and
//! habits such as chaining two sub-actions. Every step gets references from a few
//! distinct annotators chosen deterministically from the episode seed.
//!
//! Real annotations drop in as instruction JSONL with the same `(episode, step)` keys
//! and `source: "reference"`, each record with its annotator's id.

pub mod annotators;

use nalgebra::Vector3;
use nrvlm_metrics::records::InstructionRecord;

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
    /// The episode's goal ("open the top drawer") and the step's place in it.
    pub goal: String,
    pub index: usize,
    pub count: usize,
}

/// The facts of every step of an episode.
pub fn step_facts(meta: &EpisodeMeta, low_dim: &[LowDimRecord]) -> Vec<StepFacts> {
    meta.steps
        .iter()
        .map(|s| {
            let at = |f: usize| {
                let p = low_dim[f.min(low_dim.len() - 1)].gripper_pose.position;
                Vector3::new(p[0], p[1], p[2])
            };
            StepFacts {
                verb: s.verb.clone(),
                object: s.object.clone(),
                part: s.part.clone(),
                open_before: low_dim[s.start_frame.min(low_dim.len() - 1)].gripper_open,
                open_after: s.action.gripper_open,
                motion: at(s.keyframe) - at(s.start_frame),
                goal: meta.description.clone(),
                index: s.index as usize,
                count: meta.steps.len(),
            }
        })
        .collect()
}

/// The id an episode's records carry: its path under the dataset root.
pub fn episode_id(meta: &EpisodeMeta) -> String {
    format!(
        "{}/variation{}/{}/episode{:04}",
        meta.task, meta.variation, meta.split, meta.index
    )
}

/// `n` distinct annotators for step `step` of the episode with `seed`.
pub fn choose_annotators(seed: u64, step: usize, n: usize) -> Vec<&'static Annotator> {
    let mut rng = Rng::derive(seed, 0x0052_4546_0000 + step as u64);
    let mut pool: Vec<&'static Annotator> = ANNOTATORS.iter().collect();
    let mut chosen = Vec::new();
    while chosen.len() < n.min(ANNOTATORS.len()) {
        let i = rng.below(pool.len());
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
            let mut rng = Rng::derive(meta.seed ^ annotator.salt, f.index as u64);
            out.push(InstructionRecord {
                episode: id.clone(),
                step: f.index as u32,
                text: annotator.describe(f, &mut rng),
                source: "reference".to_string(),
                annotator: Some(annotator.id.to_string()),
            });
        }
    }
    out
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
        ids.dedup();
        assert_eq!(ids.len(), 3);
        assert_eq!(choose_annotators(5, 2, 50).len(), ANNOTATORS.len());
    }

    #[test]
    fn every_annotator_names_the_action_and_the_object_of_a_grasp() {
        let grasp = facts("grasp", "top drawer", "handle", true, false, [0.08, 0.0, -0.02]);
        let mut texts = Vec::new();
        for a in ANNOTATORS {
            let t = a.describe(&grasp, &mut Rng::new(1));
            let lower = t.to_lowercase();
            assert!(
                ["grasp", "grab", "grip", "hold", "close", "clamp", "seize", "pinch", "take"]
                    .iter()
                    .any(|v| lower.contains(v)),
                "{}: {t}",
                a.id
            );
            assert!(
                lower.contains("drawer") || lower.contains("handle"),
                "{}: {t}",
                a.id
            );
            texts.push(t);
        }
        texts.sort();
        texts.dedup();
        assert!(texts.len() >= 10, "annotators write alike: {texts:#?}");
    }

    #[test]
    fn every_instruction_names_the_end_effector() {
        let steps = [
            facts("approach", "red button", "cap", false, false, [0.1, 0.0, -0.2]),
            facts("pull", "top drawer", "handle", false, false, [-0.2, 0.0, 0.0]),
            facts("grasp", "top drawer", "handle", true, false, [0.0, 0.0, 0.0]),
            facts("retreat", "box", "lid", false, true, [0.0, 0.05, 0.05]),
        ];
        let effector = [
            "gripper", "hand", "finger", "claw", "grasp", "grab", "grip", "hold", "clamp", "seize", "pinch",
            "take", "release", "let go", "lets go", "drop",
        ];
        for a in ANNOTATORS {
            for f in &steps {
                let t = a.describe(f, &mut Rng::new(9)).to_lowercase();
                assert!(effector.iter().any(|e| t.contains(e)), "{}: {t}", a.id);
            }
        }
    }

    #[test]
    fn moves_describe_their_direction_for_detailed_annotators() {
        let pull = facts("pull", "top drawer", "handle", false, false, [-0.2, 0.0, 0.0]);
        let detailed: Vec<String> = ANNOTATORS
            .iter()
            .filter(|a| a.detail >= 2)
            .map(|a| a.describe(&pull, &mut Rng::new(3)).to_lowercase())
            .collect();
        assert!(!detailed.is_empty());
        for t in &detailed {
            assert!(
                t.contains("back") || t.contains("toward") || t.contains("you") || t.contains("robot"),
                "{t}"
            );
        }
    }
}
