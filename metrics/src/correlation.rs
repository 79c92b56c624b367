//! Rank correlation and a fitted line, as `scipy.stats` computes them: Spearman's rho
//! (`spearmanr`: Pearson's r of average ranks, p from Student's t with n - 2 degrees of
//! freedom), Kendall's tau-b (`kendalltau`, method "auto": the exact null distribution
//! without ties for n <= 33, else the normal approximation with tie corrections) and the
//! least-squares line (`linregress`: slope, intercept, r, the slope's standard error).
//! They answer "does success follow the metric?" across instruction sources.

use serde::Serialize;

/// A correlation coefficient with its two-sided p-value.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Correlation {
    pub coefficient: f64,
    pub p_value: f64,
    pub n: usize,
}

/// The least-squares line `y = slope * x + intercept`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Line {
    pub slope: f64,
    pub intercept: f64,
    pub r: f64,
    /// The slope's standard error (NaN below 3 points).
    pub slope_stderr: f64,
    pub n: usize,
}

/// Average ranks (1-based; ties share the mean of their ranks), as `scipy.stats.rankdata`.
pub fn ranks(x: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0.0; x.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && x[order[j + 1]] == x[order[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            r[k] = mean;
        }
        i = j + 1;
    }
    r
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// The centred sums of products (sxy, sxx, syy) around the means.
fn centred_sums(x: &[f64], y: &[f64]) -> (f64, f64, f64) {
    let (mx, my) = (mean(x), mean(y));
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    (sxy, sxx, syy)
}

/// Pearson's r (NaN when either side is constant).
pub fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let (sxy, sxx, syy) = centred_sums(x, y);
    (sxy / (sxx * syy).sqrt()).clamp(-1.0, 1.0)
}

/// Spearman's rho with scipy's two-sided p-value.
///
/// # Panics
/// If `x` and `y` differ in length.
pub fn spearman(x: &[f64], y: &[f64]) -> Correlation {
    assert_eq!(x.len(), y.len(), "paired samples");
    let n = x.len();
    let rho = pearson(&ranks(x), &ranks(y));
    let df = n as f64 - 2.0;
    let p_value = if rho.is_nan() || n < 3 {
        f64::NAN
    } else if rho.abs() >= 1.0 {
        0.0
    } else {
        let t = rho * (df / ((1.0 + rho) * (1.0 - rho))).sqrt();
        2.0 * student_t_sf(t.abs(), df)
    };
    Correlation {
        coefficient: rho,
        p_value,
        n,
    }
}

/// Kendall's tau-b with scipy's two-sided p-value (method "auto").
///
/// # Panics
/// If `x` and `y` differ in length.
pub fn kendall(x: &[f64], y: &[f64]) -> Correlation {
    assert_eq!(x.len(), y.len(), "paired samples");
    let n = x.len();
    let (mut concordant, mut discordant, mut tied_x, mut tied_y, mut tied_both) =
        (0u64, 0u64, 0u64, 0u64, 0u64);
    for i in 0..n {
        for j in i + 1..n {
            let dx = x[i].total_cmp(&x[j]);
            let dy = y[i].total_cmp(&y[j]);
            use std::cmp::Ordering::Equal;
            match (dx == Equal, dy == Equal) {
                (true, true) => tied_both += 1,
                (true, false) => tied_x += 1,
                (false, true) => tied_y += 1,
                _ if dx == dy => concordant += 1,
                _ => discordant += 1,
            }
        }
    }
    let total = (n * n.saturating_sub(1) / 2) as f64;
    // Pairs tied in x (in either way counted once), as scipy's `xtie`.
    let xtie = (tied_x + tied_both) as f64;
    let ytie = (tied_y + tied_both) as f64;
    let s = concordant as f64 - discordant as f64;
    let tau = (s / (total - xtie).sqrt() / (total - ytie).sqrt()).clamp(-1.0, 1.0);
    if n < 2 || tau.is_nan() {
        return Correlation {
            coefficient: f64::NAN,
            p_value: f64::NAN,
            n,
        };
    }
    // Without ties, concordant = total - discordant: c is scipy's min(dis, tot - dis).
    let c = discordant.min(concordant);
    let p_value = if xtie == 0.0 && ytie == 0.0 && (n <= 33 || c <= 1) {
        kendall_exact_p(n, c)
    } else {
        let (x0, x1) = tie_sums(x);
        let (y0, y1) = tie_sums(y);
        let nf = n as f64;
        let m = nf * (nf - 1.0);
        let var = (m * (2.0 * nf + 5.0) - x1 - y1) / 18.0
            + (2.0 * xtie * ytie) / m
            + x0 * y0 / (9.0 * m * (nf - 2.0));
        let z = s / var.sqrt();
        2.0 * normal_sf(z.abs())
    };
    Correlation {
        coefficient: tau,
        p_value: p_value.min(1.0),
        n,
    }
}

/// For each group of tied values of size t: sums of t(t-1)(t-2) and t(t-1)(2t+5).
fn tie_sums(x: &[f64]) -> (f64, f64) {
    let mut sorted = x.to_vec();
    sorted.sort_by(f64::total_cmp);
    let (mut a, mut b) = (0.0, 0.0);
    let mut i = 0;
    while i < sorted.len() {
        let mut j = i;
        while j + 1 < sorted.len() && sorted[j + 1] == sorted[i] {
            j += 1;
        }
        let t = (j - i + 1) as f64;
        a += t * (t - 1.0) * (t - 2.0);
        b += t * (t - 1.0) * (2.0 * t + 5.0);
        i = j + 1;
    }
    (a, b)
}

