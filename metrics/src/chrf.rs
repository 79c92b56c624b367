//! chrF and chrF++ exactly as sacrebleu 2.6.0 computes them (`sacrebleu.metrics.chrf.CHRF`).

use crate::metric::Metric;
use crate::ngrams::{count_ngrams, NgramCounts};
use crate::pystr::{py_lower, py_split};
use crate::signature::{yes_no, RefCount, Signature};
use crate::SACREBLEU_VERSION;

const PUNCTUATION: &str = "!\"#$%&'()*+,-./:;<=>?@[\\]^_`{|}~";

/// chrF settings; `Default` is sacrebleu's `CHRF()` (chrF2), `word_order: 2` gives chrF++.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Chrf {
    pub char_order: usize,
    pub word_order: usize,
    pub beta: u32,
    pub lowercase: bool,
    /// Keep whitespace in character n-grams.
    pub whitespace: bool,
    /// Use the eps-smoothed average of chrF++.py instead of sacrebleu's effective order.
    pub eps_smoothing: bool,
}

impl Default for Chrf {
    fn default() -> Self {
        Chrf {
            char_order: 6,
            word_order: 0,
            beta: 2,
            lowercase: false,
            whitespace: false,
            eps_smoothing: false,
        }
    }
}

/// sacrebleu `_remove_punctuation`: split one leading or trailing ASCII punctuation mark off each word.
fn split_punctuation(sent: &str) -> Vec<&str> {
    let mut out = Vec::new();
    for w in py_split(sent) {
        let mut chars = w.chars();
        let first = chars.next();
        let last = w.chars().next_back();
        if chars.next().is_none() {
            out.push(w);
        } else if last.is_some_and(|c| PUNCTUATION.contains(c)) {
            let cut = w.len() - last.map_or(0, char::len_utf8);
            out.push(&w[..cut]);
            out.push(&w[cut..]);
        } else if first.is_some_and(|c| PUNCTUATION.contains(c)) {
            let cut = first.map_or(0, char::len_utf8);
            out.push(&w[..cut]);
            out.push(&w[cut..]);
        } else {
            out.push(w);
        }
    }
    out
}

/// The character sequence n-grams are taken from.
fn chars_of(line: &str, whitespace: bool) -> Vec<char> {
    if whitespace {
        line.chars().collect()
    } else {
        py_split(line).flat_map(str::chars).collect()
    }
}

/// `[hyp_count if ref_ngrams else 0, ref_count, matches]` for one order.
fn match_statistics<T: Eq + std::hash::Hash>(
    hyp: &NgramCounts<'_, T>,
    reference: &NgramCounts<'_, T>,
) -> [f64; 3] {
    let mut matches = 0u32;
    let mut hyp_count = 0u32;
    for (gram, &count) in hyp {
        hyp_count += count;
        if let Some(&r) = reference.get(gram) {
            matches += count.min(r);
        }
    }
    let ref_count: u32 = reference.values().sum();
    let hyp_count = if reference.is_empty() { 0 } else { hyp_count };
    [f64::from(hyp_count), f64::from(ref_count), f64::from(matches)]
}

impl Chrf {
    /// chrF++ (word order 2).
    pub fn plus_plus() -> Self {
        Chrf {
            word_order: 2,
            ..Default::default()
        }
    }

    fn order(&self) -> usize {
        self.char_order + self.word_order
    }

    /// `CHRF._compute_f_score`.
    fn f_score(&self, stats: &[f64]) -> f64 {
        let eps = 1e-16;
        let factor = f64::from(self.beta.pow(2));
        let mut score = 0.0;
        let mut effective_order = 0;
        let (mut avg_prec, mut avg_rec) = (0.0, 0.0);
        for i in 0..self.order() {
            let (n_hyp, n_ref, n_match) = (stats[3 * i], stats[3 * i + 1], stats[3 * i + 2]);
            let prec = if n_hyp > 0.0 { n_match / n_hyp } else { eps };
            let rec = if n_ref > 0.0 { n_match / n_ref } else { eps };
            let denom = factor * prec + rec;
            score += if denom > 0.0 {
                (1.0 + factor) * prec * rec / denom
            } else {
                eps
            };
            if n_hyp > 0.0 && n_ref > 0.0 {
                avg_prec += prec;
                avg_rec += rec;
                effective_order += 1;
            }
        }
        if self.eps_smoothing {
            return 100.0 * score / self.order() as f64;
        }
        if effective_order == 0 {
            avg_prec = 0.0;
            avg_rec = 0.0;
        } else {
            avg_prec /= f64::from(effective_order);
            avg_rec /= f64::from(effective_order);
        }
        if avg_prec + avg_rec != 0.0 {
            let score = (1.0 + factor) * avg_prec * avg_rec / (factor * avg_prec + avg_rec);
            100.0 * score
        } else {
            0.0
        }
    }
}

impl Metric for Chrf {
    fn name(&self) -> String {
        format!("chrF{}{}", self.beta, "+".repeat(self.word_order))
    }

    fn segment_statistics(&self, hypothesis: &str, references: &[&str]) -> Vec<f64> {
        let prep = |s: &str| {
            if self.lowercase {
                py_lower(s)
            } else {
                s.to_string()
            }
        };
        let hyp = prep(hypothesis);
        let hyp_chars = chars_of(&hyp, self.whitespace);
        let hyp_words = split_punctuation(&hyp);
        let hyp_char_ngrams: Vec<_> = (1..=self.char_order)
            .map(|n| count_ngrams(&hyp_chars, n, n))
            .collect();
        let hyp_word_ngrams: Vec<_> = (1..=self.word_order)
            .map(|n| count_ngrams(&hyp_words, n, n))
            .collect();
        let mut best_stats = Vec::new();
        let mut best_f = -1.0;
        for reference in references {
            let reference = prep(reference);
            let ref_chars = chars_of(&reference, self.whitespace);
            let ref_words = split_punctuation(&reference);
            let mut stats = Vec::with_capacity(3 * self.order());
            for (n, h) in (1..=self.char_order).zip(&hyp_char_ngrams) {
                stats.extend(match_statistics(h, &count_ngrams(&ref_chars, n, n)));
            }
            for (n, h) in (1..=self.word_order).zip(&hyp_word_ngrams) {
                stats.extend(match_statistics(h, &count_ngrams(&ref_words, n, n)));
            }
            let f = self.f_score(&stats);
            if f > best_f {
                best_f = f;
                best_stats = stats;
            }
        }
        if best_stats.is_empty() {
            best_stats = vec![0.0; 3 * self.order()];
        }
        best_stats
    }

    fn score_from_statistics(&self, statistics: &[f64]) -> f64 {
        self.f_score(statistics)
    }

    fn signature(&self, nrefs: RefCount) -> Signature {
        Signature::new(nrefs, SACREBLEU_VERSION)
            .with("case", "c", if self.lowercase { "lc" } else { "mixed" })
            .with("eff", "e", yes_no(!self.eps_smoothing))
            .with("nc", "nc", self.char_order)
            .with("nw", "nw", self.word_order)
            .with("space", "s", yes_no(self.whitespace))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn punctuation_split_like_sacrebleu() {
        assert_eq!(
            split_punctuation("drawer. (top) a !"),
            vec!["drawer", ".", "(top", ")", "a", "!"]
        );
    }

    #[test]
    fn identical_is_100() {
        let c = Chrf::plus_plus();
        let s = c.segment_statistics("push the red button", &["push the red button"]);
        assert!((c.score_from_statistics(&s) - 100.0).abs() < 1e-9);
        assert_eq!(c.name(), "chrF2++");
    }
}
