//! Layers with a backward pass. candle-nn's `LayerNorm` and `softmax_last_dim` run fused
//! kernels applied with `apply_op*_no_bwd`: gradients stop there silently, so a model
//! trained through them never updates what lies below. These are built from ops that
//! differentiate.

use candle_core::{Tensor, D};
use candle_nn::VarBuilder;

/// LayerNorm over the last dimension (`weight`, `bias` as upstream names them).
#[derive(Clone, Debug)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Tensor,
    eps: f32,
}

impl LayerNorm {
    /// From `vb` (`weight` and `bias`); a fresh `VarMap` starts them at one and zero.
    pub fn new(size: usize, eps: f64, vb: VarBuilder) -> candle_core::Result<LayerNorm> {
        Ok(LayerNorm {
            weight: vb.get_with_hints(size, "weight", candle_nn::Init::Const(1.0))?,
            bias: vb.get_with_hints(size, "bias", candle_nn::Init::Const(0.0))?,
            eps: eps as f32,
        })
    }

    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        candle_nn::ops::layer_norm_slow(x, &self.weight, &self.bias, self.eps)
    }
}

/// Softmax over the last dimension, differentiable (candle-nn's `softmax`, not the fused
/// `softmax_last_dim`).
pub fn softmax_last(x: &Tensor) -> candle_core::Result<Tensor> {
    candle_nn::ops::softmax(x, D::Minus1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};

    #[test]
    fn gradients_pass_the_layer_norm_and_the_softmax() {
        let dev = Device::Cpu;
        let varmap = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let norm = LayerNorm::new(4, 1e-5, vb.pp("ln")).unwrap();
        let x = Var::from_tensor(&Tensor::new(&[[1f32, 2., 4., 8.]], &dev).unwrap()).unwrap();
        let y = softmax_last(&norm.forward(x.as_tensor()).unwrap()).unwrap();
        let loss = (y.get(0).unwrap().get(3).unwrap() * 1.0).unwrap();
        let grads = loss.backward().unwrap();
        let gx = grads.get(x.as_tensor()).expect("x has a gradient");
        assert!(gx.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() > 0.0);
        let gw = varmap.data().lock().unwrap()["ln.weight"].clone();
        assert!(grads.get(gw.as_tensor()).is_some());
    }
}
