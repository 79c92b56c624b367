//! BLEU exactly as sacrebleu 2.6.0 computes it (`sacrebleu.metrics.bleu.BLEU`).

use std::fmt;
use std::str::FromStr;

use serde::Serialize;

use crate::error::MetricsError;
use crate::metric::Metric;
use crate::ngrams::token_ngram_statistics;
use crate::pystr::{py_lower, py_rstrip};
use crate::signature::{yes_no, RefCount, Signature};
use crate::tokenize::{BleuTokenizer, Tokens};
use crate::SACREBLEU_VERSION;

/// Maximum n-gram order, sacrebleu's `MAX_NGRAM_ORDER`.
pub const MAX_NGRAM_ORDER: usize = 4;

/// Smoothing methods of Chen & Cherry (2014) as sacrebleu names them.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum Smoothing {
    /// NIST geometric sequence (mteval-v13a), the default.
    #[default]
    Exp,
    /// Zero-match orders get `value / total` (default 0.1).
    Floor(f64),
    /// Add `value` to matches and totals of orders >= 2 (default 1).
    AddK(f64),
    None,
}

impl Smoothing {
    fn name(self) -> &'static str {
        match self {
            Smoothing::Exp => "exp",
            Smoothing::Floor(_) => "floor",
            Smoothing::AddK(_) => "add-k",
            Smoothing::None => "none",
        }
    }
}

impl fmt::Display for Smoothing {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Smoothing::Floor(v) | Smoothing::AddK(v) => write!(f, "{}[{v:.2}]", self.name()),
            _ => f.write_str(self.name()),
        }
    }
}

impl FromStr for Smoothing {
    type Err = MetricsError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "exp" => Ok(Smoothing::Exp),
            "floor" => Ok(Smoothing::Floor(0.1)),
            "add-k" => Ok(Smoothing::AddK(1.0)),
            "none" => Ok(Smoothing::None),
            other => Err(MetricsError::UnknownOption {
                what: "smoothing method",
                value: other.to_string(),
                expected: "exp, floor, add-k, none",
            }),
        }
    }
}

/// BLEU settings; `Default` is sacrebleu's `BLEU()`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Bleu {
    pub tokenizer: BleuTokenizer,
    pub lowercase: bool,
    pub smoothing: Smoothing,
    /// Average only over orders with a non-zero total (on for sentence BLEU).
    pub effective_order: bool,
}

/// A BLEU score with the numbers sacrebleu reports beside it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BleuScore {
    pub score: f64,
    pub counts: Vec<f64>,
    pub totals: Vec<f64>,
    pub precisions: Vec<f64>,
    pub bp: f64,
    pub sys_len: usize,
    pub ref_len: usize,
}

impl BleuScore {
    /// sacrebleu's verbose part: `68.2/45.6/30.6/11.9 (BP = 0.913 ratio = 0.917 hyp_len = 66 ref_len = 72)`.
    pub fn verbose(&self) -> String {
        let prec: Vec<String> = self.precisions.iter().map(|p| format!("{p:.1}")).collect();
        let ratio = if self.ref_len > 0 {
            self.sys_len as f64 / self.ref_len as f64
        } else {
            0.0
        };
        format!(
            "{} (BP = {:.3} ratio = {:.3} hyp_len = {} ref_len = {})",
            prec.join("/"),
            self.bp,
            ratio,
            self.sys_len,
            self.ref_len
        )
    }
}

/// sacrebleu's `my_log`: log with zero floored to a huge negative number.
fn floored_log(x: f64) -> f64 {
    if x == 0.0 {
        -9_999_999_999.0
    } else {
        x.ln()
    }
}

impl Bleu {
    /// The sentence-level variant (`sacrebleu.sentence_bleu`): effective order on.
    pub fn sentence(self) -> Self {
        Bleu {
            effective_order: true,
            ..self
        }
    }

