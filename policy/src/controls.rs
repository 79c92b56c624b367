//! Control instruction files (`nrvlm-policy perturb`): what the policy is fed instead of
//! the references, to measure what it uses. Each mode writes one record per reference
//! text of every step of every episode of a split (several annotators stay several), so
//! `eval --instructions` reads them exactly as it reads the references.
//!
//! - `shuffle`: each episode's step instructions cyclically shifted (no step keeps its own);
//! - `wrong-task`: the instructions of an episode of another task;
//! - `wrong-variation`: of an episode of the same task, another variation ("top drawer"
//!   for "bottom drawer");
//! - `empty`: every step instruction empty (the high-level goal is all that is left);
//! - `spoken`: a phrasing none of the synthetic annotators uses, written here: plain
//!   spoken English with pronouns, from the step's verb alone ("grab onto it", "drag it
//!   back toward yourself"), so every step is described correctly but in words the
//!   policy never read;
//! - `spoken-named`: the same spoken phrasings with the step's object and part named in
//!   place of "it" ("grab onto the handle of the top drawer"), so the text names the
//!   objects and parts the references name and only the phrasing is new: against
//!   `spoken`, it tells the information a style leaves out from the words it uses.

use nrvlm_core::records::InstructionRecord;
use nrvlm_core::Rng;
use nrvlm_sim::dataset::reader::RecordedEpisode;

use crate::data::InstructionSource;
use crate::error::{PolicyError, Result};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    Shuffle,
    WrongTask,
    WrongVariation,
    Empty,
    Spoken,
    SpokenNamed,
}

impl Control {
    pub const ALL: [Control; 6] = [
        Control::Shuffle,
        Control::WrongTask,
        Control::WrongVariation,
        Control::Empty,
        Control::Spoken,
        Control::SpokenNamed,
    ];

    /// The name `perturb --mode` and `nrvlm ablate`'s `control:NAME` give it.
    pub fn name(self) -> &'static str {
        match self {
            Control::Shuffle => "shuffle",
            Control::WrongTask => "wrong-task",
            Control::WrongVariation => "wrong-variation",
            Control::Empty => "empty",
            Control::Spoken => "spoken",
            Control::SpokenNamed => "spoken-named",
        }
    }

    /// The control called `name` ([`Control::name`]).
    pub fn parse(name: &str) -> Result<Control> {
        Self::ALL.into_iter().find(|c| c.name() == name).ok_or_else(|| {
            PolicyError::Invalid(format!(
                "unknown control '{name}' (expected one of: {})",
                Self::ALL.map(Control::name).join(", ")
            ))
        })
    }

    /// The `source` field of the records written.
    pub fn source(self) -> &'static str {
        match self {
            Control::Shuffle => "reference-shuffled",
            Control::WrongTask => "reference-wrong-task",
            Control::WrongVariation => "reference-wrong-variation",
            Control::Empty => "empty",
            Control::Spoken => "spoken",
            Control::SpokenNamed => "spoken-named",
        }
    }
}

/// Plain spoken phrasings per verb: pronouns, no object names, none of the synthetic
/// annotators' wording.
pub fn spoken(verb: &str, rng: &mut Rng) -> String {
    let options: &[&str] = match verb {
        "approach" => &[
            "go over to it",
            "get your hand over near it",
            "head on over there",
        ],
        "reach" => &["put your hand right up against it", "touch it"],
        "grasp" => &["grab onto it", "take hold of it", "get a good grip on it"],
        "pull" => &["drag it back toward yourself", "yank it toward you"],
        "push" => &[
            "shove it away from you",
            "push on it some more",
            "keep pushing it",
        ],
        "press" => &["push down on it", "poke it"],
        "retreat" => &["back off now", "get your hand out of there"],
        "release" => &["let go of it", "drop it, leave it there"],
        "close" => &["make a fist", "squeeze your fingers shut"],
        "lift" => &["pick it up", "bring it up high"],
        "turn" => &["swing it around", "crank it round"],
        "twist" => &["screw it round", "give it a twist"],
        "slide" => &["scoot it over sideways", "drag it along to the side"],
        "place" => &["put it down right there", "set it down"],
        _ => &["now do that to it", "go ahead and do it"],
    };
    options[rng.below(options.len())].to_string()
}

