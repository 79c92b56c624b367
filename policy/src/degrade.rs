//! Controlled degradations of instructions at a chosen level in [0, 1] (`nrvlm-policy
//! perturb --mode word-dropout --level 0.3`): the dose-response series of an ablation.
//! Each kind corrupts one thing, each unit independently with probability `level`:
//!
//! - `word-dropout`: each word is dropped;
//! - `noun-swap`: each word naming an object or part of the episode's task is replaced
//!   by another object or part of that task ("handle" -> "lid");
//! - `verb-swap`: each word saying an action is replaced by another action's verb;
//! - `order-swap`: each step trades its instructions with the next step's;
//! - `paraphrase`: each word with synonyms in the grounding lexicon is replaced by one
//!   of them (the meaning kept, the wording changed).
//!
//! The words come from the grounding lexicon (`data/grounding-lexicon.json`, the one the
//! grounded metric reads). Every unit draws its own uniform number from the seed and its
//! place (episode, step, record, word), independent of the level, and is corrupted when
//! that number is below the level: a higher level corrupts a superset of a lower one's
//! units, level 0 gives the references back unchanged and level 1 corrupts every unit.

use std::collections::{BTreeMap, BTreeSet};

use nrvlm_core::records::InstructionRecord;
use nrvlm_core::Rng;
use nrvlm_metrics::grounded::{token_matches, GroundingLexicon};
use nrvlm_sim::dataset::reader::RecordedEpisode;

use crate::data::InstructionSource;
use crate::error::{PolicyError, Result};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Degradation {
    WordDropout,
    NounSwap,
    VerbSwap,
    OrderSwap,
    Paraphrase,
}

impl Degradation {
    pub const ALL: [Degradation; 5] = [
        Degradation::WordDropout,
        Degradation::NounSwap,
        Degradation::VerbSwap,
        Degradation::OrderSwap,
        Degradation::Paraphrase,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Degradation::WordDropout => "word-dropout",
            Degradation::NounSwap => "noun-swap",
            Degradation::VerbSwap => "verb-swap",
            Degradation::OrderSwap => "order-swap",
            Degradation::Paraphrase => "paraphrase",
        }
    }

    /// The kind a name spells.
    pub fn parse(name: &str) -> Result<Degradation> {
        Self::ALL.into_iter().find(|d| d.name() == name).ok_or_else(|| {
            PolicyError::Invalid(format!(
                "unknown degradation '{name}' (expected one of: {})",
                Self::ALL.map(Degradation::name).join(", ")
            ))
        })
    }
}

/// A level checked to lie in [0, 1].
pub fn check_level(level: f64) -> Result<f64> {
    if (0.0..=1.0).contains(&level) {
        Ok(level)
    } else {
        Err(PolicyError::Invalid(format!(
            "degradation level {level} is outside [0, 1]"
        )))
    }
}

/// A word of an instruction split into its punctuation and its core.
struct Word<'a> {
    lead: &'a str,
    core: &'a str,
    trail: &'a str,
}

fn split_word(w: &str) -> Word<'_> {
    // The core is the first run of letters and digits: "drawer's," -> "drawer" + "'s,".
    let start = w.find(char::is_alphanumeric).unwrap_or(w.len());
    let end = w[start..]
        .find(|c: char| !c.is_alphanumeric())
        .map_or(w.len(), |i| start + i);
    Word {
        lead: &w[..start],
        core: &w[start..end],
        trail: &w[end..],
    }
}

/// `replacement` in the case of `original` (first letter capitalised when it was).
fn in_case_of(original: &str, replacement: &str) -> String {
    if original.chars().next().is_some_and(char::is_uppercase) {
        let mut c = replacement.chars();
        c.next()
            .map(|f| f.to_uppercase().collect::<String>() + c.as_str())
            .unwrap_or_default()
    } else {
        replacement.to_string()
    }
}

