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
    /// Files and JSONL records (naming the file and line).
    #[error(transparent)]
    Core(#[from] nrvlm_core::CoreError),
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
