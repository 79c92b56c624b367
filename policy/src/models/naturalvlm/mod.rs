//! The NaturalVLM policy: the text encoder, PointNet++, Instruction Selection, the
//! affordance net, the actor net and (optionally) the prompt module, wired together.
//! One forward serves training (teacher-forced contact point and labels) and inference
//! (the affordance's best point, the labels of the selected instruction).

use candle_core::{DType, Device, Tensor};
use candle_nn::{Module, VarBuilder};
use nrvlm_nn::layers::{embedding, linear, Embedding, Linear};
use rayon::prelude::*;

use actor::{ActorConfig, ActorNet, ActorOutput};
use affordance::{best_point, Affordance, AffordanceConfig, AffordanceNet};
use config::{HeadsInstruction, PolicyConfig};
use prompt::{Found, Lexicon, PromptBases, PromptConfig};

use crate::error::{PolicyError, Result};
use crate::observe::{nearest_point, Observation};
use crate::pointnet::{Cloud, Geometry, Mlp, PointNet2};
use crate::selection::{InstructionSelection, Selection, SelectionConfig};

pub mod actor;
pub mod affordance;
pub mod config;
mod loss;
pub mod prompt;
pub mod run;
pub mod train;
mod validation;

use candle_nn::VarMap;
pub use config::PolicyConfig as Config;
pub use loss::Losses;
use nrvlm_nn::text::TextEncoder;
use nrvlm_nn::RunFolder;
use std::path::Path;
pub use validation::ValSet;

use crate::error::read_json;
use crate::runs::load_run_weights;

/// A batch: observations, the distinct texts, and per sample which texts are its
/// high-level instruction and its episode's fine-grained instructions (in step order).
pub struct BatchInput<'a> {
    pub observations: &'a [&'a Observation],
    pub texts: &'a [String],
    pub goal: &'a [usize],
    pub instructions: &'a [Vec<usize>],
    /// Per sample: actions the agent has taken in the episode (read only with
    /// `progress_input`; in training the sample's step).
    pub progress: &'a [usize],
    /// The texts' features `(U, hidden)` when already encoded (an episode's at
    /// inference, the frozen encoder's cache in training); None encodes them (training
    /// with a soft prompt, so it gets gradients).
    pub encoded: Option<&'a Tensor>,
    /// Training: the true step per sample (its instruction labels the prompts) and the
    /// demo's contact point (the actor reads the feature there).
    pub teacher: Option<Teacher<'a>>,
}

pub struct Teacher<'a> {
    pub step: &'a [usize],
    pub contact: &'a [[f32; 3]],
    /// Per sample: key the prompts by the true step's instruction (true) or by the one
    /// Selection picks, as inference does (scheduled sampling).
    pub true_prompt: &'a [bool],
}

/// A sample's verb and noun (index into the lexicon's labels) and how each was found.
pub type Labels = ((usize, Found), (usize, Found));

pub struct Forward {
    pub selection: Selection,
    pub affordance: Affordance,
    pub actor: ActorOutput,
    pub global: Tensor,
    /// (B, language): the instruction feature the heads read (Selection's weighted mix
    /// or the labelled instruction's, per `heads_instruction`).
    pub weighted: Tensor,
    /// Per sample: the point the actor read, and its coordinates.
    pub contact_index: Vec<usize>,
    pub contact_xyz: Vec<[f32; 3]>,
    /// Per sample: the verb and noun that keyed the prompts (None without the module).
    pub labels: Option<Vec<Labels>>,
    /// Per sample: the instruction index the labels came from.
    pub labelled_instruction: Vec<usize>,
}

