//! Errors of the metrics library. Every variant names the file, line or field at fault.

use std::path::PathBuf;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum MetricsError {
    #[error("unknown {what} '{value}' (expected one of: {expected})")]
    UnknownOption {
        what: &'static str,
        value: String,
        expected: &'static str,
    },
    #[error(transparent)]
    Core(#[from] nrvlm_core::CoreError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}:{line}: invalid UTF-8", path.display())]
    InvalidUtf8 { path: PathBuf, line: usize },
    #[error("{}:{line}: {message}", path.display())]
    Jsonl {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{} has {found} segments but {} has {expected}", path.display(), reference.display())]
    LineCountMismatch {
        path: PathBuf,
        found: usize,
        reference: PathBuf,
        expected: usize,
    },
    #[error("{}:{line}: duplicate record for episode '{episode}' step {step}", path.display())]
    DuplicateRecord {
        path: PathBuf,
        line: usize,
        episode: String,
        step: u32,
    },
    #[error("no reference for episode '{episode}' step {step} (hypothesis {}:{line})", path.display())]
    MissingReference {
        path: PathBuf,
        line: usize,
        episode: String,
        step: u32,
    },
    #[error("{}:{line}: reference for episode '{episode}' step {step} has no hypothesis", path.display())]
    UnmatchedReference {
        path: PathBuf,
        line: usize,
        episode: String,
        step: u32,
    },
    #[error("{message}")]
    Input { message: String },
    #[error("segment {segment}: {message}")]
    Segment { segment: usize, message: String },
}

pub type Result<T> = std::result::Result<T, MetricsError>;
