//! PerAct (Shridhar et al., CoRL 2022), reduced to fit a 2-core CPU, and PerAct + F.
//!
//! The fused point cloud is voxelised in the workspace bounds (`grid`^3 voxels of 10
//! channels, as PerAct: mean point position, colour, occupancy, voxel index); stride-equal
//! `patch`^3 blocks of voxels become tokens through one Linear (PerAct's patchifying
//! conv3d: candle 0.11 has no conv3d, and a stride-equal one is a Linear over the
//! flattened patch). A Perceiver: latents cross-attend to the patch, language and state
//! tokens, self-attend, and the patches query them back. Heads: translation as a heatmap
//! over every voxel (each patch's feature scores its own voxels); an offset within the
//! chosen voxel (our addition: at 32^3 over a metre a voxel is ~3 cm, PerAct's 100^3 is
//! 1 cm, and the planner pads every shape by 1 cm); rotation in 5-degree bins per Euler
//! axis, gripper open and collision flag from the max-pooled patch features and the chosen
//! voxel's patch. Language tokens are the frozen MiniLM's last hidden states.
//!
//! The paper's PerAct + F: Instruction Selection over the step instructions' sentence
//! features (as I-BC + F: position keys, the agent state and progress) picks a step, and
//! that instruction's tokens join the goal's.
//!
//! Voxels are laid out patch-major: voxel `t * patch^3 + v` is voxel `v` of patch `t`, so
//! a patch's logits are contiguous and the heatmap needs no 3-D permutation.

use candle_core::{DType, Module, Tensor, D};
use candle_nn::VarBuilder;
use nrvlm_nn::layers::{linear, softmax_last, LayerNorm, Linear};
use serde::{Deserialize, Serialize};

use crate::error::{PolicyError, Result};
use crate::losses::{cross_entropy, l1, rotation_cross_entropy};
use crate::pointnet::{gather_rows, Mlp};
use crate::selection::{InstructionSelection, SelectionConfig};

pub const FORMAT: &str = "nrvlm-peract/1";

/// Channels per voxel: mean point position (normalised), mean colour, occupancy, the
/// voxel's own index (normalised).
pub const VOXEL_CHANNELS: usize = 10;

/// `config.json` of a PerAct run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerActConfig {
    pub format: String,
    /// Voxels per axis (PerAct: 100).
    pub grid: usize,
    /// Voxels per patch side (PerAct: 5); must divide `grid`.
    pub patch: usize,
    /// Token width (PerAct: 512 latent, 64 input).
    pub dim: usize,
    /// Perceiver latents (PerAct: 2,048).
    pub latents: usize,
    /// Latent self-attention layers (PerAct: 6).
    pub layers: usize,
    pub heads: usize,
    /// Width of the sentence encoder's features (MiniLM: 384).
    pub language: usize,
    /// Language tokens kept per text (`[CLS]` words `[SEP]`, cut or padded; PerAct: 77).
    pub tokens: usize,
    pub hidden: usize,
    /// Bins per Euler axis (72: 5 degrees).
    pub rotation_bins: usize,
    pub fine_grained: bool,
    /// The most step instructions an episode may have (+ F's position keys).
    pub max_instructions: usize,
    /// The voxelised box (metres).
    pub bounds_min: [f32; 3],
    pub bounds_max: [f32; 3],
    /// The frame the Euler bins are measured in, `[x, y, z, w]` (fitted to the data).
    pub rotation_frame: [f32; 4],
    /// Points of the fused cloud voxelised per observation, and the height (m) above
    /// which they are kept (the NaturalVLM policy's `min_height`).
    pub points: usize,
    pub min_height: f32,
}

impl Default for PerActConfig {
    fn default() -> Self {
        PerActConfig {
            format: FORMAT.into(),
            grid: 32,
            patch: 4,
            dim: 128,
            latents: 128,
            layers: 2,
            heads: 4,
            language: 384,
            tokens: 16,
            hidden: 128,
            rotation_bins: 72,
            fine_grained: false,
            max_instructions: 16,
            // Every keyframe of the 15 tasks lies in x 0.35..0.77, y -0.47..0.39,
            // z 0.06..0.62 (full dataset, seed 0): a ~1 m box around the table's front.
            bounds_min: [0.05, -0.6, -0.01],
            bounds_max: [1.05, 0.6, 0.99],
            rotation_frame: [0.0, 0.0, 0.0, 1.0],
            points: 8192,
            min_height: 0.005,
        }
    }
}

