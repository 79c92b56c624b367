//! ROUGE-1/2/L/Lsum exactly as Google's rouge-score 0.1.2 computes them.
//!
//! The scoring itself is the `rougers` crate, which reproduces rouge-score bit for
//! bit (tokenizer, nltk's Porter stemmer, union-LCS Lsum, `score_multi`); our
//! parity fixtures check that claim (`tests/parity.rs`). This module adapts it to
//! the 0-100 scale, corpus means, multiple references and the `Metric` trait.

use rougers::RougeScorer;
use serde::Serialize;

use crate::metric::Metric;
use crate::signature::{yes_no, RefCount, Signature};

pub const ROUGE_SCORE_VERSION: &str = "0.1.2";

/// The four variants, in output order.
pub const ROUGE_TYPES: [&str; 4] = ["rouge1", "rouge2", "rougeL", "rougeLsum"];

/// Precision, recall and F1 on the 0-100 scale.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Prf {
    pub precision: f64,
    pub recall: f64,
    pub fmeasure: f64,
}

impl Prf {
    fn from_rougers(s: rougers::Score) -> Self {
        Prf {
            precision: 100.0 * s.precision,
            recall: 100.0 * s.recall,
            fmeasure: 100.0 * s.fmeasure,
        }
    }
}

/// A ROUGE scorer for some variants (`RougeScorer(types, use_stemmer)`).
#[derive(Clone, Debug)]
pub struct Rouge {
    stemmer: bool,
    scorer: RougeScorer,
}

impl Rouge {
    /// All four variants.
    pub fn new(stemmer: bool) -> Self {
        Self::with_types(&ROUGE_TYPES, stemmer)
    }

    fn with_types(types: &[&str], stemmer: bool) -> Self {
        let scorer = RougeScorer::new(types.iter().copied(), stemmer).expect("valid rouge types");
        Rouge { stemmer, scorer }
    }

    /// Scores of one hypothesis: `score(target, prediction)` for one reference,
    /// `score_multi` (best F per variant, first on ties) for several.
    pub fn score_segment(&self, hypothesis: &str, references: &[&str]) -> Vec<Prf> {
        let scores = match references {
            [single] => Some(self.scorer.score(single, hypothesis)),
            refs => self.scorer.score_multi(refs, hypothesis),
        };
        self.scorer
            .rouge_types()
            .iter()
            .map(|&t| {
                scores
                    .as_ref()
                    .and_then(|s| s.get(t))
                    .map_or_else(Prf::default, Prf::from_rougers)
            })
            .collect()
    }

    pub fn signature(&self, nrefs: RefCount) -> Signature {
        Signature::new(nrefs, format!("rouge-score-{ROUGE_SCORE_VERSION}"))
            .with("tok", "tok", "rouge-score")
            .with("stem", "st", yes_no(self.stemmer))
            .with("multi", "m", "best-f")
            .with("agg", "a", "mean")
    }
}

/// One ROUGE variant's F-measure as a `Metric` (mean over segments), for
/// bootstrap intervals and paired tests. Statistics: `[1, precision, recall, f]`.
#[derive(Clone, Debug)]
pub struct RougeF {
    name: &'static str,
    rouge: Rouge,
}

impl RougeF {
    /// `kind` is one of [`ROUGE_TYPES`].
    pub fn new(kind: &str, stemmer: bool) -> Option<Self> {
        let name = *ROUGE_TYPES.iter().find(|&&t| t == kind)?;
        Some(RougeF {
            name,
            rouge: Rouge::with_types(&[name], stemmer),
        })
    }
}

impl Metric for RougeF {
    fn name(&self) -> String {
        match self.name {
            "rouge1" => "ROUGE-1",
            "rouge2" => "ROUGE-2",
            "rougeL" => "ROUGE-L",
            _ => "ROUGE-Lsum",
        }
        .to_string()
    }

    fn segment_statistics(&self, hypothesis: &str, references: &[&str]) -> Vec<f64> {
        let s = self.rouge.score_segment(hypothesis, references)[0];
        vec![1.0, s.precision, s.recall, s.fmeasure]
    }

    fn score_from_statistics(&self, statistics: &[f64]) -> f64 {
        if statistics[0] > 0.0 {
            statistics[3] / statistics[0]
        } else {
            0.0
        }
    }

    fn signature(&self, nrefs: RefCount) -> Signature {
        self.rouge.signature(nrefs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// rouge-score's own tests (rouge_scorer_test.py).
    #[test]
    fn rouge_score_test_values() {
        let r = Rouge::new(false);
        let s = r.score_segment("testing", &["testing one two"]);
        assert!((s[0].precision - 100.0).abs() < 1e-12);
        assert!((s[0].recall - 100.0 / 3.0).abs() < 1e-12);
        assert!((s[0].fmeasure - 50.0).abs() < 1e-12);
        let s = r.score_segment("testing one", &["testing one two"]);
        assert!((s[1].fmeasure - 200.0 / 3.0).abs() < 1e-12);
        let s = r.score_segment("testing two", &["testing one two"]);
        assert!((s[2].fmeasure - 80.0).abs() < 1e-12);
        let s = r.score_segment("text first", &["first text", "first something"]);
        assert!((s[0].fmeasure - 100.0).abs() < 1e-12);
        assert!(s[1].fmeasure.abs() < 1e-12);
        assert!((s[2].fmeasure - 50.0).abs() < 1e-12);
    }
}
