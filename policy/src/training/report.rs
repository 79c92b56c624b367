//! `train.json`, the same report for every model: what was trained on what, how long it
//! took phase by phase, and the fields the model adds of its own.

use candle_core::DType;
use serde::{Deserialize, Serialize};

/// What `nrvlm-policy train` prints and writes as `train.json` when a run finishes.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainReport {
    pub data: String,
    pub tasks: Vec<String>,
    pub episodes: usize,
    pub samples: usize,
    pub steps: u64,
    pub batch: usize,
    pub seed: u64,
    pub trainable_parameters: usize,
    pub load_seconds: f64,
    /// The steps already done when the invocation that finished the run began (0: trained
    /// in one go; absent in reports before it was recorded). `train_seconds`,
    /// `samples_per_s` and `phases_ms` cover the steps after it; the log covers them all.
    #[serde(default)]
    pub resumed_from: u64,
    pub train_seconds: f64,
    pub samples_per_s: f64,
    /// `--dtype` when not f32 (bf16 / f16 compute, f32 weights).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compute_dtype: Option<String>,
    /// Mean wall time per training step, phase by phase (reports before it read None).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phases_ms: Option<Phases>,
    /// The model's own fields: NaturalVLM `prompt_module`, `text_encoder`,
    /// `contact_target_median_distance_m`, `schedule`; the baselines `method`, `final_loss`.
    #[serde(flatten)]
    pub model: serde_json::Map<String, serde_json::Value>,
    /// What wrote this report: tool, version, commit, command line (absent in reports
    /// written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<nrvlm_core::Provenance>,
}

/// Where a training step's time goes (mean milliseconds per step of this invocation).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Phases {
    /// The batch's inputs: samples drawn and augmented, texts and their features, images
    /// or voxels, the frozen encoder's tokens, targets.
    pub assemble: f64,
    /// The model's forward pass and losses.
    pub forward: f64,
    pub backward: f64,
    /// AdamW's update of every weight.
    pub optimizer: f64,
}

impl Phases {
    /// Each phase the slower of the two (shards run side by side).
    pub fn max(&self, o: &Phases) -> Phases {
        Phases {
            assemble: self.assemble.max(o.assemble),
            forward: self.forward.max(o.forward),
            backward: self.backward.max(o.backward),
            optimizer: self.optimizer.max(o.optimizer),
        }
    }

    pub fn add(&mut self, o: &Phases) {
        self.assemble += o.assemble;
        self.forward += o.forward;
        self.backward += o.backward;
        self.optimizer += o.optimizer;
    }

    pub fn scaled(&self, k: f64) -> Phases {
        Phases {
            assemble: self.assemble * k,
            forward: self.forward * k,
            backward: self.backward * k,
            optimizer: self.optimizer * k,
        }
    }
}

/// A report's `compute_dtype`: None for f32 (reports before `--dtype` read the same).
pub fn dtype_name(dtype: DType) -> Option<String> {
    (dtype != DType::F32).then(|| dtype.as_str().to_string())
}
