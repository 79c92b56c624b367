//! The Qwen3-VL vision tower: a linear patch embedding (the temporal 3-D convolution, whose
//! stride equals its kernel), bilinearly interpolated learned position embeddings, 2-D rotary
//! attention within each temporal frame, a 2x2 patch merger, and DeepStack mergers that hand
//! intermediate features to the first text layers.

use candle_core::{DType, Device, Module, Tensor, D};
use candle_nn::{
    embedding, layer_norm, linear, Activation, Embedding, LayerNorm, LayerNormConfig, Linear, VarBuilder,
};

use super::config::VisionConfig;

type CResult<T> = candle_core::Result<T>;

fn ln(dim: usize, vb: VarBuilder) -> CResult<LayerNorm> {
    layer_norm(
        dim,
        LayerNormConfig {
            eps: 1e-6,
            ..Default::default()
        },
        vb,
    )
}

fn rotate_half(x: &Tensor) -> CResult<Tensor> {
    let d = x.dim(D::Minus1)?;
    let a = x.narrow(D::Minus1, 0, d / 2)?;
    let b = x.narrow(D::Minus1, d / 2, d - d / 2)?;
    Tensor::cat(&[&b.neg()?, &a], D::Minus1)
}

struct Attention {
    qkv: Linear,
    proj: Linear,
    heads: usize,
}

impl Attention {
    /// `x` (N, dim); `cos`/`sin` (N, head_dim); attention within each `[start, end)` of `frames`.
    fn forward(&self, x: &Tensor, frames: &[(usize, usize)], cos: &Tensor, sin: &Tensor) -> CResult<Tensor> {
        let (n, dim) = x.dims2()?;
        let hd = dim / self.heads;
        let qkv = self.qkv.forward(x)?.reshape((n, 3, self.heads, hd))?;
        let (cos, sin) = (cos.unsqueeze(1)?, sin.unsqueeze(1)?);
        let rot =
            |t: Tensor| -> CResult<Tensor> { t.broadcast_mul(&cos)? + rotate_half(&t)?.broadcast_mul(&sin)? };
        let q = rot(qkv.narrow(1, 0, 1)?.squeeze(1)?)?;
        let k = rot(qkv.narrow(1, 1, 1)?.squeeze(1)?)?;
        let v = qkv.narrow(1, 2, 1)?.squeeze(1)?;
        let mut outs = Vec::with_capacity(frames.len());
        for &(start, end) in frames {
            let take = |t: &Tensor| t.narrow(0, start, end - start)?.transpose(0, 1)?.contiguous();
            let (q, k, v) = (take(&q)?, take(&k)?, take(&v)?);
            let w = (q.matmul(&k.t()?)? / (hd as f64).sqrt())?;
            let o = candle_nn::ops::softmax_last_dim(&w)?.matmul(&v)?;
            outs.push(o.transpose(0, 1)?.reshape((end - start, dim))?);
        }
        self.proj.forward(&Tensor::cat(&outs, 0)?)
    }
}

struct Block {
    norm1: LayerNorm,
    norm2: LayerNorm,
    attn: Attention,
    fc1: Linear,
    fc2: Linear,
    act: Activation,
}

impl Block {
    fn new(cfg: &VisionConfig, vb: VarBuilder) -> CResult<Block> {
        let d = cfg.hidden_size;
        Ok(Block {
            norm1: ln(d, vb.pp("norm1"))?,
            norm2: ln(d, vb.pp("norm2"))?,
            attn: Attention {
                qkv: linear(d, 3 * d, vb.pp("attn.qkv"))?,
                proj: linear(d, d, vb.pp("attn.proj"))?,
                heads: cfg.num_heads,
            },
            fc1: linear(d, cfg.intermediate_size, vb.pp("mlp.linear_fc1"))?,
            fc2: linear(cfg.intermediate_size, d, vb.pp("mlp.linear_fc2"))?,
            act: cfg.hidden_act,
        })
    }

    fn forward(&self, x: &Tensor, frames: &[(usize, usize)], cos: &Tensor, sin: &Tensor) -> CResult<Tensor> {
        let x = (x + self.attn.forward(&self.norm1.forward(x)?, frames, cos, sin)?)?;
        let h = self
            .fc2
            .forward(&self.fc1.forward(&self.norm2.forward(&x)?)?.apply(&self.act)?)?;
        x + h
    }
}