pub struct Policy {
    pub config: PolicyConfig,
    pub text: TextEncoder,
    pub pointnet: PointNet2,
    state_mlp: Mlp,
    instruction_proj: Mlp,
    instruction_out: Linear,
    goal_proj: Mlp,
    goal_out: Linear,
    /// Selection's key of an instruction's position in the episode's list.
    position_keys: Embedding,
    /// Selection's key of the actions taken so far (`progress_input`).
    progress_keys: Option<Embedding>,
    selection: InstructionSelection,
    affordance: AffordanceNet,
    actor: ActorNet,
    pub prompt: Option<PromptBases>,
    pub lexicon: Lexicon,
    /// Unit text features of the label names (fallback lookup, alignment targets), from
    /// the encoder without its soft prompt: constants of the run.
    pub verb_features: Vec<Vec<f32>>,
    pub noun_features: Vec<Vec<f32>>,
    device: Device,
    /// What the layers compute in (`--dtype`): the weights stay f32 and are cast at use
    /// (mixed precision); the outputs come back as f32.
    dtype: DType,
}

impl Policy {
    /// Builds the trainable parts from `vb` around an already loaded text encoder.
    pub fn new(config: &PolicyConfig, text: TextEncoder, lexicon: Lexicon, vb: VarBuilder) -> Result<Self> {
        let device = vb.device().clone();
        let t = text.hidden_size();
        let pointnet = PointNet2::new(&config.pointnet, vb.pp("pointnet"))?;
        let (g, p) = (
            config.pointnet.global_feature_size(),
            config.pointnet.point_feature_size(),
        );
        let l = config.language;
        let s = config.state;
        let prompt = if config.prompt_module {
            if lexicon.verbs.labels.is_empty() || lexicon.nouns.labels.is_empty() {
                return Err(PolicyError::Invalid(
                    "the prompt module needs a lexicon with verbs and nouns".into(),
                ));
            }
            Some(PromptBases::new(
                &PromptConfig {
                    verbs: lexicon.verbs.labels.len(),
                    nouns: lexicon.nouns.labels.len(),
                    size: config.prompt_size,
                    text: t,
                    action: config.actor_hidden,
                    global: g,
                    temperature: config.temperature,
                },
                vb.pp("prompt"),
            )?)
        } else {
            None
        };
        let ps = if prompt.is_some() { config.prompt_size } else { 0 };
        let goal_width = if config.heads_read_goal { l } else { 0 };
        let selection = InstructionSelection::new(
            &SelectionConfig {
                global: g,
                language: l,
                state: s,
                hidden: config.selection_hidden,
            },
            vb.pp("selection"),
        )?;
        let affordance = AffordanceNet::new(
            &AffordanceConfig {
                point: p,
                context: s + l + goal_width + ps,
                hidden: config.affordance_hidden,
            },
            vb.pp("affordance"),
        )?;
        let actor = ActorNet::new(
            &ActorConfig {
                input: p + 3 + g + s + l + goal_width + 2 * ps,
                hidden: config.actor_hidden,
                rotation_bins: config.rotation_bins,
            },
            vb.pp("actor"),
        )?;
        let mut policy = Policy {
            config: config.clone(),
            state_mlp: Mlp::new(4, &[s, s], vb.pp("state"))?,
            instruction_proj: Mlp::new(t, &[2 * l], vb.pp("instruction_proj"))?,
            instruction_out: linear(2 * l, l, vb.pp("instruction_out"))?,
            goal_proj: Mlp::new(t, &[2 * l], vb.pp("goal_proj"))?,
            goal_out: linear(2 * l, l, vb.pp("goal_out"))?,
            position_keys: embedding(config.max_instructions.max(1), l, vb.pp("position_keys"))?,
            progress_keys: if config.progress_input {
                Some(embedding(
                    config.max_instructions.max(1),
                    s,
                    vb.pp("progress_keys"),
                )?)
            } else {
                None
            },
            text,
            pointnet,
            selection,
            affordance,
            actor,
            prompt,
            lexicon,
            verb_features: Vec::new(),
            noun_features: Vec::new(),
            device,
            dtype: DType::F32,
        };
        if policy.prompt.is_some() {
            let enc = |labels: &[String]| -> Result<Vec<Vec<f32>>> {
                Ok(policy.text.encode_plain(labels)?.to_vec2::<f32>()?)
            };
            policy.verb_features = enc(&policy.lexicon.verbs.labels)?;
            policy.noun_features = enc(&policy.lexicon.nouns.labels)?;
        }
        Ok(policy)
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Computes in `dtype` from now on (f32, bf16 or f16); weights and outputs stay f32.
    pub fn set_compute_dtype(&mut self, dtype: DType) {
        self.dtype = dtype;
    }

    pub fn compute_dtype(&self) -> DType {
        self.dtype
    }

    fn state_tensor(&self, obs: &[&Observation]) -> Result<Tensor> {
        let flat: Vec<f32> = obs.iter().flat_map(|o| o.state).collect();
        Ok(Tensor::from_vec(flat, (obs.len(), 4), &self.device)?)
    }

    /// Each observation's sampling and grouping (in parallel).
    pub fn geometry(&self, observations: &[&Observation]) -> Vec<Geometry> {
        observations
            .par_iter()
            .map(|o| {
                let xyz: Vec<[f32; 3]> = o.cloud.iter().map(|p| [p[0], p[1], p[2]]).collect();
                self.config.pointnet.geometry(&xyz)
            })
            .collect()
    }

    /// The forward pass; `geometry` is computed here when not given.
    pub fn forward(&self, batch: &BatchInput<'_>) -> Result<Forward> {
        let geometry = self.geometry(batch.observations);
        self.forward_with(batch, &geometry)
    }

    pub fn forward_with(&self, batch: &BatchInput<'_>, geometry: &[Geometry]) -> Result<Forward> {
        let b = batch.observations.len();
        let clouds: Vec<&[[f32; 6]]> = batch.observations.iter().map(|o| o.cloud.as_slice()).collect();
        let cfg = &self.config;
        let dt = self.dtype;
        let cloud = Cloud::new(&clouds, &|p| cfg.normalise(p), &self.device)?;
        let points = self.pointnet.forward(&cloud, geometry, dt)?;
        let state = self
            .state_mlp
            .forward(&self.state_tensor(batch.observations)?.to_dtype(dt)?)?;

        // The frozen sentence encoder runs in f32 (its features are cached); they enter in `dt`.
        let text = match batch.encoded {
            // A cache's features are made on the host (a no-op on the CPU).
            Some(t) => t.to_device(&self.device)?,
            None => self.text.encode(batch.texts)?, // (U, T)
        }
        .to_dtype(dt)?;
        let instr_all = self
            .instruction_out
            .forward(&self.instruction_proj.forward(&text)?)?; // (U, L)
        let goal_all = self.goal_out.forward(&self.goal_proj.forward(&text)?)?;
        let goal_idx = Tensor::from_vec(
            batch.goal.iter().map(|&i| i as u32).collect::<Vec<_>>(),
            b,
            &self.device,
        )?;
        let goal = goal_all.index_select(&goal_idx, 0)?;
        let smax = batch.instructions.iter().map(Vec::len).max().unwrap_or(0);
        if smax == 0 {
            return Err(PolicyError::Invalid(
                "a sample has no fine-grained instructions".into(),
            ));
        }
        let mut idx = Vec::with_capacity(b * smax);
        let mut pad = Vec::with_capacity(b * smax);
        let mut positions = Vec::with_capacity(b * smax);
        for ins in batch.instructions {
            if ins.is_empty() {
                return Err(PolicyError::Invalid(
                    "a sample has no fine-grained instructions".into(),
                ));
            }
            for j in 0..smax {
                idx.push(ins.get(j).copied().unwrap_or(ins[0]) as u32);
                pad.push(if j < ins.len() { 0f32 } else { -1e4 });
                positions.push(j.min(cfg.max_instructions.max(1) - 1) as u32);
            }
        }
        let idx_t = Tensor::from_vec(idx, b * smax, &self.device)?;
        let instructions = instr_all
            .index_select(&idx_t, 0)?
            .reshape((b, smax, self.config.language))?;
        let pad_t = Tensor::from_vec(pad, (b, smax), &self.device)?.to_dtype(dt)?;
        let positions_t = Tensor::from_vec(positions, b * smax, &self.device)?;
        let position_keys = self
            .position_keys
            .lookup(&positions_t, dt)?
            .reshape((b, smax, cfg.language))?;
        if batch.progress.len() != b {
            return Err(PolicyError::Invalid(format!(
                "{} progress counts for {b} observations",
                batch.progress.len()
            )));
        }
        // Selection's state: the agent state, plus the actions taken when it reads them.
        let selection_state = match &self.progress_keys {
            Some(keys) => {
                let last = cfg.max_instructions.max(1) - 1;
                let done: Vec<u32> = batch.progress.iter().map(|&k| k.min(last) as u32).collect();
                (&state + keys.lookup(&Tensor::from_vec(done, b, &self.device)?, dt)?)?
            }
            None => state.clone(),
        };
        let selection = self.selection.forward(
            &points.global,
            &goal,
            &selection_state,
            &instructions,
            &position_keys,
            &pad_t,
        )?;

        // Which instruction keys the prompts: the selected one (inference), or in
        // training the true one where the schedule says so.
        let selected: Vec<usize> = {
            let w = selection.weights.to_dtype(DType::F32)?.to_vec2::<f32>()?;
            w.iter()
                .zip(batch.instructions)
                .map(|(row, ins)| best_point(&row[..ins.len()]))
                .collect()
        };
        let labelled_instruction: Vec<usize> = match &batch.teacher {
            Some(t) => (0..b)
                .map(|i| if t.true_prompt[i] { t.step[i] } else { selected[i] })
                .collect(),
            None => selected,
        };
        let weighted = match cfg.heads_instruction {
            HeadsInstruction::Weighted => selection.weighted.clone(),
            HeadsInstruction::Selected => {
                let rows: Vec<u32> = (0..b)
                    .map(|i| batch.instructions[i][labelled_instruction[i]] as u32)
                    .collect();
                instr_all.index_select(&Tensor::from_vec(rows, b, &self.device)?, 0)?
            }
        };
        let mut labels = None;
        let mut afford_ctx = vec![state.clone(), weighted.clone()];
        if cfg.heads_read_goal {
            afford_ctx.push(goal.clone());
        }
        let mut actor_extra = Vec::new();
        if let Some(prompt) = &self.prompt {
            let text_host = text.detach().to_dtype(DType::F32)?.to_vec2::<f32>()?;
            let parsed: Vec<Labels> = (0..b)
                .map(|i| {
                    let u = batch.instructions[i][labelled_instruction[i]];
                    self.lexicon.parse(
                        &batch.texts[u],
                        &text_host[u],
                        &self.verb_features,
                        &self.noun_features,
                    )
                })
                .collect();
            let verbs: Vec<u32> = parsed.iter().map(|((v, _), _)| *v as u32).collect();
            let nouns: Vec<u32> = parsed.iter().map(|(_, (n, _))| *n as u32).collect();
            let verbs_t = Tensor::from_vec(verbs, b, &self.device)?;
            let nouns_t = Tensor::from_vec(nouns, b, &self.device)?;
            afford_ctx.push(prompt.perception_prompt(&nouns_t, dt)?);
            actor_extra.push(prompt.action_prompt(&verbs_t, dt)?);
            labels = Some(parsed);
        }
        let affordance = self
            .affordance
            .forward(&points.per_point, &Tensor::cat(&afford_ctx, 1)?)?;

        let xyz_of = |i: usize, k: usize| {
            let p = batch.observations[i].cloud[k];
            [p[0], p[1], p[2]]
        };
        let (contact_index, contact_xyz): (Vec<usize>, Vec<[f32; 3]>) = match &batch.teacher {
            Some(t) => (0..b)
                .map(|i| {
                    let k = nearest_point(&batch.observations[i].cloud, &t.contact[i]);
                    (k, xyz_of(i, k))
                })
                .unzip(),
            None => {
                let logits = affordance.logits.to_dtype(DType::F32)?.to_vec2::<f32>()?;
                (0..b)
                    .map(|i| {
                        let k = best_point(&logits[i]);
                        (k, xyz_of(i, k))
                    })
                    .unzip()
            }
        };
        let contact_norm: Vec<f32> = contact_xyz.iter().flat_map(|&c| cfg.normalise(c)).collect();
        let contact_norm = Tensor::from_vec(contact_norm, (b, 3), &self.device)?.to_dtype(dt)?;
        let contact_feat = crate::pointnet::gather_rows(
            &points.per_point,
            &contact_index.iter().map(|&k| k as u32).collect::<Vec<_>>(),
            1,
        )?
        .squeeze(1)?;
        let mut actor_in = vec![
            contact_feat,
            contact_norm,
            points.global.clone(),
            state,
            weighted.clone(),
        ];
        if cfg.heads_read_goal {
            actor_in.push(goal);
        }
        actor_in.extend(actor_extra);
        let actor = self.actor.forward(&Tensor::cat(&actor_in, 1)?)?;
        // The losses and the decoding read f32 (a no-op when computing in f32).
        let f32 = |t: &Tensor| t.to_dtype(DType::F32);
        Ok(Forward {
            selection: Selection {
                logits: f32(&selection.logits)?,
                weights: f32(&selection.weights)?,
                weighted: f32(&selection.weighted)?,
            },
            affordance: Affordance {
                logits: f32(&affordance.logits)?,
                features: f32(&affordance.features)?,
            },
            actor: ActorOutput {
                offset: f32(&actor.offset)?,
                rotation: f32(&actor.rotation)?,
                gripper: f32(&actor.gripper)?,
                collision: f32(&actor.collision)?,
                features: f32(&actor.features)?,
            },
            global: f32(&points.global)?,
            weighted: f32(&weighted)?,
            contact_index,
            contact_xyz,
            labels,
            labelled_instruction,
        })
    }

    /// The label features as a tensor (alignment targets).
    pub fn verb_feature_tensor(&self) -> Result<Tensor> {
        let rows = self.verb_features.len();
        let cols = self.text.hidden_size();
        let flat: Vec<f32> = self.verb_features.iter().flatten().copied().collect();
        Ok(Tensor::from_vec(flat, (rows, cols), &self.device)?)
    }
}

/// The policy's lifecycle (LeRobot's policy class, in small): build it around a text
/// encoder, load a trained run, save its configuration and lexicon.
impl Policy {
    /// Builds a policy: text encoder from `encoder_dir`, the rest from `varmap` (fresh, or
    /// to be overwritten by loaded weights).
    pub fn build(
        config: &PolicyConfig,
        encoder_dir: &Path,
        lexicon: Lexicon,
        varmap: &VarMap,
        device: &Device,
    ) -> Result<Policy> {
        let vb = VarBuilder::from_varmap(varmap, DType::F32, device);
        let text = TextEncoder::load(encoder_dir, config.soft_prompt, vb.pp("text"))?;
        Policy::new(config, text, lexicon, vb)
    }

