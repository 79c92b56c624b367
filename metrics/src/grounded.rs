//! Grounded step accuracy: whether an instruction names what its step does, scored
//! against the step's facts (the expert's verb, object, part and gripper change)
//! instead of reference text.
//!
//! BLEU and its kin measure closeness to the references' wording: an instruction that
//! names every action and object correctly in another style scores low. This metric
//! asks, per step, five questions of the instruction, each answered from a lexicon
//! ([`GroundingLexicon`], `data/grounding-lexicon.json`, extendable by users):
//! - **action**: does it say the step's action (a phrase of the verb's entry)?
//! - **object**: does it name the object's head noun ("drawer" of "bottom drawer"), or,
//!   while the gripper holds what it grasped, a pronoun ("lift it", which then also
//!   answers attributes and part)? Not asked when the object is the robot's own gripper
//!   ("close the fingers", "let go").
//! - **attributes**: does it name every other word of the object's name (the variation:
//!   "bottom", "maroon")? Not asked for an object of one word.
//! - **part**: does it name the part ("handle")? Not asked for a whole-object part.
//! - **gripper**: when the gripper closes or opens during the step, does it say so?
//!   Not asked for a step that keeps the gripper as it was.
//!
//! A step is **grounded** when every question asked of it is answered yes. Each field's
//! score is the percentage of the steps it was asked of; as rates they come with Wilson
//! intervals. Matching is lexical (no parser), so "close" in "move over to close the
//! lid" also counts as saying the gripper closes: the score bounds what an instruction
//! names, it does not prove it was meant.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{MetricsError, Result};
use crate::signature::Signature;

/// The lexicon's format string.
pub const LEXICON_FORMAT: &str = "nrvlm-grounding-lexicon/1";
/// The lexicon bundled with the toolkit.
pub const BUNDLED_LEXICON: &str = include_str!("../data/grounding-lexicon.json");
/// The step-facts records' format string (JSONL, one record per step).
pub const FACTS_FORMAT: &str = "nrvlm-step-facts/1";

/// The phrases that say the gripper closes or opens.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GripperWords {
    pub close: Vec<String>,
    pub open: Vec<String>,
}

/// What names what: see `data/grounding-lexicon.json` for the matching rules.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GroundingLexicon {
    pub format: String,
    #[serde(default)]
    pub doc: String,
    pub verbs: BTreeMap<String, Vec<String>>,
    pub words: BTreeMap<String, Vec<String>>,
    pub gripper: GripperWords,
    pub whole_object_parts: Vec<String>,
    /// Objects that are the robot itself: their naming is not asked.
    pub self_objects: Vec<String>,
    pub pronouns: Vec<String>,
}

/// What a step does, as far as grounding asks: one record of `nrvlm-step-facts/1`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct StepFacts {
    pub episode: String,
    pub step: u32,
    /// The expert's verb ("approach", "grasp", "pull", ...).
    pub verb: String,
    /// The object's name ("bottom drawer"); its last word is the head noun.
    pub object: String,
    /// The part acted on ("handle"); a whole-object part ("body") is not asked for.
    pub part: String,
    /// The gripper's open state at the step's first and last frame.
    pub open_before: bool,
    pub open_after: bool,
    /// Whether the gripper holds what an earlier grasp closed on (a pronoun names it).
    pub holding: bool,
}

impl StepFacts {
    pub fn key(&self) -> (&str, u32) {
        (&self.episode, self.step)
    }
}

/// The answers for one instruction: `None` where the question is not asked.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct StepGrounding {
    pub action: bool,
    pub object: Option<bool>,
    pub attributes: Option<bool>,
    pub part: Option<bool>,
    pub gripper: Option<bool>,
}

impl StepGrounding {
    /// Every question asked is answered yes.
    pub fn grounded(&self) -> bool {
        self.action
            && self.object.unwrap_or(true)
            && self.attributes.unwrap_or(true)
            && self.part.unwrap_or(true)
            && self.gripper.unwrap_or(true)
    }
}

/// Hits and askings of one field.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FieldCount {
    pub hits: usize,
    pub asked: usize,
}

impl FieldCount {
    fn add(&mut self, answer: Option<bool>) {
        if let Some(yes) = answer {
            self.asked += 1;
            self.hits += usize::from(yes);
        }
    }

    /// The percentage of askings answered yes (0 when never asked).
    pub fn score(&self) -> f64 {
        if self.asked == 0 {
            0.0
        } else {
            100.0 * self.hits as f64 / self.asked as f64
        }
    }
}

/// The corpus-level counts, per field and overall.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct GroundedCounts {
    pub action: FieldCount,
    pub object: FieldCount,
    pub attributes: FieldCount,
    pub part: FieldCount,
    pub gripper: FieldCount,
    pub grounded: FieldCount,
}

