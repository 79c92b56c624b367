//! `config.json` of an `nrvlm` captioner (our own architecture, saved like a hub model).

use serde::{Deserialize, Serialize};

use crate::query::Mode;

pub const ARCHITECTURE: &str = "NrvlmCaptioner";
pub const MODEL_TYPE: &str = "nrvlm-captioner";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Config {
    pub architectures: Vec<String>,
    pub model_type: String,
    /// What it was trained on: one step's frames (video) or the first frame (image).
    pub mode: Mode,
    pub camera: String,
    /// Frames per step (video mode; image mode uses 1).
    pub frames: usize,
    /// Thumbnail side in pixels.
    pub frame_size: usize,
    pub use_depth: bool,
    pub vocab_size: usize,
    pub hidden_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub intermediate_size: usize,
    /// High-level instruction tokens kept (longer ones are cut).
    pub max_instruction_tokens: usize,
    /// Generated tokens including the end token.
    pub max_target_tokens: usize,
    /// Step indices and lengths above this share the last embedding.
    pub max_steps: usize,
    pub layer_norm_eps: f64,
    pub pad_token_id: u32,
    pub bos_token_id: u32,
    pub eos_token_id: u32,
}

impl Config {
    pub fn small(mode: Mode, vocab_size: usize) -> Config {
        Config {
            architectures: vec![ARCHITECTURE.to_string()],
            model_type: MODEL_TYPE.to_string(),
            mode,
            camera: nrvlm_sim::dataset::reader::AUTO_CAMERA.to_string(),
            frames: if mode == Mode::Video { 8 } else { 1 },
            frame_size: 32,
            use_depth: false,
            vocab_size,
            hidden_size: 128,
            num_hidden_layers: 2,
            num_attention_heads: 4,
            intermediate_size: 512,
            max_instruction_tokens: 16,
            max_target_tokens: 40,
            max_steps: 16,
            layer_norm_eps: 1e-5,
            pad_token_id: 0,
            bos_token_id: 2,
            eos_token_id: 3,
        }
    }

    pub fn channels(&self) -> usize {
        if self.use_depth {
            4
        } else {
            3
        }
    }

    pub fn frames_per_query(&self) -> usize {
        match self.mode {
            Mode::Video => self.frames,
            Mode::Image => 1,
        }
    }

    /// Visual tokens + the step token + the instruction slots.
    pub fn prefix_len(&self) -> usize {
        self.frames_per_query() + 1 + self.max_instruction_tokens
    }

    pub fn max_len(&self) -> usize {
        self.prefix_len() + self.max_target_tokens
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.architectures.first().map(String::as_str) != Some(ARCHITECTURE) {
            return Err(format!(
                "architectures is {:?}, not [\"{ARCHITECTURE}\"]",
                self.architectures
            ));
        }
        if !self.hidden_size.is_multiple_of(self.num_attention_heads) {
            return Err("hidden_size must be a multiple of num_attention_heads".into());
        }
        if self.frame_size < 8 || !self.frame_size.is_multiple_of(8) {
            return Err("frame_size must be a multiple of 8".into());
        }
        Ok(())
    }
}
