//! Layers with a backward pass. candle-nn's `LayerNorm` and `softmax_last_dim` run fused
//! kernels applied with `apply_op*_no_bwd`: gradients stop there silently, so a model
//! trained through them never updates what lies below. These are built from ops that
//! differentiate.
//!
//! Mixed precision (`--dtype bf16|f16`): the weights stay f32 (the master copy AdamW
//! updates) and every layer here computes in its *input's* dtype, casting its weights
//! on the way (the cast differentiates, so gradients reach the f32 weights). A model
//! casts its float inputs once at its boundary and its outputs back to f32 for the
//! losses; an f32 input takes candle-nn's own path, byte for byte (except [`Conv2d`] on
//! the CPU, which convolves by a matmul for a faster backward pass).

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
    /// candle-nn's Linear (a 2-d matmul for a contiguous input, then the bias), in the
    /// input's dtype, the bias added by [`crate::ops::broadcast_add`], whose backward
    /// sums the bias's gradient in one pass.
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let dtype = x.dtype();
        let weight = if dtype == self.0.weight().dtype() {
            self.0.weight().clone()
        } else {
            self.0.weight().to_dtype(dtype)?
        };
        let y = match *x.dims() {
            [b1, b2, m, k] if x.is_contiguous() => x
                .reshape((b1 * b2 * m, k))?
                .matmul(&weight.t()?)?
                .reshape((b1, b2, m, ()))?,
            [b1, b2, _, _] => x.matmul(&weight.broadcast_left((b1, b2))?.t()?)?,
            [b, m, k] if x.is_contiguous() => {
                x.reshape((b * m, k))?.matmul(&weight.t()?)?.reshape((b, m, ()))?
            }
            [b, _, _] => x.matmul(&weight.broadcast_left(b)?.t()?)?,
            _ => x.matmul(&weight.t()?)?,
        };
        match self.0.bias() {
            None => Ok(y),
            Some(bias) if bias.dtype() == dtype => crate::ops::broadcast_add(&y, bias),
            Some(bias) => crate::ops::broadcast_add(&y, &bias.to_dtype(dtype)?),
        }
    }
}

/// candle-nn's `Conv2d` (same variables, names and initialisation), computing in the
/// input's dtype. On the CPU it convolves as an im2col gather and one matmul
/// ([`conv2d_gemm`]): candle's CPU conv2d differentiates its input through
/// `conv_transpose2d`, which runs as naive loops (I-BC's backward pass took 5.7 times its
/// forward), while this one's backward pass is two matmuls and an index-add.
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
        let weight = self.0.weight().to_dtype(dtype)?;
        let bias = self.0.bias().map(|b| b.to_dtype(dtype)).transpose()?;
        if x.device().is_cpu() && self.0.config().groups == 1 {
            return conv2d_gemm(x, &weight, bias.as_ref(), self.0.config());
        }
        candle_nn::Conv2d::new(weight, bias, *self.0.config()).forward(x)
    }
}

