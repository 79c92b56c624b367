//! Training the I-BC baseline ([`crate::ibc`]) under the NaturalVLM policy's rules: the
//! train split of the training tasks, task-balanced batches drawn from `(seed, step)`
//! ([`crate::batch::Sampler`]), AdamW under warmup and cosine decay
//! ([`crate::train::Schedule::learning_rate`]), the frozen MiniLM features of the goal
//! and (for + F) of one of each step's references, drawn per sample; a JSONL log and
//! checkpoints in a [`RunFolder`], and resume that continues exactly where a run stopped.

use std::path::PathBuf;
use std::time::Instant;

use candle_core::{Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use nrvlm_core::Rng;
use nrvlm_nn::init::init_varmap;
use nrvlm_nn::text::TextEncoder;
use nrvlm_nn::{AdamW, RunFolder};
use nrvlm_sim::dataset::reader::RecordedEpisode;
use nrvlm_sim::episode::read_episode;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::batch::{Sampler, TextCache};
use crate::data::{episodes, observation_frame, InstructionSource};
use crate::error::{PolicyError, Result};
use crate::ibc::{Ibc, IbcConfig, IbcInput, IbcTargets};
use crate::images::RgbdImages;
use crate::rotation::{to_xyzw, unit, EulerBins};
use crate::train::{data_fingerprint, train_tasks, Schedule};

#[derive(Clone, Debug)]
pub struct IbcTrainOptions {
    pub data: PathBuf,
    pub out: PathBuf,
    pub config: IbcConfig,
    pub steps: u64,
    pub batch: usize,
    pub seed: u64,
    pub learning_rate: f64,
    pub warmup: u64,
    pub text_encoder: PathBuf,
    pub tasks: Vec<String>,
    pub checkpoint_every: u64,
    pub log_every: u64,
    pub stop_after: Option<u64>,
    /// Validation every this many steps (and at the run's end), on the val split's first
    /// `val_episodes_per_task` episodes of each training task.
    pub val_every: u64,
    pub val_episodes_per_task: usize,
    pub device: Device,
    /// What it computes in (`--dtype`): f32, or bf16 / f16 with f32 weights and moments.
    pub dtype: candle_core::DType,
    /// Only the first N train episodes of each task (`bench`); None: all.
    pub episodes_per_task: Option<usize>,
}

/// `checkpoint/state.json` of an I-BC run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IbcTrainState {
    pub format: String,
    pub steps_done: u64,
    pub steps: u64,
    pub seed: u64,
    pub batch: usize,
    pub learning_rate: f64,
    pub warmup: u64,
    pub data_fingerprint: String,
    pub tasks: Vec<String>,
}

/// One line of `train-log.jsonl` (means over the lines' steps).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IbcLogLine {
    pub step: u64,
    pub loss: f64,
    pub position: f64,
    pub rotation: f64,
    pub gripper: f64,
    pub collision: f64,
    pub selection: f64,
    pub learning_rate: f64,
    pub samples_per_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub val: Option<IbcValidation>,
}

/// The validation figures logged every `val_every` steps: the val split's first episodes
/// of each training task, texts drawn once, the model as at inference (+ F: the arg-max
/// instruction).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IbcValidation {
    pub samples: usize,
    pub loss: f64,
    pub selection_accuracy: f64,
    pub position_error_m: f64,
    pub rotation_error_deg: f64,
    pub gripper_accuracy: f64,
    pub collision_accuracy: f64,
}

/// The forward pass and losses of a batch; `teacher`: + F conditions on the true steps
/// (training) rather than its own selection (inference, validation).
fn forward_and_loss(
    model: &Ibc,
    b: &Batch,
    teacher: bool,
) -> Result<(crate::ibc::IbcForward, crate::ibc::IbcLosses)> {
    let fwd = model.forward(&IbcInput {
        images: &b.images,
        goal: &b.goal,
        state: &b.state,
        instructions: b.instructions.as_ref().map(|(i, p, g)| (i, p, g)),
        teacher: teacher.then_some(b.teacher.as_slice()),
    })?;
    let losses = model.loss(
        &fwd,
        &IbcTargets {
            position: &b.position,
            rotation: &b.rotation,
            gripper_open: &b.gripper,
            ignore_collisions: &b.collision,
            step: &b.step,
        },
    )?;
    Ok((fwd, losses))
}

