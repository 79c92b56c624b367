//! nrvlm-gen: step instructions from episode frames.
//!
//! - [`template`]: question templates (`prompts/*.txt`) and their placeholders
//! - [`conversation`]: per-model-family conversation wrappers
//! - [`episodes`]: a dataset's episodes and their frames; [`features`]: thumbnails
//! - [`backend`]: the generators (template, retrieval, nrvlm, llava, moondream, qwen3-vl)
//! - [`models`]: model code of our own (Qwen3-VL)
//! - [`captioner`]: our own trainable captioner; [`tiny`]: tiny random models
//! - [`caption`]: the captioning run; [`answer`]: numbered-answer parsing
//! - [`hub`]: `hub:ORG/NAME` and local model folders; [`tokenizer`]: word-level tokenizers
//! - [`cli`]: the `nrvlm-gen` command line

pub mod answer;
pub mod backend;
pub mod caption;
pub mod captioner;
pub mod cli;
pub mod conversation;
pub mod error;
pub mod features;
pub mod models;
pub mod query;
pub mod template;
pub mod tiny;
pub mod tokenizer;

pub use error::{GenError, Result};
