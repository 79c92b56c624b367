//! Twelve synthetic annotator styles. Each has its own habits: a sentence shape, how
//! much detail it gives (gripper state, direction, distance), how it names objects and
//! parts, which words it prefers, punctuation, and whether it chains a motion with
//! the gripper action of the same step. A style picks its preferred wording most of
//! the time and another synonym now and then (from the seeded rng it is given).

use super::StepFacts;
use crate::rng::Rng;

/// How sentences are built.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// "Grasp the handle."
    Imperative,
    /// "Please grasp the handle." / "Could you grasp the handle?"
    Polite,
    /// "I grasp the handle." / "Now I will grasp the handle."
    FirstPerson,
    /// "The robot grasps the handle."
    Descriptive,
    /// "grasp handle"
    Terse,
    /// "First, ...", "Next, ...", "Finally, ..."
    Sequential,
    /// "To open the drawer, grasp the handle."
    GoalFirst,
}

/// How an object's part is named.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Naming {
    /// "the handle of the top drawer"
    PartOfObject,
    /// "the top drawer's handle"
    Possessive,
    /// "the top drawer handle"
    Compound,
}

/// One synthetic annotator.
#[derive(Clone, Debug, PartialEq)]
pub struct Annotator {
    pub id: &'static str,
    /// Mixed into the rng seed so annotators vary independently.
    pub salt: u64,
    pub shape: Shape,
    /// 0: action and object; 1: + gripper state; 2: + direction; 3: + distance.
    pub detail: u8,
    /// Which synonym the annotator prefers.
    pub vocabulary: usize,
    pub naming: Naming,
    /// Chains a step's motion with its gripper action ("move to X and grasp it").
    pub chains: bool,
}

/// The annotators, in id order.
pub static ANNOTATORS: &[Annotator] = &[
    a("synth-a01", Shape::Imperative, 0, 0, Naming::PartOfObject, false),
    a("synth-a02", Shape::Polite, 1, 1, Naming::Possessive, true),
    a("synth-a03", Shape::FirstPerson, 2, 2, Naming::Compound, false),
    a("synth-a04", Shape::Descriptive, 1, 3, Naming::PartOfObject, true),
    a("synth-a05", Shape::Terse, 0, 4, Naming::Compound, false),
    a("synth-a06", Shape::Sequential, 2, 5, Naming::Possessive, true),
    a("synth-a07", Shape::GoalFirst, 1, 6, Naming::PartOfObject, false),
    a("synth-a08", Shape::Imperative, 3, 7, Naming::Compound, true),
    a("synth-a09", Shape::Polite, 2, 8, Naming::PartOfObject, false),
    a("synth-a10", Shape::Descriptive, 3, 9, Naming::Possessive, false),
    a("synth-a11", Shape::FirstPerson, 0, 10, Naming::PartOfObject, true),
    a("synth-a12", Shape::Sequential, 1, 11, Naming::Compound, false),
];

const fn a(
    id: &'static str,
    shape: Shape,
    detail: u8,
    vocabulary: usize,
    naming: Naming,
    chains: bool,
) -> Annotator {
    Annotator {
        id,
        salt: 0x9E37_79B9_0000_0000 ^ (vocabulary as u64 + 1).wrapping_mul(0x0100_0000_01B3),
        shape,
        detail,
        vocabulary,
        naming,
        chains,
    }
}

/// Word choices: the annotator's preferred entry, or now and then another one.
fn pick<'a>(options: &[&'a str], vocabulary: usize, rng: &mut Rng) -> &'a str {
    if rng.unit() < 0.2 {
        options[rng.below(options.len())]
    } else {
        options[vocabulary % options.len()]
    }
}

/// An annotator's word for a word of an object's name.
fn synonym(word: &str, vocabulary: usize) -> &str {
    let options: &[&str] = match word {
        "top" => &["top", "top", "uppermost", "highest"],
        "bottom" => &["bottom", "lowest", "bottom", "lower"],
        "middle" => &["middle", "middle", "centre", "central"],
        "left" => &["left", "left-hand"],
        "right" => &["right", "right-hand"],
        "handle" => &["handle", "handle", "bar", "handle bar"],
        "button" => &["button", "button", "switch", "push button"],
        "box" => &["box", "box", "container", "case"],
        "lid" => &["lid", "lid", "cover", "lid"],
        "tap" => &["tap", "faucet", "tap", "valve"],
        "gripper" => &["gripper", "hand", "gripper", "claw"],
        _ => return word,
    };
    options[vocabulary % options.len()]
}