fn validate(model: &Ibc, d: &Data<'_>, seed: u64) -> Result<IbcValidation> {
    let mut v = IbcValidation::default();
    let mut loss_sum = 0.0;
    for (c, chunk) in d.samples.chunks(32).enumerate() {
        let chosen: Vec<&IbcSample> = chunk.iter().collect();
        let mut rng = Rng::named(seed, &format!("ibc-validation{c}"));
        let b = assemble(d, &chosen, &mut rng)?;
        let (fwd, losses) = forward_and_loss(model, &b, false)?;
        loss_sum += f64::from(losses.total.to_scalar::<f32>()?) * chosen.len() as f64;
        let position = fwd.position.to_vec2::<f32>()?;
        let bins = fwd.rotation.argmax(2)?.to_vec2::<u32>()?;
        let gripper = fwd.gripper.argmax(1)?.to_vec1::<u32>()?;
        let collision = fwd.collision.argmax(1)?.to_vec1::<u32>()?;
        for (i, s) in chosen.iter().enumerate() {
            let p = d
                .cfg
                .denormalise([position[i][0], position[i][1], position[i][2]]);
            let err: f32 = (0..3).map(|j| (p[j] - s.position[j]).powi(2)).sum();
            v.position_error_m += f64::from(err.sqrt());
            let q = d
                .euler
                .decode([bins[i][0] as usize, bins[i][1] as usize, bins[i][2] as usize]);
            v.rotation_error_deg += q.angle_to(&unit(s.quaternion)).to_degrees();
            v.gripper_accuracy += f64::from(u8::from(gripper[i] == b.gripper[i]));
            v.collision_accuracy += f64::from(u8::from(collision[i] == b.collision[i]));
            if let Some((_, sel)) = &fwd.selection {
                v.selection_accuracy += f64::from(u8::from(sel[i] == s.step));
            }
        }
        v.samples += chosen.len();
    }
    let n = v.samples.max(1) as f64;
    v.loss = loss_sum / n;
    v.position_error_m /= n;
    v.rotation_error_deg /= n;
    v.gripper_accuracy /= n;
    v.collision_accuracy /= n;
    v.selection_accuracy /= n;
    Ok(v)
}

/// What `train --method ibc|ibc-f` prints and writes as `train.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct IbcTrainReport {
    pub method: String,
    pub data: String,
    pub tasks: Vec<String>,
    pub episodes: usize,
    pub samples: usize,
    pub steps: u64,
    pub batch: usize,
    pub seed: u64,
    pub trainable_parameters: usize,
    pub load_seconds: f64,
    pub train_seconds: f64,
    pub samples_per_s: f64,
    pub final_loss: f64,
    /// `--dtype` when not f32 (bf16 / f16 compute, f32 weights).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compute_dtype: Option<String>,
}

/// A report's `compute_dtype`: None for f32 (reports before `--dtype` read the same).
pub(crate) fn dtype_name(dtype: candle_core::DType) -> Option<String> {
    (dtype != candle_core::DType::F32).then(|| dtype.as_str().to_string())
}

/// One step of one training episode: what the cameras saw when the step began and the
/// keyframe action that ends it.
pub struct IbcSample {
    pub episode: usize,
    pub step: usize,
    pub images: RgbdImages,
    /// Gripper open, then its position (metres).
    pub state: [f32; 4],
    pub position: [f32; 3],
    pub quaternion: [f32; 4],
    pub gripper_open: bool,
    pub ignore_collisions: bool,
}

/// Every step of `episodes` (in parallel, order kept).
pub fn load_ibc_samples(
    episodes: &[RecordedEpisode],
    cfg: &IbcConfig,
    progress: &(dyn Fn() + Sync),
) -> Result<Vec<IbcSample>> {
    let per: Vec<Result<Vec<IbcSample>>> = episodes
        .par_iter()
        .enumerate()
        .map(|(e, ep)| {
            let (_, low_dim) = read_episode(&ep.dir).map_err(|err| PolicyError::File {
                path: ep.dir.clone(),
                message: err.to_string(),
            })?;
            let steps = &ep.meta.steps;
            let mut out = Vec::with_capacity(steps.len());
            for (k, s) in steps.iter().enumerate() {
                let frame = observation_frame(steps, k);
                let rec = low_dim.get(frame).ok_or_else(|| PolicyError::File {
                    path: ep.dir.join("low_dim.jsonl"),
                    message: format!("no line for frame {frame}"),
                })?;
                let (p, q) = (s.action.pose.position, s.action.pose.quaternion);
                out.push(IbcSample {
                    episode: e,
                    step: k,
                    images: RgbdImages::recorded(ep, frame, &cfg.cameras, cfg.image_size)?,
                    state: crate::observe::state(rec.gripper_open, &(&rec.gripper_pose).into()),
                    position: [p[0] as f32, p[1] as f32, p[2] as f32],
                    quaternion: [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32],
                    gripper_open: s.action.gripper_open,
                    ignore_collisions: s.action.ignore_collisions,
                });
            }
            progress();
            Ok(out)
        })
        .collect();
    let mut all = Vec::new();
    for p in per {
        all.extend(p?);
    }
    Ok(all)
}

