//! BLEU exactly as nltk 3.10 `nltk.translate.bleu_score` computes it, on
//! whitespace tokens, with its eight `SmoothingFunction` methods and quirks:
//! unnormalised fractions (so corpus sums add raw counts), a zero score when no
//! unigram matches, `sys.float_info.min` for zero orders under method 0, and
//! corpus smoothing that sees the *last* segment's hypothesis and references.

use rayon::prelude::*;
use serde::Serialize;

use crate::error::{MetricsError, Result};
use crate::ngrams::{count_ngrams, word_ngram_statistics, NgramCounts};
use crate::pystr::py_split;
use crate::signature::{RefCount, Signature};

pub const NLTK_VERSION: &str = "3.10.0";
const ORDER: usize = 4;
const WEIGHT: f64 = 0.25;
/// `SmoothingFunction()` defaults.
const EPSILON: f64 = 0.1;
const ALPHA: f64 = 5.0;
const K: f64 = 5.0;

/// `nltk.translate.bleu_score` with `SmoothingFunction().method{smoothing}` and default weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct NltkBleu {
    /// 0..=7.
    pub smoothing: u8,
}

/// nltk's corpus BLEU (0-1, as nltk returns it) with its unsmoothed modified
/// precisions (0-100), brevity penalty and lengths.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct NltkScore {
    pub bleu: f64,
    pub precisions: Vec<f64>,
    pub bp: f64,
    pub sys_len: usize,
    pub ref_len: usize,
}

/// A precision as nltk carries it: an unnormalised fraction until smoothing turns it into a float.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Precision {
    Fraction { numerator: u64, denominator: u64 },
    Float(f64),
}

impl Precision {
    fn value(self) -> f64 {
        match self {
            Precision::Fraction {
                numerator,
                denominator,
            } => numerator as f64 / denominator as f64,
            Precision::Float(v) => v,
        }
    }

    /// `p.numerator == 0`, as nltk tests it (floats are never "zero numerators" there
    /// unless their value is zero).
    fn has_zero_numerator(self) -> bool {
        match self {
            Precision::Fraction { numerator, .. } => numerator == 0,
            Precision::Float(v) => v == 0.0,
        }
    }

    fn denominator(self) -> f64 {
        match self {
            Precision::Fraction { denominator, .. } => denominator as f64,
            Precision::Float(_) => 1.0,
        }
    }
}

/// Clipped numerator and denominator of `modified_precision` for order `n`.
fn modified_precision(refs: &[Vec<&str>], hyp: &[&str], n: usize) -> (u64, u64) {
    let counts = count_ngrams(hyp, n, n);
    let ref_counts: Vec<NgramCounts<'_, &str>> = refs.iter().map(|r| count_ngrams(r, n, n)).collect();
    let mut numerator = 0u64;
    let mut total = 0u64;
    for (gram, &count) in &counts {
        total += u64::from(count);
        let max_ref = ref_counts
            .iter()
            .map(|rc| rc.get(gram).copied().unwrap_or(0))
            .max()
            .unwrap_or(0);
        numerator += u64::from(count.min(max_ref));
    }
    (numerator, total.max(1))
}

/// Python's `math.fsum`: the correctly rounded sum (Shewchuk's algorithm).
fn fsum(values: impl IntoIterator<Item = f64>) -> f64 {
    let mut partials: Vec<f64> = Vec::new();
    for mut x in values {
        let mut i = 0;
        for j in 0..partials.len() {
            let mut y = partials[j];
            if x.abs() < y.abs() {
                std::mem::swap(&mut x, &mut y);
            }
            let hi = x + y;
            let lo = y - (hi - x);
            if lo != 0.0 {
                partials[i] = lo;
                i += 1;
            }
            x = hi;
        }
        partials.truncate(i);
        partials.push(x);
    }
    let mut total = 0.0;
    // Sum from the top, with the half-way correction Python applies.
    let mut n = partials.len();
    if n > 0 {
        n -= 1;
        total = partials[n];
        let mut lo = 0.0;
        while n > 0 {
            n -= 1;
            let x = total;
            let y = partials[n];
            total = x + y;
            let yr = total - x;
            lo = y - yr;
            if lo != 0.0 {
                break;
            }
        }
        if n > 0 && ((lo < 0.0 && partials[n - 1] < 0.0) || (lo > 0.0 && partials[n - 1] > 0.0)) {
            let y = lo * 2.0;
            let x = total + y;
            if y == x - total {
                total = x;
            }
        }
    }
    total
}

