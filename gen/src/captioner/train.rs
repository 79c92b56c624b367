//! Training the captioner: teacher forcing on the training tasks' train split, each epoch
//! visiting every step once with one of its references (drawn per epoch), AdamW, a checkpoint at the end of every epoch, and resume from it.
//! Epoch e's shuffle comes from (seed, e), so a resumed run writes the same bytes as one that
//! was never interrupted.

use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use serde::{Deserialize, Serialize};
use tokenizers::Tokenizer;

use super::config::Config;
use super::data::{self, StepExample};
use super::model::{masked_cross_entropy, Captioner};
use crate::error::{read_json, GenError, Result};
use crate::query::Mode;
use crate::tokenizer::{self, BOS, EOS, PAD, UNK};
use nrvlm_core::Rng;
use nrvlm_nn::init::init_varmap;
use nrvlm_nn::{AdamW, RunFolder};

#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub data: PathBuf,
    pub out: PathBuf,
    pub mode: Mode,
    pub epochs: usize,
    pub seed: u64,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub frames: usize,
    pub frame_size: usize,
    pub use_depth: bool,
    pub hidden_size: usize,
    pub layers: usize,
    pub camera: String,
}

/// `checkpoint/state.json`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct TrainState {
    pub epochs_done: usize,
    pub optimizer_steps: u64,
    pub seed: u64,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub data: String,
}

/// One line of `train-log.jsonl`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LogLine {
    pub epoch: usize,
    pub step: u64,
    pub train_loss: f64,
    pub val_loss: Option<f64>,
    pub samples: usize,
    pub samples_per_s: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    pub out: String,
    pub examples: usize,
    pub samples_per_epoch: usize,
    pub epochs: usize,
    pub resumed_from_epoch: usize,
    pub final_train_loss: Option<f64>,
    pub final_val_loss: Option<f64>,
    pub samples_per_s: Option<f64>,
    pub parameters: usize,
    pub seconds: f64,
    /// What ran the training: tool, version, commit, command line.
    pub provenance: nrvlm_core::Provenance,
}

fn train_tokenizer(data: &Path) -> Result<Tokenizer> {
    let refs = nrvlm_core::records::read_records(&data.join("references").join("train.jsonl"))?;
    let mut texts: Vec<String> = refs
        .into_iter()
        .filter(|(_, r)| nrvlm_sim::dataset::reader::is_train_task(r.episode.split('/').next().unwrap_or("")))
        .map(|(_, r)| r.text)
        .collect();
    for t in nrvlm_sim::tasks::ALL {
        if t.group() == nrvlm_sim::task::TaskGroup::Train {
            for v in 0..t.variations() {
                texts.extend(t.descriptions(v));
            }
        }
    }
    if texts.is_empty() {
        return Err(GenError::Invalid(format!(
            "{}: no training references",
            data.display()
        )));
    }
    tokenizer::train_word_level(texts.iter().map(String::as_str), &[PAD, UNK, BOS, EOS], 1)
}

fn mean_loss(
    model: &Captioner,
    cfg: &Config,
    pairs: &[(&StepExample, Vec<u32>)],
    batch: usize,
    dev: &Device,
) -> Result<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for chunk in pairs.chunks(batch) {
        let (b, targets, mask) = data::make_batch(cfg, chunk, dev)?;
        let logits = model.forward(&b)?;
        sum += f64::from(masked_cross_entropy(&logits, &targets, &mask)?.to_scalar::<f32>()?)
            * chunk.len() as f64;
        n += chunk.len();
    }
    Ok(if n == 0 { f64::NAN } else { sum / n as f64 })
}

/// Every (step, reference) pair, tokenised.
fn pairs<'a>(examples: &'a [StepExample], tok: &Tokenizer) -> Result<Vec<(&'a StepExample, Vec<u32>)>> {
    let mut out = Vec::new();
    for ex in examples {
        for r in &ex.references {
            out.push((ex, tokenizer::encode(tok, r)?));
        }
    }
    Ok(out)
}

