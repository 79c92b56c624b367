//! The `nrvlm` captioner: a small patch-based frame encoder and a pre-LayerNorm transformer
//! decoder over one sequence `[frames][step][instruction slots][BOS][instruction being written]`
//! with causal attention (padding slots masked as keys).

use candle_core::{DType, Device, Module, Tensor, D};
use candle_nn::{embedding, linear, Embedding, Linear, VarBuilder};

use nrvlm_nn::layers::LayerNorm;

use super::config::Config;

type CResult<T> = candle_core::Result<T>;

/// Side of a frame patch in pixels and features per patch.
pub const PATCH: usize = 4;
pub const PATCH_FEATURES: usize = 32;

struct Block {
    ln1: LayerNorm,
    qkv: Linear,
    proj: Linear,
    ln2: LayerNorm,
    fc1: Linear,
    fc2: Linear,
    heads: usize,
}

impl Block {
    fn new(cfg: &Config, vb: VarBuilder) -> CResult<Block> {
        let d = cfg.hidden_size;
        Ok(Block {
            ln1: LayerNorm::new(d, cfg.layer_norm_eps, vb.pp("ln1"))?,
            qkv: linear(d, 3 * d, vb.pp("qkv"))?,
            proj: linear(d, d, vb.pp("proj"))?,
            ln2: LayerNorm::new(d, cfg.layer_norm_eps, vb.pp("ln2"))?,
            fc1: linear(d, cfg.intermediate_size, vb.pp("fc1"))?,
            fc2: linear(cfg.intermediate_size, d, vb.pp("fc2"))?,
            heads: cfg.num_attention_heads,
        })
    }

    /// `bias`: (B, 1, T, T) additive attention bias.
    fn forward(&self, x: &Tensor, bias: &Tensor) -> CResult<Tensor> {
        let (b, t, d) = x.dims3()?;
        let hd = d / self.heads;
        let h = self.ln1.forward(x)?;
        let qkv = self.qkv.forward(&h)?.reshape((b, t, 3, self.heads, hd))?;
        let q = qkv.narrow(2, 0, 1)?.squeeze(2)?.transpose(1, 2)?.contiguous()?;
        let k = qkv.narrow(2, 1, 1)?.squeeze(2)?.transpose(1, 2)?.contiguous()?;
        let v = qkv.narrow(2, 2, 1)?.squeeze(2)?.transpose(1, 2)?.contiguous()?;
        let scores = (q.matmul(&k.t()?)? * (1.0 / (hd as f64).sqrt()))?.broadcast_add(bias)?;
        let attn = candle_nn::ops::softmax(&scores, D::Minus1)?.matmul(&v)?;
        let attn = attn.transpose(1, 2)?.reshape((b, t, d))?;
        let x = (x + self.proj.forward(&attn)?)?;
        let h = self
            .fc2
            .forward(&self.fc1.forward(&self.ln2.forward(&x)?)?.gelu()?)?;
        x + h
    }
}

pub struct Captioner {
    patch: Linear,
    frame_proj: Linear,
    frame_pos: Embedding,
    step_emb: Embedding,
    length_emb: Embedding,
    tok_emb: Embedding,
    pos_emb: Embedding,
    blocks: Vec<Block>,
    ln_f: LayerNorm,
    lm_head: Linear,
    cfg: Config,
}

/// One batch, already on the device.
pub struct Batch {
    /// (B, N, C, S, S) u8 thumbnails.
    pub pixels: Tensor,
    /// (B,) u32 step index and steps length.
    pub step: Tensor,
    pub length: Tensor,
    /// (B, L_instr) u32 and its (B, L_instr) f32 validity.
    pub instruction: Tensor,
    pub instruction_mask: Tensor,
    /// (B, L) u32: BOS then the instruction written so far, and its (B, L) f32 validity.
    pub tokens: Tensor,
    pub tokens_mask: Tensor,
}

impl Captioner {
    pub fn new(cfg: &Config, vb: VarBuilder) -> CResult<Captioner> {
        let d = cfg.hidden_size;
        let patches = (cfg.frame_size / PATCH) * (cfg.frame_size / PATCH);
        let blocks = (0..cfg.num_hidden_layers)
            .map(|i| Block::new(cfg, vb.pp(format!("blocks.{i}"))))
            .collect::<CResult<Vec<_>>>()?;
        Ok(Captioner {
            patch: linear(
                cfg.channels() * PATCH * PATCH,
                PATCH_FEATURES,
                vb.pp("frame_encoder.patch"),
            )?,
            frame_proj: linear(PATCH_FEATURES * patches, d, vb.pp("frame_encoder.proj"))?,
            frame_pos: embedding(cfg.frames_per_query(), d, vb.pp("frame_pos_emb"))?,
            step_emb: embedding(cfg.max_steps, d, vb.pp("step_emb"))?,
            length_emb: embedding(cfg.max_steps, d, vb.pp("length_emb"))?,
            tok_emb: embedding(cfg.vocab_size, d, vb.pp("tok_emb"))?,
            pos_emb: embedding(cfg.max_len(), d, vb.pp("pos_emb"))?,
            blocks,
            ln_f: LayerNorm::new(d, cfg.layer_norm_eps, vb.pp("ln_f"))?,
            lm_head: linear(d, cfg.vocab_size, vb.pp("lm_head"))?,
            cfg: cfg.clone(),
        })
    }

    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Frame tokens (B, N, d): each frame cut into PATCH x PATCH patches, a shared linear map
    /// with ReLU per patch (a stride-PATCH convolution written as matmuls, which candle
    /// differentiates much faster on CPU than conv2d), then one linear map of all patches.
    fn encode_frames(&self, pixels: &Tensor) -> CResult<Tensor> {
        let (b, n, c, s, _) = pixels.dims5()?;
        let g = s / PATCH;
        let x = pixels.to_dtype(DType::F32)?;
        let x = ((x / 255.0)? - 0.5)?;
        let x = x
            .reshape((b * n, c, g, PATCH, g, PATCH))?
            .permute((0, 2, 4, 1, 3, 5))?
            .reshape((b * n, g * g, c * PATCH * PATCH))?;
        let x = self.patch.forward(&x)?.relu()?;
        let x = self.frame_proj.forward(&x.flatten_from(1)?)?;
        let x = x.reshape((b, n, ()))?;
        x.broadcast_add(&self.frame_pos.embeddings().unsqueeze(0)?)
    }

