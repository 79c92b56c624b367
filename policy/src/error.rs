//! The library's error type: every variant names the file, field or model it is about.
//! File and JSON errors come from the ground crates ([`nrvlm_core::CoreError`]), candle
//! errors as one line through [`nrvlm_nn::NnError`].

use std::path::PathBuf;

pub use nrvlm_core::error::io;
pub use nrvlm_core::fs::read_json;

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
    #[error("{0}")]
    Invalid(String),
    #[error(transparent)]
    Core(#[from] nrvlm_core::CoreError),
    #[error(transparent)]
    Nn(#[from] nrvlm_nn::NnError),
    #[error(transparent)]
    Reader(#[from] nrvlm_sim::dataset::reader::ReadError),
}

pub type Result<T> = std::result::Result<T, PolicyError>;

impl From<candle_core::Error> for PolicyError {
    fn from(e: candle_core::Error) -> Self {
        PolicyError::Nn(e.into())
    }
}