    /// Lower-case (optionally), `rstrip`, tokenise, split on whitespace.
    fn preprocess<'a>(&self, segment: &'a str) -> Tokens<'a> {
        if self.lowercase {
            self.tokenizer.tokens(py_rstrip(&py_lower(segment))).into_owned()
        } else {
            self.tokenizer.tokens(py_rstrip(segment))
        }
    }

    /// `BLEU.compute_bleu` from sufficient statistics.
    pub fn compute(&self, stats: &[f64]) -> BleuScore {
        let sys_len = stats[0] as usize;
        let ref_len = stats[1] as usize;
        let mut correct = stats[2..2 + MAX_NGRAM_ORDER].to_vec();
        let mut total = stats[2 + MAX_NGRAM_ORDER..2 + 2 * MAX_NGRAM_ORDER].to_vec();
        let bp = if sys_len < ref_len {
            if sys_len > 0 {
                (1.0 - ref_len as f64 / sys_len as f64).exp()
            } else {
                0.0
            }
        } else {
            1.0
        };
        let mut precisions = vec![0.0; MAX_NGRAM_ORDER];
        // No match at any order: 0, before any smoothing (sacrebleu's `if not any(correct)`).
        let score = if correct.iter().all(|&c| c == 0.0) {
            0.0
        } else {
            let mut smooth_mteval = 1.0;
            let mut eff_order = MAX_NGRAM_ORDER;
            for n in 0..MAX_NGRAM_ORDER {
                if let Smoothing::AddK(k) = self.smoothing {
                    if n > 0 {
                        correct[n] += k;
                        total[n] += k;
                    }
                }
                if total[n] == 0.0 {
                    break;
                }
                if self.effective_order {
                    eff_order = n + 1;
                }
                if correct[n] == 0.0 {
                    match self.smoothing {
                        Smoothing::Exp => {
                            smooth_mteval *= 2.0;
                            precisions[n] = 100.0 / (smooth_mteval * total[n]);
                        }
                        Smoothing::Floor(v) => precisions[n] = 100.0 * v / total[n],
                        _ => {}
                    }
                } else {
                    precisions[n] = 100.0 * correct[n] / total[n];
                }
            }
            let log_sum: f64 = precisions[..eff_order].iter().map(|&p| floored_log(p)).sum();
            bp * (log_sum / eff_order as f64).exp()
        };
        BleuScore {
            score,
            counts: correct,
            totals: total,
            precisions,
            bp,
            sys_len,
            ref_len,
        }
    }
}

impl Metric for Bleu {
    fn name(&self) -> String {
        "BLEU".to_string()
    }

    fn segment_statistics(&self, hypothesis: &str, references: &[&str]) -> Vec<f64> {
        let hyp = self.preprocess(hypothesis);
        let refs: Vec<Tokens> = references.iter().map(|r| self.preprocess(r)).collect();
        token_ngram_statistics(&hyp, &refs)
    }

    fn score_from_statistics(&self, statistics: &[f64]) -> f64 {
        self.compute(statistics).score
    }

    fn signature(&self, nrefs: RefCount) -> Signature {
        Signature::new(nrefs, SACREBLEU_VERSION)
            .with("case", "c", if self.lowercase { "lc" } else { "mixed" })
            .with("eff", "e", yes_no(self.effective_order))
            .with("tok", "tok", self.tokenizer.signature())
            .with("smooth", "s", self.smoothing)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// sacrebleu test_bleu.py: `compute_bleu([9,7,5,3],[10,8,6,4],11,11)` = 0.8375922397 (x100).
    #[test]
    fn compute_bleu_from_statistics() {
        let stats = [11.0, 11.0, 9.0, 7.0, 5.0, 3.0, 10.0, 8.0, 6.0, 4.0];
        let bleu = Bleu {
            smoothing: Smoothing::None,
            ..Default::default()
        };
        assert!((bleu.compute(&stats).score - 83.75922397).abs() < 1e-7);
    }

    /// More distinct tokens than packed ids can hold: the token-slice path takes over.
    #[test]
    fn large_vocabulary_segments_fall_back_to_slices() {
        let words: Vec<String> = (0..40_000).map(|i| format!("w{i}")).collect();
        let text = words.join(" ");
        let bleu = Bleu::default();
        let stats = bleu.segment_statistics(&text, &[&text]);
        assert_eq!(&stats[2..6], &[40_000.0, 39_999.0, 39_998.0, 39_997.0][..]);
        assert!((bleu.score_from_statistics(&stats) - 100.0).abs() < 1e-9);
    }

    #[test]
    fn signature_matches_sacrebleu() {
        let b = Bleu::default();
        assert_eq!(
            b.signature(RefCount::Fixed(1)).format(false),
            "nrefs:1|case:mixed|eff:no|tok:13a|smooth:exp|version:2.6.0"
        );
        let f = Bleu {
            smoothing: Smoothing::Floor(0.1),
            lowercase: true,
            ..Default::default()
        };
        assert_eq!(
            f.signature(RefCount::Variable).format(true),
            "#:var|c:lc|e:no|tok:13a|s:floor[0.10]|v:2.6.0"
        );
    }
}
