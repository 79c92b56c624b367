//! The prompt module: an action-prompt base keyed by verb and a perception-prompt base
//! keyed by noun, both learnt from the training references and demos.
//!
//! - The [`Lexicon`] maps words to verbs and nouns: a word is a cue for a label when it
//!   occurred at least [`MIN_CUE_COUNT`] times in the training references and at least
//!   [`MIN_CUE_SHARE`] of those in instructions of steps with that label (the demos' step
//!   `verb` and `object`). An instruction's label is the one its cues vote for most; an
//!   instruction with no cue falls back to the label whose name is nearest by text
//!   embedding. A worse instruction can retrieve the wrong prompt here.
//! - Each verb entry holds an action and an observation vector, each noun entry an
//!   affordance vector (learnt); the entry's instruction vector is its label name's text
//!   feature. Retrieved vectors are concatenated into the actor's and the affordance
//!   net's inputs.
//! - Losses: InfoNCE aligning (action + vision) features with the verb instruction
//!   features (the verb base's entries are the candidates), and L1 consistency between
//!   samples sharing a verb (action features) and sharing a noun (instruction and
//!   affordance features).

use std::collections::BTreeMap;

use candle_core::{DType, Tensor};
use candle_nn::{Module, VarBuilder};
use nrvlm_nn::layers::{embedding, linear, Embedding, Linear};
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::losses::normalize_rows;

pub const MIN_CUE_COUNT: usize = 3;
pub const MIN_CUE_SHARE: f64 = 0.8;

/// Lower-case alphanumeric words.
pub fn words(text: &str) -> Vec<String> {
    text.split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(str::to_lowercase)
        .collect()
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Cues {
    pub labels: Vec<String>,
    /// word -> (label index, share of the word's occurrences with that label)
    pub words: BTreeMap<String, (usize, f64)>,
}

impl Cues {
    fn learn(examples: &[(&str, &str)]) -> Cues {
        let mut labels: Vec<String> = examples.iter().map(|(_, l)| l.to_string()).collect();
        labels.sort();
        labels.dedup();
        let mut counts: BTreeMap<String, BTreeMap<usize, usize>> = BTreeMap::new();
        for (text, label) in examples {
            let li = labels.binary_search(&label.to_string()).expect("label listed");
            let mut ws = words(text);
            ws.sort();
            ws.dedup();
            for w in ws {
                *counts.entry(w).or_default().entry(li).or_default() += 1;
            }
        }
        let mut cue_words = BTreeMap::new();
        for (w, per) in counts {
            let total: usize = per.values().sum();
            let (&best, &n) = per
                .iter()
                .max_by_key(|(l, n)| (**n, std::cmp::Reverse(**l)))
                .expect("non-empty");
            let share = n as f64 / total as f64;
            if total >= MIN_CUE_COUNT && share >= MIN_CUE_SHARE {
                cue_words.insert(w, (best, share));
            }
        }
        Cues {
            labels,
            words: cue_words,
        }
    }

    /// The label the text's cues vote for (ties: the lower index), or None without cues.
    pub fn vote(&self, text: &str) -> Option<usize> {
        let mut votes = vec![0f64; self.labels.len()];
        let mut any = false;
        for w in words(text) {
            if let Some(&(l, share)) = self.words.get(&w) {
                votes[l] += share;
                any = true;
            }
        }
        if !any {
            return None;
        }
        let mut best = 0;
        for (i, &v) in votes.iter().enumerate() {
            if v > votes[best] {
                best = i;
            }
        }
        Some(best)
    }
}

/// Verbs and nouns learnt from the training references.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Lexicon {
    pub verbs: Cues,
    pub nouns: Cues,
}

/// How an instruction's label was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Found {
    Cue,
    Nearest,
}

impl Lexicon {
    /// From (instruction, verb, noun) triples.
    pub fn learn(examples: &[(String, String, String)]) -> Lexicon {
        let verbs: Vec<(&str, &str)> = examples
            .iter()
            .map(|(t, v, _)| (t.as_str(), v.as_str()))
            .collect();
        let nouns: Vec<(&str, &str)> = examples
            .iter()
            .map(|(t, _, n)| (t.as_str(), n.as_str()))
            .collect();
        Lexicon {
            verbs: Cues::learn(&verbs),
            nouns: Cues::learn(&nouns),
        }
    }

    /// The verb and noun of `text`: by cue, else the nearest label by cosine between
    /// `embedding` (the text's feature, unit length) and the label names' features.
    pub fn parse(
        &self,
        text: &str,
        embedding: &[f32],
        verb_features: &[Vec<f32>],
        noun_features: &[Vec<f32>],
    ) -> ((usize, Found), (usize, Found)) {
        let pick = |cues: &Cues, feats: &[Vec<f32>]| match cues.vote(text) {
            Some(l) => (l, Found::Cue),
            None => (nearest(embedding, feats), Found::Nearest),
        };
        (pick(&self.verbs, verb_features), pick(&self.nouns, noun_features))
    }
}

