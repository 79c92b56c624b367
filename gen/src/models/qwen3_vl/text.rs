//! The Qwen3-VL text decoder (Qwen3 layers: GQA attention with q/k RMS norms, SwiGLU MLP) with
//! multimodal RoPE: each token has a (t, h, w) position and each rotary frequency reads one of the
//! three, interleaved as Qwen3-VL does. Prompts get a causal mask that accounts for the cache
//! offset; the KV cache grows by concatenation up to a cap instead of pre-allocating.

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{embedding, linear_no_bias, rms_norm, Activation, Embedding, Linear, RmsNorm, VarBuilder};

use super::config::Config;

type CResult<T> = candle_core::Result<T>;

/// Keys and values of every layer so far.
pub struct KvCache {
    layers: Vec<Option<(Tensor, Tensor)>>,
    len: usize,
    cap: usize,
}

impl KvCache {
    pub fn new(layers: usize, cap: usize) -> KvCache {
        KvCache {
            layers: vec![None; layers],
            len: 0,
            cap,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

struct Attention {
    q_proj: Linear,
    k_proj: Linear,
    v_proj: Linear,
    o_proj: Linear,
    q_norm: RmsNorm,
    k_norm: RmsNorm,
    heads: usize,
    kv_heads: usize,
    head_dim: usize,
}

impl Attention {
    fn forward(
        &self,
        x: &Tensor,
        cos: &Tensor,
        sin: &Tensor,
        mask: Option<&Tensor>,
        cache: &mut Option<(Tensor, Tensor)>,
    ) -> CResult<Tensor> {
        let (b, l, _) = x.dims3()?;
        let shape = |t: Tensor, h: usize| t.reshape((b, l, h, self.head_dim))?.transpose(1, 2);
        let q = shape(self.q_proj.forward(x)?, self.heads)?.apply(&self.q_norm)?;
        let k = shape(self.k_proj.forward(x)?, self.kv_heads)?.apply(&self.k_norm)?;
        let v = shape(self.v_proj.forward(x)?, self.kv_heads)?.contiguous()?;
        let q = candle_nn::rotary_emb::rope(&q.contiguous()?, cos, sin)?;
        let k = candle_nn::rotary_emb::rope(&k.contiguous()?, cos, sin)?;
        let (k, v) = match cache.take() {
            Some((pk, pv)) => (Tensor::cat(&[&pk, &k], 2)?, Tensor::cat(&[&pv, &v], 2)?),
            None => (k, v),
        };
        *cache = Some((k.clone(), v.clone()));
        let groups = self.heads / self.kv_heads;
        let k = candle_transformers::utils::repeat_kv(k, groups)?.contiguous()?;
        let v = candle_transformers::utils::repeat_kv(v, groups)?.contiguous()?;
        let mut w = (q.matmul(&k.t()?)? / (self.head_dim as f64).sqrt())?;
        if let Some(m) = mask {
            w = w.broadcast_add(m)?;
        }
        let o = candle_nn::ops::softmax_last_dim(&w)?.matmul(&v)?;
        self.o_proj.forward(&o.transpose(1, 2)?.reshape((b, l, ()))?)
    }
}

struct Layer {
    attn: Attention,
    gate: Linear,
    up: Linear,
    down: Linear,
    act: Activation,
    input_norm: RmsNorm,
    post_norm: RmsNorm,
}

impl Layer {
    fn new(cfg: &Config, vb: VarBuilder) -> CResult<Layer> {
        let t = &cfg.text_config;
        let (d, hd) = (t.hidden_size, t.head_dim);
        Ok(Layer {
            attn: Attention {
                q_proj: linear_no_bias(d, t.num_attention_heads * hd, vb.pp("self_attn.q_proj"))?,
                k_proj: linear_no_bias(d, t.num_key_value_heads * hd, vb.pp("self_attn.k_proj"))?,
                v_proj: linear_no_bias(d, t.num_key_value_heads * hd, vb.pp("self_attn.v_proj"))?,
                o_proj: linear_no_bias(t.num_attention_heads * hd, d, vb.pp("self_attn.o_proj"))?,
                q_norm: rms_norm(hd, t.rms_norm_eps, vb.pp("self_attn.q_norm"))?,
                k_norm: rms_norm(hd, t.rms_norm_eps, vb.pp("self_attn.k_norm"))?,
                heads: t.num_attention_heads,
                kv_heads: t.num_key_value_heads,
                head_dim: hd,
            },
            gate: linear_no_bias(d, t.intermediate_size, vb.pp("mlp.gate_proj"))?,
            up: linear_no_bias(d, t.intermediate_size, vb.pp("mlp.up_proj"))?,
            down: linear_no_bias(t.intermediate_size, d, vb.pp("mlp.down_proj"))?,
            act: t.hidden_act,
            input_norm: rms_norm(d, t.rms_norm_eps, vb.pp("input_layernorm"))?,
            post_norm: rms_norm(d, t.rms_norm_eps, vb.pp("post_attention_layernorm"))?,
        })
    }

    fn forward(
        &self,
        x: &Tensor,
        cos: &Tensor,
        sin: &Tensor,
        mask: Option<&Tensor>,
        cache: &mut Option<(Tensor, Tensor)>,
    ) -> CResult<Tensor> {
        let x = (x + self
            .attn
            .forward(&self.input_norm.forward(x)?, cos, sin, mask, cache)?)?;
        let h = self.post_norm.forward(&x)?;
        let h = self
            .down
            .forward(&(self.gate.forward(&h)?.apply(&self.act)? * self.up.forward(&h)?)?)?;
        x + h
    }
}

/// Visual features to add after the first layers (DeepStack): the sequence positions of the
/// visual tokens in this chunk and one feature tensor (n_visual, hidden) per layer.
pub struct DeepStack<'a> {
    pub positions: &'a [u32],
    pub features: &'a [Tensor],
}

pub struct TextModel {
    embed_tokens: Embedding,
    layers: Vec<Layer>,
    norm: RmsNorm,
    lm_head: Linear,
    inv_freq: Vec<f32>,
    /// For each rotary frequency: which of (t, h, w) it reads.
    axis_of_freq: Vec<usize>,
}

impl TextModel {
    pub fn new(cfg: &Config, vb: VarBuilder) -> CResult<TextModel> {
        let t = &cfg.text_config;
        let vb_m = vb.pp("model.language_model");
        let embed_tokens = embedding(t.vocab_size, t.hidden_size, vb_m.pp("embed_tokens"))?;
        let layers = (0..t.num_hidden_layers)
            .map(|i| Layer::new(cfg, vb_m.pp(format!("layers.{i}"))))
            .collect::<CResult<Vec<_>>>()?;
        let lm_head = if cfg.tied_embeddings() {
            Linear::new(embed_tokens.embeddings().clone(), None)
        } else {
            linear_no_bias(t.hidden_size, t.vocab_size, vb.pp("lm_head"))?
        };
        let half = t.head_dim / 2;
        let inv_freq = (0..half)
            .map(|i| 1.0 / (t.rope_theta as f32).powf(2.0 * i as f32 / t.head_dim as f32))
            .collect();
        let (section, interleaved) = cfg.mrope();
        let axis_of_freq = (0..half)
            .map(|j| {
                if interleaved {
                    // Qwen3-VL: frequency j reads h if j % 3 == 1, w if j % 3 == 2 (within their
                    // sections), t otherwise.
                    match j % 3 {
                        1 if j < 3 * section[1] => 1,
                        2 if j < 3 * section[2] => 2,
                        _ => 0,
                    }
                } else if j < section[0] {
                    0
                } else if j < section[0] + section[1] {
                    1
                } else {
                    2
                }
            })
            .collect();
        Ok(TextModel {
            embed_tokens,
            layers,
            norm: rms_norm(t.hidden_size, t.rms_norm_eps, vb_m.pp("norm"))?,
            lm_head,
            inv_freq,
            axis_of_freq,
        })
    }

    pub fn embed(&self, ids: &Tensor) -> CResult<Tensor> {
        self.embed_tokens.forward(ids)
    }

    pub fn new_cache(&self, cap: usize) -> KvCache {
        KvCache::new(self.layers.len(), cap)
    }

    /// cos and sin (L, head_dim / 2) from (t, h, w) positions.
    fn rotary(&self, positions: &[[i64; 3]], dev: &Device) -> CResult<(Tensor, Tensor)> {
        let half = self.inv_freq.len();
        let mut a = Vec::with_capacity(positions.len() * half);
        for p in positions {
            for j in 0..half {
                a.push(p[self.axis_of_freq[j]] as f32 * self.inv_freq[j]);
            }
        }
        let a = Tensor::from_vec(a, (positions.len(), half), dev)?;
        Ok((a.cos()?, a.sin()?))
    }

    /// Hidden states (1, L, hidden) of `embeds` (1, L, hidden) at `positions`, appended to `cache`.
    pub fn forward(
        &self,
        embeds: &Tensor,
        positions: &[[i64; 3]],
        cache: &mut KvCache,
        deepstack: Option<&DeepStack>,
    ) -> CResult<Tensor> {
        let (_, l, _) = embeds.dims3()?;
        let dev = embeds.device();
        if positions.len() != l {
            candle_core::bail!("{} positions for {l} tokens", positions.len());
        }
        if cache.len + l > cache.cap {
            candle_core::bail!(
                "the KV cache holds at most {} tokens and this needs {} (prompt plus generated)",
                cache.cap,
                cache.len + l
            );
        }
        let (cos, sin) = self.rotary(positions, dev)?;
        let offset = cache.len;
        let mask = if l > 1 {
            let v: Vec<f32> = (0..l)
                .flat_map(|i| {
                    (0..offset + l).map(move |j| if j > offset + i { f32::NEG_INFINITY } else { 0.0 })
                })
                .collect();
            Some(Tensor::from_vec(v, (1, 1, l, offset + l), dev)?)
        } else {
            None
        };
        let mut x = embeds.clone();
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(&x, &cos, &sin, mask.as_ref(), &mut cache.layers[i])?;
            if let Some(ds) = deepstack {
                if let Some(feat) = ds.features.get(i) {
                    let idx = Tensor::from_vec(ds.positions.to_vec(), ds.positions.len(), dev)?;
                    x = x
                        .squeeze(0)?
                        .index_add(&idx, &feat.to_dtype(x.dtype())?, 0)?
                        .unsqueeze(0)?;
                }
            }
        }
        cache.len += l;
        self.norm.forward(&x)
    }

    /// Logits (1, L, vocab) of hidden states.
    pub fn logits(&self, hidden: &Tensor) -> CResult<Tensor> {
        self.lm_head.forward(hidden)?.to_dtype(DType::F32)
    }

    /// Logits of the last position only, (1, vocab).
    pub fn last_logits(&self, hidden: &Tensor) -> CResult<Tensor> {
        let l = hidden.dim(1)?;
        self.logits(&hidden.narrow(1, l - 1, 1)?)?.squeeze(1)
    }
}
