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
//! The configuration and the voxel grid (patch-major layout, voxelisation) are in
//! [`config`].

use candle_core::{DType, Module, Tensor};
use candle_nn::VarBuilder;
use nrvlm_nn::layers::{linear, softmax_last, LayerNorm, Linear};
use nrvlm_nn::ops::{broadcast_add, gelu_erf};

use crate::error::{PolicyError, Result};
use crate::losses::{cross_entropy, l1, rotation_cross_entropy};
use crate::pointnet::{gather_rows, Mlp};
use crate::selection::{InstructionSelection, SelectionConfig};

pub mod config;
pub mod run;
pub mod train;

pub use config::{state_input, voxel_batch, PerActConfig, FORMAT, VOXEL_CHANNELS};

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
            scores = broadcast_add(&scores, &m.unsqueeze(1)?.unsqueeze(1)?)?;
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
        let h = gelu_erf(&self.mlp_in.forward(&self.mlp_norm.forward(&x)?)?)?;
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
        let patches = broadcast_add(
            &self.patch_in.forward(&input.voxels.to_dtype(dt)?)?,
            &self.patch_position.to_dtype(dt)?.unsqueeze(0)?,
        )?; // (B, T, D)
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
            progress = steps.progress.to_dtype(dt)?;
            let state = Tensor::cat(&[&input.state.to_dtype(dt)?, &progress], 1)?;
            let positions = crate::selection::position_keys_of(&keys.to_dtype(dt)?, s)?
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

/// This model in the registry ([`crate::models::MODELS`]).
pub const MODEL: crate::models::Model = crate::models::Model {
    format: FORMAT,
    methods: &[
        (
            "peract",
            "PerAct: a Perceiver over the voxelised fused cloud and the goal's tokens.",
        ),
        (
            "peract-f",
            "PerAct + F: PerAct with the selected step instruction's tokens joining the goal's.",
        ),
    ],
    open: run::open,
    train: train::train_request,
};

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
            assert_eq!(
                crate::decode::arg_max_bins(&fwd.rotation).unwrap(),
                vec![[1, 2, 3], [4, 5, 6]]
            );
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