/// The row of `features` with the largest dot product with `x`.
pub fn nearest(x: &[f32], features: &[Vec<f32>]) -> usize {
    let mut best = (0, f32::NEG_INFINITY);
    for (i, f) in features.iter().enumerate() {
        let d: f32 = f.iter().zip(x).map(|(a, b)| a * b).sum();
        if d > best.1 {
            best = (i, d);
        }
    }
    best.0
}

pub struct PromptConfig {
    pub verbs: usize,
    pub nouns: usize,
    pub size: usize,
    pub text: usize,
    pub action: usize,
    pub global: usize,
    pub temperature: f64,
}

/// The two prompt bases and the projections the alignment loss uses.
pub struct PromptBases {
    action: Embedding,
    observation: Embedding,
    perception: Embedding,
    verb_key: Linear,
    action_proj: Linear,
    vision_proj: Linear,
    temperature: f64,
}

impl PromptBases {
    pub fn new(cfg: &PromptConfig, vb: VarBuilder) -> Result<Self> {
        Ok(PromptBases {
            action: embedding(cfg.verbs, cfg.size, vb.pp("action_base"))?,
            observation: embedding(cfg.verbs, cfg.size, vb.pp("observation_base"))?,
            perception: embedding(cfg.nouns, cfg.size, vb.pp("perception_base"))?,
            verb_key: linear(cfg.text, cfg.size, vb.pp("verb_key"))?,
            action_proj: linear(cfg.action, cfg.size, vb.pp("action_proj"))?,
            vision_proj: linear(cfg.global, cfg.size, vb.pp("vision_proj"))?,
            temperature: cfg.temperature,
        })
    }

    /// (B, 2 size): action and observation prompts of each sample's verb, in `dtype`.
    pub fn action_prompt(&self, verbs: &Tensor, dtype: DType) -> Result<Tensor> {
        Ok(Tensor::cat(
            &[
                self.action.lookup(verbs, dtype)?,
                self.observation.lookup(verbs, dtype)?,
            ],
            1,
        )?)
    }

    /// (B, size): the perception prompt of each sample's noun, in `dtype`.
    pub fn perception_prompt(&self, nouns: &Tensor, dtype: DType) -> Result<Tensor> {
        Ok(self.perception.lookup(nouns, dtype)?)
    }

    /// InfoNCE of normalised (action + vision) features against every verb entry's
    /// instruction feature, the sample's verb being the positive.
    pub fn alignment_loss(
        &self,
        action: &Tensor,
        vision: &Tensor,
        verb_text: &Tensor,
        verbs: &[u32],
    ) -> Result<Tensor> {
        let z = normalize_rows(&(self.action_proj.forward(action)? + self.vision_proj.forward(vision)?)?)?;
        let keys = normalize_rows(&self.verb_key.forward(verb_text)?)?;
        let logits = (z.matmul(&keys.t()?)? / self.temperature)?;
        crate::losses::cross_entropy(&logits, verbs, None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn examples() -> Vec<(String, String, String)> {
        let mut v = Vec::new();
        for _ in 0..3 {
            v.push(("Grasp the drawer handle.".into(), "grasp".into(), "drawer".into()));
            v.push((
                "Grip the handle of the drawer.".into(),
                "grasp".into(),
                "drawer".into(),
            ));
            v.push(("Pull the drawer open.".into(), "pull".into(), "drawer".into()));
            v.push(("Push the button down.".into(), "push".into(), "button".into()));
        }
        v
    }

    #[test]
    fn cues_need_count_and_share_and_vote() {
        let lex = Lexicon::learn(&examples());
        assert_eq!(lex.verbs.labels, vec!["grasp", "pull", "push"]);
        // "the" is spread over every verb: no cue; "grasp", "grip" are.
        assert!(!lex.verbs.words.contains_key("the"));
        assert_eq!(lex.verbs.vote("please grip it"), Some(0));
        assert_eq!(lex.verbs.vote("pull it"), Some(1));
        assert_eq!(lex.nouns.vote("the button"), Some(0));
        assert_eq!(lex.verbs.vote("do something"), None);
    }

    #[test]
    fn unknown_words_fall_back_to_the_nearest_label_embedding() {
        let lex = Lexicon::learn(&examples());
        let verbs = vec![vec![1.0, 0.0], vec![0.0, 1.0], vec![-1.0, 0.0]];
        let nouns = vec![vec![0.0, 1.0], vec![1.0, 0.0]];
        let ((v, vf), (n, nf)) = lex.parse("yank it", &[0.1, 0.9], &verbs, &nouns);
        assert_eq!((v, vf), (1, Found::Nearest));
        assert_eq!((n, nf), (0, Found::Nearest));
        let ((v, vf), _) = lex.parse("grasp it", &[0.1, 0.9], &verbs, &nouns);
        assert_eq!((v, vf), (0, Found::Cue));
    }
}
