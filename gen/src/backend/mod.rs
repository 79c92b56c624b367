//! Instruction generators behind one trait, one file each.
//!
//! A backend answers a [`Query`]: in image mode one question about a whole episode (answered as a
//! numbered list), in video mode one question about one step's frames (answered as one
//! instruction). Each backend wraps the question in its own model family's conversation format.

pub mod llava;
pub mod moondream;
pub mod nrvlm;
pub mod qwen3_vl;
pub mod retrieval;
pub mod template;
pub(crate) mod vlm;

use image::RgbImage;

use crate::error::{GenError, Result};
use crate::features::DepthMap;
use nrvlm_sim::dataset::reader::EpisodeRef;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// One front image of the first frame; one numbered answer for the whole episode.
    Image,
    /// The frames of each step; one instruction per step.
    Video,
}

impl Mode {
    pub fn name(self) -> &'static str {
        match self {
            Mode::Image => "image",
            Mode::Video => "video",
        }
    }
}

/// What a backend is asked.
pub struct Query<'a> {
    pub episode: &'a EpisodeRef,
    pub mode: Mode,
    /// The step (video mode).
    pub step: Option<usize>,
    /// The filled question template, not yet wrapped in a conversation.
    pub question: &'a str,
    pub frames: &'a [RgbImage],
    /// The camera the frames come from.
    pub camera: &'a str,
    /// Time of each frame in seconds from the episode start.
    pub times: &'a [f64],
    /// Depth maps of the same frames, when the backend asked for them.
    pub depth: Option<&'a [DepthMap]>,
    /// Seed of any sampling for this query.
    pub seed: u64,
}

/// Decoding settings shared by every generating backend.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Decoding {
    pub max_new_tokens: usize,
    /// 0 is greedy.
    pub temperature: f64,
    pub top_p: Option<f64>,
}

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
}

pub const BACKENDS: &[&str] = &["template", "retrieval", "nrvlm", "llava", "moondream", "qwen3-vl"];

/// Opens a backend by name. `model` is a `hub:ORG/NAME[@REV]` or a folder (for `retrieval`, the
/// dataset whose train split is searched; default the captioned dataset).
pub fn open(name: &str, model: Option<&str>, data: &std::path::Path) -> Result<Box<dyn Backend>> {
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
        "nrvlm" => Box::new(nrvlm::NrvlmBackend::load(need_model()?)?),
        "llava" => Box::new(llava::LlavaBackend::load(need_model()?)?),
        "moondream" => Box::new(moondream::MoondreamBackend::load(need_model()?)?),
        "qwen3-vl" => Box::new(qwen3_vl::Qwen3VlBackend::load(need_model()?)?),
        other => {
            return Err(GenError::Invalid(format!(
                "unknown backend '{other}' (known: {})",
                BACKENDS.join(", ")
            )))
        }
    })
}
