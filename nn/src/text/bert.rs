//! A BERT encoder whose every op has a backward pass.
//!
//! candle-transformers' `BertEncoder` normalises with candle-nn's fused `layer_norm`,
//! which is applied with `apply_op3_no_bwd`: no gradient passes it, so a soft prompt
//! below it would never learn. This is the same network (post-LN layers, exact-erf GELU,
//! the upstream tensor names `encoder.layer.N.*`) built from differentiable ops.

use candle_core::{Tensor, D};
use candle_nn::{Linear, Module, VarBuilder};
use candle_transformers::models::bert::Config as BertConfig;

use crate::error::{NnError, Result};
use crate::layers::LayerNorm;

fn dense(input: usize, output: usize, vb: VarBuilder) -> Result<Linear> {
    Ok(Linear::new(
        vb.get((output, input), "weight")?,
        Some(vb.get(output, "bias")?),
    ))
}

struct Layer {
    query: Linear,
    key: Linear,
    value: Linear,
    attention_out: Linear,
    attention_norm: LayerNorm,
    intermediate: Linear,
    output: Linear,
    output_norm: LayerNorm,
    heads: usize,
}

impl Layer {
    fn new(cfg: &BertConfig, vb: VarBuilder) -> Result<Layer> {
        let (h, i) = (cfg.hidden_size, cfg.intermediate_size);
        let att = vb.pp("attention");
        Ok(Layer {
            query: dense(h, h, att.pp("self").pp("query"))?,
            key: dense(h, h, att.pp("self").pp("key"))?,
            value: dense(h, h, att.pp("self").pp("value"))?,
            attention_out: dense(h, h, att.pp("output").pp("dense"))?,
            attention_norm: LayerNorm::new(h, cfg.layer_norm_eps, att.pp("output").pp("LayerNorm"))?,
            intermediate: dense(h, i, vb.pp("intermediate").pp("dense"))?,
            output: dense(i, h, vb.pp("output").pp("dense"))?,
            output_norm: LayerNorm::new(h, cfg.layer_norm_eps, vb.pp("output").pp("LayerNorm"))?,
            heads: cfg.num_attention_heads,
        })
    }

    fn forward(&self, x: &Tensor, mask: &Tensor) -> Result<Tensor> {
        let (b, l, h) = x.dims3()?;
        let dh = h / self.heads;
        let split = |t: Tensor| -> Result<Tensor> {
            Ok(t.reshape((b, l, self.heads, dh))?.transpose(1, 2)?.contiguous()?)
        };
        let q = split(self.query.forward(x)?)?;
        let k = split(self.key.forward(x)?)?;
        let v = split(self.value.forward(x)?)?;
        let scores = (q.matmul(&k.t()?.contiguous()?)? / (dh as f64).sqrt())?.broadcast_add(mask)?;
        let probs = candle_nn::ops::softmax(&scores, D::Minus1)?;
        let context = probs.matmul(&v)?.transpose(1, 2)?.reshape((b, l, h))?;
        let attended = self
            .attention_norm
            .forward(&(self.attention_out.forward(&context)? + x)?)?;
        let inner = self.intermediate.forward(&attended)?.gelu_erf()?;
        Ok(self
            .output_norm
            .forward(&(self.output.forward(&inner)? + attended)?)?)
    }
}

/// `encoder.layer.0..N`.
pub struct Encoder {
    layers: Vec<Layer>,
}

impl Encoder {
    pub fn new(cfg: &BertConfig, vb: VarBuilder) -> Result<Encoder> {
        if cfg.num_attention_heads == 0 || !cfg.hidden_size.is_multiple_of(cfg.num_attention_heads) {
            return Err(NnError::Invalid(format!(
                "text encoder: hidden size {} is not a multiple of {} heads",
                cfg.hidden_size, cfg.num_attention_heads
            )));
        }
        let layers = (0..cfg.num_hidden_layers)
            .map(|i| Layer::new(cfg, vb.pp("layer").pp(i.to_string())))
            .collect::<Result<_>>()?;
        Ok(Encoder { layers })
    }

    /// `hidden` (B, L, H), `mask` the additive (B, 1, 1, L) mask.
    pub fn forward(&self, hidden: &Tensor, mask: &Tensor) -> Result<Tensor> {
        let mut x = hidden.clone();
        for layer in &self.layers {
            x = layer.forward(&x, mask)?;
        }
        Ok(x)
    }
}