/// What the word-level degradations need: the lexicon's groups, per task its nouns.
pub struct Degrader {
    /// Expert verb -> its single-word phrases.
    verbs: BTreeMap<String, Vec<String>>,
    /// Synonym groups: a word and its single-word names (prefix entries by their stem).
    synonyms: Vec<Vec<String>>,
    /// Lexicon word -> every single-word name of it (prefixes kept, for matching).
    names: BTreeMap<String, Vec<String>>,
    /// Task -> the head nouns and parts its episodes act on.
    task_nouns: BTreeMap<String, Vec<String>>,
}

fn single_words(list: &[String]) -> Vec<String> {
    list.iter().filter(|p| !p.contains(' ')).cloned().collect()
}

impl Degrader {
    pub fn new(lexicon: &GroundingLexicon, episodes: &[RecordedEpisode]) -> Degrader {
        let verbs = lexicon
            .verbs
            .iter()
            .map(|(v, list)| (v.clone(), single_words(list)))
            .collect();
        let synonyms = lexicon
            .words
            .iter()
            .map(|(w, list)| {
                let mut group = vec![w.clone()];
                // A prefix entry's stem is a word of its own ("container*").
                for p in single_words(list) {
                    let word = p.trim_end_matches('*').to_string();
                    if !group.contains(&word) {
                        group.push(word);
                    }
                }
                // Plurals ("boxes" beside "box") are other forms, not synonyms.
                // (The lexicon word itself stays first.)
                let all: Vec<String> = group.clone();
                let mut kept = vec![group.remove(0)];
                kept.extend(group.into_iter().filter(|w| {
                    !["s", "es"].iter().any(|e| {
                        w.strip_suffix(e)
                            .is_some_and(|stem| all.iter().any(|o| o == stem))
                    })
                }));
                kept
            })
            .filter(|g| g.len() > 1)
            .collect();
        let names = lexicon
            .words
            .iter()
            .map(|(w, list)| {
                let mut n = single_words(list);
                n.push(w.clone());
                (w.clone(), n)
            })
            .collect();
        let mut task_nouns: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for ep in episodes {
            let nouns = task_nouns.entry(ep.meta.task.clone()).or_default();
            for s in &ep.meta.steps {
                if lexicon.self_objects.contains(&s.object) {
                    continue;
                }
                if let Some(head) = s.object.split_whitespace().last() {
                    nouns.insert(head.to_string());
                }
                if !lexicon.whole_object_parts.contains(&s.part) {
                    nouns.extend(s.part.split_whitespace().map(str::to_string));
                }
            }
        }
        Degrader {
            verbs,
            synonyms,
            names,
            task_nouns: task_nouns
                .into_iter()
                .map(|(t, n)| (t, n.into_iter().collect()))
                .collect(),
        }
    }

    /// Whether a lowercase token names `word` (its lexicon names, else the word itself).
    fn names_word(&self, token: &str, word: &str) -> bool {
        match self.names.get(word) {
            Some(list) => list.iter().any(|n| token_matches(token, n)),
            None => token_matches(token, word),
        }
    }

    /// Whether a lowercase token says some action.
    fn says_a_verb(&self, token: &str) -> bool {
        self.verbs
            .values()
            .any(|list| list.iter().any(|p| token_matches(token, p)))
    }

    /// The synonym group of a token: the group it heads, else the one group naming it
    /// (a word of several groups, such as "top" of lids and of drawers, has none); words
    /// that also say an action ("pull") are left alone.
    fn synonym_group(&self, token: &str) -> Option<&Vec<String>> {
        if self.says_a_verb(token) {
            return None;
        }
        if let Some(g) = self.synonyms.iter().find(|g| g[0] == token) {
            return Some(g);
        }
        let mut holding = self.synonyms.iter().filter(|g| g.contains(&token.to_string()));
        match (holding.next(), holding.next()) {
            (Some(g), None) => Some(g),
            _ => None,
        }
    }