impl NltkBleu {
    pub fn new(smoothing: u8) -> Result<Self> {
        if smoothing > 7 {
            return Err(MetricsError::UnknownOption {
                what: "nltk smoothing method",
                value: smoothing.to_string(),
                expected: "0..7",
            });
        }
        Ok(NltkBleu { smoothing })
    }

    pub fn signature(&self, nrefs: RefCount) -> Signature {
        Signature::new(nrefs, format!("nltk-{NLTK_VERSION}"))
            .with("tok", "tok", "whitespace")
            .with("smooth", "s", format!("method{}", self.smoothing))
    }

    /// `sentence_bleu(references, hypothesis)` on whitespace tokens, 0-1 scale.
    pub fn sentence_bleu(&self, hypothesis: &str, references: &[&str]) -> Result<f64> {
        self.corpus_bleu(&[hypothesis], &[references.to_vec()])
    }

    /// `corpus_bleu(list_of_references, hypotheses)` on whitespace tokens, 0-1 scale.
    pub fn corpus_bleu<H: AsRef<str> + Sync, R: AsRef<str> + Sync>(
        &self,
        hypotheses: &[H],
        references: &[Vec<R>],
    ) -> Result<f64> {
        Ok(self.corpus_score(hypotheses, references)?.bleu)
    }

    /// `corpus_bleu` with the statistics behind it.
    pub fn corpus_score<H: AsRef<str> + Sync, R: AsRef<str> + Sync>(
        &self,
        hypotheses: &[H],
        references: &[Vec<R>],
    ) -> Result<NltkScore> {
        let mut numerators = [0u64; ORDER];
        let mut denominators = [0u64; ORDER];
        let (mut hyp_lengths, mut ref_lengths) = (0usize, 0usize);
        // `modified_precision` clips like sacrebleu; its denominator is max(1, total).
        let per_segment: Vec<Vec<f64>> = hypotheses
            .par_iter()
            .zip(references)
            .map(|(hyp, refs)| {
                let refs: Vec<&str> = refs.iter().map(AsRef::as_ref).collect();
                word_ngram_statistics(hyp.as_ref(), &refs)
            })
            .collect();
        for stats in per_segment {
            for n in 0..ORDER {
                numerators[n] += stats[2 + n] as u64;
                denominators[n] += (stats[2 + ORDER + n] as u64).max(1);
            }
            hyp_lengths += stats[0] as usize;
            ref_lengths += stats[1] as usize;
        }
        // Smoothing methods 5-7 look at the last segment's tokens (an nltk quirk).
        let last_hyp: Vec<&str> = hypotheses
            .last()
            .map(|h| py_split(h.as_ref()).collect())
            .unwrap_or_default();
        let last_refs: Vec<Vec<&str>> = references
            .last()
            .map(|rs| rs.iter().map(|r| py_split(r.as_ref()).collect()).collect())
            .unwrap_or_default();
        let bp = if hyp_lengths > ref_lengths {
            1.0
        } else if hyp_lengths == 0 {
            0.0
        } else {
            (1.0 - ref_lengths as f64 / hyp_lengths as f64).exp()
        };
        let mut score = NltkScore {
            bleu: 0.0,
            precisions: (0..ORDER)
                .map(|i| 100.0 * numerators[i] as f64 / denominators[i] as f64)
                .collect(),
            bp,
            sys_len: hyp_lengths,
            ref_len: ref_lengths,
        };
        if numerators[0] == 0 {
            return Ok(score);
        }
        let mut p_n: Vec<Precision> = (0..ORDER)
            .map(|i| Precision::Fraction {
                numerator: numerators[i],
                denominator: denominators[i],
            })
            .collect();
        self.smooth(&mut p_n, &last_refs, &last_hyp, hyp_lengths)?;
        let logs = p_n
            .iter()
            .map(|p| p.value())
            .filter(|&v| v > 0.0)
            .map(|v| WEIGHT * v.ln());
        score.bleu = bp * fsum(logs).exp();
        Ok(score)
    }

