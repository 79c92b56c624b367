//! `nrvlm-gen tiny-model`: tiny random models of each architecture, in the same file layout and
//! config schema as the real ones (like Hugging Face's tiny-random test models), so every backend
//! runs end to end without downloaded weights. Their output is random words by design.

use std::path::Path;

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use serde_json::json;
use tokenizers::Tokenizer;

use crate::captioner::{self, Captioner};
use crate::conversation::Family;
use crate::error::{io, GenError, Result};
use crate::query::Mode;
use crate::tokenizer::{self, BOS, EOS, PAD, UNK};
use nrvlm_core::fs::write_atomic;
use nrvlm_nn::init::init_varmap;

pub const ARCHS: &[&str] = &["llava", "moondream", "qwen3-vl", "nrvlm"];

/// Words the tiny tokenizers know: the template baseline, every task description, prompt words.
fn corpus() -> Vec<String> {
    let mut texts: Vec<String> = crate::backend::template::SENTENCES
        .iter()
        .map(|s| s.to_string())
        .collect();
    for t in nrvlm_sim::tasks::ALL {
        for v in 0..t.variations() {
            texts.extend(t.descriptions(v));
        }
    }
    texts.push(
        "Question Answer USER ASSISTANT Human Assistant write numbered step instructions for the robot to \
         the task in steps . : 1 2 3 4 5 6 7 8 9 10 step of shown frames so far none grasp pull push open close \
         turn lift rotate handle gripper < > seconds 0 . 5"
            .to_string(),
    );
    texts
}

fn tiny_tokenizer(specials: &[&str]) -> Result<Tokenizer> {
    let texts = corpus();
    tokenizer::train_word_level(texts.iter().map(String::as_str), specials, 1)
}

fn write_json(path: &Path, v: &serde_json::Value) -> Result<()> {
    Ok(write_atomic(
        path,
        serde_json::to_string_pretty(v).expect("json").as_bytes(),
    )?)
}

fn save_varmap(varmap: &VarMap, seed: u64, out: &Path) -> Result<()> {
    init_varmap(varmap, seed)?;
    Ok(nrvlm_nn::run::save_weights(
        varmap,
        &out.join("model.safetensors"),
    )?)
}

fn llava(out: &Path, seed: u64) -> Result<()> {
    let mut specials = vec![PAD, UNK];
    specials.extend(Family::Llava.special_tokens());
    let tok = tiny_tokenizer(&specials)?;
    let vocab = tok.get_vocab_size(true);
    let id = |t: &str| tokenizer::token_id(&tok, t);
    let image_size = 28;
    let config = json!({
        "architectures": ["LlavaNextForConditionalGeneration"],
        "ignore_index": -100,
        "image_grid_pinpoints": [[image_size, image_size]],
        "image_token_index": id("<image>")?,
        "model_type": "llava_next",
        "projector_hidden_act": "gelu",
        "text_config": {
            "architectures": ["LlamaForCausalLM"],
            "hidden_size": 32, "intermediate_size": 64, "max_length": 512, "max_position_embeddings": 512,
            "model_type": "llama", "num_attention_heads": 4, "num_hidden_layers": 2, "num_key_value_heads": 2,
            "pad_token_id": id(PAD)?, "rms_norm_eps": 1e-5, "rope_theta": 10000.0, "torch_dtype": "float32",
            "use_cache": true, "vocab_size": vocab
        },
        "torch_dtype": "float32",
        "use_image_newline_parameter": true,
        "vision_config": {
            "hidden_size": 32, "image_size": image_size, "intermediate_size": 64, "model_type": "clip_vision_model",
            "num_attention_heads": 2, "num_hidden_layers": 2, "patch_size": 14, "projection_dim": 32,
            "vocab_size": vocab
        },
        "vision_feature_layer": -2,
        "vision_feature_select_strategy": "default",
        "vocab_size": vocab
    });
    let generation = json!({"bos_token_id": id("<s>")?, "eos_token_id": id("</s>")?, "max_length": 512, "pad_token_id": id(PAD)?});
    let preprocessor = json!({
        "aspect_ratio_setting": "pad",
        "crop_size": {"height": image_size, "width": image_size},
        "do_center_crop": false, "do_convert_rgb": true, "do_normalize": true, "do_rescale": true, "do_resize": true,
        "image_mean": [0.48145466, 0.4578275, 0.40821073],
        "image_std": [0.26862954, 0.26130258, 0.27577711],
        "resample": 3, "rescale_factor": 0.00392156862745098,
        "size": {"shortest_edge": image_size}
    });
    write_json(&out.join("config.json"), &config)?;
    write_json(&out.join("generation_config.json"), &generation)?;
    write_json(&out.join("preprocessor_config.json"), &preprocessor)?;
    tokenizer::save(&tok, &out.join("tokenizer.json"))?;
    let hf: candle_transformers::models::llava::config::HFLLaVAConfig =
        serde_json::from_value(config).expect("tiny llava config parses");
    let mut cfg = hf.to_llava_config(
        &serde_json::from_value(generation).expect("generation config"),
        &serde_json::from_value(preprocessor).expect("preprocessor config"),
    );
    cfg.mm_hidden_size = hf.vision_config.hidden_size;
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    candle_transformers::models::llava::LLaVA::load(vb, &cfg, Some(hf.to_clip_vision_config()))?;
    save_varmap(&varmap, seed, out)
}

