//! The policy's `config.json`: every size and loss weight a run was trained with.

use serde::{Deserialize, Serialize};

use crate::pointnet;

/// Version 2: xyz input features, Euler-bin rotation, instruction positions in
/// Selection, the contact point's coordinates in the actor, frozen label features.
pub const FORMAT: &str = "nrvlm-policy/2";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossWeights {
    pub selection: f64,
    pub affordance: f64,
    /// Per metre of L1 position error.
    pub offset: f64,
    /// Per axis: the mean of the three Euler-bin cross-entropies.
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
            offset: 50.0,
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
    /// Soft-prompt vectors inserted after `[CLS]` (P-tuning); 0: the frozen encoder's
    /// features are fixed, so training encodes every text once.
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
    /// Bins per Euler angle over 360 degrees (PerAct: 72, 5 degrees).
    pub rotation_bins: usize,
    /// `[x, y, z, w]`: the frame the Euler angles are taken in (fitted to the training
    /// rotations, [`crate::rotation::EulerBins::fit`]).
    pub rotation_frame: [f32; 4],
    /// Instruction positions Selection tells apart (later ones share the last).
    pub max_instructions: usize,
    /// The box coordinates are normalised to `[-1, 1]` in, for PointNet++'s input
    /// features and the actor's contact point (the simulator's workspace).
    pub workspace_min: [f32; 3],
    pub workspace_max: [f32; 3],
    pub weights: LossWeights,
    /// Which instruction feature the affordance and actor nets read. Runs saved before
    /// the field existed read Selection's weighted mix.
    #[serde(default = "HeadsInstruction::weighted")]
    pub heads_instruction: HeadsInstruction,
    /// Whether the affordance and actor nets also read the high-level goal (absent:
    /// true, as runs saved before the field). Without it the heads must take the object
    /// and part from the step instruction, so what the step says decides the action.
    #[serde(default = "yes")]
    pub heads_read_goal: bool,
    /// Selection's query also reads how many actions the agent has taken (our deviation
    /// from the paper: the 4-d state cannot tell close_box's three pushes apart). Absent:
    /// false.
    #[serde(default)]
    pub progress_input: bool,
}

/// What the heads read of the episode's instructions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HeadsInstruction {
    /// Selection's softmax-weighted mix of the instruction features.
    Weighted,
    /// The one instruction Selection picks (in training: the true step's with the
    /// teacher-forcing probability, as the prompts are keyed).
    Selected,
}

impl HeadsInstruction {
    fn weighted() -> Self {
        HeadsInstruction::Weighted
    }
}

fn yes() -> bool {
    true
}

/// The largest width any layer of a policy may have (a corrupt config must not ask
/// candle for terabytes).
pub const MAX_WIDTH: usize = 1 << 14;

