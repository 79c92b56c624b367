//! The `template` baseline: a fixed sentence per step position, no vision, no model. The floor
//! every captioner must beat.

use super::Backend;
use crate::error::Result;
use crate::query::{Decoding, Mode, Query};

/// Sentence for step k (the last one repeats for longer episodes).
pub const SENTENCES: &[&str] = &[
    "Move the gripper to the object with the gripper open.",
    "Close the gripper.",
    "Move the object with the gripper closed.",
    "Open the gripper.",
    "Move the gripper away from the object.",
];

pub fn sentence(step: usize) -> &'static str {
    SENTENCES[step.min(SENTENCES.len() - 1)]
}

#[derive(Default)]
pub struct TemplateBackend;

impl TemplateBackend {
    pub fn new() -> Self {
        TemplateBackend
    }
}

impl Backend for TemplateBackend {
    fn name(&self) -> &'static str {
        "template"
    }

    fn source(&self) -> String {
        "template".to_string()
    }

    fn generate(&mut self, q: &Query, _decoding: &Decoding) -> Result<String> {
        Ok(match (q.mode, q.step) {
            (Mode::Video, Some(step)) => sentence(step).to_string(),
            _ => (0..q.episode.steps())
                .map(|k| format!("{}. {}", k + 1, sentence(k)))
                .collect::<Vec<_>>()
                .join("\n"),
        })
    }
}
