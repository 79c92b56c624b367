//! The library's error type: every variant names the file, field or model it is about.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum GenError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {message}", path.display())]
    Template { path: PathBuf, message: String },
    #[error("{}: {message}", path.display())]
    Episode { path: PathBuf, message: String },
    #[error("{}: {message}", path.display())]
    Json { path: PathBuf, message: String },
    #[error("model {model}: {message}")]
    Model { model: String, message: String },
    #[error("{0}")]
    Invalid(String),
    /// A candle error, as its message only (candle attaches a backtrace when RUST_BACKTRACE
    /// is set, which must not end up in a one-line error).
    #[error("candle: {0}")]
    Candle(String),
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
        GenError::Candle(nrvlm_nn::candle_message(&e))
    }
}

/// Maps an I/O error to one that names the path.
pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> GenError {
    let path = path.into();
    move |source| GenError::Io { path, source }
}

/// Reads and parses a JSON file, naming the file (and line) on failure.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(&text).map_err(|e| GenError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}
