//! The losses, written out where candle's built-ins are unstable or missing.

use candle_core::{Tensor, D};

use crate::error::Result;

/// Binary cross-entropy with logits in its stable form,
/// `max(x, 0) - x t + log(1 + exp(-|x|))`, averaged over every element.
pub fn bce_with_logits(logits: &Tensor, targets: &Tensor) -> Result<Tensor> {
    let relu = logits.relu()?;
    let softplus = (logits.abs()?.neg()?.exp()? + 1.0)?.log()?;
    let per = ((relu - (logits * targets)?)? + softplus)?;
    Ok(per.mean_all()?)
}

/// Mean absolute error over every element.
pub fn l1(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    Ok((a - b)?.abs()?.mean_all()?)
}

/// Quaternion distance `1 - |<q, q*>|` of the normalised prediction (q and -q are the
/// same rotation), averaged over the batch. `pred`, `target`: (B, 4).
pub fn quaternion_distance(pred: &Tensor, target: &Tensor) -> Result<Tensor> {
    let q = normalize_rows(pred)?;
    let dot = (q * target)?.sum(D::Minus1)?.abs()?;
    Ok((1.0 - dot)?.mean_all()?)
}

/// Rows scaled to unit length (a floor keeps a zero row finite).
pub fn normalize_rows(x: &Tensor) -> Result<Tensor> {
    let norm = x.sqr()?.sum_keepdim(D::Minus1)?.sqrt()?.clamp(1e-8, f64::MAX)?;
    Ok(x.broadcast_div(&norm)?)
}

/// Cross-entropy of `logits` (B, K) against class indices, averaged; `mask` (B, K) with 0
/// for real classes and a large negative number for padding is added first.
pub fn cross_entropy(logits: &Tensor, targets: &[u32], mask: Option<&Tensor>) -> Result<Tensor> {
    let logits = match mask {
        Some(m) => logits.broadcast_add(m)?,
        None => logits.clone(),
    };
    let t = Tensor::from_vec(targets.to_vec(), targets.len(), logits.device())?;
    Ok(candle_nn::loss::cross_entropy(&logits, &t)?)
}

/// Mean pairwise L1 distance `|a_i - a_j|` (averaged over features) over the pairs
/// `i != j` with `same[i][j]`; zero when there are none. `a`: (B, D).
pub fn pairwise_l1(a: &Tensor, same: &[Vec<bool>]) -> Result<Tensor> {
    let (b, _) = a.dims2()?;
    let mut mask = vec![0f32; b * b];
    let mut count = 0usize;
    for i in 0..b {
        for j in 0..b {
            if i != j && same[i][j] {
                mask[i * b + j] = 1.0;
                count += 1;
            }
        }
    }
    if count == 0 {
        return Ok(Tensor::zeros((), a.dtype(), a.device())?);
    }
    let diff = a
        .unsqueeze(1)?
        .broadcast_sub(&a.unsqueeze(0)?)?
        .abs()?
        .mean(D::Minus1)?;
    let m = Tensor::from_vec(mask, (b, b), a.device())?;
    Ok(((diff * m)?.sum_all()? / count as f64)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn t(v: &[f32], shape: (usize, usize)) -> Tensor {
        Tensor::from_vec(v.to_vec(), shape, &Device::Cpu).unwrap()
    }
    fn scalar(x: &Tensor) -> f32 {
        x.to_scalar::<f32>().unwrap()
    }

    #[test]
    fn bce_matches_the_formula_and_stays_finite_for_large_logits() {
        let x = t(&[0.0, 2.0, -3.0, 200.0], (1, 4));
        let y = t(&[1.0, 0.0, 1.0, 0.0], (1, 4));
        let expected = [
            (2f64).ln(),
            2.0 + (1.0 + (-2f64).exp()).ln(),
            3.0 + (1.0 + (-3f64).exp()).ln(),
            200.0,
        ];
        let mean = expected.iter().sum::<f64>() / 4.0;
        let got = scalar(&bce_with_logits(&x, &y).unwrap());
        assert!((f64::from(got) - mean).abs() < 1e-4, "{got} vs {mean}");
    }

    #[test]
    fn quaternion_distance_is_sign_invariant_and_zero_on_match() {
        let q = t(&[0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, -1.0], (2, 4));
        let target = t(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], (2, 4));
        assert!(scalar(&quaternion_distance(&q, &target).unwrap()).abs() < 1e-6);
        let q = t(&[1.0, 0.0, 0.0, 0.0], (1, 4));
        let target = t(&[0.0, 0.0, 0.0, 1.0], (1, 4));
        assert!((scalar(&quaternion_distance(&q, &target).unwrap()) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn masked_cross_entropy_ignores_padding_and_pairwise_l1_counts_pairs() {
        let logits = t(&[1.0, 1.0, 50.0], (1, 3));
        let mask = t(&[0.0, 0.0, -1e4], (1, 3));
        let ce = scalar(&cross_entropy(&logits, &[0], Some(&mask)).unwrap());
        assert!((ce - 2f32.ln()).abs() < 1e-5);
        let a = t(&[0.0, 0.0, 1.0, 3.0, 10.0, 10.0], (3, 2));
        let same = vec![
            vec![true, true, false],
            vec![true, true, false],
            vec![false, false, true],
        ];
        // Pairs (0,1) and (1,0): mean |(0,0) - (1,3)| = 2.
        assert!((scalar(&pairwise_l1(&a, &same).unwrap()) - 2.0).abs() < 1e-6);
        let none = vec![vec![false; 3]; 3];
        assert_eq!(scalar(&pairwise_l1(&a, &none).unwrap()), 0.0);
    }
}