impl PerActConfig {
    /// Why the configuration cannot build a model, if it cannot.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.patch == 0 || self.grid == 0 || !self.grid.is_multiple_of(self.patch) {
            return Err(format!("patch {} must divide grid {}", self.patch, self.grid));
        }
        if self.heads == 0 || !self.dim.is_multiple_of(self.heads) {
            return Err(format!("heads {} must divide dim {}", self.heads, self.dim));
        }
        if self.latents == 0 || self.tokens == 0 {
            return Err("latents and tokens must be at least 1".into());
        }
        if self.rotation_bins < 2 || self.max_instructions == 0 {
            return Err("rotation_bins must be at least 2 and max_instructions at least 1".into());
        }
        if (0..3).any(|i| self.bounds_max[i] <= self.bounds_min[i]) {
            return Err("bounds_max must exceed bounds_min on every axis".into());
        }
        if self.points == 0 {
            return Err("points must be at least 1".into());
        }
        Ok(())
    }

    /// `p` moved into the bounds (an augmented target may leave them), a hair inside.
    pub fn clamp(&self, p: [f32; 3]) -> [f32; 3] {
        std::array::from_fn(|i| {
            let eps = 1e-4 * (self.bounds_max[i] - self.bounds_min[i]);
            p[i].clamp(self.bounds_min[i] + eps, self.bounds_max[i] - eps)
        })
    }

    /// Patches per axis.
    pub fn patches_per_axis(&self) -> usize {
        self.grid / self.patch
    }

    /// Patch tokens.
    pub fn patch_tokens(&self) -> usize {
        self.patches_per_axis().pow(3)
    }

    /// Voxels in a patch.
    pub fn patch_voxels(&self) -> usize {
        self.patch.pow(3)
    }

    /// Every voxel.
    pub fn voxels(&self) -> usize {
        self.grid.pow(3)
    }

    fn voxel_size(&self, axis: usize) -> f32 {
        (self.bounds_max[axis] - self.bounds_min[axis]) / self.grid as f32
    }

    /// The voxel (patch-major index) holding `p`, and where in it `p` lies (voxel units,
    /// -0.5..0.5 from its centre); None outside the bounds.
    pub fn voxel_of(&self, p: [f32; 3]) -> Option<(usize, [f32; 3])> {
        let mut cell = [0usize; 3];
        let mut offset = [0f32; 3];
        for i in 0..3 {
            let u = (p[i] - self.bounds_min[i]) / self.voxel_size(i);
            if !(0.0..self.grid as f32).contains(&u) {
                return None;
            }
            cell[i] = (u.floor() as usize).min(self.grid - 1);
            offset[i] = u - cell[i] as f32 - 0.5;
        }
        Some((self.flat_index(cell), offset))
    }

    /// The patch-major index of voxel `cell` (per-axis voxel coordinates).
    fn flat_index(&self, cell: [usize; 3]) -> usize {
        let (p, g) = (self.patch, self.patches_per_axis());
        let token = ((cell[0] / p) * g + cell[1] / p) * g + cell[2] / p;
        let within = ((cell[0] % p) * p + cell[1] % p) * p + cell[2] % p;
        token * self.patch_voxels() + within
    }

    /// Per-axis voxel coordinates of a patch-major index.
    fn cell_of(&self, flat: usize) -> [usize; 3] {
        let (p, g) = (self.patch, self.patches_per_axis());
        let (token, within) = (flat / self.patch_voxels(), flat % self.patch_voxels());
        let t = [token / (g * g), token / g % g, token % g];
        let w = [within / (p * p), within / p % p, within % p];
        std::array::from_fn(|i| t[i] * p + w[i])
    }

    /// The point at `offset` (voxel units from the centre) in voxel `flat`, metres.
    pub fn position_in(&self, flat: usize, offset: [f32; 3]) -> [f32; 3] {
        let cell = self.cell_of(flat);
        std::array::from_fn(|i| self.bounds_min[i] + (cell[i] as f32 + 0.5 + offset[i]) * self.voxel_size(i))
    }

    /// A position in metres, normalised to `[-1, 1]` within the bounds.
    pub fn normalise(&self, p: [f32; 3]) -> [f32; 3] {
        std::array::from_fn(|i| {
            2.0 * (p[i] - self.bounds_min[i]) / (self.bounds_max[i] - self.bounds_min[i]) - 1.0
        })
    }

    /// The voxel grid of a cloud (rows `[x, y, z, r, g, b]`, colour in -0.5..0.5), as
    /// `patch_tokens` rows of `patch_voxels * VOXEL_CHANNELS` values (patch-major,
    /// channel-last); points outside the bounds are dropped.
    pub fn voxelize(&self, cloud: &[[f32; 6]]) -> Vec<f32> {
        let n = self.voxels();
        let mut sums = vec![[0f32; 6]; n];
        let mut counts = vec![0u32; n];
        for p in cloud {
            if let Some((v, _)) = self.voxel_of([p[0], p[1], p[2]]) {
                for (s, x) in sums[v].iter_mut().zip(p) {
                    *s += x;
                }
                counts[v] += 1;
            }
        }
        let mut out = Vec::with_capacity(n * VOXEL_CHANNELS);
        let last = (self.grid - 1).max(1) as f32;
        for v in 0..n {
            let cell = self.cell_of(v);
            if counts[v] > 0 {
                let k = 1.0 / counts[v] as f32;
                let mean = self.normalise([sums[v][0] * k, sums[v][1] * k, sums[v][2] * k]);
                out.extend_from_slice(&mean);
                out.extend(sums[v][3..].iter().map(|c| c * k));
                out.push(1.0);
            } else {
                out.extend_from_slice(&[0.0; 7]);
            }
            out.extend(cell.iter().map(|&c| 2.0 * c as f32 / last - 1.0));
        }
        out
    }
}