impl PolicyConfig {
    /// Checks every size and constant a model is built from: widths in 1..=[`MAX_WIDTH`]
    /// (the soft prompt and the prompt module's may be 0), a sane point hierarchy,
    /// positive finite temperatures and widths, a workspace box with volume. The
    /// message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let width = |name: &str, v: usize, zero_ok: bool| -> Result<(), String> {
            if (v == 0 && !zero_ok) || v > MAX_WIDTH {
                return Err(format!(
                    "{name} is {v}, outside {}..={MAX_WIDTH}",
                    u8::from(!zero_ok)
                ));
            }
            Ok(())
        };
        width("soft_prompt", self.soft_prompt, true)?;
        width("language", self.language, false)?;
        width("state", self.state, false)?;
        width("selection_hidden", self.selection_hidden, false)?;
        width("affordance_hidden", self.affordance_hidden, false)?;
        width("actor_hidden", self.actor_hidden, false)?;
        width("prompt_size", self.prompt_size, !self.prompt_module)?;
        width("max_instructions", self.max_instructions, false)?;
        if !(2..=3600).contains(&self.rotation_bins) {
            return Err(format!(
                "rotation_bins is {}, outside 2..=3600",
                self.rotation_bins
            ));
        }
        for (name, v) in [
            ("temperature", self.temperature),
            ("affordance_sigma", f64::from(self.affordance_sigma)),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} is {v}, not a positive number"));
            }
        }
        if !self.min_height.is_finite() || self.rotation_frame.iter().any(|v| !v.is_finite()) {
            return Err("min_height and rotation_frame must be finite".into());
        }
        for i in 0..3 {
            let (lo, hi) = (self.workspace_min[i], self.workspace_max[i]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(format!(
                    "workspace_min[{i}] {lo} is not below workspace_max[{i}] {hi}"
                ));
            }
        }
        let pn = &self.pointnet;
        if !(64..=1 << 16).contains(&pn.points) {
            return Err(format!("pointnet.points is {}, outside 64..=65536", pn.points));
        }
        width("pointnet.in_features", pn.in_features, false)?;
        if pn.levels.is_empty() || pn.fp_mlps.len() != pn.levels.len() || pn.global_mlp.is_empty() {
            return Err("pointnet needs levels, one fp_mlps entry per level and a global_mlp".into());
        }
        let mut below = pn.points;
        for (k, l) in pn.levels.iter().enumerate() {
            if l.centroids == 0 || l.centroids > below || l.neighbours == 0 || l.neighbours > below {
                return Err(format!(
                    "pointnet.levels[{k}]: {} centroids and {} neighbours from {below} points",
                    l.centroids, l.neighbours
                ));
            }
            if !(l.radius.is_finite() && l.radius > 0.0) || l.mlp.is_empty() {
                return Err(format!(
                    "pointnet.levels[{k}]: radius must be positive and mlp non-empty"
                ));
            }
            for &w in &l.mlp {
                width(&format!("pointnet.levels[{k}].mlp"), w, false)?;
            }
            below = l.centroids;
        }
        for (k, mlp) in pn.fp_mlps.iter().enumerate() {
            if mlp.is_empty() {
                return Err(format!("pointnet.fp_mlps[{k}] is empty"));
            }
            for &w in mlp {
                width(&format!("pointnet.fp_mlps[{k}]"), w, false)?;
            }
        }
        for &w in &pn.global_mlp {
            width("pointnet.global_mlp", w, false)?;
        }
        Ok(())
    }

    pub fn euler_bins(&self) -> crate::rotation::EulerBins {
        crate::rotation::EulerBins::new(self.rotation_bins, self.rotation_frame)
    }

    /// `p` mapped to `[-1, 1]` per axis over the workspace.
    pub fn normalise(&self, p: [f32; 3]) -> [f32; 3] {
        let mut out = [0.0; 3];
        for i in 0..3 {
            let (lo, hi) = (self.workspace_min[i], self.workspace_max[i]);
            out[i] = 2.0 * (p[i] - lo) / (hi - lo) - 1.0;
        }
        out
    }
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig {
            format: FORMAT.to_string(),
            pointnet: pointnet::Config::default(),
            soft_prompt: 0,
            language: 128,
            state: 32,
            selection_hidden: 256,
            affordance_hidden: 128,
            actor_hidden: 256,
            prompt_module: true,
            prompt_size: 64,
            temperature: 0.5,
            affordance_sigma: 0.03,
            min_height: 0.005,
            rotation_bins: 72,
            rotation_frame: [0.0, 0.0, 0.0, 1.0],
            max_instructions: 16,
            workspace_min: nrvlm_sim::scene::TABLETOP_BOUNDS.min.map(|v| v as f32),
            workspace_max: nrvlm_sim::scene::TABLETOP_BOUNDS.max.map(|v| v as f32),
            weights: LossWeights::default(),
            heads_instruction: HeadsInstruction::Selected,
            heads_read_goal: false,
            progress_input: true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_saved_before_the_heads_options_load_with_their_old_wiring() {
        let mut v = serde_json::to_value(PolicyConfig::default()).unwrap();
        for key in ["heads_instruction", "heads_read_goal", "progress_input"] {
            v.as_object_mut().unwrap().remove(key);
        }
        let old: PolicyConfig = serde_json::from_value(v).unwrap();
        assert_eq!(old.heads_instruction, HeadsInstruction::Weighted);
        assert!(old.heads_read_goal);
        assert!(!old.progress_input);
        let new = PolicyConfig::default();
        assert_eq!(new.heads_instruction, HeadsInstruction::Selected);
        assert!(!new.heads_read_goal && new.progress_input);
    }

    #[test]
    fn the_default_and_the_bundled_runs_validate() {
        PolicyConfig::default().validate().unwrap();
        for run in ["nrvlm-policy", "nrvlm-policy-next"] {
            let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../data/models")
                .join(run)
                .join("config.json");
            let cfg: PolicyConfig = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
            cfg.validate().unwrap();
        }
        let bad = PolicyConfig {
            language: usize::MAX,
            ..PolicyConfig::default()
        };
        assert!(bad.validate().unwrap_err().starts_with("language is"));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(256))]

        /// A nearly valid config.json (a value replaced or removed) reads and validates
        /// or fails, never panics.
        #[test]
        fn nearly_valid_configs_read_and_validate_or_fail(
            v in nrvlm_core::testing::mutated(serde_json::to_value(PolicyConfig::default()).unwrap(), 4)
        ) {
            if let Ok(cfg) = serde_json::from_value::<PolicyConfig>(v) {
                let _ = cfg.validate();
            }
        }
    }
}
