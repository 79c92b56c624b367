//! Training examples for the captioner: one per (episode, step), with its thumbnails, the
//! tokenised high-level instruction and the step's references.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};
use image::RgbImage;
use rayon::prelude::*;
use tokenizers::Tokenizer;

use super::config::Config;
use super::model::Batch;
use crate::error::Result;
use crate::features::{thumbnail, DepthMap};
use crate::query::Mode;
use crate::tokenizer;
use nrvlm_sim::dataset::reader::{self as episodes, RecordedEpisode};

pub struct StepExample {
    pub episode: String,
    pub task: String,
    pub step: usize,
    pub steps: usize,
    /// N x C x S x S.
    pub pixels: Vec<u8>,
    pub instruction: Vec<u32>,
    pub references: Vec<String>,
}

/// Thumbnails of a query's frames, laid out as the model reads them.
pub fn query_pixels(cfg: &Config, frames: &[RgbImage], depth: Option<&[DepthMap]>) -> Vec<u8> {
    let n = cfg.frames_per_query();
    let idx = episodes::uniform_indices(frames.len(), n);
    let mut out = Vec::with_capacity(n * cfg.channels() * cfg.frame_size * cfg.frame_size);
    for i in idx {
        let d = if cfg.use_depth {
            depth.and_then(|d| d.get(i))
        } else {
            None
        };
        let mut t = thumbnail(&frames[i], d, cfg.frame_size);
        if cfg.use_depth && d.is_none() {
            t.extend(std::iter::repeat_n(255, cfg.frame_size * cfg.frame_size));
        }
        out.extend(t);
    }
    out
}

/// The frame numbers a query of `mode` shows for `step`.
pub fn frame_numbers(
    ep: &RecordedEpisode,
    camera: &str,
    mode: Mode,
    step: usize,
    frames: usize,
) -> Result<Vec<usize>> {
    Ok(match mode {
        Mode::Video => episodes::step_frame_numbers(ep, camera, step, frames)?,
        Mode::Image => vec![episodes::first_frame_number(ep, camera)?],
    })
}

/// The frames a query shows: their numbers, RGB images and (when asked) depth maps.
pub struct LoadedFrames {
    pub numbers: Vec<usize>,
    pub rgb: Vec<RgbImage>,
    pub depth: Option<Vec<DepthMap>>,
}

/// Loads the frames a query of `mode` shows for `step` (with depth when asked).
pub fn load_frames(
    ep: &RecordedEpisode,
    camera: &str,
    mode: Mode,
    step: usize,
    frames: usize,
    with_depth: bool,
) -> Result<LoadedFrames> {
    let numbers = frame_numbers(ep, camera, mode, step, frames)?;
    let rgb = numbers
        .iter()
        .map(|&f| crate::features::read_rgb(ep, camera, f))
        .collect::<Result<Vec<_>>>()?;
    let depth = if with_depth {
        Some(
            numbers
                .iter()
                .map(|&f| {
                    let (width, height, metres) = episodes::read_depth(ep, camera, f)?;
                    Ok(DepthMap {
                        width,
                        height,
                        metres,
                    })
                })
                .collect::<Result<Vec<_>>>()?,
        )
    } else {
        None
    };
    Ok(LoadedFrames { numbers, rgb, depth })
}

pub fn instruction_ids(cfg: &Config, tok: &Tokenizer, text: &str) -> Result<Vec<u32>> {
    let mut ids = tokenizer::encode(tok, text)?;
    ids.truncate(cfg.max_instruction_tokens);
    Ok(ids)
}

