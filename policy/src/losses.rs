//! The losses, written out where candle's built-ins are unstable or missing.

use candle_core::{Tensor, D};

use crate::error::Result;

/// Cross-entropy of each row's softmax against a target distribution over the same
/// entries (`targets` rows are normalised here), averaged over rows: the affordance as a
/// spatial softmax over the cloud's points, as PerAct's translation over voxels.
pub fn soft_cross_entropy(logits: &Tensor, targets: &Tensor) -> Result<Tensor> {
    let sums = targets.sum_keepdim(D::Minus1)?.clamp(1e-12, f64::MAX)?;
    let t = targets.broadcast_div(&sums)?;
    let log_p = candle_nn::ops::log_softmax(logits, D::Minus1)?;
    Ok((t * log_p)?.sum(D::Minus1)?.neg()?.mean_all()?)
}

/// Mean absolute error over every element.
pub fn l1(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    Ok((a - b)?.abs()?.mean_all()?)
}

/// The mean over the three Euler axes of the bins' cross-entropy. `logits`: (B, 3, K),
/// `targets`: per sample the three bins.
pub fn rotation_cross_entropy(logits: &Tensor, targets: &[[u32; 3]]) -> Result<Tensor> {
    let (b, axes, k) = logits.dims3()?;
    let flat: Vec<u32> = targets.iter().flatten().copied().collect();
    cross_entropy(&logits.reshape((b * axes, k))?, &flat, None)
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
    fn soft_cross_entropy_normalises_targets_and_is_least_on_the_target() {
        let logits = t(&[0.0, 0.0, 0.0, 0.0], (1, 4));
        let targets = t(&[2.0, 2.0, 0.0, 0.0], (1, 4));
        // Uniform prediction: -sum 0.5 ln(1/4) * 2 = ln 4.
        let ce = scalar(&soft_cross_entropy(&logits, &targets).unwrap());
        assert!((ce - 4f32.ln()).abs() < 1e-5, "{ce}");
        let peaked = t(&[20.0, 20.0, -20.0, -20.0], (1, 4));
        let low = scalar(&soft_cross_entropy(&peaked, &targets).unwrap());
        assert!((low - 2f32.ln()).abs() < 1e-4, "{low}");
    }

    #[test]
    fn rotation_cross_entropy_averages_the_axes() {
        // Axis 0 certain and right, axes 1 and 2 uniform over 2 bins: mean = 2/3 ln 2.
        let logits = Tensor::from_vec(vec![0f32, 60.0, 0.0, 0.0, 1.0, 1.0], (1, 3, 2), &Device::Cpu).unwrap();
        let ce = scalar(&rotation_cross_entropy(&logits, &[[1, 0, 1]]).unwrap());
        assert!((ce - 2.0 / 3.0 * 2f32.ln()).abs() < 1e-5, "{ce}");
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
