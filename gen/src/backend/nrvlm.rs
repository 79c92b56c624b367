//! The `nrvlm` backend: our captioner, trained by `nrvlm-gen train`. It reads the step's frames
//! and the high-level instruction directly; the question template only decides the mode's
//! output shape (it has no language model to read a question with).

use super::Backend;
use crate::captioner::{self, data};
use crate::error::{GenError, Result};
use crate::query::{Decoding, Mode, Query};
use nrvlm_nn::hub::{self, ModelSpec};
use nrvlm_nn::Placement;

pub struct NrvlmBackend {
    loaded: captioner::Loaded,
    source: String,
}

impl NrvlmBackend {
    pub fn load(model: &str, place: &Placement) -> Result<NrvlmBackend> {
        super::cpu_f32_only("nrvlm", place)?;
        let spec = ModelSpec::parse(model)?;
        let files = hub::resolve(&spec, &["config.json", "model.safetensors", "tokenizer.json"])?;
        let loaded = captioner::load(&files, &place.device)?;
        let source = format!("nrvlm:{}", files.source_id(&files.path("model.safetensors"))?);
        Ok(NrvlmBackend { loaded, source })
    }
}

impl Backend for NrvlmBackend {
    fn name(&self) -> &'static str {
        "nrvlm"
    }

    fn source(&self) -> String {
        self.source.clone()
    }

    fn trained_frames(&self) -> Option<usize> {
        (self.loaded.config.mode == Mode::Video).then_some(self.loaded.config.frames)
    }

    fn wants_depth(&self) -> bool {
        self.loaded.config.use_depth
    }

    fn generate(&mut self, q: &Query, d: &Decoding) -> Result<String> {
        let cfg = &self.loaded.config;
        if cfg.mode != q.mode {
            return Err(GenError::Invalid(format!(
                "this nrvlm model was trained in {} mode; caption with --mode {}",
                cfg.mode.name(),
                cfg.mode.name()
            )));
        }
        let pixels = data::query_pixels(cfg, q.frames, q.depth);
        let instruction = data::instruction_ids(cfg, &self.loaded.tokenizer, &q.episode.meta.description)?;
        let steps = q.episode.steps();
        let one = |step: usize, seed: u64| self.loaded.generate(&pixels, &instruction, step, steps, d, seed);
        match (q.mode, q.step) {
            (Mode::Video, Some(step)) => one(step, q.seed),
            _ => Ok((0..steps)
                .map(|k| Ok(format!("{}. {}", k + 1, one(k, q.seed.wrapping_add(k as u64))?)))
                .collect::<Result<Vec<_>>>()?
                .join("\n")),
        }
    }
}