/// Epoch `epoch`'s samples: every step once, with one of its references drawn from
/// (seed, epoch), in a shuffled order. Indices into `pairs`, whose entries are grouped by step.
fn epoch_order(examples: &[StepExample], seed: u64, epoch: usize) -> Vec<usize> {
    let mut rng = Rng::named(seed, &format!("epoch{epoch}"));
    let mut order = Vec::with_capacity(examples.len());
    let mut first = 0;
    for ex in examples {
        let n = ex.references.len();
        if n > 0 {
            order.push(first + rng.below(n));
        }
        first += n;
    }
    rng.shuffle(&mut order);
    order
}

/// Trains (or resumes) into `opts.out`; `progress(done, total)` is called after every batch.
pub fn train(opts: &TrainOptions, progress: &dyn Fn(u64, u64)) -> Result<TrainReport> {
    let started = Instant::now();
    let dev = Device::Cpu;
    let out = &opts.out;
    let run = RunFolder::open(out)?;
    let resume: Option<TrainState> = run.saved_state()?;
    let (cfg, tok) = if let Some(state) = &resume {
        if state.seed != opts.seed
            || state.batch_size != opts.batch_size
            || state.learning_rate != opts.learning_rate
        {
            return Err(GenError::Invalid(format!(
                "{}: a run with seed {}, batch {}, lr {} is there; resume with the same settings or use another --out",
                out.display(),
                state.seed,
                state.batch_size,
                state.learning_rate
            )));
        }
        let cfg: Config = read_json(&out.join("config.json"))?;
        if cfg.mode != opts.mode {
            return Err(GenError::Invalid(format!(
                "{}: the model there was trained in {} mode",
                out.display(),
                cfg.mode.name()
            )));
        }
        // Every other option that shapes the model must match too: a resume that
        // silently kept the saved ones would not be the run the command asks for.
        let frames = if opts.mode == Mode::Video { opts.frames } else { 1 };
        let differs = [
            ("--frames", cfg.frames.to_string(), frames.to_string()),
            (
                "--frame-size",
                cfg.frame_size.to_string(),
                opts.frame_size.to_string(),
            ),
            ("--depth", cfg.use_depth.to_string(), opts.use_depth.to_string()),
            (
                "--hidden",
                cfg.hidden_size.to_string(),
                opts.hidden_size.to_string(),
            ),
            (
                "--layers",
                cfg.num_hidden_layers.to_string(),
                opts.layers.to_string(),
            ),
            ("--camera", cfg.camera.clone(), opts.camera.clone()),
        ]
        .into_iter()
        .find(|(_, there, here)| there != here);
        if let Some((flag, there, here)) = differs {
            return Err(GenError::Invalid(format!(
                "{}: the run there has {flag} {there}, this command {flag} {here}; resume with the same \
                 settings or use another --out",
                out.display()
            )));
        }
        (cfg, tokenizer::load(&out.join("tokenizer.json"))?)
    } else {
        let tok = train_tokenizer(&opts.data)?;
        let mut cfg = Config::small(opts.mode, tok.get_vocab_size(true));
        cfg.frames = if opts.mode == Mode::Video { opts.frames } else { 1 };
        cfg.frame_size = opts.frame_size;
        cfg.use_depth = opts.use_depth;
        cfg.hidden_size = opts.hidden_size;
        cfg.intermediate_size = 4 * opts.hidden_size;
        cfg.num_hidden_layers = opts.layers;
        cfg.camera = opts.camera.clone();
        cfg.pad_token_id = tokenizer::token_id(&tok, PAD)?;
        cfg.bos_token_id = tokenizer::token_id(&tok, BOS)?;
        cfg.eos_token_id = tokenizer::token_id(&tok, EOS)?;
        cfg.validate().map_err(GenError::Invalid)?;
        (cfg, tok)
    };
    let train_examples = data::load_examples(&opts.data, "train", &cfg, &tok, true)?;
    // A dataset without a val split trains without a validation loss.
    let val_examples = data::load_examples(&opts.data, "val", &cfg, &tok, true).unwrap_or_default();
    let train_pairs = pairs(&train_examples, &tok)?;
    let val_pairs = pairs(&val_examples, &tok)?;
    if train_pairs.is_empty() {
        return Err(GenError::Invalid(format!(
            "{}: no training steps with references",
            opts.data.display()
        )));
    }

    let mut varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
    let model = Captioner::new(&cfg, vb)?;
    let mut optimizer = AdamW::new(&varmap, opts.learning_rate)?;
    let mut log: Vec<LogLine> = Vec::new();
    let start_epoch = match &resume {
        Some(state) => {
            run.load_checkpoint(&mut varmap, &mut optimizer, state.optimizer_steps)?;
            log = run.read_log()?;
            log.retain(|l: &LogLine| l.epoch < state.epochs_done);
            state.epochs_done
        }
        None => {
            init_varmap(&varmap, opts.seed)?;
            run.write_json("config.json", &cfg)?;
            tokenizer::save(&tok, &out.join("tokenizer.json"))?;
            0
        }
    };
    let parameters: usize = varmap.all_vars().iter().map(|v| v.elem_count()).sum();
    let samples_per_epoch = train_examples.iter().filter(|e| !e.references.is_empty()).count();
    let batches_per_epoch = samples_per_epoch.div_ceil(opts.batch_size) as u64;
    let total = batches_per_epoch * opts.epochs as u64;
    let mut done = batches_per_epoch * start_epoch as u64;
    progress(done, total);
    for epoch in start_epoch..opts.epochs {
        let epoch_start = Instant::now();
        let order = epoch_order(&train_examples, opts.seed, epoch);
        let (mut sum, mut n) = (0.0, 0usize);
        for chunk in order.chunks(opts.batch_size) {
            let items: Vec<(&StepExample, Vec<u32>)> = chunk
                .iter()
                .map(|&i| (train_pairs[i].0, train_pairs[i].1.clone()))
                .collect();
            let (batch, targets, mask) = data::make_batch(&cfg, &items, &dev)?;
            let logits = model.forward(&batch)?;
            let loss = masked_cross_entropy(&logits, &targets, &mask)?;
            let value = f64::from(loss.to_scalar::<f32>()?);
            // A diverged run (a learning rate far too large) must not save a NaN model.
            if !value.is_finite() {
                return Err(GenError::Invalid(format!(
                    "{}: the training loss became {value} at epoch {epoch}, optimizer step {}; lower --lr \
                     (it is {})",
                    out.display(),
                    optimizer.step,
                    opts.learning_rate
                )));
            }
            optimizer.backward_step(&loss)?;
            sum += value * items.len() as f64;
            n += items.len();
            done += 1;
            progress(done, total);
        }
        let seconds = epoch_start.elapsed().as_secs_f64();
        let val_loss = if val_pairs.is_empty() {
            None
        } else {
            Some(mean_loss(&model, &cfg, &val_pairs, opts.batch_size, &dev)?)
        };
        log.push(LogLine {
            epoch,
            step: optimizer.step,
            train_loss: sum / n.max(1) as f64,
            val_loss,
            samples: n,
            samples_per_s: n as f64 / seconds.max(1e-9),
        });
        // The log, then the checkpoint (its state last).
        run.write_log(&log)?;
        let state = TrainState {
            epochs_done: epoch + 1,
            optimizer_steps: optimizer.step,
            seed: opts.seed,
            batch_size: opts.batch_size,
            learning_rate: opts.learning_rate,
            data: opts.data.display().to_string(),
        };
        run.save_checkpoint(&varmap, &optimizer, &state)?;
    }
    let last = log.last();
    Ok(TrainReport {
        provenance: nrvlm_core::Provenance::current(env!("CARGO_PKG_NAME"), env!("CARGO_PKG_VERSION")),
        out: out.display().to_string(),
        examples: train_examples.len(),
        samples_per_epoch,
        epochs: opts.epochs,
        resumed_from_epoch: start_epoch,
        final_train_loss: last.map(|l| l.train_loss),
        final_val_loss: last.and_then(|l| l.val_loss),
        samples_per_s: last.map(|l| l.samples_per_s),
        parameters,
        seconds: started.elapsed().as_secs_f64(),
    })
}
