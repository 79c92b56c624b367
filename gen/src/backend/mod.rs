//! Instruction generators behind one trait, one file each.
//!
//! A backend answers a [`Query`]: in image mode one question about a whole episode (answered as a
//! numbered list), in video mode one question about one step's frames (answered as one
//! instruction). Each backend wraps the question in its own model family's conversation format.

pub mod check;
pub mod llava;
pub mod moondream;
pub mod nrvlm;
pub mod qwen3_vl;
pub mod retrieval;
pub mod template;
pub(crate) mod vlm;

use crate::error::{GenError, Result};
use crate::query::{Decoding, Query};
use nrvlm_nn::Placement;

pub trait Backend {
    /// The backend's name (`--backend`).
    fn name(&self) -> &'static str;
    /// What goes into the records' `source`: backend, model, revision or weights hash.
    fn source(&self) -> String;
    /// The conversation format it wraps questions in, if any.
    fn family(&self) -> Option<crate::conversation::Family> {
        None
    }
    /// Whether queries should carry depth maps.
    fn wants_depth(&self) -> bool {
        false
    }
    fn generate(&mut self, query: &Query, decoding: &Decoding) -> Result<String>;
    /// Frames per video-mode query the model was trained on, when it has one fixed
    /// count (our captioner); a query of another count is refused, not resampled.
    fn trained_frames(&self) -> Option<usize> {
        None
    }
}

/// Refuses another placement than the CPU in f32 for a backend whose model code is our
/// own (Qwen3-VL, the captioner): it computes in f32 and is tested on the CPU only.
fn cpu_f32_only(backend: &str, place: &Placement) -> Result<()> {
    if !place.is_cpu_f32() {
        return Err(GenError::Invalid(format!(
            "--backend {backend} runs on the CPU in f32 only (our own model code, tested there); \
             --device and --dtype are for llava and moondream"
        )));
    }
    Ok(())
}

pub const BACKENDS: &[&str] = &["template", "retrieval", "nrvlm", "llava", "moondream", "qwen3-vl"];

/// Opens a backend by name. `model` is a `hub:ORG/NAME[@REV]` or a folder (for `retrieval`, the
/// dataset whose train split is searched; default the captioned dataset).
pub fn open(
    name: &str,
    model: Option<&str>,
    data: &std::path::Path,
    place: &Placement,
) -> Result<Box<dyn Backend>> {
    let need_model = || {
        model.ok_or_else(|| {
            GenError::Invalid(format!(
                "--backend {name} needs --model (hub:ORG/NAME or a folder)"
            ))
        })
    };
    Ok(match name {
        "template" => Box::new(template::TemplateBackend::new()),
        "retrieval" => Box::new(retrieval::Retrieval::build(
            model.map(std::path::Path::new).unwrap_or(data),
        )?),
        "nrvlm" => Box::new(nrvlm::NrvlmBackend::load(need_model()?, place)?),
        "llava" => Box::new(llava::LlavaBackend::load(need_model()?, place)?),
        "moondream" => Box::new(moondream::MoondreamBackend::load(need_model()?, place)?),
        "qwen3-vl" => Box::new(qwen3_vl::Qwen3VlBackend::load(need_model()?, place)?),
        other => {
            return Err(GenError::Invalid(format!(
                "unknown backend '{other}' (known: {})",
                BACKENDS.join(", ")
            )))
        }
    })
}
