//! Twenty synthetic annotator styles. Each has habits (a sentence shape, how much detail
//! it gives, how it names objects and parts, its favourite words and how loyal it is to
//! them, whether it chains a motion with the grasp that ends it) and tendencies drawn
//! per reference from the seeded rng: a pronoun for the object in hand, leaving out an
//! obvious part or adjective, a spatial reference relative to the robot ("the handle on
//! the left"), an adverb, and the slips of a careless annotator ([`super::noise`]).
//! Whatever the style, the verb phrase comes from the step's verb
//! ([`super::lexicon::verb_phrases`]), so every reference says what the step does.

use super::lexicon::{adverbs, capitalise, gripper_clause, pick, say_word, synonyms, verb_phrases};
use super::noise;
use super::StepFacts;
use crate::rng::Rng;

pub use super::roster::{Annotator, Naming, Shape, ANNOTATORS};

const PRONOUN: usize = 0;
const OMIT: usize = 1;
const SPATIAL: usize = 2;
const ADVERB: usize = 3;
const CARELESS: usize = 4;

/// Third person singular of a verb phrase's first word ("push the" -> "pushes the").
fn third_person(phrase: &str) -> String {
    if let Some(rest) = phrase.strip_prefix("then ") {
        return format!("then {}", third_person(rest));
    }
    let (first, rest) = phrase.split_once(' ').unwrap_or((phrase, ""));
    let conjugated = match first {
        "have" => "has".to_string(),
        "go" => "goes".to_string(),
        "do" => "does".to_string(),
        w if w.ends_with('s')
            || w.ends_with("sh")
            || w.ends_with("ch")
            || w.ends_with('x')
            || w.ends_with('z') =>
        {
            format!("{w}es")
        }
        w if w.ends_with('y') && !w.ends_with("ay") && !w.ends_with("ey") && !w.ends_with("oy") => {
            format!("{}ies", &w[..w.len() - 1])
        }
        w => format!("{w}s"),
    };
    if rest.is_empty() {
        conjugated
    } else {
        format!("{conjugated} {rest}")
    }
}

/// Where the gripper goes, from the robot's point of view (x forward, y left, z up).
fn direction(f: &StepFacts, habit: usize, rng: &mut Rng) -> Option<&'static str> {
    let m = f.motion;
    if m.norm() < 0.02 {
        return None;
    }
    let axis = (0..3)
        .max_by(|&a, &b| m[a].abs().total_cmp(&m[b].abs()))
        .expect("three axes");
    let options: &[&str] = match (axis, m[axis] > 0.0) {
        (0, true) => &[
            "forward",
            "away from the robot",
            "forward, away from you",
            "outward",
        ],
        (0, false) => &[
            "back toward the robot",
            "backward toward you",
            "back",
            "toward the base",
        ],
        (1, true) => &["to the left", "leftward", "over to the left", "left"],
        (1, false) => &["to the right", "rightward", "over to the right", "right"],
        (2, true) => &["up", "upward", "upwards", "higher"],
        _ => &["down", "downward", "downwards", "lower"],
    };
    Some(pick(options, habit, 0.6, rng))
}

/// Where a target is, relative to the robot, as a phrase after its noun.
fn spatial(f: &StepFacts, habit: usize, rng: &mut Rng) -> Option<&'static str> {
    let p = f.target?;
    let options: &[&str] = if p.y > 0.1 {
        &[
            "on the left",
            "to your left",
            "on the left side",
            "over on the left",
            "at the left",
        ]
    } else if p.y < -0.1 {
        &[
            "on the right",
            "to your right",
            "on the right side",
            "over on the right",
            "at the right",
        ]
    } else if p.x < 0.4 {
        &[
            "close to you",
            "nearest the robot",
            "right in front of you",
            "just ahead",
        ]
    } else {
        &[
            "in front of you",
            "straight ahead",
            "in the middle",
            "ahead of the robot",
        ]
    };
    Some(pick(options, habit, 0.5, rng))
}

/// The noun phrases of a step: the part it acts on and its object.
struct Nouns {
    target: String,
    object: String,
    /// Words the annotator must not misspell.
    protected: Vec<String>,
}

impl Annotator {
    fn chance(&self, which: usize, rng: &mut Rng) -> bool {
        rng.unit() < self.tendencies[which]
    }

