//! `moondream`: Moondream (SigLIP-style ViT + Phi) through candle-transformers.
//!
//! `config.json` with `phi_config` and `vision_config` (candle's schema) is read as is; a folder
//! without them (vikhyatk/moondream1/2 as published) gets candle's `Config::v2()`, as candle's
//! example does. The prompt is `<image>\n\nQuestion: ...\n\nAnswer:` with the image embeddings
//! after the BOS token. In video mode the step's last frame is the image.

use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;
use candle_transformers::models::moondream::{Config, Model};
use tokenizers::Tokenizer;

use super::check::ConfigCheck;
use super::vlm::{image_tensor, tokenize_around_image, Sampler};
use super::Backend;
use crate::conversation::Family;
use crate::error::{read_json, GenError, Result};
use crate::query::{Decoding, Mode, Query};
use nrvlm_nn::hub::{self, ModelSpec};
use nrvlm_nn::Placement;

pub struct MoondreamBackend {
    place: Placement,
    model: Model,
    tokenizer: Tokenizer,
    image_size: usize,
    bos: u32,
    eos: Vec<u32>,
    source: String,
}

impl MoondreamBackend {
    pub fn load(model: &str, place: &Placement) -> Result<MoondreamBackend> {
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
        check_config(&files.path("config.json"), &raw, &weights)?;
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
        super::check::weights_fit(&files.path("config.json"), &weights, |vb| Model::new(&config, vb))?;
        // SAFETY: the weight files are not modified while mapped.
        let vb = unsafe { VarBuilder::from_mmaped_safetensors(&weights, place.dtype, &place.device)? };
        let model = Model::new(&config, vb).map_err(|e| GenError::Model {
            model: spec.display(),
            message: format!("loading weights: {}", nrvlm_nn::candle_message(&e)),
        })?;
        let source = format!("moondream:{}", files.source_id(&weights[0])?);
        Ok(MoondreamBackend {
            place: place.clone(),
            model,
            tokenizer,
            image_size: side * 14,
            bos,
            eos,
            source,
        })
    }
}

/// The sizes candle-transformers' moondream divides by or slices with, and the layer
/// counts, against the weights; a config without `phi_config` is candle's `Config::v2()`.
fn r(x: &(String, usize)) -> (&str, usize) {
    (x.0.as_str(), x.1)
}

fn check_config(
    path: &std::path::Path,
    raw: &serde_json::Value,
    weights: &[std::path::PathBuf],
) -> Result<()> {
    // Config::v2()'s values (its fields are private to candle-transformers).
    let v2 = serde_json::json!({
        "phi_config": {"n_embd": 2048, "n_layer": 24, "n_head": 32, "rotary_dim": 32, "vocab_size": 51200},
        "vision_config": {"embed_dim": 1152, "num_blocks": 27, "num_heads": 16, "model_dim": 2048,
                          "hidden_dim": 8192, "hidden_features": 4304, "image_embedding_dim": 1152}
    });
    let cfg = if raw.get("phi_config").is_some() { raw } else { &v2 };
    let field = |pointer: &'static str| -> (String, usize) {
        let name = pointer.trim_start_matches('/').replace('/', ".");
        // Non-integers were refused when the config was parsed; absent reads as 0.
        (
            name,
            cfg.pointer(pointer)
                .and_then(serde_json::Value::as_u64)
                .unwrap_or(0) as usize,
        )
    };
    let check = ConfigCheck::new(path, weights)?;
    let f = |p: &'static str| field(p);
    let (embd, head, rotary) = (
        f("/phi_config/n_embd"),
        f("/phi_config/n_head"),
        f("/phi_config/rotary_dim"),
    );
    check.positive(&[r(&f("/phi_config/vocab_size")), r(&rotary)])?;
    check.divisible(r(&embd), r(&head))?;
    let head_dim = ("phi_config.n_embd / n_head".to_string(), embd.1 / head.1);
    check.at_most(r(&rotary), r(&head_dim))?;
    check.even(r(&rotary))?;
    check.layers(r(&f("/phi_config/n_layer")), "text_model.transformer.h")?;
    let (dim, heads) = (f("/vision_config/embed_dim"), f("/vision_config/num_heads"));
    check.divisible(r(&dim), r(&heads))?;
    check.positive(&[
        r(&f("/vision_config/model_dim")),
        r(&f("/vision_config/hidden_dim")),
        r(&f("/vision_config/hidden_features")),
        r(&f("/vision_config/image_embedding_dim")),
    ])?;
    check.layers(
        r(&f("/vision_config/num_blocks")),
        "vision_encoder.encoder.model.visual.blocks",
    )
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
        let dev = self.place.device.clone();
        let frame = match q.mode {
            Mode::Image => &q.frames[0],
            Mode::Video => &q.frames[q.frames.len() - 1],
        };
        let image = image_tensor(frame, self.image_size, [0.5; 3], [0.5; 3], &dev)?
            .to_dtype(self.place.dtype)?
            .unsqueeze(0)?;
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
