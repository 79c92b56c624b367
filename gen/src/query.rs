//! What a generator is asked and how it decodes: the reading mode, one query, the
//! sampling settings. The backends answer queries and the captioner is trained per
//! mode, so both take these from here (neither imports the other for them).

use image::RgbImage;
use nrvlm_sim::dataset::reader::RecordedEpisode;

use crate::features::DepthMap;

/// The most frames per step a query shows (video models take 8; a step spans a few
/// dozen recorded frames, so more only repeats them).
pub const MAX_FRAMES: usize = 64;
/// The most tokens generated per query.
pub const MAX_NEW_TOKENS: usize = 4096;
/// Frames per step when neither the user nor the model says.
pub const DEFAULT_FRAMES: usize = 8;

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
    pub episode: &'a RecordedEpisode,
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