impl GroundedCounts {
    pub fn add(&mut self, g: &StepGrounding) {
        self.action.add(Some(g.action));
        self.object.add(g.object);
        self.attributes.add(g.attributes);
        self.part.add(g.part);
        self.gripper.add(g.gripper);
        self.grounded.add(Some(g.grounded()));
    }

    /// The fields in report order with their names.
    pub fn fields(&self) -> [(&'static str, FieldCount); 6] {
        [
            ("grounded", self.grounded),
            ("action", self.action),
            ("object", self.object),
            ("attributes", self.attributes),
            ("part", self.part),
            ("gripper", self.gripper),
        ]
    }
}

/// A lexicon phrase: its words, each exact (with inflections) or a prefix (`*`).
#[derive(Clone, Debug)]
struct Phrase(Vec<(String, bool)>);

impl Phrase {
    fn parse(text: &str) -> Phrase {
        Phrase(
            tokens(text.trim_end_matches('*'))
                .into_iter()
                .map(|w| (w, false))
                .collect::<Vec<_>>(),
        )
        .with_prefix_last(text.trim_end().ends_with('*'))
    }

    fn with_prefix_last(mut self, prefix: bool) -> Phrase {
        if let Some(last) = self.0.last_mut() {
            last.1 = prefix;
        }
        self
    }

    fn occurs_in(&self, text: &[String]) -> bool {
        !self.0.is_empty()
            && text.windows(self.0.len()).any(|window| {
                window
                    .iter()
                    .zip(&self.0)
                    .all(|(token, (word, prefix))| word_matches(token, word, *prefix))
            })
    }
}

/// A token against a lexicon word: a prefix, or the word and its regular inflections.
fn word_matches(token: &str, word: &str, prefix: bool) -> bool {
    if prefix {
        return token.starts_with(word);
    }
    if token == word {
        return true;
    }
    let Some(rest) = token.strip_prefix(word) else {
        // A final e dropped before -ing / -ed ("slide" -> "sliding").
        return word
            .strip_suffix('e')
            .is_some_and(|stem| token.strip_prefix(stem).is_some_and(|r| r == "ing" || r == "ed"));
    };
    let doubled = word.chars().last().map(|c| format!("{c}"));
    matches!(rest, "s" | "es" | "ed" | "d" | "ing")
        || doubled.is_some_and(|d| rest == format!("{d}ing") || rest == format!("{d}ed"))
}

/// Whether `token` is named by one lexicon word: `word*` is a prefix, any other word
/// matches itself and its regular inflections.
pub fn token_matches(token: &str, lexicon_word: &str) -> bool {
    match lexicon_word.strip_suffix('*') {
        Some(prefix) => token.starts_with(prefix),
        None => word_matches(token, lexicon_word, false),
    }
}

/// Lowercase alphanumeric runs (apostrophes dropped: "don't" -> "dont").
pub fn tokens(text: &str) -> Vec<String> {
    text.to_lowercase()
        .replace(['\'', '\u{2019}'], "")
        .split(|c: char| !c.is_alphanumeric())
        .filter(|t| !t.is_empty())
        .map(str::to_string)
        .collect()
}

/// The lexicon compiled for matching.
#[derive(Clone, Debug)]
pub struct Grounding {
    lexicon: GroundingLexicon,
    verbs: BTreeMap<String, Vec<Phrase>>,
    words: BTreeMap<String, Vec<Phrase>>,
    close: Vec<Phrase>,
    open: Vec<Phrase>,
    pronouns: Vec<Phrase>,
    /// A short hash of the lexicon's bytes, for the signature.
    lexicon_hash: String,
}

fn phrases(list: &[String]) -> Vec<Phrase> {
    list.iter().map(|p| Phrase::parse(p)).collect()
}

impl Grounding {
    /// The bundled lexicon.
    pub fn bundled() -> Grounding {
        Self::from_json(BUNDLED_LEXICON, Path::new("data/grounding-lexicon.json"))
            .expect("the bundled grounding lexicon parses (tested)")
    }

    /// A lexicon file.
    pub fn from_file(path: &Path) -> Result<Grounding> {
        let text = std::fs::read_to_string(path).map_err(nrvlm_core::error::io(path))?;
        Self::from_json(&text, path)
    }