/// `text` with each word "it" (and the "there" of "over there") replaced by the step's
/// object and part ("the handle of the top drawer"; the object alone where the part is
/// empty or names the object: "the brown door", not "the door of the brown door").
/// A step that names no object keeps its text.
pub fn name_it(text: &str, object: &str, part: &str) -> String {
    if object.is_empty() {
        return text.to_string();
    }
    let names_object = part == object || object.ends_with(&format!(" {part}"));
    let named = if part.is_empty() || names_object {
        format!("the {object}")
    } else {
        format!("the {part} of the {object}")
    };
    // "head on over there" names its goal by "there".
    let text = text.replace("over there", "over to it");
    text.split(' ')
        .map(|w| match w.strip_prefix("it") {
            Some(rest) if rest.chars().all(|c| c.is_ascii_punctuation()) => format!("{named}{rest}"),
            _ => w.to_string(),
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// The control file's records for `episodes` (their references in `refs`).
pub fn control_records(
    mode: Control,
    episodes: &[RecordedEpisode],
    refs: &InstructionSource,
    seed: u64,
) -> Result<Vec<InstructionRecord>> {
    let mut records = Vec::new();
    for (i, ep) in episodes.iter().enumerate() {
        let mut rng = Rng::named(seed, &ep.id);
        let n = ep.steps();
        let record = |k: usize, text: String| InstructionRecord {
            episode: ep.id.clone(),
            step: k as u32,
            text,
            source: mode.source().into(),
            annotator: None,
        };
        // Where step k's instructions come from: (episode, step).
        let from: Vec<(usize, usize)> = match mode {
            Control::Shuffle => {
                // A random cyclic shift by 1..n-1 moves every step (n > 1).
                let shift = if n > 1 { 1 + rng.below(n - 1) } else { 0 };
                (0..n).map(|k| (i, (k + shift) % n)).collect()
            }
            Control::WrongTask | Control::WrongVariation => {
                let others: Vec<usize> = (0..episodes.len())
                    .filter(|&j| {
                        let o = &episodes[j].meta;
                        if mode == Control::WrongTask {
                            o.task != ep.meta.task
                        } else {
                            o.task == ep.meta.task && o.variation != ep.meta.variation
                        }
                    })
                    .collect();
                if others.is_empty() {
                    return Err(PolicyError::Invalid(format!(
                        "{}: no episode of {} in the split to take instructions from",
                        ep.id,
                        if mode == Control::WrongTask {
                            "another task".to_string()
                        } else {
                            format!("another variation of {}", ep.meta.task)
                        }
                    )));
                }
                let j = others[rng.below(others.len())];
                let m = episodes[j].steps();
                (0..n).map(|k| (j, k % m)).collect()
            }
            Control::Empty => {
                records.extend((0..n).map(|k| record(k, String::new())));
                continue;
            }
            Control::Spoken | Control::SpokenNamed => {
                for (k, step) in ep.meta.steps.iter().enumerate() {
                    // The same draw in both modes: they differ only in the naming.
                    let text = spoken(&step.verb, &mut rng);
                    let text = if mode == Control::SpokenNamed {
                        name_it(&text, &step.object, &step.part)
                    } else {
                        text
                    };
                    records.push(record(k, text));
                }
                continue;
            }
        };
        for (k, (e, s)) in from.into_iter().enumerate() {
            for text in refs.all(&episodes[e], s)? {
                records.push(record(k, text.clone()));
            }
        }
    }
    Ok(records)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spoken_phrasings_name_no_object_and_cover_unknown_verbs() {
        let mut rng = Rng::new(1);
        for verb in ["approach", "grasp", "pull", "push", "teleport"] {
            let t = spoken(verb, &mut rng);
            assert!(!t.is_empty());
            for object in ["drawer", "handle", "door", "box", "lid"] {
                assert!(!t.contains(object), "{t}");
            }
        }
        assert!(spoken("teleport", &mut Rng::new(0)).split(' ').count() > 1);
    }

    #[test]
    fn naming_replaces_the_word_it_only() {
        let named = |t| name_it(t, "top drawer", "handle");
        assert_eq!(named("grab onto it"), "grab onto the handle of the top drawer");
        assert_eq!(
            named("drop it, leave it there"),
            "drop the handle of the top drawer, leave the handle of the top drawer there"
        );
        assert_eq!(
            named("head on over there"),
            "head on over to the handle of the top drawer"
        );
        assert_eq!(named("get your hand out of there"), "get your hand out of there");
        assert_eq!(named("its item"), "its item", "not a word inside another");
        assert_eq!(name_it("poke it", "button", ""), "poke the button");
        assert_eq!(name_it("poke it", "button", "button"), "poke the button");
        assert_eq!(name_it("yank it", "brown door", "door"), "yank the brown door");
        assert_eq!(name_it("touch it", "", ""), "touch it", "no object to name");
    }
}
