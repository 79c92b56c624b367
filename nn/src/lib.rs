//! nrvlm-nn: what every trained model of nrvlm shares, on candle.
//!
//! - [`optim`]: AdamW whose moments a checkpoint can save (resumed = uninterrupted), and
//!   the warmup + cosine learning-rate schedule;
//! - [`init`]: seeded initialisation of every `VarMap` variable (candle's CPU RNG
//!   cannot be seeded);
//! - [`layers`]: LayerNorm and softmax with a backward pass (candle-nn's fused ones
//!   pass no gradient);
//! - [`ops`]: ReLU, GELU, a masked max-pool, broadcast add/sub/mul and a weighted
//!   gather with one-pass backwards on the CPU (the same numbers as candle's);
//! - [`run`]: a training run's folder: checkpoint, state guard, log, weights;
//! - [`text`]: the sentence encoder (MiniLM / any BERT) with an optional soft prompt,
//!   where it is found (`NRVLM_MINILM_DIR`, the hub), a tiny random one for tests;
//! - [`hub`]: `hub:ORG/NAME[@REV]` or a local folder, through the Hugging Face cache;
//! - [`error`]: the error type, with candle errors as one line.

pub mod device;
pub mod error;
pub mod hub;
pub mod init;
pub mod layers;
pub mod ops;
pub mod optim;
pub mod run;
pub mod text;

pub use candle_core::{DType, Device};
pub use device::Placement;
pub use error::{candle_message, NnError, Result};
pub use optim::AdamW;
pub use run::RunFolder;