/// The model's state input: gripper open, then its position normalised like the targets.
pub fn state_input(cfg: &IbcConfig, state: [f32; 4]) -> [f32; 4] {
    let p = cfg.normalise([state[1], state[2], state[3]]);
    [state[0], p[0], p[1], p[2]]
}

/// A batch's inputs and targets, built on the host from `(seed, step)` only.
struct Batch {
    images: Tensor,
    goal: Tensor,
    state: Tensor,
    instructions: Option<(Tensor, Tensor, Tensor)>,
    teacher: Vec<usize>,
    position: Tensor,
    rotation: Vec<[u32; 3]>,
    gripper: Vec<u32>,
    collision: Vec<u32>,
    step: Vec<u32>,
}

struct Data<'a> {
    cfg: &'a IbcConfig,
    episodes: &'a [RecordedEpisode],
    refs: &'a InstructionSource,
    samples: &'a [IbcSample],
    sampler: Option<&'a Sampler>,
    texts: &'a TextCache,
    euler: &'a EulerBins,
    device: &'a Device,
}

fn make_batch(d: &Data<'_>, n: usize, seed: u64, step: u64) -> Result<Batch> {
    let mut rng = Rng::named(seed, &format!("ibc-batch{step}"));
    let sampler = d
        .sampler
        .ok_or_else(|| PolicyError::Invalid("no sampler for this data".into()))?;
    let chosen: Vec<&IbcSample> = sampler
        .draw(&mut rng, n)
        .into_iter()
        .map(|i| &d.samples[i])
        .collect();
    assemble(d, &chosen, &mut rng)
}

/// The batch of `chosen`, its texts drawn from `rng`.
fn assemble(d: &Data<'_>, chosen: &[&IbcSample], rng: &mut Rng) -> Result<Batch> {
    let b = chosen.len();
    let images = RgbdImages::batch(&chosen.iter().map(|s| &s.images).collect::<Vec<_>>(), d.device)?;
    let goals: Vec<String> = chosen
        .iter()
        .map(|s| d.episodes[s.episode].meta.description.clone())
        .collect();
    let goal = d.texts.tensor(&goals, 0.0, rng, d.device)?;
    let state: Vec<f32> = chosen.iter().flat_map(|s| state_input(d.cfg, s.state)).collect();
    let instructions = if d.cfg.fine_grained {
        // One reference of each of the episode's steps, drawn per sample.
        let most = chosen
            .iter()
            .map(|s| d.episodes[s.episode].steps())
            .max()
            .unwrap_or(1);
        let mut texts = Vec::with_capacity(b * most);
        let mut pad = Vec::with_capacity(b * most);
        for s in chosen {
            let ep = &d.episodes[s.episode];
            for k in 0..most {
                if k < ep.steps() {
                    let all = d.refs.all(ep, k)?;
                    texts.push(all[rng.below(all.len())].clone());
                    pad.push(0f32);
                } else {
                    texts.push(ep.meta.description.clone());
                    pad.push(-1e4);
                }
            }
        }
        let features = d.texts.tensor(&texts, 0.0, rng, d.device)?;
        let width = features.dim(1)?;
        let progress: Vec<f32> = chosen
            .iter()
            .map(|s| s.step as f32 / d.cfg.max_instructions as f32)
            .collect();
        Some((
            features.reshape((b, most, width))?,
            Tensor::from_vec(pad, (b, most), d.device)?,
            Tensor::from_vec(progress, (b, 1), d.device)?,
        ))
    } else {
        None
    };
    let position: Vec<f32> = chosen.iter().flat_map(|s| d.cfg.normalise(s.position)).collect();
    Ok(Batch {
        images,
        goal,
        state: Tensor::from_vec(state, (b, 4), d.device)?,
        instructions,
        teacher: chosen.iter().map(|s| s.step).collect(),
        position: Tensor::from_vec(position, (b, 3), d.device)?,
        rotation: chosen
            .iter()
            .map(|s| d.euler.encode(&unit(s.quaternion)))
            .collect(),
        gripper: chosen.iter().map(|s| u32::from(s.gripper_open)).collect(),
        collision: chosen.iter().map(|s| u32::from(s.ignore_collisions)).collect(),
        step: chosen.iter().map(|s| s.step as u32).collect(),
    })
}