/// Multi-head attention of `x` (B, Q, D) over `context` (B, K, D), an additive key mask
/// (B, K) optional.
struct Attention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    heads: usize,
}

impl Attention {
    fn new(dim: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Attention {
            q: linear(dim, dim, vb.pp("q"))?,
            k: linear(dim, dim, vb.pp("k"))?,
            v: linear(dim, dim, vb.pp("v"))?,
            o: linear(dim, dim, vb.pp("o"))?,
            heads,
        })
    }

    fn forward(&self, x: &Tensor, context: &Tensor, mask: Option<&Tensor>) -> Result<Tensor> {
        let (b, q, d) = x.dims3()?;
        let k = context.dim(1)?;
        let (h, hd) = (self.heads, d / self.heads);
        let split = |t: Tensor, n: usize| -> candle_core::Result<Tensor> {
            t.reshape((b, n, h, hd))?.transpose(1, 2)?.contiguous()
        };
        let qh = split(self.q.forward(x)?, q)?;
        let kh = split(self.k.forward(context)?, k)?;
        let vh = split(self.v.forward(context)?, k)?;
        let mut scores = (qh.matmul(&kh.t()?)? * (1.0 / (hd as f64).sqrt()))?;
        if let Some(m) = mask {
            scores = scores.broadcast_add(&m.unsqueeze(1)?.unsqueeze(1)?)?;
        }
        let out = softmax_last(&scores)?
            .matmul(&vh)?
            .transpose(1, 2)?
            .contiguous()?
            .reshape((b, q, d))?;
        Ok(self.o.forward(&out)?)
    }
}

/// A pre-norm transformer block: attention (to `context`, or to itself), then an MLP.
struct Block {
    norm: LayerNorm,
    context_norm: Option<LayerNorm>,
    attention: Attention,
    mlp_norm: LayerNorm,
    mlp_in: Linear,
    mlp_out: Linear,
}

impl Block {
    fn new(dim: usize, heads: usize, cross: bool, vb: VarBuilder) -> Result<Self> {
        Ok(Block {
            norm: LayerNorm::new(dim, 1e-5, vb.pp("norm"))?,
            context_norm: if cross {
                Some(LayerNorm::new(dim, 1e-5, vb.pp("context_norm"))?)
            } else {
                None
            },
            attention: Attention::new(dim, heads, vb.pp("attention"))?,
            mlp_norm: LayerNorm::new(dim, 1e-5, vb.pp("mlp_norm"))?,
            mlp_in: linear(dim, 2 * dim, vb.pp("mlp_in"))?,
            mlp_out: linear(2 * dim, dim, vb.pp("mlp_out"))?,
        })
    }

