//! chrF and chrF++ exactly as sacrebleu 2.6.0 computes them (`sacrebleu.metrics.chrf.CHRF`).

use crate::metric::Metric;
use rustc_hash::FxHashMap;

use crate::ngrams::{count_ngrams, NgramCounts, PackedCounts};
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

/// Orders up to 7 fit a packed key (7 x 16 bits plus the order code).
const MAX_PACKED_ORDER: usize = 7;

/// One side's characters (whitespace removed unless kept) and punctuation-split words.
struct Side<'a> {
    chars: Vec<char>,
    words: Vec<&'a str>,
}

/// The same side as 16-bit codes: characters by code point, words by a per-segment id.
struct Coded {
    chars: Vec<u16>,
    words: Vec<u16>,
}

impl<'a> Side<'a> {
    fn new(text: &'a str, whitespace: bool) -> Self {
        Side {
            chars: chars_of(text, whitespace),
            words: split_punctuation(text),
        }
    }

    /// `None` when a character is outside the Basic Multilingual Plane or a segment has
    /// more than 65536 distinct words: the slice-keyed path handles those.
    fn encode(&self, vocab: &mut FxHashMap<&'a str, u16>) -> Option<Coded> {
        let chars = self
            .chars
            .iter()
            .map(|&c| u16::try_from(u32::from(c)).ok())
            .collect::<Option<_>>()?;
        let mut words = Vec::with_capacity(self.words.len());
        for &w in &self.words {
            let next = u16::try_from(vocab.len()).ok();
            let id = match vocab.get(w) {
                Some(&id) => id,
                None => {
                    let id = next?;
                    vocab.insert(w, id);
                    id
                }
            };
            words.push(id);
        }
        Some(Coded { chars, words })
    }
}

/// An n-gram of 16-bit codes with its order code (1..=6 characters, then words) on top.
fn packed_key(order_code: usize, gram: &[u16]) -> u128 {
    (order_code as u128) << 120 | gram.iter().fold(0u128, |acc, &c| acc << 16 | u128::from(c))
}

impl Chrf {
    /// Per-order `[hyp count if the reference has n-grams of that order, ref count,
    /// matches]` against one reference, with packed integer n-grams. Matches are
    /// counted as a budget: each reference n-gram can be matched as often as it occurs.
    fn packed_statistics(&self, hyp: &Coded, reference: &Coded) -> Vec<f64> {
        let ref_orders = self.orders(reference);
        let hyp_orders = self.orders(hyp);
        let total: usize = ref_orders
            .iter()
            .map(|(n, s)| (s.len() + 1).saturating_sub(*n))
            .sum();
        let mut budget = PackedCounts::<u128>::with_capacity(total);
        for (code, (n, seq)) in ref_orders.iter().enumerate() {
            for gram in seq.windows(*n) {
                *budget.entry(packed_key(code + 1, gram)) += 1;
            }
        }
        let mut stats = Vec::with_capacity(3 * self.order());
        for (code, ((n, hyp_seq), (_, ref_seq))) in hyp_orders.iter().zip(&ref_orders).enumerate() {
            let hyp_count = (hyp_seq.len() + 1).saturating_sub(*n);
            let ref_count = (ref_seq.len() + 1).saturating_sub(*n);
            let mut matches = 0u32;
            for gram in hyp_seq.windows(*n) {
                if let Some(left) = budget.get_mut(packed_key(code + 1, gram)) {
                    if *left > 0 {
                        *left -= 1;
                        matches += 1;
                    }
                }
            }
            let hyp_count = if ref_count > 0 { hyp_count } else { 0 };
            stats.extend([hyp_count as f64, ref_count as f64, f64::from(matches)]);
        }
        stats
    }

    /// Every order as (n, the sequence its n-grams come from): characters, then words.
    fn orders<'c>(&self, c: &'c Coded) -> Vec<(usize, &'c [u16])> {
        let chars = (1..=self.char_order).map(|n| (n, c.chars.as_slice()));
        chars
            .chain((1..=self.word_order).map(|n| (n, c.words.as_slice())))
            .collect()
    }

    /// The same statistics with token-slice keys, for any characters.
    fn sliced_statistics(&self, hyp: &Side, reference: &Side) -> Vec<f64> {
        let mut stats = Vec::with_capacity(3 * self.order());
        for n in 1..=self.char_order {
            stats.extend(match_statistics(
                &count_ngrams(&hyp.chars, n, n),
                &count_ngrams(&reference.chars, n, n),
            ));
        }
        for n in 1..=self.word_order {
            stats.extend(match_statistics(
                &count_ngrams(&hyp.words, n, n),
                &count_ngrams(&reference.words, n, n),
            ));
        }
        stats
    }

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
        let refs: Vec<String> = references.iter().map(|r| prep(r)).collect();
        let hyp_side = Side::new(&hyp, self.whitespace);
        let ref_sides: Vec<Side> = refs.iter().map(|r| Side::new(r, self.whitespace)).collect();
        let packed = self.char_order <= MAX_PACKED_ORDER && self.word_order <= MAX_PACKED_ORDER;
        let mut vocab = FxHashMap::default();
        let coded = packed
            .then(|| {
                let h = hyp_side.encode(&mut vocab)?;
                let r: Option<Vec<Coded>> = ref_sides.iter().map(|r| r.encode(&mut vocab)).collect();
                Some((h, r?))
            })
            .flatten();
        let per_reference: Vec<Vec<f64>> = match &coded {
            Some((h, rs)) => rs.iter().map(|r| self.packed_statistics(h, r)).collect(),
            None => ref_sides
                .iter()
                .map(|r| self.sliced_statistics(&hyp_side, r))
                .collect(),
        };
        // The reference with the best F (the first on ties), as sacrebleu.
        let mut best_stats = Vec::new();
        let mut best_f = -1.0;
        for stats in per_reference {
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
    fn packed_and_sliced_statistics_agree() {
        let c = Chrf::plus_plus();
        let (h, r) = (
            "open the top drawer, then the top one.",
            "Open the drawer on top; then stop.",
        );
        let (hs, rs) = (Side::new(h, false), Side::new(r, false));
        let mut vocab = FxHashMap::default();
        let (hc, rc) = (hs.encode(&mut vocab).unwrap(), rs.encode(&mut vocab).unwrap());
        assert_eq!(c.packed_statistics(&hc, &rc), c.sliced_statistics(&hs, &rs));
        // Outside the BMP the sliced path takes over.
        assert!(Side::new("a 🔴 b", false)
            .encode(&mut FxHashMap::default())
            .is_none());
    }

    #[test]
    fn identical_is_100() {
        let c = Chrf::plus_plus();
        let s = c.segment_statistics("push the red button", &["push the red button"]);
        assert!((c.score_from_statistics(&s) - 100.0).abs() < 1e-9);
        assert_eq!(c.name(), "chrF2++");
    }
}
