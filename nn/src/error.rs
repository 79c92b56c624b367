//! The crate's error type: every variant names the file or model it is about.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum NnError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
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
}

pub type Result<T> = std::result::Result<T, NnError>;

impl From<candle_core::Error> for NnError {
    fn from(e: candle_core::Error) -> Self {
        NnError::Candle(candle_message(&e))
    }
}

/// A candle error's message without the backtrace candle may have attached.
pub fn candle_message(e: &candle_core::Error) -> String {
    match e {
        candle_core::Error::WithBacktrace { inner, .. } => candle_message(inner),
        candle_core::Error::Context { inner, context } => format!("{context}: {}", candle_message(inner)),
        other => other.to_string().replace('\n', " "),
    }
}

/// Maps an I/O error to one that names the path.
pub fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> NnError {
    let path = path.into();
    move |source| NnError::Io { path, source }
}

/// Reads and parses a JSON file, naming the file (and line) on failure.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(&text).map_err(|e| NnError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn candle_errors_lose_their_backtrace() {
        let e = candle_core::Error::Msg("the KV cache is full".into());
        let wrapped = candle_core::Error::WithBacktrace {
            inner: Box::new(e),
            backtrace: Box::new(std::backtrace::Backtrace::force_capture()),
        };
        let g: super::NnError = wrapped.into();
        assert_eq!(g.to_string(), "candle: the KV cache is full");
    }
}
