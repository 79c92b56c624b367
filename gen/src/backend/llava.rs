//! `llava`: LLaVA (CLIP vision tower + projector + Llama) through candle-transformers.
//!
//! Reads the llava-hf layout (`config.json` with `text_config` / `vision_config`, plus
//! `generation_config.json` and `preprocessor_config.json`) or the original liuhaotian layout
//! (CLIP ViT-L/14-336 implied). The image goes in as one base view resized to the vision tower's
//! square input; LLaVA 1.6's extra high-resolution crops ("anyres") are not used. In video mode
//! the step's last frame is the image.

use candle_core::Tensor;
use candle_nn::VarBuilder;
use candle_transformers::models::clip::vision_model::ClipVisionConfig;
use candle_transformers::models::llama::{Cache, Config as LlamaConfig};
use candle_transformers::models::llava::config::{
    HFGenerationConfig, HFLLaVAConfig, HFPreProcessorConfig, LLaVAConfig,
};
use candle_transformers::models::llava::LLaVA;
use tokenizers::Tokenizer;

use super::check::ConfigCheck;
use super::vlm::{image_tensor, tokenize_around_image, Sampler};
use super::Backend;
use crate::conversation::Family;
use crate::error::{read_json, GenError, Result};
use crate::query::{Decoding, Mode, Query};
use nrvlm_nn::hub::{self, ModelSpec};
use nrvlm_nn::Placement;

const CLIP_MEAN: [f32; 3] = [0.481_454_66, 0.457_827_5, 0.408_210_73];
const CLIP_STD: [f32; 3] = [0.268_629_54, 0.261_302_6, 0.275_777_1];

pub struct LlavaBackend {
    place: Placement,
    model: LLaVA,
    llama_config: LlamaConfig,
    config: LLaVAConfig,
    tokenizer: Tokenizer,
    image_size: usize,
    mean: [f32; 3],
    std: [f32; 3],
    source: String,
}

impl LlavaBackend {
    pub fn load(model: &str, place: &Placement) -> Result<LlavaBackend> {
        let spec = ModelSpec::parse(model)?;
        let files = hub::resolve(&spec, &["config.json", "tokenizer.json"])?;
        let weights = hub::weight_files(&files)?;
        let raw: serde_json::Value = read_json(&files.path("config.json"))?;
        let model_err = |message: String| GenError::Model {
            model: spec.display(),
            message,
        };
        let (config, clip, mean, std) = if raw.get("text_config").is_some() {
            let hf: HFLLaVAConfig = read_json(&files.path("config.json"))?;
            check_hf_config(&files.path("config.json"), &hf, &weights)?;
            let extra = hub::resolve(&spec, &["generation_config.json", "preprocessor_config.json"])?;
            let gen: HFGenerationConfig = read_json(&extra.path("generation_config.json"))?;
            let pre: HFPreProcessorConfig = read_json(&extra.path("preprocessor_config.json"))?;
            let mut cfg = hf.to_llava_config(&gen, &pre);
            // candle fills in ViT-L's width; the projector input is the vision tower's.
            cfg.mm_hidden_size = hf.vision_config.hidden_size;
            let mean = [pre.image_mean[0], pre.image_mean[1], pre.image_mean[2]];
            let std = [pre.image_std[0], pre.image_std[1], pre.image_std[2]];
            (cfg, hf.to_clip_vision_config(), mean, std)
        } else {
            let cfg: LLaVAConfig = read_json(&files.path("config.json"))?;
            check_text(
                &ConfigCheck::new(&files.path("config.json"), &weights)?,
                "",
                (cfg.hidden_size, cfg.num_attention_heads, cfg.num_key_value_heads),
                cfg.num_hidden_layers,
                &["model.layers", "language_model.model.layers"],
            )?;
            (
                cfg,
                ClipVisionConfig::clip_vit_large_patch14_336(),
                CLIP_MEAN,
                CLIP_STD,
            )
        };
        let tokenizer = crate::tokenizer::load(&files.path("tokenizer.json"))?;
        super::check::weights_fit(&files.path("config.json"), &weights, |vb| {
            LLaVA::load(vb, &config, Some(clip.clone()))
        })?;
        // SAFETY: the weight files are not modified while mapped.
        let vb = unsafe { VarBuilder::from_mmaped_safetensors(&weights, place.dtype, &place.device)? };
        let image_size = clip.image_size;
        let llava = LLaVA::load(vb, &config, Some(clip))
            .map_err(|e| model_err(format!("loading weights: {}", nrvlm_nn::candle_message(&e))))?;
        let llama_config = config.to_llama_config();
        let source = format!("llava:{}", files.source_id(&weights[0])?);
        Ok(LlavaBackend {
            place: place.clone(),
            model: llava,
            llama_config,
            config,
            tokenizer,
            image_size,
            mean,
            std,
            source,
        })
    }
}