/// A 2-d convolution of `x` (N, C, H, W) with `weight` (O, C, kh, kw) as candle's
/// `conv2d` computes it (padding, stride, dilation; one group), built from ops whose
/// backward passes are fast on the CPU: the padded input channels-last, every output
/// pixel's receptive field gathered by one `index_select` (its backward an index-add),
/// then one matmul with the weights laid out as (kh * kw * C, O).
pub fn conv2d_gemm(
    x: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    cfg: &candle_nn::Conv2dConfig,
) -> candle_core::Result<Tensor> {
    let (n, c, h, w) = x.dims4()?;
    let (o, wc, kh, kw) = weight.dims4()?;
    if wc != c || cfg.groups != 1 {
        candle_core::bail!(
            "conv2d_gemm: {c} input channels, the weight has {wc} (groups {})",
            cfg.groups
        );
    }
    let (p, s, d) = (cfg.padding, cfg.stride.max(1), cfg.dilation.max(1));
    let (hp, wp) = (h + 2 * p, w + 2 * p);
    let (reach_h, reach_w) = (d * (kh - 1) + 1, d * (kw - 1) + 1);
    if hp < reach_h || wp < reach_w {
        candle_core::bail!("conv2d_gemm: a {kh}x{kw} kernel does not fit a {h}x{w} input padded by {p}");
    }
    let (ho, wo) = ((hp - reach_h) / s + 1, (wp - reach_w) / s + 1);
    let padded = x
        .permute((0, 2, 3, 1))?
        .pad_with_zeros(1, p, p)?
        .pad_with_zeros(2, p, p)?
        .reshape((n, hp * wp, c))?;
    // For each output pixel, its kernel's taps in (ky, kx) order: the rows of `padded`.
    let mut ids = Vec::with_capacity(ho * wo * kh * kw);
    for oy in 0..ho {
        for ox in 0..wo {
            for ky in 0..kh {
                for kx in 0..kw {
                    ids.push(((oy * s + ky * d) * wp + ox * s + kx * d) as u32);
                }
            }
        }
    }
    let ids = Tensor::from_vec(ids, ho * wo * kh * kw, x.device())?;
    let columns = padded
        .index_select(&ids, 1)?
        .reshape((n * ho * wo, kh * kw * c))?;
    let taps = weight.permute((2, 3, 1, 0))?.reshape((kh * kw * c, o))?;
    let y = columns
        .matmul(&taps)?
        .reshape((n, ho, wo, o))?
        .permute((0, 3, 1, 2))?
        .contiguous()?;
    match bias {
        Some(b) => y.broadcast_add(&b.reshape((1, o, 1, 1))?),
        None => Ok(y),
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
            return layer_norm(x, &self.weight, &self.bias, self.eps);
        }
        let x = x.to_dtype(self.weight.dtype())?;
        layer_norm(&x, &self.weight, &self.bias, self.eps)?.to_dtype(dtype)
    }
}

