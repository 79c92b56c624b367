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
use crate::numpy_rng::NumpyRng;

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

/// Resampled segment indices: `rng.choice(n, size=(samples, n), replace=True)`.
fn bootstrap_indices(n_segments: usize, samples: usize, seed: u64) -> Vec<Vec<usize>> {
    let mut rng = NumpyRng::new(seed);
    (0..samples).map(|_| rng.choice(n_segments, n_segments)).collect()
}

fn resampled_scores(metric: &dyn Metric, stats: &[Vec<f64>], indices: &[Vec<usize>]) -> Vec<f64> {
    let width = stats.first().map_or(0, Vec::len);
    indices
        .par_iter()
        .map(|sample| {
            let mut total = vec![0.0; width];
            for &i in sample {
                for (t, v) in total.iter_mut().zip(&stats[i]) {
                    *t += v;
                }
            }
            metric.score_from_statistics(&total)
        })
        .collect()
}

/// Bootstrap 95% interval of a corpus metric from its segment statistics.
pub fn bootstrap_ci(
    metric: &dyn Metric,
    stats: &[Vec<f64>],
    samples: usize,
    seed: u64,
) -> ConfidenceInterval {
    let indices = bootstrap_indices(stats.len(), samples, seed);
    estimate_ci(&resampled_scores(metric, stats, &indices))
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
            let indices = bootstrap_indices(baseline.len(), trials, seed);
            let bl = resampled_scores(metric, baseline, &indices);
            let sys = resampled_scores(metric, system, &indices);
            let diffs: Vec<f64> = sys.iter().zip(&bl).map(|(s, b)| (s - b).abs()).collect();
            let mean_diff = diffs.iter().sum::<f64>() / diffs.len() as f64;
            PairedResult {
                baseline_score,
                system_score,
                p_value: p_value(diffs.iter().map(|d| d - mean_diff), observed, trials),
                baseline_ci: Some(estimate_ci(&bl)),
                system_ci: Some(estimate_ci(&sys)),
            }
        }
        PairedTestKind::Ar => {
            let mut rng = NumpyRng::new(seed);
            let n = baseline.len();
            // One fill of trials * n draws, as numpy fills the (trials, n) array.
            let all = rng.bools(trials * n);
            let swaps: Vec<&[bool]> = all.chunks(n.max(1)).collect();
            let width = baseline.first().map_or(0, Vec::len);
            let stats: Vec<f64> = swaps
                .par_iter()
                .map(|pos| {
                    let mut a = vec![0.0; width];
                    let mut b = vec![0.0; width];
                    for (i, &keep) in pos.iter().enumerate() {
                        let (to_a, to_b) = if keep {
                            (&baseline[i], &system[i])
                        } else {
                            (&system[i], &baseline[i])
                        };
                        for k in 0..width {
                            a[k] += to_a[k];
                            b[k] += to_b[k];
                        }
                    }
                    (metric.score_from_statistics(&a) - metric.score_from_statistics(&b)).abs()
                })
                .collect();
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
