//! Bootstrap confidence intervals and paired significance tests, as sacrebleu 2.6.0
//! runs them (`sacrebleu.significance`): numpy's `default_rng(seed)` picks the same
//! resamples and swaps, sorted scores at `n // 40` and `n - n // 40 - 1` bound the
//! 95% interval, and `p = (#{stat > observed} + 1) / (trials + 1)`.
//!
//! One deliberate difference: sacrebleu sums resampled statistics in float32
//! before scoring them; we use f64, so interval bounds agree to a few 1e-6.

use rayon::prelude::*;
use serde::Serialize;

use crate::metric::Metric;
use crate::numpy_rng::{BoolFill, NumpyRng};

/// sacrebleu's default seed (`SACREBLEU_SEED`).
pub const DEFAULT_SEED: u64 = 12345;
/// sacrebleu's default bootstrap resamples (`--confidence-n`, `--paired-bs-n`).
pub const DEFAULT_BOOTSTRAP_SAMPLES: usize = 1000;
/// sacrebleu's default approximate-randomization trials (`--paired-ar-n`).
pub const DEFAULT_AR_TRIALS: usize = 10_000;

/// Mean of resampled scores and half the width of the 95% interval (`μ ± ci`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ConfidenceInterval {
    pub mean: f64,
    pub half_width: f64,
}

/// `estimate_ci` on resampled scores.
pub fn estimate_ci(scores: &[f64]) -> ConfidenceInterval {
    let mut sorted = scores.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    let lower = n / 40;
    let upper = n - lower - 1;
    ConfidenceInterval {
        mean: sorted.iter().sum::<f64>() / n as f64,
        half_width: 0.5 * (sorted[upper] - sorted[lower]),
    }
}

/// Resamples drawn and scored at a time: bounded memory for long corpora (sacrebleu
/// holds all `samples x n` indices at once).
const CHUNK: usize = 64;

fn resample_score(metric: &dyn Metric, stats: &[Vec<f64>], sample: &[usize]) -> f64 {
    let width = stats.first().map_or(0, Vec::len);
    let mut total = vec![0.0; width];
    for &i in sample {
        for (t, v) in total.iter_mut().zip(&stats[i]) {
            *t += v;
        }
    }
    metric.score_from_statistics(&total)
}

/// Scores of `samples` bootstrap resamples of each statistics set, all sets using the
/// same resampled segments: `rng.choice(n, size=(samples, n), replace=True)`.
fn resampled_scores(metric: &dyn Metric, sets: &[&[Vec<f64>]], samples: usize, seed: u64) -> Vec<Vec<f64>> {
    let n = sets.first().map_or(0, |s| s.len());
    let mut rng = NumpyRng::new(seed);
    let mut scores = vec![Vec::with_capacity(samples); sets.len()];
    let mut done = 0;
    while done < samples {
        let take = CHUNK.min(samples - done);
        let indices: Vec<Vec<usize>> = (0..take).map(|_| rng.choice(n, n)).collect();
        for (set, out) in sets.iter().zip(&mut scores) {
            let chunk: Vec<f64> = indices
                .par_iter()
                .map(|s| resample_score(metric, set, s))
                .collect();
            out.extend(chunk);
        }
        done += take;
    }
    scores
}

/// Bootstrap 95% interval of a corpus metric from its segment statistics.
pub fn bootstrap_ci(
    metric: &dyn Metric,
    stats: &[Vec<f64>],
    samples: usize,
    seed: u64,
) -> ConfidenceInterval {
    estimate_ci(&resampled_scores(metric, &[stats], samples, seed)[0])
}

/// `|score(A) - score(B)|` where A takes the baseline's statistics where `keep` is set
/// and the system's elsewhere, and B the other way round.
fn swapped_difference(metric: &dyn Metric, baseline: &[Vec<f64>], system: &[Vec<f64>], keep: &[bool]) -> f64 {
    let width = baseline.first().map_or(0, Vec::len);
    let mut a = vec![0.0; width];
    let mut b = vec![0.0; width];
    for (i, &k) in keep.iter().enumerate() {
        let (to_a, to_b) = if k {
            (&baseline[i], &system[i])
        } else {
            (&system[i], &baseline[i])
        };
        for j in 0..width {
            a[j] += to_a[j];
            b[j] += to_b[j];
        }
    }
    (metric.score_from_statistics(&a) - metric.score_from_statistics(&b)).abs()
}

/// Which paired test to run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PairedTestKind {
    /// Paired bootstrap resampling.
    Bs,
    /// Approximate randomization.
    Ar,
}

/// The outcome of comparing a system to the baseline on one metric.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairedResult {
    pub baseline_score: f64,
    pub system_score: f64,
    pub p_value: f64,
    /// Bootstrap intervals (paired bootstrap only).
    pub baseline_ci: Option<ConfidenceInterval>,
    pub system_ci: Option<ConfidenceInterval>,
}

fn p_value(stats: impl Iterator<Item = f64>, observed: f64, trials: usize) -> f64 {
    let c = stats.filter(|&s| s > observed).count();
    (c as f64 + 1.0) / (trials as f64 + 1.0)
}

/// A paired test of `system` against `baseline` (statistics of the same segments).
pub fn paired_test(
    metric: &dyn Metric,
    baseline: &[Vec<f64>],
    system: &[Vec<f64>],
    kind: PairedTestKind,
    trials: usize,
    seed: u64,
) -> PairedResult {
    let total = |s: &[Vec<f64>]| metric.score_from_statistics(&crate::metric::sum_statistics(s));
    let baseline_score = total(baseline);
    let system_score = total(system);
    let observed = (baseline_score - system_score).abs();
    match kind {
        PairedTestKind::Bs => {
            let scores = resampled_scores(metric, &[baseline, system], trials, seed);
            let (bl, sys) = (&scores[0], &scores[1]);
            let diffs: Vec<f64> = sys.iter().zip(bl).map(|(s, b)| (s - b).abs()).collect();
            let mean_diff = diffs.iter().sum::<f64>() / diffs.len() as f64;
            PairedResult {
                baseline_score,
                system_score,
                p_value: p_value(diffs.iter().map(|d| d - mean_diff), observed, trials),
                baseline_ci: Some(estimate_ci(bl)),
                system_ci: Some(estimate_ci(sys)),
            }
        }
        PairedTestKind::Ar => {
            // One numpy fill of trials x n swaps, produced a chunk of trials at a time.
            let n = baseline.len();
            let mut rng = NumpyRng::new(seed);
            let mut fill = BoolFill::default();
            let mut stats = Vec::with_capacity(trials);
            let mut done = 0;
            while done < trials {
                let take = CHUNK.min(trials - done);
                let mut swaps = vec![false; take * n];
                fill.fill(&mut rng, &mut swaps);
                let chunk: Vec<f64> = swaps
                    .par_chunks(n.max(1))
                    .map(|keep| swapped_difference(metric, baseline, system, keep))
                    .collect();
                stats.extend(chunk);
                done += take;
            }
            PairedResult {
                baseline_score,
                system_score,
                p_value: p_value(stats.into_iter(), observed, trials),
                baseline_ci: None,
                system_ci: None,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ci_bounds_use_sacrebleu_indices() {
        let scores: Vec<f64> = (0..40).map(f64::from).collect();
        let ci = estimate_ci(&scores);
        // n // 40 = 1 and 40 - 1 - 1 = 38.
        assert_eq!(ci.half_width, 0.5 * (38.0 - 1.0));
        assert_eq!(ci.mean, 19.5);
    }
}