/// Every step of `split` (training tasks only when `train_tasks_only`) with its references
/// from `<data>/references/<split>.jsonl`.
pub fn load_examples(
    data: &Path,
    split: &str,
    cfg: &Config,
    tok: &Tokenizer,
    train_tasks_only: bool,
) -> Result<Vec<StepExample>> {
    let eps: Vec<RecordedEpisode> = episodes::list_split(data, split, &[])?
        .into_iter()
        .filter(|e| !train_tasks_only || e.is_train_task())
        .collect();
    let mut refs: HashMap<(String, u32), Vec<String>> = HashMap::new();
    for (_, r) in nrvlm_core::records::read_records(&data.join("references").join(format!("{split}.jsonl")))?
    {
        refs.entry((r.episode, r.step)).or_default().push(r.text);
    }
    let per_episode: Vec<Vec<StepExample>> = eps
        .par_iter()
        .map(|ep| {
            let instruction = instruction_ids(cfg, tok, &ep.meta.description)?;
            let mut out = Vec::new();
            for step in 0..ep.steps() {
                let LoadedFrames { rgb, depth, .. } =
                    load_frames(ep, &cfg.camera, cfg.mode, step, cfg.frames, cfg.use_depth)?;
                out.push(StepExample {
                    episode: ep.id.clone(),
                    task: ep.meta.task.clone(),
                    step,
                    steps: ep.steps(),
                    pixels: query_pixels(cfg, &rgb, depth.as_deref()),
                    instruction: instruction.clone(),
                    references: refs
                        .get(&(ep.id.clone(), step as u32))
                        .cloned()
                        .unwrap_or_default(),
                });
            }
            Ok(out)
        })
        .collect::<Result<_>>()?;
    Ok(per_episode.into_iter().flatten().collect())
}

/// A batch of (example, token ids of its target) pairs; `targets` are the ids to predict
/// (the target then EOS) with their mask.
pub fn make_batch(
    cfg: &Config,
    items: &[(&StepExample, Vec<u32>)],
    dev: &Device,
) -> candle_core::Result<(Batch, Tensor, Tensor)> {
    let b = items.len();
    let n = cfg.frames_per_query();
    let s = cfg.frame_size;
    let c = cfg.channels();
    let li = cfg.max_instruction_tokens;
    let lt = items
        .iter()
        .map(|(_, t)| t.len().min(cfg.max_target_tokens - 1) + 1)
        .max()
        .unwrap_or(1);
    let mut pixels = Vec::with_capacity(b * n * c * s * s);
    let (mut step, mut length) = (Vec::with_capacity(b), Vec::with_capacity(b));
    let (mut instr, mut instr_mask) = (Vec::with_capacity(b * li), Vec::with_capacity(b * li));
    let (mut toks, mut targets, mut mask) = (Vec::new(), Vec::new(), Vec::new());
    for (ex, target) in items {
        pixels.extend_from_slice(&ex.pixels);
        step.push(ex.step.min(cfg.max_steps - 1) as u32);
        length.push(ex.steps.min(cfg.max_steps - 1) as u32);
        for i in 0..li {
            instr.push(ex.instruction.get(i).copied().unwrap_or(cfg.pad_token_id));
            instr_mask.push(if i < ex.instruction.len() { 1f32 } else { 0.0 });
        }
        let t = &target[..target.len().min(cfg.max_target_tokens - 1)];
        for i in 0..lt {
            toks.push(if i == 0 {
                cfg.bos_token_id
            } else {
                t.get(i - 1).copied().unwrap_or(cfg.pad_token_id)
            });
            targets.push(match i.cmp(&t.len()) {
                std::cmp::Ordering::Less => t[i],
                std::cmp::Ordering::Equal => cfg.eos_token_id,
                std::cmp::Ordering::Greater => cfg.pad_token_id,
            });
            mask.push(if i <= t.len() { 1f32 } else { 0.0 });
        }
    }
    let batch = Batch {
        pixels: Tensor::from_vec(pixels, (b, n, c, s, s), dev)?,
        step: Tensor::from_vec(step, b, dev)?,
        length: Tensor::from_vec(length, b, dev)?,
        instruction: Tensor::from_vec(instr, (b, li), dev)?,
        instruction_mask: Tensor::from_vec(instr_mask, (b, li), dev)?,
        tokens: Tensor::from_vec(toks, (b, lt), dev)?,
        tokens_mask: Tensor::from_vec(mask.clone(), (b, lt), dev)?,
    };
    Ok((
        batch,
        Tensor::from_vec(targets, (b, lt), dev)?,
        Tensor::from_vec(mask, (b, lt), dev)?,
    ))
}