    /// Logits (B, L, vocab) for every position of `tokens`.
    pub fn forward(&self, batch: &Batch) -> CResult<Tensor> {
        let dev = batch.tokens.device();
        let frames = self.encode_frames(&batch.pixels)?;
        let (b, n, _) = frames.dims3()?;
        let step =
            (self.step_emb.forward(&batch.step)? + self.length_emb.forward(&batch.length)?)?.unsqueeze(1)?;
        let instr = self.tok_emb.forward(&batch.instruction)?;
        let toks = self.tok_emb.forward(&batch.tokens)?;
        let x = Tensor::cat(&[&frames, &step, &instr, &toks], 1)?;
        let t = x.dim(1)?;
        let pos = self.pos_emb.embeddings().narrow(0, 0, t)?;
        let mut x = x.broadcast_add(&pos.unsqueeze(0)?)?;
        // Key validity: frames and the step token always, instruction and tokens by mask.
        let ones = Tensor::ones((b, n + 1), DType::F32, dev)?;
        let keys = Tensor::cat(&[&ones, &batch.instruction_mask, &batch.tokens_mask], 1)?;
        let key_bias = ((keys - 1.0)? * 1e9)?.reshape((b, 1, 1, t))?;
        let bias = causal_bias(t, dev)?.broadcast_add(&key_bias)?;
        for block in &self.blocks {
            x = block.forward(&x, &bias)?;
        }
        let prefix = t - batch.tokens.dim(1)?;
        let x = x.narrow(1, prefix, t - prefix)?;
        self.lm_head.forward(&self.ln_f.forward(&x)?)
    }
}

/// (1, 1, T, T): 0 on and below the diagonal, -1e9 above.
fn causal_bias(t: usize, dev: &Device) -> CResult<Tensor> {
    let v: Vec<f32> = (0..t)
        .flat_map(|i| (0..t).map(move |j| if j > i { -1e9 } else { 0.0 }))
        .collect();
    Tensor::from_vec(v, (1, 1, t, t), dev)
}

/// Mean cross-entropy of `logits` (B, L, V) against `targets` (B, L) where `mask` (B, L) is 1.
pub fn masked_cross_entropy(logits: &Tensor, targets: &Tensor, mask: &Tensor) -> CResult<Tensor> {
    let logp = candle_nn::ops::log_softmax(logits, D::Minus1)?;
    let picked = logp
        .gather(&targets.unsqueeze(D::Minus1)?, D::Minus1)?
        .squeeze(D::Minus1)?;
    let total = (picked * mask)?.sum_all()?;
    let count = mask.sum_all()?.clamp(1.0, f64::INFINITY)?;
    total.neg()?.div(&count)
}

#[cfg(test)]
mod gradient_tests {
    use super::*;
    use crate::query::Mode;
    use candle_nn::VarMap;

    #[test]
    fn gradients_pass_layer_norm_and_attention() {
        // With candle-nn's fused LayerNorm and softmax_last_dim no gradient reached the
        // queries and keys, nor anything below a LayerNorm but through the residual.
        let cfg = Config::small(Mode::Video, 20);
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let block = Block::new(&cfg, vb.pp("b")).unwrap();
        nrvlm_nn::init::init_varmap(&varmap, 1).unwrap();
        let d = cfg.hidden_size;
        let x = candle_core::Var::from_tensor(
            &Tensor::arange(0f32, (2 * 5 * d) as f32, &Device::Cpu)
                .unwrap()
                .reshape((2, 5, d))
                .unwrap()
                .affine(0.01, 0.0)
                .unwrap()
                .sin()
                .unwrap(),
        )
        .unwrap();
        let bias = Tensor::zeros((2, 1, 5, 5), DType::F32, &Device::Cpu).unwrap();
        let y = block.forward(x.as_tensor(), &bias).unwrap();
        let loss = y.sqr().unwrap().sum_all().unwrap();
        let grads = loss.backward().unwrap();
        let data = varmap.data().lock().unwrap();
        let qkv = grads.get(data["b.qkv.weight"].as_tensor()).unwrap();
        // The query rows (the first d) get a gradient only through the softmax.
        let q_grad = qkv.narrow(0, 0, d).unwrap().abs().unwrap().sum_all().unwrap();
        assert!(q_grad.to_scalar::<f32>().unwrap() > 0.0);
        assert!(grads.get(data["b.ln1.weight"].as_tensor()).is_some());
    }
}
