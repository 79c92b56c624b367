//! Rates and their tests: Wilson score intervals for a success rate and the exact sign
//! test (McNemar's exact form) for paired successes, as a policy table or an ablation
//! compares rollouts of the same episodes.

/// Wilson score interval (95%) of `k` successes in `n`.
pub fn wilson(k: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let centre = p + z * z / (2.0 * n);
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    let d = 1.0 + z * z / n;
    (((centre - half) / d).max(0.0), ((centre + half) / d).min(1.0))
}

/// Exact two-sided sign test: `b` and `c` discordant pairs, p = P(min >= observed
/// imbalance) under Binomial(b + c, 1/2), doubled and capped at 1.
pub fn sign_test(b: usize, c: usize) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    let k = b.min(c);
    // Sum of C(n, i) / 2^n for i <= k, in logs to stay finite for large n.
    let ln_choose = |n: usize, i: usize| -> f64 {
        let lg = |m: usize| (1..=m).map(|x| (x as f64).ln()).sum::<f64>();
        lg(n) - lg(i) - lg(n - i)
    };
    let tail: f64 = (0..=k)
        .map(|i| (ln_choose(n, i) - n as f64 * std::f64::consts::LN_2).exp())
        .sum();
    (2.0 * tail).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_and_sign_test_match_known_values() {
        // The Wilson formula for 5 of 20 (as statsmodels' proportion_confint): (0.1119, 0.4687).
        let (lo, hi) = wilson(5, 20);
        assert!(
            (lo - 0.1119).abs() < 1e-3 && (hi - 0.4687).abs() < 1e-3,
            "{lo} {hi}"
        );
        assert_eq!(wilson(0, 0), (0.0, 1.0));
        // Exact: 2 * sum_{i<=2} C(12, i) / 2^12 = 0.0385742 (Python math.comb).
        assert!((sign_test(2, 10) - 0.038_574).abs() < 1e-5);
        assert!((sign_test(10, 2) - sign_test(2, 10)).abs() < 1e-12);
        assert_eq!(sign_test(0, 0), 1.0);
        assert_eq!(sign_test(5, 5), 1.0);
        // Large counts stay finite: the same sum for 130 of 300 is 0.0241820.
        assert!(
            (sign_test(130, 170) - 0.024_182).abs() < 1e-5,
            "{}",
            sign_test(130, 170)
        );
    }
}
