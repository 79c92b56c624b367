//! I-BC, the paper's BC-Z-like baseline : a CNN over the cameras' RGB-D images,
//! FiLM-conditioned on the frozen sentence feature of the high-level instruction, with
//! heads for the next keyframe action (position, Euler-bin rotation, gripper open,
//! collision flag). **I-BC + F** adds the fine-grained step instructions through an
//! Instruction Selection network ([`crate::selection`]): its query is the pooled image
//! feature, the goal, the agent state and the episode's progress; the selected step
//! instruction (the true step while training, the arg-max at inference) joins the action
//! trunk's input (late fusion: the images are encoded once, conditioned on the goal).
//!
//! Differences from BC-Z, by design: a small four-block CNN instead of ResNet-18 (this
//! project trains on two CPU cores), one shared trunk for every camera, global average
//! pooling, and PerAct's 5-degree Euler bins instead of axis-angle regression so the two
//! baselines and the NaturalVLM policy decode rotations the same way.

use candle_core::{DType, Tensor, D};
use candle_nn::{Conv2dConfig, Module, VarBuilder};
use nrvlm_nn::layers::{conv2d, linear, Conv2d, Linear};

use crate::error::Result;
use crate::losses::{cross_entropy, l1, rotation_cross_entropy};
use crate::pointnet::Mlp;
use crate::selection::{InstructionSelection, SelectionConfig};

pub mod config;
pub mod images;
pub mod run;
pub mod train;

pub use config::{IbcConfig, FORMAT};

/// A conv block: 3x3 (5x5 for the first) stride-2 convolution, FiLM from the condition,
/// ReLU.
struct FilmBlock {
    conv: Conv2d,
    film: Linear,
    channels: usize,
}

impl FilmBlock {
    fn new(input: usize, channels: usize, kernel: usize, condition: usize, vb: VarBuilder) -> Result<Self> {
        let cfg = Conv2dConfig {
            padding: kernel / 2,
            stride: 2,
            ..Default::default()
        };
        Ok(FilmBlock {
            conv: conv2d(input, channels, kernel, cfg, vb.pp("conv"))?,
            film: linear(condition, 2 * channels, vb.pp("film"))?,
            channels,
        })
    }

    /// `x`: (N, C_in, H, W), `condition`: (N, condition).
    fn forward(&self, x: &Tensor, condition: &Tensor) -> Result<Tensor> {
        let y = self.conv.forward(x)?;
        let gb = self.film.forward(condition)?;
        // gamma = 1 + the first half, so an untrained FiLM starts near the identity.
        let gamma = (gb.narrow(1, 0, self.channels)? + 1.0)?
            .unsqueeze(2)?
            .unsqueeze(3)?;
        let beta = gb
            .narrow(1, self.channels, self.channels)?
            .unsqueeze(2)?
            .unsqueeze(3)?;
        Ok(nrvlm_nn::ops::relu(
            &y.broadcast_mul(&gamma)?.broadcast_add(&beta)?,
        )?)
    }
}

/// What one forward pass reads.
pub struct IbcInput<'a> {
    /// (B, cameras, 4, H, W): RGB in [-0.5, 0.5], depth in metres minus 1.
    pub images: &'a Tensor,
    /// (B, language): the high-level instruction's feature.
    pub goal: &'a Tensor,
    /// (B, 4): gripper open, then the gripper's position normalised like the targets.
    pub state: &'a Tensor,
    /// +F: (B, S, language) step instruction features, (B, S) padding (0 or -1e4), and
    /// (B, 1) progress (actions taken / max_instructions).
    pub instructions: Option<(&'a Tensor, &'a Tensor, &'a Tensor)>,
    /// +F while training: the true step of each sample (teacher forcing).
    pub teacher: Option<&'a [usize]>,
}

/// What it gives.
pub struct IbcForward {
    /// (B, 3): the next keyframe position, normalised.
    pub position: Tensor,
    /// (B, 3, bins).
    pub rotation: Tensor,
    /// (B, 2): closed, open.
    pub gripper: Tensor,
    /// (B, 2): collision-checked, collisions ignored.
    pub collision: Tensor,
    /// +F: (B, S) selection logits and the step each sample was conditioned on.
    pub selection: Option<(Tensor, Vec<usize>)>,
}

/// The targets of one batch (positions normalised).
pub struct IbcTargets<'a> {
    pub position: &'a Tensor,
    pub rotation: &'a [[u32; 3]],
    pub gripper_open: &'a [u32],
    pub ignore_collisions: &'a [u32],
    pub step: &'a [u32],
}

