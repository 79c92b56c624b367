//! The demo's policy stage: the bundled NaturalVLM policy, the step-text run (trained on
//! the full dataset's train split; its heads read the selected step instruction, so its
//! success depends on the instructions; see the README) rolled out on the simulated episodes' scenes, once per
//! instruction source (the synthetic references, the template baseline, the bundled
//! captioner), so the table shows what the instruction source does to task success.
//! It needs the MiniLM text encoder; without one the stage is skipped with a note.

use std::path::Path;

use anyhow::{Context, Result};
use nrvlm_policy::data::PerTask;
use nrvlm_policy::eval::{evaluate_episodes, EvalOptions, EvalReport, Method};
use nrvlm_policy::models::naturalvlm::Policy;

/// The bundled policy, written out and loaded like any run folder.
const RUN_FILES: &[(&str, &[u8])] = &[
    (
        "config.json",
        include_bytes!("../../data/models/nrvlm-policy-steptext/config.json"),
    ),
    (
        "lexicon.json",
        include_bytes!("../../data/models/nrvlm-policy-steptext/lexicon.json"),
    ),
    (
        "model.safetensors",
        include_bytes!("../../data/models/nrvlm-policy-steptext/model.safetensors"),
    ),
];

/// What the stage did: a report per instruction source, or why it was skipped.
pub enum PolicyStage {
    Ran(Vec<EvalReport>),
    Skipped(String),
}

/// Rolls the bundled policy out on every episode under `episodes` with each of the
/// instruction files in `generated` (`references.jsonl`, `template.jsonl`, `nrvlm.jsonl`).
pub fn run_policy(episodes: &Path, generated: &Path, seed: u64) -> Result<PolicyStage> {
    let encoder = match nrvlm_nn::text::locate(None) {
        Ok(dir) => dir,
        Err(e) => return Ok(PolicyStage::Skipped(e.to_string())),
    };
    let run = generated.join("nrvlm-policy");
    std::fs::create_dir_all(&run).with_context(|| format!("creating {}", run.display()))?;
    for (name, bytes) in RUN_FILES {
        std::fs::write(run.join(name), bytes)
            .with_context(|| format!("writing {}", run.join(name).display()))?;
    }
    let policy = Policy::load(&run, Some(&encoder), &nrvlm_nn::Device::Cpu)?;
    let mut chosen = Vec::new();
    chosen.extend(nrvlm_sim::dataset::reader::list_split(
        episodes,
        super::DEMO_SPLIT,
        &[],
    )?);
    let mut reports = Vec::new();
    for (label, file) in [
        ("references", "references.jsonl"),
        ("template", "template.jsonl"),
        ("nrvlm captioner", "nrvlm.jsonl"),
    ] {
        let opts = EvalOptions {
            method: Method::Policy,
            run: Some(run.clone()),
            data: episodes.to_path_buf(),
            split: super::DEMO_SPLIT.into(),
            tasks: Vec::new(),
            episodes_per_task: PerTask::at_most(1),
            max_steps: nrvlm_sim::rollout::MAX_ACTIONS,
            instructions: Some(generated.join(file)),
            allow_missing: false,
            seed,
            text_encoder: Some(encoder.clone()),
            no_rollouts: false,
            label: Some(label.to_string()),
            retry_ignoring_collisions: false,
            generic_goal: false,
            videos: None,
            device: nrvlm_nn::Device::Cpu,
            dtype: nrvlm_nn::DType::F32,
        };
        let (mut report, _) = evaluate_episodes(
            &opts,
            Some(&policy as &dyn nrvlm_policy::models::Agent),
            &chosen,
            &|_, _| {},
        )?;
        // Name files the same way whatever folder the run used.
        report.run = Some("data/models/nrvlm-policy-steptext".into());
        report.data = "episodes".into();
        report.instructions = format!("generated/{file}");
        reports.push(report);
    }
    Ok(PolicyStage::Ran(reports))
}