/// candle-nn's `layer_norm_slow` for an input in the weights' dtype, the scale and
/// shift applied by [`crate::ops`] (whose backward sums their gradients in one pass).
fn layer_norm(x: &Tensor, weight: &Tensor, bias: &Tensor, eps: f32) -> candle_core::Result<Tensor> {
    let hidden = x.dim(D::Minus1)?;
    let mean = (x.sum_keepdim(D::Minus1)? / hidden as f64)?;
    let x = x.broadcast_sub(&mean)?;
    let variance = (x.sqr()?.sum_keepdim(D::Minus1)? / hidden as f64)?;
    let normed = x.broadcast_div(&(variance + f64::from(eps))?.sqrt()?)?;
    crate::ops::broadcast_add(&crate::ops::broadcast_mul(&normed, weight)?, bias)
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

    /// Pseudo-random values in -1..1 (no Rng dependency in these tests).
    fn values(n: usize, salt: u32) -> Vec<f32> {
        (0..n as u32)
            .map(|i| {
                let x = (i.wrapping_mul(2654435761) ^ salt.wrapping_mul(40503)).wrapping_mul(2246822519);
                (x >> 8) as f32 / (1u32 << 23) as f32 - 1.0
            })
            .collect()
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    }

    #[test]
    fn gemm_convolution_matches_candles_values_and_gradients() {
        let dev = Device::Cpu;
        // (N, C, H, W, O, kernel, padding, stride, dilation); the dilated case is square:
        // candle 0.11 sizes its conv2d input gradient from the height alone.
        let cases = [
            (2, 4, 16, 16, 3, 5, 2, 2, 1),
            (1, 3, 9, 7, 2, 3, 1, 2, 1),
            (2, 2, 8, 8, 4, 3, 0, 1, 1),
            (1, 2, 11, 11, 3, 3, 2, 3, 2),
            (3, 1, 5, 6, 2, 1, 0, 1, 1),
        ];
        for (i, &(n, c, h, w, o, k, padding, stride, dilation)) in cases.iter().enumerate() {
            let cfg = candle_nn::Conv2dConfig {
                padding,
                stride,
                dilation,
                ..Default::default()
            };
            let x = Var::from_vec(values(n * c * h * w, i as u32), (n, c, h, w), &dev).unwrap();
            let wt = Var::from_vec(values(o * c * k * k, 100 + i as u32), (o, c, k, k), &dev).unwrap();
            let b = Var::from_vec(values(o, 200 + i as u32), o, &dev).unwrap();
            let ours = conv2d_gemm(x.as_tensor(), wt.as_tensor(), Some(b.as_tensor()), &cfg).unwrap();
            let theirs = x
                .as_tensor()
                .conv2d(wt.as_tensor(), padding, stride, dilation, 1)
                .unwrap()
                .broadcast_add(&b.as_tensor().reshape((1, o, 1, 1)).unwrap())
                .unwrap();
            assert_eq!(ours.dims(), theirs.dims(), "case {i}");
            assert!(max_diff(&ours, &theirs) < 1e-4, "case {i}: values");
            // A loss that weights every output differently, so each gradient is checked.
            let weights =
                Tensor::from_vec(values(ours.elem_count(), 300 + i as u32), ours.dims(), &dev).unwrap();
            let g1 = (ours * &weights).unwrap().sum_all().unwrap().backward().unwrap();
            let g2 = (theirs * &weights)
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            for (name, v) in [("input", &x), ("weight", &wt), ("bias", &b)] {
                let (a, e) = (g1.get(v.as_tensor()).unwrap(), g2.get(v.as_tensor()).unwrap());
                assert!(max_diff(a, e) < 1e-3, "case {i}: {name} gradient");
            }
        }
        // The layer takes this path on the CPU, also for a half-precision input.
        let varmap = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let cfg = candle_nn::Conv2dConfig {
            padding: 1,
            stride: 2,
            ..Default::default()
        };
        let layer = conv2d(2, 3, 3, cfg, vb.pp("c")).unwrap();
        let x = Tensor::from_vec(values(2 * 8 * 8, 7), (1, 2, 8, 8), &dev).unwrap();
        let expected = x
            .conv2d(
                &varmap.data().lock().unwrap()["c.weight"].as_tensor().clone(),
                1,
                2,
                1,
                1,
            )
            .unwrap();
        let bias = varmap.data().lock().unwrap()["c.bias"]
            .as_tensor()
            .reshape((1, 3, 1, 1))
            .unwrap();
        let expected = expected.broadcast_add(&bias).unwrap();
        assert!(max_diff(&layer.forward(&x).unwrap(), &expected) < 1e-5);
        let half = layer.forward(&x.to_dtype(DType::BF16).unwrap()).unwrap();
        assert_eq!(half.dtype(), DType::BF16);
        assert!(max_diff(&half.to_dtype(DType::F32).unwrap(), &expected) < 0.05);
    }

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

    /// The same values and gradients, bit for bit, as candle-nn's `layer_norm_slow`.
    #[test]
    fn layer_norm_is_candles_bit_for_bit() {
        use crate::ops::test_support::bits;
        let dev = Device::Cpu;
        let x = Var::from_vec(values(2 * 3 * 8, 1), (2, 3, 8), &dev).unwrap();
        let w = Var::from_vec(values(8, 2), 8, &dev).unwrap();
        let b = Var::from_vec(values(8, 3), 8, &dev).unwrap();
        let probe = Tensor::from_vec(values(2 * 3 * 8, 4), (2, 3, 8), &dev).unwrap();
        let ours = layer_norm(&x, &w, &b, 1e-5).unwrap();
        let theirs = candle_nn::ops::layer_norm_slow(&x, &w, &b, 1e-5).unwrap();
        assert_eq!(bits(&ours), bits(&theirs));
        let g_ours = (ours * &probe).unwrap().sum_all().unwrap().backward().unwrap();
        let g_theirs = (theirs * &probe).unwrap().sum_all().unwrap().backward().unwrap();
        for v in [&x, &w, &b] {
            assert_eq!(bits(g_ours.get(v).unwrap()), bits(g_theirs.get(v).unwrap()));
        }
    }
}