    fn forward(&self, x: &Tensor, context: Option<(&Tensor, Option<&Tensor>)>) -> Result<Tensor> {
        let xn = self.norm.forward(x)?;
        let attended = match (context, &self.context_norm) {
            (Some((c, mask)), Some(norm)) => self.attention.forward(&xn, &norm.forward(c)?, mask)?,
            _ => self.attention.forward(&xn, &xn, None)?,
        };
        let x = (x + attended)?;
        let h = self.mlp_in.forward(&self.mlp_norm.forward(&x)?)?.gelu_erf()?;
        Ok((&x + self.mlp_out.forward(&h)?)?)
    }
}

/// Gives the tokens and mask of each sample's chosen step.
pub type TokensOf<'a> = dyn Fn(&[usize]) -> Result<(Tensor, Tensor)> + 'a;

/// + F's inputs: the episode's step instructions and how to get a chosen one's tokens.
pub struct PerActSteps<'a> {
    /// (B, S, language) sentence features, (B, S) padding (0 or -1e4), (B, 1) progress
    /// (actions taken / max_instructions).
    pub features: &'a Tensor,
    pub pad: &'a Tensor,
    pub progress: &'a Tensor,
    /// Training: each sample's true step (teacher forcing); None: Selection's arg-max.
    pub teacher: Option<&'a [usize]>,
    /// The tokens and mask, `(B, tokens, language)` and `(B, tokens)`, of each sample's
    /// chosen step (its index into the sample's list).
    pub tokens_of: &'a TokensOf<'a>,
}

/// What one forward pass reads.
pub struct PerActInput<'a> {
    /// (B, patch_tokens, patch_voxels * VOXEL_CHANNELS): [`PerActConfig::voxelize`] rows.
    pub voxels: &'a Tensor,
    /// (B, tokens, language) and (B, tokens): the high-level instruction's tokens.
    pub goal_tokens: &'a Tensor,
    pub goal_mask: &'a Tensor,
    /// (B, language): its sentence feature (+ F's Selection query).
    pub goal: &'a Tensor,
    /// (B, 4): gripper open, then the gripper's position normalised to the bounds.
    pub state: &'a Tensor,
    pub steps: Option<PerActSteps<'a>>,
    /// Training: the target voxel of each sample (the offset and the rotation heads read
    /// there); None: the heatmap's arg-max.
    pub teacher_voxel: Option<&'a [usize]>,
}

/// What it gives (every tensor f32).
pub struct PerActForward {
    /// (B, voxels): translation logits, patch-major.
    pub translation: Tensor,
    /// Per sample: the voxel the heads read (teacher's or arg-max).
    pub voxel: Vec<usize>,
    /// (B, 3): the offset within that voxel, voxel units in -0.5..0.5.
    pub offset: Tensor,
    /// (B, 3, bins), (B, 2) closed / open, (B, 2) collision-checked / ignored.
    pub rotation: Tensor,
    pub gripper: Tensor,
    pub collision: Tensor,
    /// + F: (B, S) selection logits and the step each sample was conditioned on.
    pub selection: Option<(Tensor, Vec<usize>)>,
}

/// The targets of one batch.
pub struct PerActTargets<'a> {
    pub voxel: &'a [u32],
    /// (B, 3) voxel units.
    pub offset: &'a Tensor,
    pub rotation: &'a [[u32; 3]],
    pub gripper_open: &'a [u32],
    pub ignore_collisions: &'a [u32],
    pub step: &'a [u32],
}

/// The losses of a batch (their sum is minimised) and their values.
pub struct PerActLosses {
    pub total: Tensor,
    pub translation: f32,
    pub offset: f32,
    pub rotation: f32,
    pub gripper: f32,
    pub collision: f32,
    pub selection: f32,
}

pub struct PerAct {
    pub config: PerActConfig,
    patch_in: Linear,
    patch_position: Tensor,
    language_in: Linear,
    state_in: Linear,
    latents: Tensor,
    encode: Block,
    layers: Vec<Block>,
    decode: Block,
    voxel_logits: Linear,
    voxel_offset: Linear,
    trunk: Mlp,
    rotation: Linear,
    gripper: Linear,
    collision: Linear,
    selection: Option<(InstructionSelection, Tensor)>,
    /// What the layers compute in (`--dtype`); weights and outputs stay f32.
    dtype: DType,
}

