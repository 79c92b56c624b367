//! Qwen3-VL, written here because candle-transformers 0.11.1's cannot be used as is: its vision
//! tower is in a private module, its prompt pass has no causal mask (candle issue 3505), its text
//! model applies 1-D RoPE instead of multimodal RoPE, and its KV cache pre-allocates
//! `max_position_embeddings` positions (262,144 for the 2B model). This one follows the
//! upstream PyTorch model: interleaved M-RoPE over (t, h, w) positions, DeepStack feature
//! injection, a causal mask with the cache offset, and a growing KV cache with a cap.
//! Weight names are Hugging Face's (`model.visual.*`, `model.language_model.*`, `lm_head`).

pub mod config;
pub mod processor;
pub mod text;
pub mod vision;

pub use config::Config;

#[cfg(test)]
mod tests;