    fn smooth(&self, p_n: &mut [Precision], refs: &[Vec<&str>], hyp: &[&str], hyp_len: usize) -> Result<()> {
        let hyp_len = if hyp_len > 0 { hyp_len } else { hyp.len() };
        match self.smoothing {
            0 => {
                for p in p_n.iter_mut() {
                    if p.has_zero_numerator() {
                        *p = Precision::Float(f64::MIN_POSITIVE);
                    }
                }
            }
            1 => {
                for p in p_n.iter_mut() {
                    if p.has_zero_numerator() {
                        *p = Precision::Float(EPSILON / p.denominator());
                    }
                }
            }
            2 => {
                for p in p_n.iter_mut().skip(1) {
                    if let Precision::Fraction {
                        numerator,
                        denominator,
                    } = *p
                    {
                        *p = Precision::Fraction {
                            numerator: numerator + 1,
                            denominator: denominator + 1,
                        };
                    }
                }
            }
            3 => {
                let mut incvnt = 1;
                for p in p_n.iter_mut() {
                    if p.has_zero_numerator() {
                        *p = Precision::Float(1.0 / (2f64.powi(incvnt) * p.denominator()));
                        incvnt += 1;
                    }
                }
            }
            4 => method4(p_n, hyp_len),
            5 => method5(p_n, refs, hyp),
            6 => method6(p_n, hyp)?,
            7 => {
                method4(p_n, hyp_len);
                method5(p_n, refs, hyp);
            }
            _ => unreachable!("validated in NltkBleu::new"),
        }
        Ok(())
    }
}

fn method4(p_n: &mut [Precision], hyp_len: usize) {
    let mut incvnt = 1;
    for p in p_n.iter_mut() {
        if p.has_zero_numerator() && hyp_len > 1 {
            let numerator = 1.0 / (2f64.powi(incvnt) * K / (hyp_len as f64).ln());
            *p = Precision::Float(numerator / p.denominator());
            incvnt += 1;
        }
    }
}

fn method5(p_n: &mut [Precision], refs: &[Vec<&str>], hyp: &[&str]) {
    let (num5, den5) = modified_precision(refs, hyp, 5);
    let mut plus1: Vec<f64> = p_n.iter().map(|p| p.value()).collect();
    plus1.push(num5 as f64 / den5 as f64);
    let mut prev = p_n[0].value() + 1.0;
    for i in 0..p_n.len() {
        let v = (prev + plus1[i] + plus1[i + 1]) / 3.0;
        p_n[i] = Precision::Float(v);
        prev = v;
    }
}

fn method6(p_n: &mut [Precision], hyp: &[&str]) -> Result<()> {
    if p_n[2].value() == 0.0 {
        return Err(MetricsError::Input {
            message:
                "nltk smoothing method 6 needs a non-zero trigram precision (nltk raises AssertionError)"
                    .to_string(),
        });
    }
    for i in 2..p_n.len() {
        let pi0 = if p_n[i - 2].value() == 0.0 {
            0.0
        } else {
            p_n[i - 1].value().powi(2) / p_n[i - 2].value()
        };
        let m = match p_n[i] {
            Precision::Fraction { numerator, .. } => numerator as f64,
            Precision::Float(v) => v,
        };
        let l = hyp.len().saturating_sub(i) as f64;
        p_n[i] = Precision::Float((m + ALPHA * pi0) / (l + ALPHA));
    }
    Ok(())
}