/// The language model's sizes: widths divisible by the head counts, every layer in the
/// weights (`prefixes`: where the layer tensors may live).
fn check_text(
    check: &ConfigCheck<'_>,
    at: &str,
    (hidden, heads, kv_heads): (usize, usize, usize),
    layers: usize,
    prefixes: &[&str],
) -> Result<()> {
    let f = |name: &str| format!("{at}{name}");
    let (hidden_f, heads_f, kv_f, layers_f) = (
        f("hidden_size"),
        f("num_attention_heads"),
        f("num_key_value_heads"),
        f("num_hidden_layers"),
    );
    check.divisible((&hidden_f, hidden), (&heads_f, heads))?;
    check.divisible((&heads_f, heads), (&kv_f, kv_heads))?;
    let prefix = prefixes
        .iter()
        .find(|p| check.layers((&layers_f, 1), p).is_ok())
        .unwrap_or(&prefixes[0]);
    check.layers((&layers_f, layers), prefix)
}

/// A Hugging Face LLaVA config (`text_config`, `vision_config`) against its weights.
fn check_hf_config(path: &std::path::Path, hf: &HFLLaVAConfig, weights: &[std::path::PathBuf]) -> Result<()> {
    let check = ConfigCheck::new(path, weights)?;
    let t = &hf.text_config;
    check.positive(&[
        ("vocab_size", hf.vocab_size),
        ("text_config.intermediate_size", t.intermediate_size),
        ("text_config.max_position_embeddings", t.max_position_embeddings),
    ])?;
    check_text(
        &check,
        "text_config.",
        (t.hidden_size, t.num_attention_heads, t.num_key_value_heads),
        t.num_hidden_layers,
        &["language_model.model.layers"],
    )?;
    let v = &hf.vision_config;
    check.positive(&[
        ("vision_config.intermediate_size", v.intermediate_size),
        ("vision_config.projection_dim", v.projection_dim),
    ])?;
    check.divisible(
        ("vision_config.hidden_size", v.hidden_size),
        ("vision_config.num_attention_heads", v.num_attention_heads),
    )?;
    check.divisible(
        ("vision_config.image_size", v.image_size),
        ("vision_config.patch_size", v.patch_size),
    )?;
    check.layers(
        ("vision_config.num_hidden_layers", v.num_hidden_layers),
        "vision_tower.vision_model.encoder.layers",
    )
}

impl Backend for LlavaBackend {
    fn name(&self) -> &'static str {
        "llava"
    }

    fn source(&self) -> String {
        self.source.clone()
    }

    fn family(&self) -> Option<Family> {
        Some(Family::Llava)
    }

    fn generate(&mut self, q: &Query, d: &Decoding) -> Result<String> {
        let dev = self.place.device.clone();
        let frame = match q.mode {
            Mode::Image => &q.frames[0],
            Mode::Video => &q.frames[q.frames.len() - 1],
        };
        let image = image_tensor(frame, self.image_size, self.mean, self.std, &dev)?
            .to_dtype(self.place.dtype)?
            .unsqueeze(0)?;
        let (before, after) = tokenize_around_image(&self.tokenizer, Family::Llava, q.question, false)?;
        let mut ids: Vec<i64> = vec![self.config.bos_token_id as i64];
        ids.extend(before.iter().map(|&t| i64::from(t)));
        ids.push(self.config.image_token_index as i64);
        ids.extend(after.iter().map(|&t| i64::from(t)));
        let input_ids = Tensor::new(ids.as_slice(), &dev)?.unsqueeze(0)?;
        let (w, h) = frame.dimensions();
        let embeds = self
            .model
            .prepare_inputs_labels_for_multimodal(&input_ids, &[image], &[(w, h)])?;
        let prompt_len = embeds.dim(1)?;
        let mut cache = Cache::new(true, self.place.dtype, &self.llama_config, &dev)?;
        let first = self.model.forward(&embeds, 0, &mut cache)?;
        let eos = [self.config.eos_token_id as u32];
        let model = &self.model;
        Sampler {
            tokenizer: &self.tokenizer,
            family: Family::Llava,
            eos: &eos,
            seed: q.seed,
            decoding: d,
        }
        .run(first, prompt_len, |id, pos| {
            let e = model.llama.embed(&Tensor::new(&[id], &dev)?)?.unsqueeze(0)?;
            Ok(model.forward(&e, pos, &mut cache)?)
        })
    }
}