fn moondream(out: &Path, seed: u64) -> Result<()> {
    let mut specials = vec![PAD, UNK];
    specials.extend(Family::Moondream.special_tokens());
    let tok = tiny_tokenizer(&specials)?;
    let vocab = tok.get_vocab_size(true);
    // The patch embedding is fixed at Linear(3 * 14 * 14 -> 1152) in candle, so the vision width
    // cannot shrink; everything else is tiny. 2 x 2 patches of 14 px: a 28 px image.
    let config = json!({
        "phi_config": {
            "vocab_size": vocab, "n_positions": 512, "n_embd": 32, "n_layer": 2, "n_inner": null, "n_head": 4,
            "rotary_dim": 8, "activation_function": "gelu_new", "layer_norm_epsilon": 1e-5,
            "tie_word_embeddings": false, "pad_vocab_size_multiple": 1
        },
        "vision_config": {
            "image_embedding_dim": 1152, "model_dim": 32, "hidden_dim": 64, "hidden_features": 32,
            "embed_len": 4, "embed_dim": 1152, "num_blocks": 1, "num_heads": 2, "act": "gelu_pytorch_tanh"
        }
    });
    write_json(&out.join("config.json"), &config)?;
    tokenizer::save(&tok, &out.join("tokenizer.json"))?;
    let cfg: candle_transformers::models::moondream::Config =
        serde_json::from_value(config).expect("tiny moondream config");
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    candle_transformers::models::moondream::Model::new(&cfg, vb)?;
    save_varmap(&varmap, seed, out)
}

fn qwen3_vl(out: &Path, seed: u64) -> Result<()> {
    let mut specials = vec![PAD, UNK];
    specials.extend(Family::Qwen.special_tokens());
    let tok = tiny_tokenizer(&specials)?;
    let vocab = tok.get_vocab_size(true);
    let id = |t: &str| tokenizer::token_id(&tok, t);
    // The shapes of Qwen3-VL-2B's config, shrunk: 4-px patches merged 2x2, a 4x4 position grid.
    let config = json!({
        "architectures": ["Qwen3VLForConditionalGeneration"],
        "model_type": "qwen3_vl",
        "image_token_id": id("<|image_pad|>")?,
        "video_token_id": id("<|video_pad|>")?,
        "vision_start_token_id": id("<|vision_start|>")?,
        "vision_end_token_id": id("<|vision_end|>")?,
        "tie_word_embeddings": true,
        "text_config": {
            "head_dim": 8, "vocab_size": vocab, "hidden_size": 32, "intermediate_size": 64,
            "num_hidden_layers": 2, "num_attention_heads": 4, "num_key_value_heads": 2, "hidden_act": "silu",
            "max_position_embeddings": 8192, "rms_norm_eps": 1e-6, "tie_word_embeddings": true,
            "rope_theta": 5000000.0,
            "rope_scaling": {"mrope_interleaved": true, "mrope_section": [2, 1, 1], "rope_type": "default"}
        },
        "vision_config": {
            "depth": 2, "hidden_size": 16, "out_hidden_size": 32, "hidden_act": "gelu_pytorch_tanh",
            "intermediate_size": 32, "num_heads": 2, "in_channels": 3, "patch_size": 4, "spatial_merge_size": 2,
            "temporal_patch_size": 2, "num_position_embeddings": 16, "deepstack_visual_indexes": [0]
        }
    });
    // 128 px frames become 32 x 32: 8 x 8 patches, 16 visual tokens per temporal patch.
    let preprocessor = json!({
        "size": {"shortest_edge": 256, "longest_edge": 1024},
        "patch_size": 4, "merge_size": 2, "temporal_patch_size": 2,
        "image_mean": [0.5, 0.5, 0.5], "image_std": [0.5, 0.5, 0.5]
    });
    write_json(&out.join("config.json"), &config)?;
    write_json(&out.join("preprocessor_config.json"), &preprocessor)?;
    write_json(&out.join("video_preprocessor_config.json"), &preprocessor)?;
    tokenizer::save(&tok, &out.join("tokenizer.json"))?;
    let cfg: crate::models::qwen3_vl::Config = serde_json::from_value(config).expect("tiny qwen3-vl config");
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    crate::models::qwen3_vl::vision::VisionModel::new(&cfg.vision_config, vb.pp("model.visual"))?;
    crate::models::qwen3_vl::text::TextModel::new(&cfg, vb)?;
    save_varmap(&varmap, seed, out)
}

fn nrvlm(out: &Path, seed: u64, mode: Mode) -> Result<()> {
    let tok = tiny_tokenizer(&[PAD, UNK, BOS, EOS])?;
    let mut cfg = captioner::Config::small(mode, tok.get_vocab_size(true));
    cfg.hidden_size = 32;
    cfg.intermediate_size = 64;
    cfg.num_hidden_layers = 1;
    cfg.frame_size = 16;
    cfg.pad_token_id = tokenizer::token_id(&tok, PAD)?;
    cfg.bos_token_id = tokenizer::token_id(&tok, BOS)?;
    cfg.eos_token_id = tokenizer::token_id(&tok, EOS)?;
    write_atomic(
        &out.join("config.json"),
        serde_json::to_string_pretty(&cfg).expect("config").as_bytes(),
    )?;
    tokenizer::save(&tok, &out.join("tokenizer.json"))?;
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    Captioner::new(&cfg, vb)?;
    save_varmap(&varmap, seed, out)
}

/// Writes a tiny random model of `arch` into `out` (created).
pub fn write_tiny_model(arch: &str, out: &Path, seed: u64, mode: Mode) -> Result<()> {
    std::fs::create_dir_all(out).map_err(io(out))?;
    match arch {
        "llava" => llava(out, seed),
        "moondream" => moondream(out, seed),
        "qwen3-vl" => qwen3_vl(out, seed),
        "nrvlm" => nrvlm(out, seed, mode),
        other => Err(GenError::Invalid(format!(
            "unknown architecture '{other}' (known: {})",
            ARCHS.join(", ")
        ))),
    }
}