/// The losses of a batch: their sum is what is minimised.
pub struct IbcLosses {
    pub total: Tensor,
    pub position: f32,
    pub rotation: f32,
    pub gripper: f32,
    pub collision: f32,
    pub selection: f32,
}

pub struct Ibc {
    pub config: IbcConfig,
    blocks: Vec<FilmBlock>,
    trunk: Mlp,
    position: Linear,
    rotation: Linear,
    gripper: Linear,
    collision: Linear,
    selection: Option<(InstructionSelection, Tensor)>,
    /// What the layers compute in (`--dtype`); weights and outputs stay f32.
    dtype: DType,
}

impl Ibc {
    pub fn new(cfg: &IbcConfig, vb: VarBuilder) -> Result<Ibc> {
        cfg.validate().map_err(crate::PolicyError::Invalid)?;
        let mut blocks = Vec::new();
        let mut input = 4;
        for (i, &c) in cfg.channels.iter().enumerate() {
            let kernel = if i == 0 { 5 } else { 3 };
            blocks.push(FilmBlock::new(
                input,
                c,
                kernel,
                cfg.language,
                vb.pp(format!("cnn.{i}")),
            )?);
            input = c;
        }
        let visual = cfg.cameras.len() * input;
        let trunk_in = visual + 4 + if cfg.fine_grained { cfg.language } else { 0 };
        let selection = if cfg.fine_grained {
            let sel = InstructionSelection::new(
                &SelectionConfig {
                    global: visual,
                    language: cfg.language,
                    state: 5,
                    hidden: cfg.hidden,
                },
                vb.pp("selection"),
            )?;
            let keys = vb.get_with_hints(
                (cfg.max_instructions, cfg.language),
                "selection.position_keys",
                candle_nn::Init::Randn {
                    mean: 0.0,
                    stdev: 0.02,
                },
            )?;
            Some((sel, keys))
        } else {
            None
        };
        Ok(Ibc {
            config: cfg.clone(),
            blocks,
            trunk: Mlp::new(trunk_in, &[cfg.hidden, cfg.hidden], vb.pp("trunk"))?,
            position: linear(cfg.hidden, 3, vb.pp("position"))?,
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

    pub fn forward(&self, input: &IbcInput<'_>) -> Result<IbcForward> {
        let dt = self.dtype;
        let (b, cams, ch, h, w) = input.images.dims5()?;
        let mut x = input.images.to_dtype(dt)?.reshape((b * cams, ch, h, w))?;
        let language = input.goal.dim(1)?;
        let goal = input.goal.to_dtype(dt)?;
        let input_state = input.state.to_dtype(dt)?;
        let condition = goal
            .unsqueeze(1)?
            .broadcast_as((b, cams, language))?
            .reshape((b * cams, language))?;
        for block in &self.blocks {
            x = block.forward(&x, &condition)?;
        }
        let pooled = x.mean(D::Minus1)?.mean(D::Minus1)?; // (B * cams, C)
        let visual = pooled.reshape((b, ()))?;
        let mut trunk_in = vec![visual.clone(), input_state.clone()];
        let mut selection = None;
        if let Some((sel, keys)) = &self.selection {
            let (instructions, pad, progress) = input
                .instructions
                .ok_or_else(|| crate::PolicyError::Invalid("I-BC + F needs the step instructions".into()))?;
            let s = instructions.dim(1)?;
            let (instructions, pad) = (&instructions.to_dtype(dt)?, &pad.to_dtype(dt)?);
            let positions = crate::selection::position_keys_of(&keys.to_dtype(dt)?, s)?
                .unsqueeze(0)?
                .broadcast_as((b, s, language))?;
            let state = Tensor::cat(&[&input_state, &progress.to_dtype(dt)?], 1)?;
            let out = sel.forward(&visual, &goal, &state, instructions, &positions, pad)?;
            let chosen: Vec<usize> = match input.teacher {
                Some(t) => t.to_vec(),
                None => out
                    .logits
                    .argmax(1)?
                    .to_vec1::<u32>()?
                    .into_iter()
                    .map(|i| i as usize)
                    .collect(),
            };
            let rows: Vec<Tensor> = chosen
                .iter()
                .enumerate()
                .map(|(i, &k)| instructions.get(i)?.get(k))
                .collect::<candle_core::Result<_>>()?;
            trunk_in.push(Tensor::stack(&rows, 0)?);
            selection = Some((out.logits.to_dtype(DType::F32)?, chosen));
        }
        let z = self.trunk.forward(&Tensor::cat(&trunk_in, 1)?)?;
        // The losses and the decoding read f32 (a no-op when computing in f32).
        let f32 = |t: Tensor| t.to_dtype(DType::F32);
        Ok(IbcForward {
            position: f32(self.position.forward(&z)?.tanh()?)?,
            rotation: f32(self
                .rotation
                .forward(&z)?
                .reshape((b, 3, self.config.rotation_bins))?)?,
            gripper: f32(self.gripper.forward(&z)?)?,
            collision: f32(self.collision.forward(&z)?)?,
            selection,
        })
    }

    /// L1 on the normalised position, cross-entropy on the rotation bins, gripper and
    /// collision flag, and (+F) on the selected step; summed with unit weights.
    pub fn loss(&self, fwd: &IbcForward, t: &IbcTargets<'_>) -> Result<IbcLosses> {
        let position = l1(&fwd.position, t.position)?;
        let rotation = rotation_cross_entropy(&fwd.rotation, t.rotation)?;
        let gripper = cross_entropy(&fwd.gripper, t.gripper_open, None)?;
        let collision = cross_entropy(&fwd.collision, t.ignore_collisions, None)?;
        let mut total = (((&position * 10.0)? + &rotation)? + (&gripper + &collision)?)?;
        let mut selection = 0.0;
        if let Some((logits, _)) = &fwd.selection {
            let s = cross_entropy(logits, t.step, None)?;
            selection = s.to_scalar::<f32>()?;
            total = (total + s)?;
        }
        Ok(IbcLosses {
            position: position.to_scalar::<f32>()?,
            rotation: rotation.to_scalar::<f32>()?,
            gripper: gripper.to_scalar::<f32>()?,
            collision: collision.to_scalar::<f32>()?,
            selection,
            total,
        })
    }
}

/// This model in the registry ([`crate::models::MODELS`]).
pub const MODEL: crate::models::Model = crate::models::Model {
    format: FORMAT,
    methods: &[
        (
            "ibc",
            "I-BC, the BC-Z-like baseline: a FiLM CNN over the four RGB-D images and the goal.",
        ),
        (
            "ibc-f",
            "I-BC + F: I-BC with the step instructions through Instruction Selection.",
        ),
    ],
    open: run::open,
    train: train::train_request,
};

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    fn tiny(fine_grained: bool) -> IbcConfig {
        IbcConfig {
            cameras: vec!["front".into(), "wrist".into()],
            image_size: 16,
            channels: vec![8, 8],
            language: 6,
            hidden: 16,
            rotation_bins: 8,
            fine_grained,
            max_instructions: 4,
            ..IbcConfig::default()
        }
    }

    /// Two scenes told apart only by their images, two goals, two steps.
    struct Batch {
        images: Tensor,
        goal: Tensor,
        state: Tensor,
        instructions: Tensor,
        pad: Tensor,
        progress: Tensor,
        position: Tensor,
        rotation: Vec<[u32; 3]>,
        gripper: Vec<u32>,
        collision: Vec<u32>,
        step: Vec<u32>,
    }

    fn batch(dev: &Device) -> Batch {
        let b = 4;
        let mut img = vec![0f32; b * 2 * 4 * 16 * 16];
        for i in 0..b {
            // A bright patch left (scenes 0, 2) or right (1, 3) in the front camera.
            for y in 4..8 {
                for x in 0..16 {
                    if (x < 8) == (i % 2 == 0) {
                        img[((i * 2) * 4) * 256 + y * 16 + x] = 0.5;
                    }
                }
            }
        }
        let t = |v: Vec<f32>, s: &[usize]| Tensor::from_vec(v, s, dev).unwrap();
        let goal: Vec<f32> = (0..b)
            .flat_map(|i| (0..6).map(move |j| if j == i / 2 { 1.0 } else { 0.0 }))
            .collect();
        let instructions: Vec<f32> = (0..b)
            .flat_map(|_| (0..3).flat_map(|k| (0..6).map(move |j| if j == k + 2 { 1.0 } else { 0.0 })))
            .collect();
        Batch {
            images: t(img, &[b, 2, 4, 16, 16]),
            goal: t(goal, &[b, 6]),
            state: t(vec![0.0; b * 4], &[b, 4]),
            instructions: t(instructions, &[b, 3, 6]),
            pad: t(vec![0.0; b * 3], &[b, 3]),
            progress: t((0..b).map(|i| (i % 3) as f32 / 4.0).collect(), &[b, 1]),
            position: t(
                (0..b)
                    .flat_map(|i| [if i % 2 == 0 { -0.5 } else { 0.5 }, 0.1, (i / 2) as f32 * 0.4])
                    .collect(),
                &[b, 3],
            ),
            rotation: (0..b).map(|i| [i as u32 % 8, 3, 5]).collect(),
            gripper: (0..b).map(|i| (i % 2) as u32).collect(),
            collision: (0..b).map(|i| (i / 2) as u32).collect(),
            step: (0..b).map(|i| (i % 3) as u32).collect(),
        }
    }

    fn train(fine_grained: bool, steps: usize) -> (f32, f32, Ibc, Batch) {
        let dev = Device::Cpu;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let model = Ibc::new(&tiny(fine_grained), vb).unwrap();
        nrvlm_nn::init::init_varmap(&varmap, 3).unwrap();
        let mut optim = nrvlm_nn::AdamW::new(&varmap, 3e-3).unwrap();
        let b = batch(&dev);
        let mut first = f32::NAN;
        let mut last = f32::NAN;
        for i in 0..steps {
            let teacher: Vec<usize> = b.step.iter().map(|&s| s as usize).collect();
            let input = IbcInput {
                images: &b.images,
                goal: &b.goal,
                state: &b.state,
                instructions: Some((&b.instructions, &b.pad, &b.progress)),
                teacher: Some(&teacher),
            };
            let fwd = model.forward(&input).unwrap();
            let losses = model
                .loss(
                    &fwd,
                    &IbcTargets {
                        position: &b.position,
                        rotation: &b.rotation,
                        gripper_open: &b.gripper,
                        ignore_collisions: &b.collision,
                        step: &b.step,
                    },
                )
                .unwrap();
            let v = losses.total.to_scalar::<f32>().unwrap();
            if i == 0 {
                first = v;
            }
            last = v;
            optim.backward_step(&losses.total).unwrap();
        }
        (first, last, model, b)
    }

    #[test]
    fn shapes_and_bounds() {
        let cfg = IbcConfig::default();
        let p = [0.1, -0.2, 1.0];
        let back = cfg.denormalise(cfg.normalise(p));
        assert!((0..3).all(|i| (back[i] - p[i]).abs() < 1e-6));
        assert!(IbcConfig {
            image_size: 8,
            ..IbcConfig::default()
        }
        .validate()
        .is_err());
        let (_, _, model, b) = train(false, 1);
        let fwd = model
            .forward(&IbcInput {
                images: &b.images,
                goal: &b.goal,
                state: &b.state,
                instructions: None,
                teacher: None,
            })
            .unwrap();
        assert_eq!(fwd.position.dims(), &[4, 3]);
        assert_eq!(fwd.rotation.dims(), &[4, 3, 8]);
        assert_eq!(
            (fwd.gripper.dims(), fwd.collision.dims()),
            (&[4, 2][..], &[4, 2][..])
        );
        assert!(fwd.selection.is_none());
    }

    #[test]
    fn training_fits_a_batch_that_only_the_images_and_goal_explain() {
        let (first, last, model, b) = train(false, 150);
        assert!(last < 0.3 * first, "loss {first} -> {last}");
        // The goal conditions the features: another goal, another action.
        let other_goal = Tensor::zeros((4, 6), DType::F32, &Device::Cpu).unwrap();
        let run = |goal: &Tensor| {
            model
                .forward(&IbcInput {
                    images: &b.images,
                    goal,
                    state: &b.state,
                    instructions: None,
                    teacher: None,
                })
                .unwrap()
                .position
                .to_vec2::<f32>()
                .unwrap()
        };
        let (a, c) = (run(&b.goal), run(&other_goal));
        assert!(a
            .iter()
            .flatten()
            .zip(c.iter().flatten())
            .any(|(x, y)| (x - y).abs() > 1e-3));
    }

    #[test]
    fn fine_grained_selection_learns_the_step() {
        let (first, last, model, b) = train(true, 150);
        assert!(last < 0.3 * first, "loss {first} -> {last}");
        let fwd = model
            .forward(&IbcInput {
                images: &b.images,
                goal: &b.goal,
                state: &b.state,
                instructions: Some((&b.instructions, &b.pad, &b.progress)),
                teacher: None,
            })
            .unwrap();
        let (_, chosen) = fwd.selection.unwrap();
        assert_eq!(chosen, b.step.iter().map(|&s| s as usize).collect::<Vec<_>>());
    }
}
