//! The PerAct baseline end to end on a tiny dataset (one train task) with a tiny random
//! BERT: training reduces the loss for PerAct and PerAct + F, a run stopped at a
//! checkpoint resumes to the uninterrupted run's bytes, and `eval` rolls out both
//! variants through the command line, the same command giving the same rollouts.

use std::path::Path;

use nrvlm_policy::cli::main_with_args;
use nrvlm_policy::models::peract::train::{train_peract, PerActTrainOptions};
use nrvlm_policy::models::peract::PerActConfig;
use nrvlm_policy::training::LogLine;

mod common;
use common::{dataset, encoder, p, scratch};

fn opts(out: &Path, fine_grained: bool, steps: u64) -> PerActTrainOptions {
    PerActTrainOptions {
        data: dataset().to_path_buf(),
        out: out.to_path_buf(),
        config: PerActConfig {
            grid: 16,
            patch: 4,
            dim: 32,
            latents: 16,
            layers: 1,
            heads: 2,
            tokens: 8,
            hidden: 32,
            rotation_bins: 16,
            points: 2048,
            fine_grained,
            ..PerActConfig::default()
        },
        steps,
        batch: 8,
        seed: 5,
        learning_rate: 3e-3,
        warmup: 5,
        text_encoder: encoder().to_path_buf(),
        tasks: vec!["push_button".into()],
        checkpoint_every: 1000,
        log_every: 10,
        stop_after: None,
        val_every: 10,
        val_episodes_per_task: 10,
        device: candle_core::Device::Cpu,
        dtype: candle_core::DType::F32,
        episodes_per_task: None,
        shards: 2,
    }
}

fn log(dir: &Path) -> Vec<LogLine> {
    std::fs::read_to_string(dir.join("train-log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: LogLine = serde_json::from_str(l).unwrap();
            v.samples_per_s = 0.0;
            v
        })
        .collect()
}

#[test]
fn training_reduces_the_loss_of_both_variants() {
    for fine_grained in [false, true] {
        let dir = scratch().join(format!("fit-{fine_grained}"));
        let report = train_peract(&opts(&dir, fine_grained, 40), &|_, _, _| {}).unwrap();
        assert_eq!(
            report.model["method"],
            if fine_grained { "peract-f" } else { "peract" }
        );
        let lines = log(&dir);
        assert_eq!(lines.len(), 4);
        let (first, last) = (&lines[0], &lines[3]);
        assert!(
            last.loss < 0.8 * first.loss,
            "{fine_grained}: {} -> {}",
            first.loss,
            last.loss
        );
        assert!(
            last.terms.get("position").unwrap() < first.terms.get("position").unwrap(),
            "the voxel heatmap learns"
        );
        assert!(first.terms.get("offset").unwrap() > 0.0, "the offset is logged");
        assert_eq!(first.terms.get("selection").unwrap() > 0.0, fine_grained);
        let val = last.val.as_ref().expect("a validation line at the end");
        assert!(val.samples > 0 && val.position_error_m.is_finite() && val.loss.is_finite());
        assert!(val.position_error_m < 1.5, "{val:?}");
        assert!((0.0..=1.0).contains(&val.gripper_accuracy));
        let cfg: PerActConfig =
            serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap();
        assert_eq!(
            (cfg.format.as_str(), cfg.fine_grained),
            (nrvlm_policy::models::peract::FORMAT, fine_grained)
        );
    }
}

#[test]
fn a_stopped_run_resumes_to_the_uninterrupted_runs_bytes() {
    let a = scratch().join("whole");
    let b = scratch().join("stopped");
    // Log lines at 6 (where the stopped run stops), 10 (validation) and 12.
    let whole = |out: &Path| PerActTrainOptions {
        log_every: 6,
        ..opts(out, true, 12)
    };
    assert_eq!(train_peract(&whole(&a), &|_, _, _| {}).unwrap().resumed_from, 0);
    let mut half = whole(&b);
    half.stop_after = Some(6);
    half.checkpoint_every = 6;
    train_peract(&half, &|_, _, _| {}).unwrap();
    assert!(!b.join("train.json").is_file());
    let report = train_peract(&whole(&b), &|_, _, _| {}).unwrap();
    assert_eq!(
        report.resumed_from, 6,
        "the report says its timings cover steps 6..12"
    );
    let bytes = |d: &Path| std::fs::read(d.join("model.safetensors")).unwrap();
    assert_eq!(bytes(&a), bytes(&b));
    assert_eq!(log(&a), log(&b));
    // A checkpoint made with other options is not resumed.
    let mut other = whole(&b);
    other.seed = 6;
    let err = train_peract(&other, &|_, _, _| {}).err().unwrap().to_string();
    assert!(err.contains("other options"), "{err}");
}

#[test]
fn eval_rolls_out_both_variants_through_the_command_line() {
    for fine_grained in [false, true] {
        let run = scratch().join(format!("eval-run-{fine_grained}"));
        train_peract(&opts(&run, fine_grained, 10), &|_, _, _| {}).unwrap();
        let eval = |name: &str| {
            let out = scratch().join(format!("{name}-{fine_grained}.json"));
            let code = main_with_args([
                "nrvlm-policy",
                "eval",
                "--run",
                p(&run),
                "--data",
                p(dataset()),
                "--text-encoder",
                p(encoder()),
                "--max-steps",
                "3",
                "--out",
                p(&out),
            ]);
            assert_eq!(code, 0);
            let report: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
            let episodes = std::fs::read_to_string(out.with_extension("episodes.jsonl")).unwrap();
            (report, episodes)
        };
        let (report, episodes) = eval("a");
        assert_eq!(report["model"], if fine_grained { "peract-f" } else { "peract" });
        let task = &report["tasks"][0];
        assert_eq!(task["episodes"], 1);
        let steps = task["selection_steps"].as_u64().unwrap();
        assert_eq!(steps > 0, fine_grained, "{task}");
        assert!(episodes.contains("\"actions\""));
        assert_eq!(eval("b").1, episodes, "the same command, the same rollouts");
    }
}