/// scipy's `_kendall_p_exact(n, c)`, two-sided: c is the smaller of the discordant and
/// concordant pair counts.
fn kendall_exact_p(n: usize, c: u64) -> f64 {
    let factorial = |k: usize| (1..=k).map(|i| i as f64).product::<f64>();
    let c = c as usize;
    if n <= 2 {
        return 1.0;
    }
    if c == 0 {
        return 2.0 / factorial(n);
    }
    if c == 1 {
        return 2.0 / factorial(n - 1);
    }
    if 4 * c == n * (n - 1) {
        return 1.0;
    }
    let mut counts = vec![0.0f64; c + 1];
    counts[0] = 1.0;
    counts[1] = 1.0;
    for j in 3..=n {
        for i in 1..=c {
            counts[i] += counts[i - 1];
        }
        if j <= c {
            for i in (j..=c).rev() {
                counts[i] -= counts[i - j];
            }
        }
    }
    (2.0 * counts.iter().sum::<f64>() / factorial(n)).min(1.0)
}

/// The least-squares line, as `scipy.stats.linregress`.
///
/// # Panics
/// If `x` and `y` differ in length.
pub fn linear_fit(x: &[f64], y: &[f64]) -> Line {
    assert_eq!(x.len(), y.len(), "paired samples");
    let n = x.len();
    let (sxy, sxx, syy) = centred_sums(x, y);
    let slope = sxy / sxx;
    let r = (sxy / (sxx * syy).sqrt()).clamp(-1.0, 1.0);
    let slope_stderr = if n > 2 {
        ((1.0 - r * r) * syy / sxx / (n as f64 - 2.0)).sqrt()
    } else {
        f64::NAN
    };
    Line {
        slope,
        intercept: mean(y) - slope * mean(x),
        r,
        slope_stderr,
        n,
    }
}

/// P(T > t) for Student's t with `df` degrees of freedom.
pub fn student_t_sf(t: f64, df: f64) -> f64 {
    let x = df / (df + t * t);
    let tail = 0.5 * incomplete_beta(0.5 * df, 0.5, x);
    if t >= 0.0 {
        tail
    } else {
        1.0 - tail
    }
}

/// P(Z > z) for the standard normal: erfc(z / sqrt 2) / 2 through the incomplete gamma.
pub fn normal_sf(z: f64) -> f64 {
    let half = 0.5 * upper_incomplete_gamma(0.5, 0.5 * z * z);
    if z >= 0.0 {
        half
    } else {
        1.0 - half
    }
}

fn ln_gamma(x: f64) -> f64 {
    // Lanczos (g = 7, n = 9), accurate to ~1e-15 for x > 0.
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularized incomplete beta I_x(a, b) (continued fraction, Lentz's method).
pub fn incomplete_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front = (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x > (a + 1.0) / (a + b + 2.0) {
        return 1.0 - incomplete_beta(b, a, 1.0 - x);
    }
    const TINY: f64 = 1e-300;
    let mut f = 1.0;
    let mut c = 1.0;
    let mut d = 0.0;
    for i in 0..=400 {
        let m = (i / 2) as f64;
        let numerator = if i == 0 {
            1.0
        } else if i % 2 == 0 {
            m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m))
        } else {
            -((a + m) * (a + b + m) * x) / ((a + 2.0 * m) * (a + 2.0 * m + 1.0))
        };
        d = 1.0 + numerator * d;
        if d.abs() < TINY {
            d = TINY;
        }
        d = 1.0 / d;
        c = 1.0 + numerator / c;
        if c.abs() < TINY {
            c = TINY;
        }
        let cd = c * d;
        f *= cd;
        if (1.0 - cd).abs() < 1e-15 {
            return front * (f - 1.0) / a;
        }
    }
    front * (f - 1.0) / a
}

/// The regularized upper incomplete gamma Q(a, x).
fn upper_incomplete_gamma(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    let ln_front = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        // Series for P, then Q = 1 - P.
        let (mut sum, mut term, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..1000 {
            ap += 1.0;
            term *= x / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        1.0 - sum * ln_front.exp()
    } else {
        // Continued fraction for Q (Lentz).
        const TINY: f64 = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / TINY;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..1000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < TINY {
                d = TINY;
            }
            c = b + an / c;
            if c.abs() < TINY {
                c = TINY;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        ln_front.exp() * h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_average_ties() {
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![3.5, 1.0, 3.5, 2.0]);
    }

    #[test]
    fn the_special_functions_match_known_values() {
        // P(T > 2.0), df = 10: 0.036694017385370196 (scipy.stats.t.sf).
        assert!((student_t_sf(2.0, 10.0) - 0.036_694_017_385_370_196).abs() < 1e-12);
        // P(Z > 1.96) = 0.024997895148220435.
        assert!((normal_sf(1.96) - 0.024_997_895_148_220_435).abs() < 1e-13);
        assert!((normal_sf(-1.0) - 0.841_344_746_068_542_9).abs() < 1e-13);
    }

    #[test]
    fn kendall_exact_counts_permutations() {
        // n = 4 without ties: 24 permutations; P(discordant <= 1) two-sided = 2 * 4 / 24.
        assert!((kendall_exact_p(4, 1) - 2.0 / 6.0).abs() < 1e-12);
    }
}
