//! The library's error type: every variant names the file, field or model it is about.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
    #[error("{0}")]
    Invalid(String),
    /// A candle error, as its message only (no backtrace in a one-line error).
    #[error("candle: {0}")]
    Candle(String),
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
        PolicyError::Candle(nrvlm_nn::candle_message(&e))
    }
}

/// Maps an I/O error to one that names the path.
pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> PolicyError {
    let path = path.into();
    move |source| PolicyError::Io { path, source }
}

/// Reads and parses a JSON file, naming the file on failure.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(&text).map_err(|e| PolicyError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}