impl PerAct {
    pub fn new(cfg: &PerActConfig, vb: VarBuilder) -> Result<PerAct> {
        cfg.validate().map_err(PolicyError::Invalid)?;
        let d = cfg.dim;
        let small = candle_nn::Init::Randn {
            mean: 0.0,
            stdev: 0.02,
        };
        let selection = if cfg.fine_grained {
            let sel = InstructionSelection::new(
                &SelectionConfig {
                    global: d,
                    language: cfg.language,
                    state: 5,
                    hidden: cfg.hidden,
                },
                vb.pp("selection"),
            )?;
            let keys = vb.get_with_hints(
                (cfg.max_instructions, cfg.language),
                "selection.position_keys",
                small,
            )?;
            Some((sel, keys))
        } else {
            None
        };
        Ok(PerAct {
            config: cfg.clone(),
            patch_in: linear(cfg.patch_voxels() * VOXEL_CHANNELS, d, vb.pp("patch_in"))?,
            patch_position: vb.get_with_hints((cfg.patch_tokens(), d), "patch_position", small)?,
            language_in: linear(cfg.language, d, vb.pp("language_in"))?,
            state_in: linear(5, d, vb.pp("state_in"))?,
            latents: vb.get_with_hints((cfg.latents, d), "latents", small)?,
            encode: Block::new(d, cfg.heads, true, vb.pp("encode"))?,
            layers: (0..cfg.layers)
                .map(|i| Block::new(d, cfg.heads, false, vb.pp(format!("layers.{i}"))))
                .collect::<Result<_>>()?,
            decode: Block::new(d, cfg.heads, true, vb.pp("decode"))?,
            voxel_logits: linear(d, cfg.patch_voxels(), vb.pp("voxel_logits"))?,
            voxel_offset: linear(d, 3 * cfg.patch_voxels(), vb.pp("voxel_offset"))?,
            trunk: Mlp::new(2 * d, &[cfg.hidden, cfg.hidden], vb.pp("trunk"))?,
            rotation: linear(cfg.hidden, 3 * cfg.rotation_bins, vb.pp("rotation"))?,
            gripper: linear(cfg.hidden, 2, vb.pp("gripper"))?,
            collision: linear(cfg.hidden, 2, vb.pp("collision"))?,
            selection,
            dtype: DType::F32,
        })
    }

    /// Computes in `dtype` from now on (f32, bf16 or f16); weights and outputs stay f32.
    pub fn set_compute_dtype(&mut self, dtype: DType) {
        self.dtype = dtype;
    }