/// Groups of merge x merge patches into one token of the text width.
struct Merger {
    norm: LayerNorm,
    postshuffle_norm: bool,
    unit: usize,
    fc1: Linear,
    fc2: Linear,
}

impl Merger {
    fn new(cfg: &VisionConfig, postshuffle_norm: bool, vb: VarBuilder) -> CResult<Merger> {
        let unit = cfg.spatial_merge_size * cfg.spatial_merge_size;
        let merged = cfg.hidden_size * unit;
        Ok(Merger {
            norm: ln(
                if postshuffle_norm { merged } else { cfg.hidden_size },
                vb.pp("norm"),
            )?,
            postshuffle_norm,
            unit,
            fc1: linear(merged, merged, vb.pp("linear_fc1"))?,
            fc2: linear(merged, cfg.out_hidden_size, vb.pp("linear_fc2"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> CResult<Tensor> {
        let (n, d) = x.dims2()?;
        let groups = n / self.unit;
        let x = if self.postshuffle_norm {
            self.norm.forward(&x.reshape((groups, d * self.unit))?)?
        } else {
            self.norm.forward(x)?.reshape((groups, d * self.unit))?
        };
        self.fc2.forward(&self.fc1.forward(&x)?.gelu_erf()?)
    }
}

pub struct VisionModel {
    patch_weight: Tensor,
    patch_bias: Tensor,
    pos_embed: Embedding,
    blocks: Vec<Block>,
    merger: Merger,
    deepstack: Vec<(usize, Merger)>,
    cfg: VisionConfig,
    grid_side: usize,
}

impl VisionModel {
    pub fn new(cfg: &VisionConfig, vb: VarBuilder) -> CResult<VisionModel> {
        let (c, tp, p, d) = (
            cfg.in_channels,
            cfg.temporal_patch_size,
            cfg.patch_size,
            cfg.hidden_size,
        );
        let patch_weight = vb
            .get((d, c, tp, p, p), "patch_embed.proj.weight")?
            .reshape((d, c * tp * p * p))?;
        let patch_bias = vb.get(d, "patch_embed.proj.bias")?;
        let grid_side = (cfg.num_position_embeddings as f64).sqrt().round() as usize;
        if grid_side * grid_side != cfg.num_position_embeddings {
            candle_core::bail!(
                "num_position_embeddings {} is not a perfect square",
                cfg.num_position_embeddings
            );
        }
        let blocks = (0..cfg.depth)
            .map(|i| Block::new(cfg, vb.pp(format!("blocks.{i}"))))
            .collect::<CResult<Vec<_>>>()?;
        let deepstack = cfg
            .deepstack_visual_indexes
            .iter()
            .enumerate()
            .map(|(i, &layer)| {
                Ok((
                    layer,
                    Merger::new(cfg, true, vb.pp(format!("deepstack_merger_list.{i}")))?,
                ))
            })
            .collect::<CResult<Vec<_>>>()?;
        Ok(VisionModel {
            patch_weight,
            patch_bias,
            pos_embed: embedding(cfg.num_position_embeddings, d, vb.pp("pos_embed"))?,
            blocks,
            merger: Merger::new(cfg, false, vb.pp("merger"))?,
            deepstack,
            cfg: cfg.clone(),
            grid_side,
        })
    }

    /// Patch coordinates (row, col) in the merge-block order the processor emits.
    fn coordinates(&self, gh: usize, gw: usize) -> Vec<(usize, usize)> {
        let m = self.cfg.spatial_merge_size;
        let mut out = Vec::with_capacity(gh * gw);
        for bh in 0..gh / m {
            for bw in 0..gw / m {
                for mh in 0..m {
                    for mw in 0..m {
                        out.push((bh * m + mh, bw * m + mw));
                    }
                }
            }
        }
        out
    }

    /// The learned grid of position embeddings, bilinearly interpolated to (gh, gw).
    fn position_embeddings(&self, gh: usize, gw: usize, dev: &Device) -> CResult<Tensor> {
        let side = self.grid_side;
        let lin = |n: usize| -> Vec<f32> {
            if n == 1 {
                vec![0.0]
            } else {
                (0..n)
                    .map(|i| i as f32 * (side - 1) as f32 / (n - 1) as f32)
                    .collect()
            }
        };
        let (hs, ws) = (lin(gh), lin(gw));
        let mut idx = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
        let mut wts = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
        for (r, c) in self.coordinates(gh, gw) {
            let (h, w) = (hs[r], ws[c]);
            let (hf, wf) = (h.floor() as usize, w.floor() as usize);
            let (hc, wc) = (
                (h.ceil() as usize).min(side - 1),
                (w.ceil() as usize).min(side - 1),
            );
            let (dh, dw) = (h - hf as f32, w - wf as f32);
            for (k, (i, wt)) in [
                (hf * side + wf, (1.0 - dh) * (1.0 - dw)),
                (hf * side + wc, (1.0 - dh) * dw),
                (hc * side + wf, dh * (1.0 - dw)),
                (hc * side + wc, dh * dw),
            ]
            .into_iter()
            .enumerate()
            {
                idx[k].push(i as u32);
                wts[k].push(wt);
            }
        }
        let mut total: Option<Tensor> = None;
        for k in 0..4 {
            let n = idx[k].len();
            let e = self
                .pos_embed
                .forward(&Tensor::from_vec(idx[k].clone(), n, dev)?)?;
            let e = e.broadcast_mul(&Tensor::from_vec(wts[k].clone(), (n, 1), dev)?)?;
            total = Some(match total {
                Some(t) => (t + e)?,
                None => e,
            });
        }
        Ok(total.expect("four corners"))
    }

    /// cos and sin (N, head_dim) of the 2-D rotary embedding (rows in one half, columns in the other).
    fn rotary(&self, gh: usize, gw: usize, dev: &Device) -> CResult<(Tensor, Tensor)> {
        let hd = self.cfg.hidden_size / self.cfg.num_heads;
        let dim = hd / 2;
        let inv: Vec<f32> = (0..dim)
            .step_by(2)
            .map(|i| 1.0 / 10000f32.powf(i as f32 / dim as f32))
            .collect();
        let coords = self.coordinates(gh, gw);
        let mut angles = Vec::with_capacity(coords.len() * hd);
        for (r, c) in &coords {
            let half: Vec<f32> = inv
                .iter()
                .map(|f| *r as f32 * f)
                .chain(inv.iter().map(|f| *c as f32 * f))
                .collect();
            angles.extend_from_slice(&half);
            angles.extend_from_slice(&half);
        }
        let a = Tensor::from_vec(angles, (coords.len(), hd), dev)?;
        Ok((a.cos()?, a.sin()?))
    }

    /// Embeds `(grid_t * gh * gw, C * tp * p * p)` patches; returns the merged tokens
    /// `(grid_t * gh * gw / merge^2, out_hidden)` and the DeepStack features, one per index.
    pub fn forward(&self, patches: &Tensor, grid: [usize; 3]) -> CResult<(Tensor, Vec<Tensor>)> {
        let [gt, gh, gw] = grid;
        let dev = patches.device();
        let x = patches
            .to_dtype(DType::F32)?
            .matmul(&self.patch_weight.t()?)?
            .broadcast_add(&self.patch_bias)?;
        let pos = self.position_embeddings(gh, gw, dev)?.repeat((gt, 1))?;
        let mut x = (x + pos)?;
        let (cos, sin) = self.rotary(gh, gw, dev)?;
        let (cos, sin) = (cos.repeat((gt, 1))?, sin.repeat((gt, 1))?);
        let frames: Vec<(usize, usize)> = (0..gt).map(|t| (t * gh * gw, (t + 1) * gh * gw)).collect();
        let mut deep = Vec::new();
        for (i, block) in self.blocks.iter().enumerate() {
            x = block.forward(&x, &frames, &cos, &sin)?;
            for (layer, merger) in &self.deepstack {
                if *layer == i {
                    deep.push(merger.forward(&x)?);
                }
            }
        }
        Ok((self.merger.forward(&x)?, deep))
    }
}