    /// A lexicon from its JSON text (`path` names it in errors).
    pub fn from_json(text: &str, path: &Path) -> Result<Grounding> {
        let lexicon: GroundingLexicon = serde_json::from_str(text).map_err(|e| MetricsError::Input {
            message: format!("{}:{}: not a grounding lexicon: {e}", path.display(), e.line()),
        })?;
        if lexicon.format != LEXICON_FORMAT {
            return Err(MetricsError::Input {
                message: format!(
                    "{}: format '{}', expected '{LEXICON_FORMAT}'",
                    path.display(),
                    lexicon.format
                ),
            });
        }
        let compile = |map: &BTreeMap<String, Vec<String>>| {
            map.iter()
                .map(|(k, v)| (k.clone(), phrases(v)))
                .collect::<BTreeMap<_, _>>()
        };
        Ok(Grounding {
            verbs: compile(&lexicon.verbs),
            words: compile(&lexicon.words),
            close: phrases(&lexicon.gripper.close),
            open: phrases(&lexicon.gripper.open),
            pronouns: phrases(&lexicon.pronouns),
            lexicon_hash: format!("{:016x}", nrvlm_core::rng::fnv1a(text)),
            lexicon,
        })
    }

    pub fn lexicon(&self) -> &GroundingLexicon {
        &self.lexicon
    }

    /// The phrases that name `word` (the word itself when the lexicon has no entry).
    fn names(&self, word: &str) -> Vec<Phrase> {
        self.words
            .get(word)
            .cloned()
            .unwrap_or_else(|| vec![Phrase::parse(word)])
    }

    fn says_any(text: &[String], list: &[Phrase]) -> bool {
        list.iter().any(|p| p.occurs_in(text))
    }

    /// The answers for one instruction of a step.
    pub fn score_step(&self, instruction: &str, facts: &StepFacts) -> StepGrounding {
        let text = tokens(instruction);
        let action = match self.verbs.get(&facts.verb) {
            Some(list) => Self::says_any(&text, list),
            None => Phrase::parse(&format!("{}*", facts.verb)).occurs_in(&text),
        };
        let object_words = tokens(&facts.object);
        let (head, modifiers) = match object_words.split_last() {
            Some((head, modifiers)) => (head.as_str(), modifiers),
            None => ("", &[][..]),
        };
        let is_self = self.lexicon.self_objects.contains(&facts.object);
        let named = Self::says_any(&text, &self.names(head));
        // A pronoun for what the gripper holds designates it whole (its variation and part).
        let by_pronoun = !named && facts.holding && Self::says_any(&text, &self.pronouns);
        let object = (!is_self).then_some(named || by_pronoun);
        let attributes = (!is_self && !modifiers.is_empty())
            .then(|| by_pronoun || modifiers.iter().all(|m| Self::says_any(&text, &self.names(m))));
        let part_words = tokens(&facts.part);
        let part = (!is_self
            && !part_words.is_empty()
            && !self.lexicon.whole_object_parts.contains(&facts.part)
            && part_words != object_words)
            .then(|| by_pronoun || part_words.iter().all(|w| Self::says_any(&text, &self.names(w))));
        let gripper = match (facts.open_before, facts.open_after) {
            (true, false) => Some(Self::says_any(&text, &self.close)),
            (false, true) => Some(Self::says_any(&text, &self.open)),
            _ => None,
        };
        StepGrounding {
            action,
            object,
            attributes,
            part,
            gripper,
        }
    }