    /// What replaces one word's core, if it is corrupted.
    fn replacement(&self, kind: Degradation, task: &str, token: &str, pick: f64) -> Option<String> {
        let choose = |options: Vec<&String>| {
            (!options.is_empty())
                .then(|| options[((pick * options.len() as f64) as usize).min(options.len() - 1)].clone())
        };
        match kind {
            Degradation::NounSwap => {
                if self.says_a_verb(token) {
                    return None;
                }
                let nouns = self.task_nouns.get(task)?;
                let named = nouns.iter().find(|n| self.names_word(token, n))?;
                choose(
                    nouns
                        .iter()
                        .filter(|o| *o != named && !self.names_word(token, o))
                        .collect(),
                )
            }
            Degradation::VerbSwap => {
                let says = |list: &Vec<String>| list.iter().any(|p| token_matches(token, p));
                if !self.verbs.values().any(says) {
                    return None;
                }
                choose(
                    self.verbs
                        .iter()
                        .filter(|(_, list)| !says(list))
                        .map(|(v, _)| v)
                        .collect(),
                )
            }
            Degradation::Paraphrase => {
                let group = self.synonym_group(token)?;
                choose(group.iter().filter(|o| o.as_str() != token).collect())
            }
            Degradation::WordDropout | Degradation::OrderSwap => None,
        }
    }

    /// One instruction degraded; `rng` is the instruction's own stream. Whitespace
    /// between kept words is kept as it was (newlines separate sentences for ROUGE-Lsum).
    pub fn degrade_text(
        &self,
        kind: Degradation,
        level: f64,
        task: &str,
        text: &str,
        rng: &mut Rng,
    ) -> String {
        let mut out = String::with_capacity(text.len());
        for piece in text.split_inclusive(char::is_whitespace) {
            let w = piece.trim_end_matches(char::is_whitespace);
            let space = &piece[w.len()..];
            // Two draws per piece whatever happens, so a word's fate depends neither on
            // the words before it nor on the level.
            let u = rng.unit();
            let pick = rng.unit();
            if w.is_empty() || u >= level {
                out.push_str(piece);
                continue;
            }
            if kind == Degradation::WordDropout {
                continue;
            }
            let word = split_word(w);
            let token = word.core.to_lowercase();
            match (!token.is_empty())
                .then(|| self.replacement(kind, task, &token, pick))
                .flatten()
            {
                Some(r) => {
                    out.push_str(word.lead);
                    out.push_str(&in_case_of(word.core, &r));
                    out.push_str(word.trail);
                    out.push_str(space);
                }
                None => out.push_str(piece),
            }
        }
        // A dropped last word leaves the space before it.
        if kind == Degradation::WordDropout {
            let keep = out.trim_end_matches(char::is_whitespace).len();
            let original = text.len() - text.trim_end_matches(char::is_whitespace).len();
            out.truncate(keep);
            out.push_str(&text[text.len() - original..]);
        }
        out
    }
}

