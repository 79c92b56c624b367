//! Layers with a backward pass. candle-nn's `LayerNorm` and `softmax_last_dim` run fused
//! kernels applied with `apply_op*_no_bwd`: gradients stop there silently, so a model
//! trained through them never updates what lies below. These are built from ops that
//! differentiate.
//!
//! Mixed precision (`--dtype bf16|f16`): the weights stay f32 (the master copy AdamW
//! updates) and every layer here computes in its *input's* dtype, casting its weights
//! on the way (the cast differentiates, so gradients reach the f32 weights). A model
//! casts its float inputs once at its boundary and its outputs back to f32 for the
//! losses; an f32 input takes candle-nn's own path, byte for byte.

use candle_core::{DType, Module, Tensor, D};
use candle_nn::VarBuilder;

/// candle-nn's `Linear` (same variables, names and initialisation), computing in the
/// input's dtype.
#[derive(Clone, Debug)]
pub struct Linear(candle_nn::Linear);

/// `candle_nn::linear` as a [`Linear`].
pub fn linear(input: usize, output: usize, vb: VarBuilder) -> candle_core::Result<Linear> {
    candle_nn::linear(input, output, vb).map(Linear)
}

/// `candle_nn::linear_no_bias` as a [`Linear`].
pub fn linear_no_bias(input: usize, output: usize, vb: VarBuilder) -> candle_core::Result<Linear> {
    candle_nn::linear_no_bias(input, output, vb).map(Linear)
}

impl Linear {
    pub fn weight(&self) -> &Tensor {
        self.0.weight()
    }

    pub fn bias(&self) -> Option<&Tensor> {
        self.0.bias()
    }
}

impl Module for Linear {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let dtype = x.dtype();
        if dtype == self.0.weight().dtype() {
            return self.0.forward(x);
        }
        let bias = self.0.bias().map(|b| b.to_dtype(dtype)).transpose()?;
        candle_nn::Linear::new(self.0.weight().to_dtype(dtype)?, bias).forward(x)
    }
}

/// candle-nn's `Conv2d`, computing in the input's dtype.
#[derive(Clone, Debug)]
pub struct Conv2d(candle_nn::Conv2d);

/// `candle_nn::conv2d` as a [`Conv2d`].
pub fn conv2d(
    input: usize,
    output: usize,
    kernel: usize,
    cfg: candle_nn::Conv2dConfig,
    vb: VarBuilder,
) -> candle_core::Result<Conv2d> {
    candle_nn::conv2d(input, output, kernel, cfg, vb).map(Conv2d)
}

impl Module for Conv2d {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let dtype = x.dtype();
        if dtype == self.0.weight().dtype() {
            return self.0.forward(x);
        }
        if dtype == DType::BF16 && x.device().is_cpu() {
            // candle's CPU conv2d has no bf16 kernel (its matmul widens, conv's does not):
            // convolve in the weights' f32 there, the result back in bf16.
            return self
                .0
                .forward(&x.to_dtype(self.0.weight().dtype())?)?
                .to_dtype(dtype);
        }
        let bias = self.0.bias().map(|b| b.to_dtype(dtype)).transpose()?;
        candle_nn::Conv2d::new(self.0.weight().to_dtype(dtype)?, bias, *self.0.config()).forward(x)
    }
}

/// candle-nn's `Embedding`, its rows given in the dtype asked for (indices carry none).
#[derive(Clone, Debug)]
pub struct Embedding(candle_nn::Embedding);

/// `candle_nn::embedding` as an [`Embedding`].
pub fn embedding(rows: usize, size: usize, vb: VarBuilder) -> candle_core::Result<Embedding> {
    candle_nn::embedding(rows, size, vb).map(Embedding)
}

impl Embedding {
    /// The rows of `ids`, in `dtype`.
    pub fn lookup(&self, ids: &Tensor, dtype: DType) -> candle_core::Result<Tensor> {
        self.0.forward(ids)?.to_dtype(dtype)
    }

    pub fn embeddings(&self) -> &Tensor {
        self.0.embeddings()
    }
}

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

    /// In f32 whatever the input's dtype (half-precision variance loses too much), the
    /// result in the input's dtype.
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let dtype = x.dtype();
        if dtype == self.weight.dtype() {
            return candle_nn::ops::layer_norm_slow(x, &self.weight, &self.bias, self.eps);
        }
        let x = x.to_dtype(self.weight.dtype())?;
        candle_nn::ops::layer_norm_slow(&x, &self.weight, &self.bias, self.eps)?.to_dtype(dtype)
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
    fn half_precision_inputs_compute_in_their_dtype_and_train_the_f32_weights() {
        let dev = Device::Cpu;
        let varmap = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let fc = linear(3, 2, vb.pp("fc")).unwrap();
        let norm = LayerNorm::new(2, 1e-5, vb.pp("ln")).unwrap();
        let emb = embedding(4, 2, vb.pp("emb")).unwrap();
        let x = Tensor::new(&[[1f32, -2., 0.5]], &dev).unwrap();
        let full = fc.forward(&x).unwrap();
        for dtype in [DType::BF16, DType::F16] {
            let half = fc.forward(&x.to_dtype(dtype).unwrap()).unwrap();
            assert_eq!(half.dtype(), dtype);
            let diff = (half.to_dtype(DType::F32).unwrap() - &full).unwrap();
            let err = diff.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(err < 0.05, "{dtype:?} differs from f32 by {err}");
            let conv = conv2d(2, 3, 3, Default::default(), vb.pp(format!("conv{dtype:?}"))).unwrap();
            let image = Tensor::ones((1, 2, 4, 4), DType::F32, &dev).unwrap();
            let y = conv.forward(&image.to_dtype(dtype).unwrap()).unwrap();
            assert_eq!(y.dtype(), dtype);
            let diff = (y.to_dtype(DType::F32).unwrap() - conv.forward(&image).unwrap()).unwrap();
            assert!(diff.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap() < 0.05);
            let ids = Tensor::new(&[1u32, 3], &dev).unwrap();
            assert_eq!(emb.lookup(&ids, dtype).unwrap().dtype(), dtype);
            let y = norm.forward(&half).unwrap();
            assert_eq!(y.dtype(), dtype);
            let loss = y.to_dtype(DType::F32).unwrap().sqr().unwrap().sum_all().unwrap();
            let grads = loss.backward().unwrap();
            let w = varmap.data().lock().unwrap()["fc.weight"].clone();
            let g = grads.get(w.as_tensor()).expect("the f32 weight has a gradient");
            assert_eq!(g.dtype(), DType::F32);
        }
    }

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
