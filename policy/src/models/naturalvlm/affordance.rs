//! The affordance net: a per-point score of where to act. Input per point: its PointNet++
//! feature and the cloud's context (state, weighted instruction, high-level instruction,
//! and with the prompt module the perception prompt). The first layer is split into a
//! per-point and a per-cloud part (the same as a Linear on the concatenation, without
//! materialising the broadcast context N times).

use candle_core::Tensor;
use candle_nn::{Module, VarBuilder};
use nrvlm_nn::layers::{linear, linear_no_bias, Linear};
use nrvlm_nn::ops::{broadcast_add, relu};

use crate::error::Result;

pub struct AffordanceConfig {
    pub point: usize,
    pub context: usize,
    pub hidden: usize,
}

pub struct AffordanceNet {
    point_in: Linear,
    context_in: Linear,
    mid: Linear,
    out: Linear,
}

pub struct Affordance {
    /// (B, N) logits; the score is their softmax over the cloud (trained as a spatial
    /// softmax against the normalised Gaussian around the contact point).
    pub logits: Tensor,
    /// (B, N, hidden / 2): the features before the score (used by the consistency loss).
    pub features: Tensor,
}

impl AffordanceNet {
    pub fn new(cfg: &AffordanceConfig, vb: VarBuilder) -> Result<Self> {
        Ok(AffordanceNet {
            point_in: linear(cfg.point, cfg.hidden, vb.pp("point_in"))?,
            context_in: linear_no_bias(cfg.context, cfg.hidden, vb.pp("context_in"))?,
            mid: linear(cfg.hidden, cfg.hidden / 2, vb.pp("mid"))?,
            out: linear(cfg.hidden / 2, 1, vb.pp("out"))?,
        })
    }

    /// `points`: (B, N, point), `context`: (B, context).
    pub fn forward(&self, points: &Tensor, context: &Tensor) -> Result<Affordance> {
        let h = relu(&broadcast_add(
            &self.point_in.forward(points)?,
            &self.context_in.forward(context)?.unsqueeze(1)?,
        )?)?;
        let features = relu(&self.mid.forward(&h)?)?;
        let logits = self.out.forward(&features)?.squeeze(2)?;
        Ok(Affordance { logits, features })
    }
}

/// Ground truth: `exp(-d^2 / (2 sigma^2))` of each point's distance to the contact point.
pub fn gaussian_targets(points: &[[f32; 3]], contact: &[f32; 3], sigma: f32) -> Vec<f32> {
    points
        .iter()
        .map(|p| {
            let d2 = (p[0] - contact[0]).powi(2) + (p[1] - contact[1]).powi(2) + (p[2] - contact[2]).powi(2);
            (-d2 / (2.0 * sigma * sigma)).exp()
        })
        .collect()
}

/// The index of the highest score (the contact point chosen at inference).
pub fn best_point(logits: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in logits.iter().enumerate() {
        if v > logits[best] {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn scores_every_point_and_targets_peak_at_the_contact() {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let net = AffordanceNet::new(
            &AffordanceConfig {
                point: 5,
                context: 3,
                hidden: 8,
            },
            vb,
        )
        .unwrap();
        let points = Tensor::ones((2, 7, 5), DType::F32, &Device::Cpu).unwrap();
        let ctx = Tensor::ones((2, 3), DType::F32, &Device::Cpu).unwrap();
        let out = net.forward(&points, &ctx).unwrap();
        assert_eq!(out.logits.dims(), &[2, 7]);
        assert_eq!(out.features.dims(), &[2, 7, 4]);
        let t = gaussian_targets(
            &[[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [1.0, 0.0, 0.0]],
            &[0.0, 0.0, 0.0],
            0.05,
        );
        assert!((t[0] - 1.0).abs() < 1e-6);
        assert!((t[1] - (-0.5f32).exp()).abs() < 1e-5);
        assert!(t[2] < 1e-6);
        assert_eq!(best_point(&[0.1, 3.0, -2.0, 3.0]), 1);
    }
}