    fn nouns(&self, f: &StepFacts, rng: &mut Rng) -> Nouns {
        let mut protected = Vec::new();
        let words: Vec<&str> = f.object.split(' ').collect();
        let (head, adjectives) = words.split_last().expect("an object has a name");
        let head_said = say_word(head, self.vocabulary, self.loyalty, rng);
        let mut said: Vec<String> = adjectives
            .iter()
            .map(|w| say_word(w, self.vocabulary, self.loyalty, rng))
            .collect();
        // Leaving out an adjective: "the drawer" for "the top drawer".
        if !said.is_empty() && self.chance(OMIT, rng) && rng.unit() < 0.5 {
            said.clear();
        }
        protected.extend(head_said.split(' ').map(str::to_string));
        said.push(head_said.clone());
        let object_core = said.join(" ");
        let mut object = format!("the {object_core}");
        let part_is_object = f.part == "body"
            || (f.part == "cap" && f.object.ends_with("button"))
            || f.part == *head
            || synonyms(head).contains(&f.part.as_str());
        let target = if part_is_object {
            object.clone()
        } else {
            let part = say_word(&f.part, self.vocabulary, self.loyalty, rng);
            protected.extend(part.split(' ').map(str::to_string));
            // A part named like its object ("the door of the left door") is the object.
            if part == head_said || part.ends_with(&head_said) || head_said.ends_with(&part) {
                object.clone()
            } else if self.chance(OMIT, rng) {
                // An obvious part left out ("grab the drawer"), or the part alone.
                if rng.unit() < 0.5 {
                    object.clone()
                } else {
                    format!("the {part}")
                }
            } else {
                match self.naming {
                    Naming::PartOfObject => format!("the {part} of {object}"),
                    Naming::Possessive => format!("the {object_core}'s {part}"),
                    Naming::Compound => format!("the {object_core} {part}"),
                }
            }
        };
        let mut target = target;
        if self.chance(SPATIAL, rng) {
            if let Some(place) = spatial(f, self.vocabulary, rng) {
                if target == object {
                    object = format!("{object} {place}");
                    target = object.clone();
                } else {
                    target = format!("{target} {place}");
                }
            }
        }
        // The object in hand is "it" for annotators who say so.
        if f.holding && self.chance(PRONOUN, rng) {
            target = "it".to_string();
            object = "it".to_string();
        }
        Nouns {
            target,
            object,
            protected,
        }
    }

    /// The verb phrase of a whole step (base form, no punctuation) and its protected words.
    fn verb_phrase(&self, f: &StepFacts, rng: &mut Rng) -> (String, Vec<String>) {
        let moved = f.motion.norm() >= 0.02;
        let closes = f.open_before && !f.open_after;
        let opens = !f.open_before && f.open_after;
        let moving_to_grasp = f.verb == "grasp" && !closes;
        let nouns = self.nouns(f, rng);
        let phrases = verb_phrases(&f.verb, moving_to_grasp);
        let options = if f.repeat > 0 && rng.unit() < 0.7 {
            phrases.again
        } else {
            phrases.main
        };
        let template = pick(options, self.vocabulary, self.loyalty, rng);
        let mut protected = nouns.protected.clone();
        protected.extend(
            template
                .split(' ')
                .filter(|w| !w.starts_with('{'))
                .map(str::to_string),
        );
        let fill = |t: &str, target: &str, object: &str| {
            t.replace("{t}", target)
                .replace("{o}", object)
                .replace("{verb}", &f.verb)
        };
        let mut phrase = fill(template, &nouns.target, &nouns.object);
        // "Move to the handle and grab it".
        if self.chains && closes && moved && f.verb == "grasp" && !nouns.target.starts_with("it") {
            let approach = pick(
                verb_phrases("approach", false).main,
                self.vocabulary,
                self.loyalty,
                rng,
            );
            protected.extend(
                approach
                    .split(' ')
                    .filter(|w| !w.starts_with('{'))
                    .map(str::to_string),
            );
            phrase = format!(
                "{} and {}",
                fill(approach, &nouns.target, &nouns.object),
                fill(template, "it", "it")
            );
        }
        // A gripper change that the verb does not say.
        if closes && f.verb != "grasp" {
            phrase = format!(
                "{phrase} {}",
                pick(gripper_clause(true), self.vocabulary, self.loyalty, rng)
            );
        } else if opens && f.verb != "release" {
            phrase = format!(
                "{phrase} {}",
                pick(gripper_clause(false), self.vocabulary, self.loyalty, rng)
            );
        }
        if self.chance(ADVERB, rng) {
            let adverb = pick(adverbs(&f.verb), self.vocabulary, self.loyalty, rng);
            phrase = format!("{phrase} {adverb}");
        }
        if self.detail >= 1 && !closes && !opens && rng.unit() < 0.6 {
            let state = if f.open_after {
                [
                    "with the gripper open",
                    "keeping the fingers open",
                    "with an open hand",
                ]
            } else {
                [
                    "with the gripper closed",
                    "keeping the fingers closed",
                    "with a closed hand",
                ]
            };
            phrase = format!("{phrase} {}", pick(&state, self.vocabulary, self.loyalty, rng));
        }
        if self.detail >= 2 && rng.unit() < 0.7 {
            if let Some(dir) = direction(f, self.vocabulary, rng) {
                phrase = format!("{phrase}, moving {dir}");
                if self.detail >= 3 {
                    let cm = (f.motion.norm() * 100.0 / 5.0).round().max(1.0) * 5.0;
                    phrase = format!("{phrase} about {cm:.0} cm");
                }
            }
        }
        (phrase, protected)
    }

