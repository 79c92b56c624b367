//! The library's error type: every variant names the file, field or model it is about.
//! File and JSON errors come from the ground crates ([`nrvlm_core::CoreError`]), candle
//! errors as one line through [`nrvlm_nn::NnError`].

use std::path::PathBuf;

pub use nrvlm_core::error::io;
pub use nrvlm_core::fs::read_json;

#[derive(Debug, thiserror::Error)]
pub enum GenError {
    #[error("{}: {message}", path.display())]
    Template { path: PathBuf, message: String },
    #[error("{}: {message}", path.display())]
    Episode { path: PathBuf, message: String },
    #[error("model {model}: {message}")]
    Model { model: String, message: String },
    #[error("{0}")]
    Invalid(String),
    #[error(transparent)]
    Core(#[from] nrvlm_core::CoreError),
    #[error(transparent)]
    Reader(#[from] nrvlm_sim::dataset::reader::ReadError),
    #[error(transparent)]
    Nn(#[from] nrvlm_nn::NnError),
}

pub type Result<T> = std::result::Result<T, GenError>;

impl From<candle_core::Error> for GenError {
    fn from(e: candle_core::Error) -> Self {
        GenError::Nn(e.into())
    }
}