pub fn train_ibc(
    opts: &IbcTrainOptions,
    progress: &(dyn Fn(&str, u64, u64) + Sync),
) -> Result<IbcTrainReport> {
    let start = Instant::now();
    let tasks = train_tasks(&opts.tasks);
    let mut cfg = opts.config.clone();
    cfg.validate().map_err(PolicyError::Invalid)?;
    let mut eps = episodes(&opts.data, "train", &tasks)?;
    if let Some(n) = opts.episodes_per_task {
        let mut kept = Vec::new();
        for t in &tasks {
            kept.extend(eps.iter().filter(|e| &e.meta.task == t).take(n).cloned());
        }
        eps = kept;
    }
    let refs = InstructionSource::references(&eps)?;
    let done = std::sync::atomic::AtomicU64::new(0);
    let total = eps.len() as u64;
    let samples = load_ibc_samples(&eps, &cfg, &|| {
        let d = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress("loading train", d, total);
    })?;
    if let Some(s) = samples.iter().find(|s| s.step >= cfg.max_instructions) {
        return Err(PolicyError::Invalid(format!(
            "{}: step {} is past the model's {} instruction positions",
            eps[s.episode].id, s.step, cfg.max_instructions
        )));
    }
    let mut val_eps = Vec::new();
    for t in &tasks {
        let all = episodes(&opts.data, "val", std::slice::from_ref(t))?;
        val_eps.extend(all.into_iter().take(opts.val_episodes_per_task));
    }
    let val_refs = InstructionSource::references(&val_eps)?;
    let val_samples = load_ibc_samples(&val_eps, &cfg, &|| {})?;
    // The position head ends in tanh: a target outside the bounds could never be reached.
    if let Some(s) = samples
        .iter()
        .find(|s| (0..3).any(|i| !(cfg.bounds_min[i]..=cfg.bounds_max[i]).contains(&s.position[i])))
    {
        return Err(PolicyError::Invalid(format!(
            "{} step {}: the target position {:?} is outside the model's bounds {:?}..{:?}",
            eps[s.episode].id, s.step, s.position, cfg.bounds_min, cfg.bounds_max
        )));
    }
    let rotations: Vec<_> = samples.iter().map(|s| unit(s.quaternion)).collect();
    cfg.rotation_frame = to_xyzw(&EulerBins::fit(&rotations));
    let euler = EulerBins::new(cfg.rotation_bins, cfg.rotation_frame);

    let run = RunFolder::open(&opts.out)?;
    let encoder = TextEncoder::load_frozen(&opts.text_encoder)?;
    cfg.language = encoder.hidden_size();
    let mut texts: Vec<String> = eps
        .iter()
        .chain(&val_eps)
        .map(|e| e.meta.description.clone())
        .collect();
    if cfg.fine_grained {
        for (e, source) in eps
            .iter()
            .map(|e| (e, &refs))
            .chain(val_eps.iter().map(|e| (e, &val_refs)))
        {
            for k in 0..e.steps() {
                texts.extend(source.all(e, k)?.iter().cloned());
            }
        }
    }
    let cache = TextCache::load_or_build(
        run.dir(),
        &opts.text_encoder.display().to_string(),
        &encoder,
        texts,
        &|d, t| progress("encoding texts", d as u64, t as u64),
    )?;
    let sample_episodes: Vec<usize> = samples.iter().map(|s| s.episode).collect();
    let sampler = Sampler::by_episode(&sample_episodes, &eps)?;
    let load_seconds = start.elapsed().as_secs_f64();

    let mut varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, candle_core::DType::F32, &opts.device);
    let mut model = Ibc::new(&cfg, vb.pp("ibc"))?;
    model.set_compute_dtype(opts.dtype);
    init_varmap(&varmap, opts.seed)?;
    let mut optim = AdamW::new(&varmap, opts.learning_rate)?;
    let state = IbcTrainState {
        format: crate::ibc::FORMAT.into(),
        steps_done: 0,
        steps: opts.steps,
        seed: opts.seed,
        batch: opts.batch,
        learning_rate: opts.learning_rate,
        warmup: opts.warmup,
        data_fingerprint: data_fingerprint(&eps, &refs),
        tasks: tasks.clone(),
    };
    let mut steps_done = 0;
    if let Some(saved) = run.saved_state::<IbcTrainState>()? {
        let mut cmp = saved.clone();
        cmp.steps_done = 0;
        if cmp != state {
            return Err(PolicyError::Invalid(format!(
                "{}: the checkpoint was made with other options (steps, seed, batch, learning rate, \
                 warmup, data or tasks); use another --out or the same options",
                run.state_path().display()
            )));
        }
        let saved_cfg: IbcConfig = crate::error::read_json(&opts.out.join("config.json"))?;
        if saved_cfg != cfg {
            return Err(PolicyError::Invalid(format!(
                "{}: the run was made with another model configuration",
                opts.out.join("config.json").display()
            )));
        }
        run.load_checkpoint(&mut varmap, &mut optim, saved.steps_done)?;
        steps_done = saved.steps_done;
        run.keep_log_lines(|l| serde_json::from_str::<IbcLogLine>(l).is_ok_and(|x| x.step <= steps_done))?;
    } else {
        run.write_log::<IbcLogLine>(&[])?;
    }
    run.write_json("config.json", &cfg)?;

    let data = Data {
        cfg: &cfg,
        episodes: &eps,
        refs: &refs,
        samples: &samples,
        sampler: Some(&sampler),
        texts: &cache,
        euler: &euler,
        device: &opts.device,
    };
    let val_data = Data {
        cfg: &cfg,
        episodes: &val_eps,
        refs: &val_refs,
        samples: &val_samples,
        sampler: None,
        texts: &cache,
        euler: &euler,
        device: &opts.device,
    };
    let schedule = Schedule {
        warmup: opts.warmup,
        ..Schedule::default()
    };
    let train_start = Instant::now();
    let mut trained = 0usize;
    let mut sums = IbcLogLine::default();
    let mut in_window = 0u64;
    let mut window = Instant::now();
    let mut last_loss = f64::NAN;
    let end = opts.stop_after.map_or(opts.steps, |s| s.min(opts.steps));
    for step in steps_done..end {
        let b = make_batch(&data, opts.batch, opts.seed, step)?;
        let (_, losses) = forward_and_loss(&model, &b, true)?;
        let loss = f64::from(losses.total.to_scalar::<f32>()?);
        if !loss.is_finite() {
            return Err(PolicyError::Invalid(format!(
                "step {step}: the loss is not finite"
            )));
        }
        optim.lr = schedule.learning_rate(opts.learning_rate, step, opts.steps);
        optim.backward_step(&losses.total)?;
        trained += b.teacher.len();
        in_window += 1;
        sums.loss += loss;
        sums.position += f64::from(losses.position);
        sums.rotation += f64::from(losses.rotation);
        sums.gripper += f64::from(losses.gripper);
        sums.collision += f64::from(losses.collision);
        sums.selection += f64::from(losses.selection);
        last_loss = loss;
        let now = step + 1;
        if now % opts.log_every == 0 || now == end || now % opts.val_every == 0 {
            let k = 1.0 / in_window as f64;
            let line = IbcLogLine {
                step: now,
                loss: sums.loss * k,
                position: sums.position * k,
                rotation: sums.rotation * k,
                gripper: sums.gripper * k,
                collision: sums.collision * k,
                selection: sums.selection * k,
                learning_rate: optim.lr,
                samples_per_s: (in_window as usize * opts.batch) as f64
                    / window.elapsed().as_secs_f64().max(1e-9),
                val: if now % opts.val_every == 0 || now == opts.steps {
                    progress("validating", now, opts.steps);
                    Some(validate(&model, &val_data, opts.seed)?)
                } else {
                    None
                },
            };
            run.append_log(&line)?;
            sums = IbcLogLine::default();
            in_window = 0;
            window = Instant::now();
        }
        if now % opts.checkpoint_every == 0 || now == end {
            let mut st = state.clone();
            st.steps_done = now;
            run.save_checkpoint(&varmap, &optim, &st)?;
        }
        progress("training", now, opts.steps);
    }
    let train_seconds = train_start.elapsed().as_secs_f64();
    let report = IbcTrainReport {
        method: if cfg.fine_grained { "ibc-f" } else { "ibc" }.into(),
        data: nrvlm_core::fs::portable_path(&opts.data),
        tasks,
        episodes: eps.len(),
        samples: samples.len(),
        steps: opts.steps,
        batch: opts.batch,
        seed: opts.seed,
        trainable_parameters: varmap.all_vars().iter().map(|v| v.elem_count()).sum(),
        load_seconds,
        train_seconds,
        samples_per_s: trained as f64 / train_seconds.max(1e-9),
        final_loss: last_loss,
        compute_dtype: dtype_name(opts.dtype),
    };
    if end == opts.steps {
        run.write_json("train.json", &report)?;
    }
    Ok(report)
}
