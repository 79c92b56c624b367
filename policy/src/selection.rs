//! Instruction Selection: which of the episode's fine-grained instructions applies now.
//! Each instruction feature, plus a learnt key of its position in the episode's list, is
//! scored against a scene query built from the global point feature, the high-level
//! instruction and the agent state; a softmax over the episode's instructions gives the
//! weights, trained with NLL against the true step. The position key is our addition
//! (the list is ordered; near-duplicate steps such as close_box's pushes read alike);
//! the weighted feature passed on mixes the instructions' content only.

use candle_core::Tensor;
use candle_nn::{Module, VarBuilder};
use nrvlm_nn::layers::{linear, Linear};

use crate::error::Result;
use crate::pointnet::Mlp;

pub struct SelectionConfig {
    pub global: usize,
    pub language: usize,
    pub state: usize,
    pub hidden: usize,
}

pub struct InstructionSelection {
    query: Mlp,
    query_out: Linear,
    scale: f64,
}

pub struct Selection {
    /// (B, S) logits, padding already masked.
    pub logits: Tensor,
    /// (B, S) softmax weights.
    pub weights: Tensor,
    /// (B, language): the weighted instruction feature.
    pub weighted: Tensor,
}

/// The (S, language) position keys of an episode's S instructions from a model's (K,
/// language) learnt keys: row j is key min(j, K - 1). An episode with more steps than the
/// model has keys (a novel task can be longer than every training one) gives its later
/// steps the last key, as NaturalVLM's own selection does, instead of failing.
pub fn position_keys_of(keys: &Tensor, steps: usize) -> Result<Tensor> {
    let k = keys.dim(0)?;
    if steps <= k {
        return Ok(keys.narrow(0, 0, steps)?);
    }
    let rows: Vec<u32> = (0..steps).map(|j| j.min(k.saturating_sub(1)) as u32).collect();
    Ok(keys.index_select(&Tensor::from_vec(rows, steps, keys.device())?, 0)?)
}

impl InstructionSelection {
    pub fn new(cfg: &SelectionConfig, vb: VarBuilder) -> Result<Self> {
        let input = cfg.global + cfg.language + cfg.state;
        Ok(InstructionSelection {
            query: Mlp::new(input, &[cfg.hidden], vb.pp("query"))?,
            query_out: linear(cfg.hidden, cfg.language, vb.pp("query_out"))?,
            scale: 1.0 / (cfg.language as f64).sqrt(),
        })
    }

    /// `instructions`: (B, S, language) projected features, `positions`: (B, S,
    /// language) position keys, `pad`: (B, S) with 0 for real instructions and -1e4 for
    /// padding.
    pub fn forward(
        &self,
        global: &Tensor,
        goal: &Tensor,
        state: &Tensor,
        instructions: &Tensor,
        positions: &Tensor,
        pad: &Tensor,
    ) -> Result<Selection> {
        let q = self
            .query_out
            .forward(&self.query.forward(&Tensor::cat(&[global, goal, state], 1)?)?)?;
        let keys = (instructions + positions)?;
        let logits = (keys.matmul(&q.unsqueeze(2)?)?.squeeze(2)? * self.scale)?;
        let logits = (logits + pad)?;
        // candle-nn's fused softmax_last_dim has no backward; this one does.
        let weights = candle_nn::ops::softmax(&logits, candle_core::D::Minus1)?;
        let weighted = weights.unsqueeze(1)?.matmul(instructions)?.squeeze(1)?;
        Ok(Selection {
            logits,
            weights,
            weighted,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn padding_gets_no_weight_and_the_weighted_feature_mixes_real_rows() {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let cfg = SelectionConfig {
            global: 6,
            language: 4,
            state: 2,
            hidden: 8,
        };
        let net = InstructionSelection::new(&cfg, vb).unwrap();
        let dev = Device::Cpu;
        let global = Tensor::ones((2, 6), DType::F32, &dev).unwrap();
        let goal = Tensor::ones((2, 4), DType::F32, &dev).unwrap();
        let state = Tensor::ones((2, 2), DType::F32, &dev).unwrap();
        let ins = Tensor::arange(0f32, 24.0, &dev)
            .unwrap()
            .reshape((2, 3, 4))
            .unwrap()
            .affine(0.1, 0.0)
            .unwrap();
        // Sample 1 has two instructions; its third slot is padding.
        let pad = Tensor::from_vec(vec![0f32, 0.0, 0.0, 0.0, 0.0, -1e4], (2, 3), &dev).unwrap();
        let positions = Tensor::zeros((2, 3, 4), DType::F32, &dev).unwrap();
        let sel = net
            .forward(&global, &goal, &state, &ins, &positions, &pad)
            .unwrap();
        let w = sel.weights.to_vec2::<f32>().unwrap();
        assert!(w[1][2] < 1e-6);
        for row in &w {
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        }
        assert_eq!(sel.weighted.dims(), &[2, 4]);
        // The weighted feature of sample 1 lies between its two real rows.
        let x = sel.weighted.to_vec2::<f32>().unwrap()[1][0];
        assert!((1.2 - 1e-4..=1.6 + 1e-4).contains(&x), "{x}");
    }

    #[test]
    fn steps_past_the_last_position_key_share_it() {
        let dev = Device::Cpu;
        // Three keys of width 2: row j holds (j, j).
        let keys = Tensor::from_vec(vec![0f32, 0.0, 1.0, 1.0, 2.0, 2.0], (3, 2), &dev).unwrap();
        let rows = |steps: usize| {
            position_keys_of(&keys, steps)
                .unwrap()
                .to_vec2::<f32>()
                .unwrap()
                .iter()
                .map(|r| r[0] as usize)
                .collect::<Vec<_>>()
        };
        assert_eq!(rows(2), vec![0, 1]);
        assert_eq!(rows(3), vec![0, 1, 2]);
        assert_eq!(rows(5), vec![0, 1, 2, 2, 2]);
    }
}