    pub fn forward(&self, input: &PerActInput<'_>) -> Result<PerActForward> {
        let cfg = &self.config;
        let dt = self.dtype;
        let (b, tokens, _) = input.voxels.dims3()?;
        if tokens != cfg.patch_tokens() {
            return Err(PolicyError::Invalid(format!(
                "{tokens} voxel patches, the model has {}",
                cfg.patch_tokens()
            )));
        }
        let patches = self
            .patch_in
            .forward(&input.voxels.to_dtype(dt)?)?
            .broadcast_add(&self.patch_position.to_dtype(dt)?.unsqueeze(0)?)?; // (B, T, D)
        let goal = input.goal.to_dtype(dt)?;
        let zero = Tensor::zeros((b, 1), dt, input.voxels.device())?;
        let mut progress = zero.clone();
        let mut language = vec![input.goal_tokens.to_dtype(dt)?];
        let mut language_mask = vec![input.goal_mask.to_dtype(dt)?];
        let mut selection = None;
        if let Some((sel, keys)) = &self.selection {
            let steps = input
                .steps
                .as_ref()
                .ok_or_else(|| PolicyError::Invalid("PerAct + F needs the step instructions".into()))?;
            let s = steps.features.dim(1)?;
            if s > cfg.max_instructions {
                return Err(PolicyError::Invalid(format!(
                    "{s} step instructions, the model has position keys for {}",
                    cfg.max_instructions
                )));
            }
            progress = steps.progress.to_dtype(dt)?;
            let state = Tensor::cat(&[&input.state.to_dtype(dt)?, &progress], 1)?;
            let positions =
                keys.to_dtype(dt)?
                    .narrow(0, 0, s)?
                    .unsqueeze(0)?
                    .broadcast_as((b, s, cfg.language))?;
            let out = sel.forward(
                &patches.mean(1)?,
                &goal,
                &state,
                &steps.features.to_dtype(dt)?,
                &positions,
                &steps.pad.to_dtype(dt)?,
            )?;
            let chosen: Vec<usize> = match steps.teacher {
                Some(t) => t.to_vec(),
                None => out
                    .logits
                    .argmax(1)?
                    .to_vec1::<u32>()?
                    .into_iter()
                    .map(|i| i as usize)
                    .collect(),
            };
            let (step_tokens, step_mask) = (steps.tokens_of)(&chosen)?;
            language.push(step_tokens.to_dtype(dt)?);
            language_mask.push(step_mask.to_dtype(dt)?);
            selection = Some((out.logits.to_dtype(DType::F32)?, chosen));
        }
        let language = self.language_in.forward(&Tensor::cat(&language, 1)?)?;
        let state = self
            .state_in
            .forward(&Tensor::cat(&[&input.state.to_dtype(dt)?, &progress], 1)?)?
            .unsqueeze(1)?;
        let context = Tensor::cat(&[&patches, &language, &state], 1)?;
        let mask = Tensor::cat(
            &[
                &Tensor::zeros((b, tokens), dt, patches.device())?,
                &Tensor::cat(&language_mask, 1)?,
                &zero,
            ],
            1,
        )?;
        let latents = self
            .latents
            .to_dtype(dt)?
            .unsqueeze(0)?
            .broadcast_as((b, cfg.latents, cfg.dim))?
            .contiguous()?;
        let mut z = self.encode.forward(&latents, Some((&context, Some(&mask))))?;
        for layer in &self.layers {
            z = layer.forward(&z, None)?;
        }
        let decoded = self.decode.forward(&patches, Some((&z, None)))?; // (B, T, D)
        let pv = cfg.patch_voxels();
        let translation = self
            .voxel_logits
            .forward(&decoded)?
            .reshape((b, tokens * pv))?
            .to_dtype(DType::F32)?;
        let voxel: Vec<usize> = match input.teacher_voxel {
            Some(t) => t.to_vec(),
            None => translation
                .argmax(1)?
                .to_vec1::<u32>()?
                .into_iter()
                .map(|i| i as usize)
                .collect(),
        };
        let at_patch: Vec<u32> = voxel.iter().map(|&v| (v / pv) as u32).collect();
        let patch_feature = gather_rows(&decoded, &at_patch, 1)?.squeeze(1)?;
        // The offset head maps each patch's feature to its voxels' offsets; only the read
        // voxel's is needed, so it runs on that patch alone (the same values as running it
        // on every patch and picking one, without a (B, voxels, 3) tensor and its gradient).
        let in_patch: Vec<u32> = voxel.iter().map(|&v| (v % pv) as u32).collect();
        let offsets = self.voxel_offset.forward(&patch_feature)?.reshape((b, pv, 3))?;
        let offset = (gather_rows(&offsets, &in_patch, 1)?.squeeze(1)?.tanh()? * 0.5)?;
        let pooled = decoded.max(1)?;
        let h = self.trunk.forward(&Tensor::cat(&[&pooled, &patch_feature], 1)?)?;
        let f32 = |t: Tensor| t.to_dtype(DType::F32);
        Ok(PerActForward {
            translation,
            voxel,
            offset: f32(offset)?,
            rotation: f32(self.rotation.forward(&h)?.reshape((b, 3, cfg.rotation_bins))?)?,
            gripper: f32(self.gripper.forward(&h)?)?,
            collision: f32(self.collision.forward(&h)?)?,
            selection,
        })
    }

    /// Cross-entropy over the voxels, L1 on the offset (voxel units), cross-entropy on the
    /// rotation bins, gripper, collision flag and (+ F) the selected step; unit weights.
    pub fn loss(&self, fwd: &PerActForward, t: &PerActTargets<'_>) -> Result<PerActLosses> {
        let translation = cross_entropy(&fwd.translation, t.voxel, None)?;
        let offset = l1(&fwd.offset, t.offset)?;
        let rotation = rotation_cross_entropy(&fwd.rotation, t.rotation)?;
        let gripper = cross_entropy(&fwd.gripper, t.gripper_open, None)?;
        let collision = cross_entropy(&fwd.collision, t.ignore_collisions, None)?;
        let mut total = (((&translation + &offset)? + &rotation)? + (&gripper + &collision)?)?;
        let mut selection = 0.0;
        if let Some((logits, _)) = &fwd.selection {
            let s = cross_entropy(logits, t.step, None)?;
            selection = s.to_scalar::<f32>()?;
            total = (total + s)?;
        }
        Ok(PerActLosses {
            translation: translation.to_scalar::<f32>()?,
            offset: offset.to_scalar::<f32>()?,
            rotation: rotation.to_scalar::<f32>()?,
            gripper: gripper.to_scalar::<f32>()?,
            collision: collision.to_scalar::<f32>()?,
            selection,
            total,
        })
    }

