//! The crate's error type: every variant names the file or model it is about.

#[derive(Debug, thiserror::Error)]
pub enum NnError {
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

pub use nrvlm_core::error::io;
pub use nrvlm_core::fs::read_json;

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
