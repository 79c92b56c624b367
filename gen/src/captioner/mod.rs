//! The `nrvlm` captioner: our own small model, trained from scratch on the train split.
//! A trained model folder holds `config.json`, `model.safetensors` and `tokenizer.json` like a
//! hub model (plus `train-log.jsonl` and `checkpoint/` for resuming).

pub mod config;
pub mod data;
pub mod model;
pub mod train;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use candle_transformers::generation::LogitsProcessor;
use tokenizers::Tokenizer;

pub use config::Config;
pub use model::Captioner;

use crate::error::{GenError, Result};
use nrvlm_nn::hub::ModelFiles;

/// A loaded captioner with its tokenizer.
pub struct Loaded {
    pub model: Captioner,
    pub tokenizer: Tokenizer,
    pub config: Config,
}

pub fn load(files: &ModelFiles, dev: &Device) -> Result<Loaded> {
    let model_name = files.spec.display();
    let config: Config = crate::error::read_json(&files.path("config.json"))?;
    config.validate().map_err(|message| GenError::Model {
        model: model_name.clone(),
        message: format!("config.json: {message}"),
    })?;
    let tokenizer = crate::tokenizer::load(&files.path("tokenizer.json"))?;
    // SAFETY: the weights file is not modified while mapped (candle's documented contract).
    let vb =
        unsafe { VarBuilder::from_mmaped_safetensors(&[files.path("model.safetensors")], DType::F32, dev)? };
    let model = Captioner::new(&config, vb).map_err(|e| GenError::Model {
        model: model_name,
        message: format!("model.safetensors: {}", nrvlm_nn::candle_message(&e)),
    })?;
    Ok(Loaded {
        model,
        tokenizer,
        config,
    })
}

impl Loaded {
    /// Writes one instruction for a step given its thumbnails.
    pub fn generate(
        &self,
        pixels: &[u8],
        instruction: &[u32],
        step: usize,
        steps: usize,
        decoding: &crate::query::Decoding,
        seed: u64,
    ) -> Result<String> {
        let (temperature, top_p, max_new_tokens) =
            (decoding.temperature, decoding.top_p, decoding.max_new_tokens);
        let cfg = &self.config;
        let dev = Device::Cpu;
        let ex = data::StepExample {
            episode: String::new(),
            task: String::new(),
            step,
            steps,
            pixels: pixels.to_vec(),
            instruction: instruction.to_vec(),
            references: Vec::new(),
        };
        let mut logits_processor =
            LogitsProcessor::new(seed, (temperature > 0.0).then_some(temperature), top_p);
        let mut out: Vec<u32> = Vec::new();
        let limit = max_new_tokens.min(cfg.max_target_tokens - 1);
        while out.len() < limit {
            let (batch, _, _) = data::make_batch(cfg, &[(&ex, out.clone())], &dev)?;
            // make_batch appends room for EOS; the last real position is len(out).
            let logits = self.model.forward(&batch)?;
            let last: Tensor = logits.get(0)?.get(out.len())?;
            let next = logits_processor.sample(&last)?;
            if next == cfg.eos_token_id {
                break;
            }
            out.push(next);
        }
        crate::tokenizer::decode(&self.tokenizer, &out)
    }
}