    /// The annotator's instruction for one step.
    pub fn describe(&self, f: &StepFacts, rng: &mut Rng) -> String {
        let (vp, protected) = self.verb_phrase(f, rng);
        let last = f.index + 1 == f.count;
        let sentence = match self.shape {
            Shape::Imperative => match rng.below_scaled(5) {
                0 => format!("Now {vp}."),
                _ => format!("{}.", capitalise(&vp)),
            },
            Shape::Polite => match (self.vocabulary + rng.below_scaled(3)) % 4 {
                0 => format!("Please {vp}."),
                1 => format!("Could you {vp}?"),
                2 => format!("Can you {vp}, please?"),
                _ => format!("{}, please.", capitalise(&vp)),
            },
            Shape::FirstPerson => match rng.below_scaled(4) {
                0 => format!("I {vp}."),
                1 => format!("Now I will {vp}."),
                2 => format!("I'm going to {vp}."),
                _ => format!("Let me {vp}."),
            },
            Shape::Descriptive => {
                let subject = pick(
                    &["The robot", "The arm", "The robot arm", "Next the robot"],
                    self.vocabulary,
                    0.5,
                    rng,
                );
                let parts: Vec<String> = vp.split(" and ").map(third_person).collect();
                format!("{subject} {}.", parts.join(" and "))
            }
            Shape::Terse => vp.replace("the ", "").replace(", ", " "),
            Shape::Sequential => {
                let lead = if f.index == 0 {
                    pick(&["First,", "To start,", "First"], self.vocabulary, 0.6, rng)
                } else if last {
                    pick(&["Finally,", "Lastly,", "Last,"], self.vocabulary, 0.6, rng)
                } else {
                    pick(
                        &["Next,", "Then", "After that,", "Now", "Once that's done,"],
                        self.vocabulary,
                        0.3,
                        rng,
                    )
                };
                format!("{lead} {vp}.")
            }
            Shape::GoalFirst => {
                if f.index == 0 {
                    format!("To {}, {vp}.", f.goal)
                } else if last && rng.unit() < 0.5 {
                    format!("{} to finish.", capitalise(&vp))
                } else {
                    format!("{}.", capitalise(&vp))
                }
            }
            Shape::Need => match rng.below_scaled(4) {
                0 => format!("You need to {vp}."),
                1 => format!("The next step is to {vp}."),
                2 => format!("We have to {vp}."),
                _ => format!("Now you should {vp}."),
            },
        };
        if self.chance(CARELESS, rng) {
            match rng.below_scaled(4) {
                0 => noise::typo(&sentence, &protected, rng),
                1 => noise::drop_article(&sentence, rng),
                2 if sentence.contains("left") || sentence.contains("right") => noise::swap_sides(&sentence),
                _ => sentence.trim_end_matches(['.', '?']).to_lowercase(),
            }
        } else {
            sentence
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn third_person_conjugates_the_first_word() {
        assert_eq!(third_person("push the drawer"), "pushes the drawer");
        assert_eq!(third_person("grasp it"), "grasps it");
        assert_eq!(third_person("reach toward"), "reaches toward");
        assert_eq!(third_person("go to"), "goes to");
        assert_eq!(third_person("carry"), "carries");
        assert_eq!(third_person("then open the gripper"), "then opens the gripper");
    }

    #[test]
    fn ids_are_unique() {
        let mut ids: Vec<_> = ANNOTATORS.iter().map(|a| a.id).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), ANNOTATORS.len());
        assert!(ANNOTATORS.len() >= 10);
    }
}