    /// The signature: the lexicon's hash and the fields asked.
    pub fn signature(&self) -> Signature {
        // No reference text is read: nrefs 0.
        Signature::new(
            crate::RefCount::Fixed(0),
            concat!("nrvlm-metrics-", env!("CARGO_PKG_VERSION")),
        )
        .with("metric", "m", "grounded")
        .with("lexicon", "lex", &self.lexicon_hash)
        .with("fields", "f", "action+object+attributes+part+gripper")
    }
}

/// Step facts keyed by (episode, step).
pub type FactsIndex = BTreeMap<(String, u32), StepFacts>;

/// Reads step-facts JSONL (`nrvlm-step-facts/1`), one record per step.
pub fn read_facts(path: &Path) -> Result<FactsIndex> {
    let bytes = std::fs::read(path).map_err(nrvlm_core::error::io(path))?;
    let mut index = FactsIndex::new();
    for (i, line) in nrvlm_core::records::split_lines(&bytes).into_iter().enumerate() {
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        let facts: StepFacts = serde_json::from_slice(line).map_err(|e| MetricsError::Input {
            message: format!("{}:{}: not a step-facts record: {e}", path.display(), i + 1),
        })?;
        let key = (facts.episode.clone(), facts.step);
        if index.insert(key, facts).is_some() {
            return Err(MetricsError::Input {
                message: format!(
                    "{}:{}: a second record for the same (episode, step)",
                    path.display(),
                    i + 1
                ),
            });
        }
    }
    Ok(index)
}

/// Grounded counts of instruction records against their steps' facts; a record whose
/// step has no facts is an error naming it.
pub fn score_records(
    grounding: &Grounding,
    records: &[nrvlm_core::records::InstructionRecord],
    facts: &FactsIndex,
) -> Result<(GroundedCounts, Vec<StepGrounding>)> {
    let mut counts = GroundedCounts::default();
    let mut per_record = Vec::with_capacity(records.len());
    for r in records {
        let f = facts
            .get(&(r.episode.clone(), r.step))
            .ok_or_else(|| MetricsError::Input {
                message: format!(
                    "no step facts for episode '{}' step {} (is the facts file from the same dataset?)",
                    r.episode, r.step
                ),
            })?;
        let g = grounding.score_step(&r.text, f);
        counts.add(&g);
        per_record.push(g);
    }
    Ok((counts, per_record))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts(verb: &str, object: &str, part: &str, before: bool, after: bool, holding: bool) -> StepFacts {
        StepFacts {
            episode: "e".into(),
            step: 0,
            verb: verb.into(),
            object: object.into(),
            part: part.into(),
            open_before: before,
            open_after: after,
            holding,
        }
    }

    #[test]
    fn the_bundled_lexicon_parses_and_covers_every_expert_verb() {
        let g = Grounding::bundled();
        for verb in [
            "approach", "grasp", "pull", "push", "press", "turn", "twist", "slide", "lift", "place",
            "retreat", "reach", "close", "release",
        ] {
            assert!(g.lexicon().verbs.contains_key(verb), "{verb}");
        }
    }

    #[test]
    fn inflections_and_prefixes_match_and_other_words_do_not() {
        assert!(word_matches("pulls", "pull", false));
        assert!(word_matches("sliding", "slide", false));
        assert!(word_matches("grabbing", "grab", false));
        assert!(word_matches("rotating", "rotat", true));
        assert!(!word_matches("tape", "tap", false));
        assert!(!word_matches("top", "to", false));
    }

    #[test]
    fn a_correct_instruction_in_another_style_is_grounded() {
        let g = Grounding::bundled();
        let f = facts("grasp", "bottom drawer", "handle", true, false, false);
        let s = g.score_step("Close your fingers around the lowest drawer's knob.", &f);
        assert_eq!(
            s,
            StepGrounding {
                action: true,
                object: Some(true),
                attributes: Some(true),
                part: Some(true),
                gripper: Some(true),
            }
        );
        assert!(s.grounded());
    }

    #[test]
    fn a_wrong_variation_misses_the_attributes_and_a_wrong_verb_the_action() {
        let g = Grounding::bundled();
        let f = facts("pull", "bottom drawer", "handle", false, false, true);
        let s = g.score_step("push the top drawer shut", &f);
        assert!(!s.action);
        assert_eq!(s.object, Some(true));
        assert_eq!(s.attributes, Some(false));
        assert_eq!(s.gripper, None);
        assert!(!s.grounded());
    }

    #[test]
    fn a_pronoun_names_only_the_object_in_hand() {
        let g = Grounding::bundled();
        let held = facts("lift", "red cube", "body", false, false, true);
        assert_eq!(g.score_step("lift it up", &held).object, Some(true));
        let turning = facts("turn", "brown door", "handle", false, false, true);
        assert!(g.score_step("rotate it", &turning).grounded());
        let free = facts("approach", "red cube", "body", true, true, false);
        assert_eq!(g.score_step("go to it", &free).object, Some(false));
        // A whole-object part is not asked for.
        assert_eq!(g.score_step("go to it", &free).part, None);
    }

    #[test]
    fn counts_ask_each_field_only_where_it_applies() {
        let g = Grounding::bundled();
        let mut counts = GroundedCounts::default();
        // "pull" is also a word for a handle: "tug" is not.
        counts.add(&g.score_step(
            "tug the drawer",
            &facts("pull", "drawer", "handle", false, false, true),
        ));
        counts.add(&g.score_step(
            "let go",
            &facts("release", "gripper", "fingers", false, true, false),
        ));
        assert_eq!(counts.action, FieldCount { hits: 2, asked: 2 });
        assert_eq!(counts.attributes.asked, 0);
        // The gripper's own naming is not asked of "let go".
        assert_eq!(counts.object, FieldCount { hits: 1, asked: 1 });
        assert_eq!(counts.part, FieldCount { hits: 0, asked: 1 });
        assert_eq!(counts.gripper, FieldCount { hits: 1, asked: 1 });
        assert_eq!(counts.grounded, FieldCount { hits: 1, asked: 2 });
    }

    #[test]
    fn a_lexicon_of_another_format_is_refused_with_its_path() {
        let e = Grounding::from_json(
            r#"{"format":"x","verbs":{},"words":{},"gripper":{"close":[],"open":[]},"whole_object_parts":[],"self_objects":[],"pronouns":[]}"#,
            Path::new("lex.json"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("lex.json") && e.contains(LEXICON_FORMAT), "{e}");
    }
}
