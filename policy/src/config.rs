//! The policy's `config.json`: every size and loss weight a run was trained with.

use serde::{Deserialize, Serialize};

use crate::pointnet;

pub const FORMAT: &str = "nrvlm-policy/1";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossWeights {
    pub selection: f64,
    pub affordance: f64,
    /// Per metre of L1 position error.
    pub offset: f64,
    pub rotation: f64,
    pub gripper: f64,
    pub collision: f64,
    pub alignment: f64,
    pub consistency: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights {
            selection: 1.0,
            affordance: 1.0,
            offset: 10.0,
            rotation: 1.0,
            gripper: 1.0,
            collision: 1.0,
            alignment: 0.01,
            consistency: 1e-3,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PolicyConfig {
    pub format: String,
    pub pointnet: pointnet::Config,
    /// Soft-prompt vectors inserted after `[CLS]` (P-tuning).
    pub soft_prompt: usize,
    /// Width the instruction features are projected to.
    pub language: usize,
    pub state: usize,
    pub selection_hidden: usize,
    pub affordance_hidden: usize,
    pub actor_hidden: usize,
    /// The prompt module (`--no-prompt`: the paper's "w/o Pr").
    pub prompt_module: bool,
    pub prompt_size: usize,
    pub temperature: f64,
    /// Width (m) of the Gaussian around the contact point.
    pub affordance_sigma: f32,
    /// Points above this height (m) are kept: the table top itself carries nothing.
    pub min_height: f32,
    pub weights: LossWeights,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            format: FORMAT.to_string(),
            pointnet: pointnet::Config::default(),
            soft_prompt: 20,
            language: 128,
            state: 32,
            selection_hidden: 256,
            affordance_hidden: 128,
            actor_hidden: 256,
            prompt_module: true,
            prompt_size: 64,
            temperature: 0.5,
            affordance_sigma: 0.05,
            min_height: 0.005,
            weights: LossWeights::default(),
        }
    }
}