fn name_object(object: &str, vocabulary: usize) -> String {
    object
        .split(' ')
        .map(|w| synonym(w, vocabulary))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Third person singular of a verb phrase's first word ("push the" -> "pushes the").
fn third_person(phrase: &str) -> String {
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
fn direction(f: &StepFacts, vocabulary: usize) -> Option<&'static str> {
    let m = f.motion;
    if m.norm() < 0.02 {
        return None;
    }
    let axis = (0..3)
        .max_by(|&a, &b| m[a].abs().total_cmp(&m[b].abs()))
        .expect("three axes");
    let options: &[&str] = match (axis, m[axis] > 0.0) {
        (0, true) => &["forward", "away from the robot", "forward, away from you"],
        (0, false) => &["back toward the robot", "backward toward you", "back"],
        (1, true) => &["to the left", "leftward", "over to the left"],
        (1, false) => &["to the right", "rightward", "over to the right"],
        (2, true) => &["up", "upward", "upwards"],
        _ => &["down", "downward", "downwards"],
    };
    Some(options[vocabulary % options.len()])
}

impl Annotator {
    /// The noun phrase for the step's part of its object.
    fn part_phrase(&self, f: &StepFacts) -> String {
        let object = name_object(&f.object, self.vocabulary);
        if f.object == "gripper" {
            return format!("the {}", synonym("gripper", self.vocabulary));
        }
        // A button is named by its cap's owner ("the red button"); an item by itself.
        if (f.part == "cap" && f.object.ends_with("button")) || f.part == "body" {
            return format!("the {object}");
        }
        let part = synonym(&f.part, self.vocabulary);
        match self.naming {
            Naming::PartOfObject => format!("the {part} of the {object}"),
            Naming::Possessive => format!("the {object}'s {part}"),
            Naming::Compound => format!("the {object} {part}"),
        }
    }

    fn object_phrase(&self, f: &StepFacts) -> String {
        format!("the {}", name_object(&f.object, self.vocabulary))
    }

    /// The gripper action of a step whose gripper closes.
    fn close_phrase(&self, f: &StepFacts, rng: &mut Rng) -> String {
        if f.verb == "grasp" {
            let target = self.part_phrase(f);
            let verb = pick(
                &[
                    "grasp",
                    "grab",
                    "grip",
                    "take hold of",
                    "close the gripper on",
                    "clamp",
                    "seize",
                    "pinch",
                ],
                self.vocabulary,
                rng,
            );
            format!("{verb} {target}")
        } else {
            pick(
                &[
                    "close the gripper",
                    "close the fingers",
                    "shut the gripper",
                    "close the hand",
                ],
                self.vocabulary,
                rng,
            )
            .to_string()
        }
    }

    fn open_phrase(&self, f: &StepFacts, rng: &mut Rng) -> String {
        if f.object == "gripper" {
            return pick(
                &["open the gripper", "open the fingers", "open the hand"],
                self.vocabulary,
                rng,
            )
            .to_string();
        }
        let target = self.part_phrase(f);
        let verb = pick(
            &["release", "let go of", "open the gripper and release", "drop"],
            self.vocabulary,
            rng,
        );
        format!("{verb} {target}")
    }

    /// The motion of a step, by its verb.
    fn move_phrase(&self, f: &StepFacts, rng: &mut Rng) -> String {
        let part = self.part_phrase(f);
        let object = self.object_phrase(f);
        match f.verb.as_str() {
            "approach" | "grasp" => {
                let verb = pick(
                    &[
                        "move to",
                        "go to",
                        "approach",
                        "bring the gripper to",
                        "reach toward",
                        "position the gripper at",
                        "head to",
                        "move the hand to",
                    ],
                    self.vocabulary,
                    rng,
                );
                format!("{verb} {part}")
            }
            "reach" => {
                let verb = pick(
                    &["touch", "make contact with", "put the fingers against", "reach"],
                    self.vocabulary,
                    rng,
                );
                format!("{verb} {part}")
            }
            "pull" => {
                let v = pick(
                    &["pull", "pull out", "draw out", "drag", "slide out", "pull open"],
                    self.vocabulary,
                    rng,
                );
                format!("{v} {object}")
            }
            "push" => {
                let v = pick(
                    &[
                        "push",
                        "push shut",
                        "shove",
                        "press against",
                        "slide closed",
                        "push in",
                    ],
                    self.vocabulary,
                    rng,
                );
                if v.contains(' ') && !v.starts_with("press") {
                    let (verb, particle) = v.split_once(' ').expect("two words");
                    format!("{verb} {object} {particle}")
                } else {
                    format!("{v} {object}")
                }
            }
            "press" => {
                let v = pick(
                    &["press", "push down", "press down on", "hit", "push"],
                    self.vocabulary,
                    rng,
                );
                format!("{v} {object}")
            }
            "turn" | "twist" => {
                let v = pick(&["turn", "rotate", "twist"], self.vocabulary, rng);
                format!("{v} {part}")
            }
            "slide" => {
                let v = pick(
                    &["slide", "slide open", "push aside", "slide sideways"],
                    self.vocabulary,
                    rng,
                );
                match v.split_once(' ') {
                    Some((verb, rest)) => format!("{verb} {object} {rest}"),
                    None => format!("{v} {object}"),
                }
            }
            "lift" => {
                let v = pick(&["lift", "raise", "pick up", "lift up"], self.vocabulary, rng);
                format!("{v} {part}")
            }
            "place" => {
                let v = pick(&["put down", "set down", "place", "lower"], self.vocabulary, rng);
                match v.split_once(' ') {
                    Some((verb, rest)) => format!("{verb} {part} {rest}"),
                    None => format!("{v} {part}"),
                }
            }
            "retreat" => {
                let v = pick(
                    &[
                        "move back",
                        "pull the gripper away",
                        "back off",
                        "withdraw the hand",
                        "move away",
                    ],
                    self.vocabulary,
                    rng,
                );
                v.to_string()
            }
            other => format!("{other} {part}"),
        }
    }

    /// The verb phrase of a whole step (base form, no punctuation).
    fn verb_phrase(&self, f: &StepFacts, rng: &mut Rng) -> String {
        let moved = f.motion.norm() >= 0.02;
        let closes = f.open_before && !f.open_after;
        let opens = !f.open_before && f.open_after;
        let mut phrase = if closes {
            let close = self.close_phrase(f, rng);
            if self.chains && moved {
                format!("{} and {close}", self.move_phrase(f, rng))
            } else {
                close
            }
        } else if opens {
            // The arm moves first, then the gripper opens.
            let open = self.open_phrase(f, rng);
            if self.chains && moved {
                format!("{} and {open}", self.move_phrase(f, rng))
            } else {
                open
            }
        } else if moved {
            self.move_phrase(f, rng)
        } else if !f.open_after {
            format!(
                "{} {}",
                pick(
                    &["keep holding", "hold on to", "keep a grip on"],
                    self.vocabulary,
                    rng
                ),
                self.part_phrase(f)
            )
        } else {
            format!(
                "{} {}",
                pick(&["wait at", "pause at", "stay in front of"], self.vocabulary, rng),
                self.part_phrase(f)
            )
        };
        // Every instruction names the end effector: terse annotators just say which.
        if self.detail == 0 && !closes && !opens {
            let tool = pick(
                &["with the gripper", "using the hand", "with the robot hand"],
                self.vocabulary,
                rng,
            );
            phrase = format!("{phrase} {tool}");
        }
        if self.detail >= 1 && !closes && !opens {
            let state = if f.open_after {
                pick(
                    &[
                        "with the gripper open",
                        "keeping the fingers open",
                        "with an open hand",
                    ],
                    self.vocabulary,
                    rng,
                )
            } else {
                pick(
                    &[
                        "with the gripper closed",
                        "keeping the fingers closed",
                        "with a closed hand",
                    ],
                    self.vocabulary,
                    rng,
                )
            };
            phrase = format!("{phrase} {state}");
        }
        if self.detail >= 2 {
            if let Some(dir) = direction(f, self.vocabulary) {
                phrase = format!("{phrase}, moving {dir}");
                if self.detail >= 3 {
                    let cm = (f.motion.norm() * 100.0 / 5.0).round().max(1.0) * 5.0;
                    phrase = format!("{phrase} about {cm:.0} cm");
                }
            }
        }
        phrase
    }

    /// The annotator's instruction for one step.
    pub fn describe(&self, f: &StepFacts, rng: &mut Rng) -> String {
        let vp = self.verb_phrase(f, rng);
        let sentence = match self.shape {
            Shape::Imperative => format!("{}.", capitalise(&vp)),
            Shape::Polite => {
                if self.vocabulary.is_multiple_of(2) {
                    format!("Please {vp}.")
                } else {
                    format!("Could you {vp}?")
                }
            }
            Shape::FirstPerson => {
                if rng.unit() < 0.5 {
                    format!("I {vp}.")
                } else {
                    format!("Now I will {vp}.")
                }
            }
            Shape::Descriptive => {
                let subject = ["The robot", "The arm", "The robot arm"][self.vocabulary % 3];
                let parts: Vec<String> = vp.split(" and ").map(third_person).collect();
                format!("{subject} {}.", parts.join(" and "))
            }
            Shape::Terse => vp.replace("the ", "").replace(", ", " "),
            Shape::Sequential => {
                let lead = if f.index == 0 {
                    "First,"
                } else if f.index + 1 == f.count {
                    "Finally,"
                } else {
                    ["Next,", "Then,", "After that,"][rng.below(3)]
                };
                format!("{lead} {vp}.")
            }
            Shape::GoalFirst => {
                if f.index == 0 {
                    format!("To {}, {vp}.", f.goal)
                } else {
                    format!("{}.", capitalise(&vp))
                }
            }
        };
        sentence
    }
}

fn capitalise(s: &str) -> String {
    let mut chars = s.chars();
    match chars.next() {
        Some(c) => c.to_uppercase().collect::<String>() + chars.as_str(),
        None => String::new(),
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
