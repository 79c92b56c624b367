//! BLEU-1..4 and CIDEr-D exactly as pycocoevalcap 1.2 (coco-caption) computes them
//! on *already tokenised* text: tokens are the whitespace split of each segment.
//! The Stanford PTB tokenisation (Java) that coco-caption runs first is not
//! reproduced; tokenise beforehand if you need it.

use rustc_hash::FxHashMap;
use serde::Serialize;

use crate::error::{MetricsError, Result};
use crate::pystr::py_split;
use crate::signature::{RefCount, Signature};

pub const PYCOCOEVALCAP_VERSION: &str = "1.2";
const ORDER: usize = 4;
/// CIDEr-D's Gaussian length penalty width.
const SIGMA: f64 = 6.0;

/// Corpus and per-segment scores (x 100, so 0-100 for BLEU; CIDEr-D is unbounded).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CocoScores {
    /// Bleu_1..Bleu_4.
    pub bleu: [f64; ORDER],
    pub bleu_segments: Vec<[f64; ORDER]>,
    pub cider_d: f64,
    pub cider_d_segments: Vec<f64>,
}

type Counts<'a> = FxHashMap<&'a [&'a str], u32>;

/// `precook`: n-gram counts of orders 1..=4, in first-occurrence order per order.
fn precook<'a>(words: &'a [&'a str]) -> Vec<(&'a [&'a str], u32)> {
    let mut index: Counts<'a> = FxHashMap::default();
    let mut out: Vec<(&'a [&'a str], u32)> = Vec::new();
    for k in 1..=ORDER {
        if words.len() < k {
            break;
        }
        for gram in words.windows(k) {
            match index.get(gram) {
                Some(&i) => out[i as usize].1 += 1,
                None => {
                    index.insert(gram, out.len() as u32);
                    out.push((gram, 1));
                }
            }
        }
    }
    out
}

/// The signature of these scores.
pub fn signature(nrefs: RefCount) -> Signature {
    Signature::new(nrefs, format!("pycocoevalcap-{PYCOCOEVALCAP_VERSION}"))
        .with("tok", "tok", "whitespace")
        .with("reflen", "rl", "closest")
        .with("sigma", "sg", SIGMA)
}

/// pycocoevalcap `Bleu(4)` with `option='closest'`, and `Cider()` (CIDEr-D).
pub fn coco_scores<H: AsRef<str>, R: AsRef<str>>(
    hypotheses: &[H],
    references: &[Vec<R>],
) -> Result<CocoScores> {
    let hyp_words: Vec<Vec<&str>> = hypotheses
        .iter()
        .map(|h| py_split(h.as_ref()).collect())
        .collect();
    let ref_words: Vec<Vec<Vec<&str>>> = references
        .iter()
        .map(|rs| rs.iter().map(|r| py_split(r.as_ref()).collect()).collect())
        .collect();
    let hyp_counts: Vec<_> = hyp_words.iter().map(|w| precook(w)).collect();
    let ref_counts: Vec<Vec<_>> = ref_words
        .iter()
        .map(|rs| rs.iter().map(|w| precook(w)).collect())
        .collect();
    let (bleu, bleu_segments) = bleu(&hyp_words, &ref_words, &hyp_counts, &ref_counts);
    let (cider_d, cider_d_segments) = cider_d(&hyp_counts, &ref_counts)?;
    Ok(CocoScores {
        bleu: bleu.map(|b| 100.0 * b),
        bleu_segments: bleu_segments.into_iter().map(|s| s.map(|b| 100.0 * b)).collect(),
        cider_d: 100.0 * cider_d,
        cider_d_segments: cider_d_segments.into_iter().map(|s| 100.0 * s).collect(),
    })
}

type Cooked<'a> = Vec<(&'a [&'a str], u32)>;

/// `BleuScorer.compute_score(option='closest')`: cumulative BLEU-1..4, 0-1.
fn bleu(
    hyp_words: &[Vec<&str>],
    ref_words: &[Vec<Vec<&str>>],
    hyp_counts: &[Cooked<'_>],
    ref_counts: &[Vec<Cooked<'_>>],
) -> ([f64; ORDER], Vec<[f64; ORDER]>) {
    const SMALL: f64 = 1e-9;
    const TINY: f64 = 1e-15;
    let mut total_guess = [0f64; ORDER];
    let mut total_correct = [0f64; ORDER];
    let (mut total_test, mut total_ref) = (0usize, 0usize);
    let mut segments = Vec::with_capacity(hyp_words.len());
    for i in 0..hyp_words.len() {
        let test_len = hyp_words[i].len();
        let mut max_counts: FxHashMap<&[&str], u32> = FxHashMap::default();
        for rc in &ref_counts[i] {
            for &(g, c) in rc {
                let slot = max_counts.entry(g).or_insert(0);
                *slot = (*slot).max(c);
            }
        }
        // Closest reference length; `min((abs(l - testlen), l))` ties to the shorter.
        let ref_len = ref_words[i]
            .iter()
            .map(|r| (r.len().abs_diff(test_len), r.len()))
            .min()
            .map_or(0, |(_, l)| l);
        // `max(0, testlen - k + 1)` n-grams of order k = 1..4.
        let guess: [f64; ORDER] = std::array::from_fn(|k| test_len.saturating_sub(k) as f64);
        let mut correct = [0f64; ORDER];
        for &(g, c) in &hyp_counts[i] {
            correct[g.len() - 1] += f64::from(c.min(max_counts.get(g).copied().unwrap_or(0)));
        }
        total_test += test_len;
        total_ref += ref_len;
        for k in 0..ORDER {
            total_guess[k] += guess[k];
            total_correct[k] += correct[k];
        }
        segments.push(cumulative_bleu(
            &correct,
            &guess,
            test_len as f64,
            ref_len as f64,
            TINY,
            SMALL,
        ));
    }
    let corpus = cumulative_bleu(
        &total_correct,
        &total_guess,
        total_test as f64,
        total_ref as f64,
        TINY,
        SMALL,
    );
    (corpus, segments)
}

fn cumulative_bleu(
    correct: &[f64],
    guess: &[f64],
    test_len: f64,
    ref_len: f64,
    tiny: f64,
    small: f64,
) -> [f64; ORDER] {
    let mut out = [0f64; ORDER];
    let mut bleu = 1.0;
    for k in 0..ORDER {
        bleu *= (correct[k] + tiny) / (guess[k] + small);
        out[k] = bleu.powf(1.0 / (k as f64 + 1.0));
    }
    let ratio = (test_len + tiny) / (ref_len + small);
    if ratio < 1.0 {
        for b in &mut out {
            *b *= (1.0 - 1.0 / ratio).exp();
        }
    }
    out
}

/// `CiderScorer.compute_score()`: CIDEr-D (n = 4, sigma = 6, clipped, x 10), 0-10.
fn cider_d(hyp_counts: &[Cooked<'_>], ref_counts: &[Vec<Cooked<'_>>]) -> Result<(f64, Vec<f64>)> {
    let mut document_frequency: FxHashMap<&[&str], f64> = FxHashMap::default();
    for refs in ref_counts {
        let mut seen: FxHashMap<&[&str], ()> = FxHashMap::default();
        for rc in refs {
            for &(g, _) in rc {
                seen.insert(g, ());
            }
        }
        for g in seen.into_keys() {
            *document_frequency.entry(g).or_insert(0.0) += 1.0;
        }
    }
    if document_frequency.is_empty() {
        // coco-caption fails here (max() of an empty sequence).
        return Err(MetricsError::Input {
            message: "CIDEr-D: the references contain no words".to_string(),
        });
    }
    let ref_len = (hyp_counts.len() as f64).ln();
    let to_vec = |cnts| counts2vec(cnts, &document_frequency, ref_len);
    let mut scores = Vec::with_capacity(hyp_counts.len());
    for (test, refs) in hyp_counts.iter().zip(ref_counts) {
        let (vec, norm, length) = to_vec(test);
        let mut score = [0f64; ORDER];
        for r in refs {
            let (vec_ref, norm_ref, length_ref) = to_vec(r);
            let delta = length - length_ref;
            for n in 0..ORDER {
                let mut val = 0.0;
                for &(g, _) in test.iter().filter(|(g, _)| g.len() == n + 1) {
                    let h = vec[n][g];
                    let r = vec_ref[n].get(g).copied().unwrap_or(0.0);
                    val += h.min(r) * r;
                }
                if norm[n] != 0.0 && norm_ref[n] != 0.0 {
                    val /= norm[n] * norm_ref[n];
                }
                val *= std::f64::consts::E.powf(-delta.powi(2) / (2.0 * SIGMA.powi(2)));
                score[n] += val;
            }
        }
        let mut avg = score.iter().sum::<f64>() / ORDER as f64;
        avg /= refs.len() as f64;
        avg *= 10.0;
        scores.push(avg);
    }
    let mean = scores.iter().sum::<f64>() / scores.len().max(1) as f64;
    Ok((mean, scores))
}

type TfIdf<'a> = (Vec<FxHashMap<&'a [&'a str], f64>>, [f64; ORDER], f64);

/// coco-caption's `counts2vec`: tf-idf vectors per order, their norms, and the
/// "length", which counts bigrams (n == 1), not words.
fn counts2vec<'a>(
    cnts: &Cooked<'a>,
    document_frequency: &FxHashMap<&[&str], f64>,
    ref_len: f64,
) -> TfIdf<'a> {
    let mut vec: Vec<FxHashMap<&'a [&'a str], f64>> = vec![FxHashMap::default(); ORDER];
    let mut norm = [0f64; ORDER];
    let mut length = 0u32;
    for &(g, tf) in cnts {
        let df = document_frequency.get(g).copied().unwrap_or(0.0).max(1.0).ln();
        let n = g.len() - 1;
        let v = f64::from(tf) * (ref_len - df);
        vec[n].insert(g, v);
        norm[n] += v.powi(2);
        if n == 1 {
            length += tf;
        }
    }
    (vec, norm.map(f64::sqrt), f64::from(length))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_bleu_is_almost_one_as_coco() {
        let s = coco_scores(&["a b c d e"], &[vec!["a b c d e"]]).unwrap();
        // (n + 1e-15) / (n + 1e-9) per order, as coco-caption.
        assert!(s.bleu[3] < 100.0 && s.bleu[3] > 99.99999);
    }

    #[test]
    fn empty_references_are_an_error() {
        assert!(coco_scores(&["a"], &[vec![""]]).is_err());
    }
}
