//! `moondream`: Moondream (SigLIP-style ViT + Phi) through candle-transformers.
//!
//! `config.json` with `phi_config` and `vision_config` (candle's schema) is read as is; a folder
//! without them (vikhyatk/moondream1/2 as published) gets candle's `Config::v2()`, as candle's
//! example does. The prompt is `<image>\n\nQuestion: ...\n\nAnswer:` with the image embeddings
//! after the BOS token. In video mode the step's last frame is the image.

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::VarBuilder;
use candle_transformers::models::moondream::{Config, Model};
use tokenizers::Tokenizer;

use super::vlm::{image_tensor, tokenize_around_image, Sampler};
use super::Backend;
use crate::conversation::Family;
use crate::error::{read_json, GenError, Result};
use crate::query::{Decoding, Mode, Query};
use nrvlm_nn::hub::{self, ModelSpec};

pub struct MoondreamBackend {
    model: Model,
    tokenizer: Tokenizer,
    image_size: usize,
    bos: u32,
    eos: Vec<u32>,
    source: String,
}

impl MoondreamBackend {
    pub fn load(model: &str) -> Result<MoondreamBackend> {
        let spec = ModelSpec::parse(model)?;
        let files = hub::resolve(&spec, &["config.json", "tokenizer.json"])?;
        let weights = hub::weight_files(&files)?;
        let raw: serde_json::Value = read_json(&files.path("config.json"))?;
        let (config, embed_len) = if raw.get("phi_config").is_some() {
            let cfg: Config =
                serde_json::from_value(raw.clone()).map_err(|e| nrvlm_core::CoreError::Json {
                    path: files.path("config.json"),
                    message: e.to_string(),
                })?;
            let len = raw["vision_config"]["embed_len"].as_u64().unwrap_or(729) as usize;
            (cfg, len)
        } else {
            (Config::v2(), 729)
        };
        let side = (embed_len as f64).sqrt().round() as usize;
        if side * side != embed_len {
            return Err(nrvlm_core::CoreError::Json {
                path: files.path("config.json"),
                message: format!(
                    "vision_config.embed_len {embed_len} is not a square number of 14-px patches"
                ),
            }
            .into());
        }
        let tokenizer = crate::tokenizer::load(&files.path("tokenizer.json"))?;
        let token = |t: &str| tokenizer.token_to_id(t);
        let bos = token("<|endoftext|>").ok_or_else(|| GenError::Model {
            model: spec.display(),
            message: "tokenizer has no <|endoftext|>".into(),
        })?;
        let mut eos = vec![bos];
        eos.extend(token("<END>"));
        let dev = Device::Cpu;
        // SAFETY: the weight files are not modified while mapped.
        let vb = unsafe { VarBuilder::from_mmaped_safetensors(&weights, DType::F32, &dev)? };
        let model = Model::new(&config, vb).map_err(|e| GenError::Model {
            model: spec.display(),
            message: format!("loading weights: {}", nrvlm_nn::candle_message(&e)),
        })?;
        let source = format!("moondream:{}", files.source_id(&weights[0])?);
        Ok(MoondreamBackend {
            model,
            tokenizer,
            image_size: side * 14,
            bos,
            eos,
            source,
        })
    }
}

impl Backend for MoondreamBackend {
    fn name(&self) -> &'static str {
        "moondream"
    }

    fn source(&self) -> String {
        self.source.clone()
    }

    fn family(&self) -> Option<Family> {
        Some(Family::Moondream)
    }

    fn generate(&mut self, q: &Query, d: &Decoding) -> Result<String> {
        let dev = Device::Cpu;
        let frame = match q.mode {
            Mode::Image => &q.frames[0],
            Mode::Video => &q.frames[q.frames.len() - 1],
        };
        let image = image_tensor(frame, self.image_size, [0.5; 3], [0.5; 3], &dev)?.unsqueeze(0)?;
        let img_embeds = self.model.vision_encoder.forward(&image)?;
        let (_, after) = tokenize_around_image(&self.tokenizer, Family::Moondream, q.question, false)?;
        let prompt_len = 1 + img_embeds.dim(1)? + after.len();
        let tokens = Tensor::new(after.as_slice(), &dev)?.unsqueeze(0)?;
        let bos = Tensor::new(&[self.bos], &dev)?.unsqueeze(0)?;
        self.model.text_model.clear_kv_cache();
        let first = self
            .model
            .text_model
            .forward_with_img(&bos, &tokens, &img_embeds)?;
        let text_model = &mut self.model.text_model;
        Sampler {
            tokenizer: &self.tokenizer,
            family: Family::Moondream,
            eos: &self.eos,
            seed: q.seed,
            decoding: d,
        }
        .run(first, prompt_len, |id, _pos| {
            Ok(text_model.forward(&Tensor::new(&[id], &dev)?.unsqueeze(0)?)?)
        })
    }
}