    /// Loads a trained run (`config.json`, `lexicon.json`, `model.safetensors`) onto `device`.
    pub fn load(run: &Path, text_encoder: Option<&Path>, device: &Device) -> Result<Policy> {
        let config: PolicyConfig = read_json(&run.join("config.json"))?;
        if config.format != config::FORMAT {
            return Err(PolicyError::File {
                path: run.join("config.json"),
                message: format!("format {:?}, expected {:?}", config.format, config::FORMAT),
            });
        }
        config.validate().map_err(|message| PolicyError::File {
            path: run.join("config.json"),
            message,
        })?;
        let lexicon: Lexicon = read_json(&run.join("lexicon.json"))?;
        let encoder = nrvlm_nn::text::locate(text_encoder)?;
        let mut varmap = VarMap::new();
        let policy = Policy::build(&config, &encoder, lexicon, &varmap, device)?;
        load_run_weights(&mut varmap, run)?;
        Ok(policy)
    }

    /// Writes the run's `config.json` and `lexicon.json` (the weights go with the run
    /// folder's checkpoints).
    pub fn save_config(&self, run: &RunFolder) -> Result<()> {
        run.write_json("config.json", &self.config)?;
        run.write_json("lexicon.json", &self.lexicon)?;
        Ok(())
    }
}

/// This model in the registry ([`crate::models::MODELS`]).
pub const MODEL: crate::models::Model = crate::models::Model {
    format: config::FORMAT,
    methods: &[(
        "naturalvlm",
        "The NaturalVLM policy (point clouds, Instruction Selection, affordance, prompts).",
    )],
    open: run::open,
    train: train::train_request,
};