/// The degraded instruction records of `episodes` (their references in `refs`), one per
/// reference text of every step, as `control_records` writes them.
pub fn degraded_records(
    kind: Degradation,
    level: f64,
    lexicon: &GroundingLexicon,
    episodes: &[RecordedEpisode],
    refs: &InstructionSource,
    seed: u64,
) -> Result<Vec<InstructionRecord>> {
    let level = check_level(level)?;
    let degrader = Degrader::new(lexicon, episodes);
    let source = format!("degrade-{}-{level}", kind.name());
    let mut records = Vec::new();
    for ep in episodes {
        let n = ep.steps();
        // Where step k's texts come from: itself, or its partner in a swapped pair.
        let mut from: Vec<usize> = (0..n).collect();
        if kind == Degradation::OrderSwap {
            let mut rng = Rng::named(seed, &format!("order-swap:{}", ep.id));
            let mut k = 0;
            while k + 1 < n {
                if rng.unit() < level {
                    from.swap(k, k + 1);
                    k += 2;
                } else {
                    k += 1;
                }
            }
        }
        for (k, &s) in from.iter().enumerate() {
            for (r, text) in refs.all(ep, s)?.iter().enumerate() {
                let mut rng = Rng::named(seed, &format!("{}:{}:{k}:{r}", kind.name(), ep.id));
                let text = if kind == Degradation::OrderSwap {
                    text.clone()
                } else {
                    degrader.degrade_text(kind, level, &ep.meta.task, text, &mut rng)
                };
                records.push(InstructionRecord {
                    episode: ep.id.clone(),
                    step: k as u32,
                    text,
                    source: source.clone(),
                    annotator: None,
                });
            }
        }
    }
    Ok(records)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nrvlm_metrics::Grounding;

    fn degrader() -> Degrader {
        let g = Grounding::bundled();
        let mut d = Degrader::new(g.lexicon(), &[]);
        d.task_nouns
            .insert("open_drawer".into(), vec!["drawer".into(), "handle".into()]);
        d
    }

    fn run(kind: Degradation, level: f64, text: &str, seed: u64) -> String {
        degrader().degrade_text(kind, level, "open_drawer", text, &mut Rng::new(seed))
    }

    #[test]
    fn level_zero_keeps_the_text_and_level_one_corrupts_every_unit() {
        let text = "Grasp the bottom drawer's handle, then pull.";
        for kind in Degradation::ALL {
            assert_eq!(run(kind, 0.0, text, 3), text, "{kind:?}");
        }
        assert_eq!(run(Degradation::WordDropout, 1.0, text, 3), "");
        let swapped = run(Degradation::NounSwap, 1.0, text, 3);
        assert!(
            swapped.contains("drawer's") || swapped.contains("handle's"),
            "{swapped}"
        );
        assert!(!swapped.contains("handle,") && swapped.contains(","), "{swapped}");
        let verbs = run(Degradation::VerbSwap, 1.0, text, 3);
        assert!(!verbs.starts_with("Grasp") && !verbs.contains("pull."), "{verbs}");
        assert!(verbs.chars().next().unwrap().is_uppercase(), "{verbs}");
    }

    #[test]
    fn a_higher_level_corrupts_a_superset_of_a_lower_one() {
        let text = "move the open gripper over to the bottom drawer handle and grasp it firmly";
        for seed in 0..20 {
            let low = run(Degradation::WordDropout, 0.3, text, seed);
            let high = run(Degradation::WordDropout, 0.6, text, seed);
            // Every word kept at 0.6 is kept at 0.3 (in order).
            let mut kept = low.split(' ');
            assert!(
                high.split(' ')
                    .filter(|w| !w.is_empty())
                    .all(|w| kept.any(|k| k == w)),
                "{low} | {high}"
            );
        }
    }

    #[test]
    fn paraphrase_keeps_the_meaning_words() {
        let out = run(Degradation::Paraphrase, 1.0, "pull the bottom drawer handle", 1);
        assert_ne!(out, "pull the bottom drawer handle");
        let g = Grounding::bundled();
        let facts = nrvlm_metrics::StepFacts {
            episode: "e".into(),
            step: 0,
            verb: "pull".into(),
            object: "bottom drawer".into(),
            part: "handle".into(),
            open_before: false,
            open_after: false,
            holding: true,
        };
        let s = g.score_step(&out, &facts);
        assert!(
            s.action && s.attributes == Some(true) && s.part == Some(true),
            "{out}"
        );
    }

    #[test]
    fn levels_outside_the_unit_interval_and_unknown_kinds_are_refused() {
        assert!(check_level(1.5)
            .unwrap_err()
            .to_string()
            .contains("outside [0, 1]"));
        assert!(check_level(-0.1).is_err() && check_level(f64::NAN).is_err());
        assert!(Degradation::parse("noun-swap").is_ok());
        assert!(Degradation::parse("swap")
            .unwrap_err()
            .to_string()
            .contains("word-dropout"));
    }
}