/// nltk `corpus_bleu` without smoothing (method0) as a [`Metric`], so that bootstrap
/// intervals and paired tests work on it: unsmoothed corpus BLEU depends only on summed
/// per-segment statistics. Scores are 0-100.
#[derive(Clone, Copy, Debug, Default)]
pub struct NltkCorpusBleu;

impl crate::metric::Metric for NltkCorpusBleu {
    fn name(&self) -> String {
        "BLEU (nltk)".to_string()
    }

    fn segment_statistics(&self, hypothesis: &str, references: &[&str]) -> Vec<f64> {
        let mut stats = word_ngram_statistics(hypothesis, references);
        // nltk adds max(1, count) per segment to each denominator.
        for n in 0..ORDER {
            stats[2 + ORDER + n] = stats[2 + ORDER + n].max(1.0);
        }
        stats
    }

    fn score_from_statistics(&self, stats: &[f64]) -> f64 {
        let (hyp_len, ref_len) = (stats[0], stats[1]);
        if stats[2] == 0.0 {
            return 0.0;
        }
        let bp = if hyp_len > ref_len {
            1.0
        } else if hyp_len == 0.0 {
            0.0
        } else {
            (1.0 - ref_len / hyp_len).exp()
        };
        // method0: a zero precision becomes sys.float_info.min (so the score is ~0).
        let logs = (0..ORDER)
            .map(|n| {
                if stats[2 + n] == 0.0 {
                    f64::MIN_POSITIVE
                } else {
                    stats[2 + n] / stats[2 + ORDER + n]
                }
            })
            .map(|v| WEIGHT * v.ln());
        100.0 * bp * fsum(logs).exp()
    }

    fn signature(&self, nrefs: RefCount) -> Signature {
        NltkBleu::default().signature(nrefs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fsum_is_exact() {
        assert_eq!(fsum([0.1; 10]), 1.0);
        assert_eq!(fsum([1e100, 1.0, -1e100]), 1.0);
    }

    #[test]
    fn corpus_metric_matches_corpus_bleu() {
        use crate::metric::{corpus_score, Corpus};
        let hyps = vec![
            "the cat sat on the mat".to_string(),
            "a dog ran in the park today".to_string(),
            "x".to_string(),
        ];
        let refs = vec![
            vec![
                "the cat sat on a mat".to_string(),
                "there is a cat on the mat".to_string(),
            ],
            vec!["a dog runs in the park".to_string()],
            vec!["y z".to_string()],
        ];
        let direct = 100.0 * NltkBleu::default().corpus_bleu(&hyps, &refs).unwrap();
        let via_metric = corpus_score(
            &NltkCorpusBleu,
            &Corpus {
                hypotheses: hyps,
                references: refs,
            },
        );
        assert!((direct - via_metric).abs() < 1e-9, "{direct} vs {via_metric}");
        assert!(direct > 0.0);
        // No 4-gram matches anywhere: nltk's method0 gives ~0, not the mean of the others.
        let hyps = vec!["the the the drawer with".to_string()];
        let refs = vec![vec!["open the drawer with the handle".to_string()]];
        let direct = 100.0 * NltkBleu::default().corpus_bleu(&hyps, &refs).unwrap();
        let via_metric = corpus_score(
            &NltkCorpusBleu,
            &Corpus {
                hypotheses: hyps,
                references: refs,
            },
        );
        assert!(direct < 1e-6 && via_metric < 1e-6, "{direct} vs {via_metric}");
    }

    #[test]
    fn identical_is_one() {
        let b = NltkBleu::default();
        let s = b
            .sentence_bleu("open the top drawer now", &["open the top drawer now"])
            .unwrap();
        assert!((s - 1.0).abs() < 1e-12);
    }

    #[test]
    fn no_unigram_match_is_zero() {
        let b = NltkBleu::new(1).unwrap();
        assert_eq!(b.sentence_bleu("a b c", &["d e f"]).unwrap(), 0.0);
    }
}
