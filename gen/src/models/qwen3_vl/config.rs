//! `config.json` of Qwen3-VL (the upstream schema; fields we do not use are ignored).

use candle_nn::Activation;
use serde::{Deserialize, Serialize};

fn three() -> usize {
    3
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct VisionConfig {
    pub depth: usize,
    pub hidden_size: usize,
    pub out_hidden_size: usize,
    pub hidden_act: Activation,
    pub intermediate_size: usize,
    pub num_heads: usize,
    #[serde(default = "three", alias = "in_chans")]
    pub in_channels: usize,
    pub patch_size: usize,
    pub spatial_merge_size: usize,
    pub temporal_patch_size: usize,
    pub num_position_embeddings: usize,
    #[serde(default)]
    pub deepstack_visual_indexes: Vec<usize>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RopeScaling {
    /// Frequencies given to the t, h and w positions (sums to head_dim / 2).
    #[serde(default)]
    pub mrope_section: Vec<usize>,
    /// Qwen3-VL interleaves t/h/w over the frequencies; Qwen2-VL used contiguous sections.
    #[serde(default)]
    pub mrope_interleaved: bool,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TextConfig {
    pub head_dim: usize,
    pub vocab_size: usize,
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub num_key_value_heads: usize,
    pub hidden_act: Activation,
    pub max_position_embeddings: usize,
    pub rms_norm_eps: f64,
    #[serde(default)]
    pub tie_word_embeddings: Option<bool>,
    pub rope_theta: f64,
    #[serde(default)]
    pub rope_scaling: Option<RopeScaling>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Config {
    pub text_config: TextConfig,
    pub vision_config: VisionConfig,
    pub image_token_id: u32,
    pub video_token_id: u32,
    pub vision_start_token_id: u32,
    pub vision_end_token_id: u32,
    #[serde(default)]
    pub tie_word_embeddings: Option<bool>,
}

impl Config {
    pub fn tied_embeddings(&self) -> bool {
        self.tie_word_embeddings
            .or(self.text_config.tie_word_embeddings)
            .unwrap_or(false)
    }

    /// The M-RoPE split of head_dim / 2 frequencies; Qwen3-VL's default when absent.
    pub fn mrope(&self) -> (Vec<usize>, bool) {
        let half = self.text_config.head_dim / 2;
        match &self.text_config.rope_scaling {
            Some(r) if r.mrope_section.iter().sum::<usize>() == half => {
                (r.mrope_section.clone(), r.mrope_interleaved)
            }
            _ => {
                // [24, 20, 20] for head_dim 128, scaled.
                let h = half * 20 / 64;
                (vec![half - 2 * h, h, h], true)
            }
        }
    }
}
