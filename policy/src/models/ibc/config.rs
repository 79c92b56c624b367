//! I-BC's `config.json`: the cameras and image side it reads, the CNN's widths, the
//! bounds its position head covers, and the model's state input.

use serde::{Deserialize, Serialize};

/// The format tag of an I-BC run's `config.json`.
pub const FORMAT: &str = "nrvlm-ibc/1";

/// `config.json` of an I-BC run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IbcConfig {
    pub format: String,
    /// The cameras read, in this order; each gives an RGB-D image (4 channels).
    pub cameras: Vec<String>,
    /// The side images are resized to (square).
    pub image_size: usize,
    /// Output channels of each conv block (each halves the resolution).
    pub channels: Vec<usize>,
    /// Width of the sentence features (MiniLM: 384).
    pub language: usize,
    pub hidden: usize,
    /// Bins per Euler axis (72: PerAct's 5 degrees).
    pub rotation_bins: usize,
    /// The "+F" variant: Instruction Selection over the step instructions.
    pub fine_grained: bool,
    /// The most step instructions an episode may have (+F's position keys).
    pub max_instructions: usize,
    /// Positions are predicted normalised to these bounds (metres), as `[-1, 1]`.
    pub bounds_min: [f32; 3],
    pub bounds_max: [f32; 3],
    /// The frame the Euler bins are measured in, `[x, y, z, w]` (fitted to the data).
    pub rotation_frame: [f32; 4],
}

impl Default for IbcConfig {
    fn default() -> Self {
        IbcConfig {
            format: FORMAT.into(),
            cameras: ["front", "left_shoulder", "right_shoulder", "wrist"]
                .map(String::from)
                .to_vec(),
            image_size: 128,
            channels: vec![32, 64, 64, 64],
            language: 384,
            hidden: 256,
            rotation_bins: 72,
            fine_grained: false,
            max_instructions: 16,
            // The simulator's table-top box, as the NaturalVLM policy's workspace.
            bounds_min: nrvlm_sim::scene::TABLETOP_BOUNDS.min.map(|v| v as f32),
            bounds_max: nrvlm_sim::scene::TABLETOP_BOUNDS.max.map(|v| v as f32),
            rotation_frame: [0.0, 0.0, 0.0, 1.0],
        }
    }
}

impl IbcConfig {
    /// Why the configuration cannot build a model, if it cannot.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.cameras.is_empty() || self.channels.is_empty() {
            return Err("an I-BC model needs at least one camera and one conv block".into());
        }
        if self.image_size >> self.channels.len() == 0 {
            return Err(format!(
                "image_size {} is too small for {} stride-2 blocks",
                self.image_size,
                self.channels.len()
            ));
        }
        if self.rotation_bins < 2 || self.max_instructions == 0 {
            return Err("rotation_bins must be at least 2 and max_instructions at least 1".into());
        }
        if (0..3).any(|i| self.bounds_max[i] <= self.bounds_min[i]) {
            return Err("bounds_max must exceed bounds_min on every axis".into());
        }
        Ok(())
    }

    /// A position in metres, normalised to `[-1, 1]` within the bounds.
    pub fn normalise(&self, p: [f32; 3]) -> [f32; 3] {
        std::array::from_fn(|i| {
            2.0 * (p[i] - self.bounds_min[i]) / (self.bounds_max[i] - self.bounds_min[i]) - 1.0
        })
    }

    /// The inverse of [`IbcConfig::normalise`].
    pub fn denormalise(&self, p: [f32; 3]) -> [f32; 3] {
        std::array::from_fn(|i| {
            self.bounds_min[i] + (p[i] + 1.0) * 0.5 * (self.bounds_max[i] - self.bounds_min[i])
        })
    }
}

/// The model's state input: gripper open, then its position normalised like the targets.
pub fn state_input(cfg: &IbcConfig, state: [f32; 4]) -> [f32; 4] {
    let p = cfg.normalise([state[1], state[2], state[3]]);
    [state[0], p[0], p[1], p[2]]
}