    /// The predicted position of each sample (metres): its voxel and offset.
    pub fn positions(&self, fwd: &PerActForward) -> Result<Vec<[f32; 3]>> {
        let offsets = fwd.offset.to_vec2::<f32>()?;
        Ok(fwd
            .voxel
            .iter()
            .zip(offsets)
            .map(|(&v, o)| self.config.position_in(v, [o[0], o[1], o[2]]))
            .collect())
    }
}

/// The rotation head's arg-max bins per sample.
pub fn rotation_bins(fwd: &PerActForward) -> Result<Vec<[usize; 3]>> {
    Ok(fwd
        .rotation
        .argmax(D::Minus1)?
        .to_vec2::<u32>()?
        .into_iter()
        .map(|r| [r[0] as usize, r[1] as usize, r[2] as usize])
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use candle_nn::VarMap;

    fn tiny(fine_grained: bool) -> PerActConfig {
        PerActConfig {
            grid: 8,
            patch: 2,
            dim: 16,
            latents: 8,
            layers: 1,
            heads: 2,
            language: 6,
            tokens: 3,
            hidden: 16,
            rotation_bins: 8,
            fine_grained,
            max_instructions: 4,
            bounds_min: [0.0, 0.0, 0.0],
            bounds_max: [1.0, 1.0, 1.0],
            ..PerActConfig::default()
        }
    }

    #[test]
    fn voxel_indices_round_trip_and_the_grid_puts_points_in_their_voxel() {
        let cfg = tiny(false);
        let mut seen = std::collections::HashSet::new();
        for x in 0..8 {
            for y in 0..8 {
                for z in 0..8 {
                    let v = cfg.flat_index([x, y, z]);
                    assert_eq!(cfg.cell_of(v), [x, y, z]);
                    assert!(seen.insert(v));
                }
            }
        }
        assert_eq!(seen.len(), cfg.voxels());
        let p = [0.30, 0.71, 0.05];
        let (v, off) = cfg.voxel_of(p).unwrap();
        let back = cfg.position_in(v, off);
        assert!((0..3).all(|i| (back[i] - p[i]).abs() < 1e-5), "{back:?}");
        assert!(off.iter().all(|o| (-0.5..=0.5).contains(o)));
        assert!(cfg.voxel_of([1.2, 0.5, 0.5]).is_none());
        // One red point: its voxel alone is occupied, with its colour and mean position.
        let grid = cfg.voxelize(&[[p[0], p[1], p[2], 0.5, -0.5, 0.0], [2.0, 0.0, 0.0, 0.1, 0.1, 0.1]]);
        assert_eq!(grid.len(), cfg.voxels() * VOXEL_CHANNELS);
        let occupied: Vec<usize> = (0..cfg.voxels())
            .filter(|&u| grid[u * VOXEL_CHANNELS + 6] == 1.0)
            .collect();
        assert_eq!(occupied, vec![v]);
        let row = &grid[v * VOXEL_CHANNELS..(v + 1) * VOXEL_CHANNELS];
        assert_eq!(&row[3..6], &[0.5, -0.5, 0.0]);
        let n = cfg.normalise(p);
        assert!((0..3).all(|i| (row[i] - n[i]).abs() < 1e-6));
    }

    /// One fixed batch, overfitted: the heatmap finds the target voxel and + F the step.
    #[test]
    fn a_tiny_model_learns_a_batch_in_both_variants() {
        for fine_grained in [false, true] {
            let dev = Device::Cpu;
            let cfg = tiny(fine_grained);
            let varmap = VarMap::new();
            let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
            let model = PerAct::new(&cfg, vb).unwrap();
            nrvlm_nn::init::init_varmap(&varmap, 3).unwrap();
            let mut opt = nrvlm_nn::AdamW::new(&varmap, 3e-3).unwrap();
            // Two scenes, each a coloured point at its target.
            let targets = [[0.2f32, 0.7, 0.4], [0.8, 0.1, 0.6]];
            let mut voxels = Vec::new();
            for t in &targets {
                voxels.extend(cfg.voxelize(&[[t[0], t[1], t[2], 0.5, 0.5, 0.5]]));
            }
            let row = cfg.patch_voxels() * VOXEL_CHANNELS;
            let voxels = Tensor::from_vec(voxels, (2, cfg.patch_tokens(), row), &dev).unwrap();
            let t = |v: Vec<f32>, s: &[usize]| Tensor::from_vec(v, s, &dev).unwrap();
            let goal_tokens = t(vec![0.1; 2 * 3 * 6], &[2, 3, 6]);
            let goal_mask = t(vec![0.0, 0.0, -1e4, 0.0, -1e4, -1e4], &[2, 3]);
            let goal = t(vec![0.2; 12], &[2, 6]);
            let state = t(vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.5], &[2, 4]);
            let features = t((0..2 * 3 * 6).map(|i| (i % 7) as f32 * 0.1).collect(), &[2, 3, 6]);
            let pad = t(vec![0.0, 0.0, 0.0, 0.0, 0.0, -1e4], &[2, 3]);
            let progress = t(vec![0.0, 0.25], &[2, 1]);
            let step = [0u32, 1];
            let asked = std::cell::RefCell::new(Vec::new());
            let tokens_of = |chosen: &[usize]| -> Result<(Tensor, Tensor)> {
                asked.borrow_mut().push(chosen.to_vec());
                let v: Vec<f32> = chosen.iter().flat_map(|&k| vec![k as f32; 3 * 6]).collect();
                Ok((t(v, &[2, 3, 6]), t(vec![0.0; 6], &[2, 3])))
            };
            let cells: Vec<(usize, [f32; 3])> = targets.iter().map(|p| cfg.voxel_of(*p).unwrap()).collect();
            let voxel: Vec<u32> = cells.iter().map(|c| c.0 as u32).collect();
            let voxel_usize: Vec<usize> = cells.iter().map(|c| c.0).collect();
            let offset = t(cells.iter().flat_map(|c| c.1).collect(), &[2, 3]);
            let teacher = [0usize, 1];
            let forward = |teach: bool| {
                let steps = fine_grained.then(|| PerActSteps {
                    features: &features,
                    pad: &pad,
                    progress: &progress,
                    teacher: teach.then_some(&teacher[..]),
                    tokens_of: &tokens_of,
                });
                model
                    .forward(&PerActInput {
                        voxels: &voxels,
                        goal_tokens: &goal_tokens,
                        goal_mask: &goal_mask,
                        goal: &goal,
                        state: &state,
                        steps,
                        teacher_voxel: teach.then_some(&voxel_usize[..]),
                    })
                    .unwrap()
            };
            let targets_of = PerActTargets {
                voxel: &voxel,
                offset: &offset,
                rotation: &[[1, 2, 3], [4, 5, 6]],
                gripper_open: &[1, 0],
                ignore_collisions: &[0, 1],
                step: &step,
            };
            let mut first = None;
            let mut last = 0.0;
            for _ in 0..60 {
                let fwd = forward(true);
                let losses = model.loss(&fwd, &targets_of).unwrap();
                last = losses.total.to_scalar::<f32>().unwrap();
                first.get_or_insert(last);
                opt.backward_step(&losses.total).unwrap();
            }
            let first = first.unwrap();
            assert!(last < 0.3 * first, "{fine_grained}: {first} -> {last}");
            let fwd = forward(false);
            assert_eq!(fwd.voxel, voxel_usize, "{fine_grained}: the heatmap's arg-max");
            let pos = model.positions(&fwd).unwrap();
            for (p, q) in pos.iter().zip(&targets) {
                let err: f32 = (0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f32>().sqrt();
                assert!(err < 0.06, "{fine_grained}: {p:?} for {q:?}");
            }
            assert_eq!(rotation_bins(&fwd).unwrap(), vec![[1, 2, 3], [4, 5, 6]]);
            match &fwd.selection {
                Some((logits, chosen)) => {
                    assert!(fine_grained);
                    assert_eq!(logits.dims(), &[2, 3]);
                    assert_eq!(chosen, &vec![0, 1], "Selection learnt the steps");
                    assert_eq!(asked.borrow().last().unwrap(), chosen);
                }
                None => assert!(!fine_grained),
            }
        }
    }
}
