//! `work/plan.json`: what an ablation is, how two folders' plans are compared on resume and
//! merge, and the command that makes it.

use serde::{Deserialize, Serialize};

use super::Protocol;

pub const PLAN_FORMAT: &str = "nrvlm-ablation-plan/1";

/// `work/plan.json`: what the ablation is. Two folders hold the same ablation when
/// their plans agree on everything but where the dataset and the run were read.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub format: String,
    pub data: String,
    pub run: String,
    /// FNV-1a of the run's `model.safetensors` (the policy, wherever it lies).
    pub run_weights: String,
    pub prompt_module: bool,
    pub split: String,
    pub episodes_per_task: Option<usize>,
    pub seed: u64,
    pub protocol: Protocol,
    pub max_steps: usize,
    pub confidence_n: usize,
    pub sources: Vec<PlanSource>,
    pub baseline: String,
    pub episodes: Vec<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanSource {
    pub name: String,
    pub spec: String,
}

impl Plan {
    /// The first field in which two plans differ, other than the paths.
    pub(super) fn differs_from(&self, other: &Plan) -> Option<&'static str> {
        let checks: [(&'static str, bool); 12] = [
            ("format", self.format == other.format),
            ("run_weights", self.run_weights == other.run_weights),
            ("prompt_module", self.prompt_module == other.prompt_module),
            ("split", self.split == other.split),
            (
                "episodes_per_task",
                self.episodes_per_task == other.episodes_per_task,
            ),
            ("seed", self.seed == other.seed),
            ("protocol", self.protocol == other.protocol),
            ("max_steps", self.max_steps == other.max_steps),
            ("confidence_n", self.confidence_n == other.confidence_n),
            ("sources", self.sources == other.sources),
            ("baseline", self.baseline == other.baseline),
            ("episodes", self.episodes == other.episodes),
        ];
        checks.iter().find(|(_, same)| !same).map(|(f, _)| *f)
    }

    /// The command that makes this ablation, spelt from the plan (so a resumed or merged
    /// run records the same one).
    pub fn command(&self) -> String {
        let mut c = format!(
            "nrvlm ablate --data {} --run {} --split {} --seed {} --protocol {} --max-steps {} --confidence-n {}",
            self.data,
            self.run,
            self.split,
            self.seed,
            match self.protocol {
                Protocol::Rlbench => "rlbench",
                Protocol::Peract => "peract",
            },
            self.max_steps,
            self.confidence_n
        );
        if let Some(n) = self.episodes_per_task {
            c.push_str(&format!(" --episodes-per-task {n}"));
        }
        for s in &self.sources {
            c.push_str(&format!(" --source {}={}", s.name, s.spec));
        }
        c
    }
}
