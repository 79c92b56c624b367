//! The I-BC baseline end to end on a tiny dataset (one train task) with a tiny random
//! BERT: training reduces the loss for I-BC and I-BC + F, is deterministic, and a run
//! stopped at a checkpoint resumes to the uninterrupted run's bytes.

use std::path::Path;

use nrvlm_policy::cli::main_with_args;
use nrvlm_policy::models::ibc::train::{train_ibc, IbcTrainOptions};
use nrvlm_policy::models::ibc::IbcConfig;
use nrvlm_policy::training::LogLine;

mod common;
use common::{dataset, encoder, p, scratch};

fn opts(out: &Path, fine_grained: bool, steps: u64) -> IbcTrainOptions {
    IbcTrainOptions {
        data: dataset().to_path_buf(),
        out: out.to_path_buf(),
        config: IbcConfig {
            image_size: 32,
            channels: vec![8, 16, 16],
            hidden: 32,
            rotation_bins: 16,
            fine_grained,
            ..IbcConfig::default()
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
        let report = train_ibc(&opts(&dir, fine_grained, 60), &|_, _, _| {}).unwrap();
        assert_eq!(report.model["method"], if fine_grained { "ibc-f" } else { "ibc" });
        let lines = log(&dir);
        assert_eq!(lines.len(), 6);
        let (first, last) = (&lines[0], &lines[5]);
        assert!(
            last.loss < 0.7 * first.loss,
            "{fine_grained}: {} -> {}",
            first.loss,
            last.loss
        );
        assert_eq!(first.terms.get("selection").unwrap() > 0.0, fine_grained);
        // Validation at every 10th step: the val split's episode, the model as at inference.
        let val = last.val.as_ref().expect("a validation line at the end");
        assert!(val.samples > 0 && val.position_error_m.is_finite() && val.loss.is_finite());
        assert!((0.0..=1.0).contains(&val.gripper_accuracy));
        assert!(val.selection_accuracy > 0.0 || !fine_grained, "{val:?}");
        for f in [
            "config.json",
            "model.safetensors",
            "train.json",
            "checkpoint/state.json",
        ] {
            assert!(dir.join(f).is_file(), "{f}");
        }
        let cfg: IbcConfig =
            serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap();
        assert_eq!(
            (cfg.format.as_str(), cfg.fine_grained),
            (nrvlm_policy::models::ibc::FORMAT, fine_grained)
        );
    }
}

#[test]
fn a_stopped_run_resumes_to_the_uninterrupted_runs_bytes() {
    let a = scratch().join("whole");
    let b = scratch().join("stopped");
    assert_eq!(
        train_ibc(&opts(&a, true, 20), &|_, _, _| {})
            .unwrap()
            .resumed_from,
        0
    );
    let mut half = opts(&b, true, 20);
    half.stop_after = Some(10);
    half.checkpoint_every = 10;
    train_ibc(&half, &|_, _, _| {}).unwrap();
    assert!(!b.join("train.json").is_file());
    let report = train_ibc(&opts(&b, true, 20), &|_, _, _| {}).unwrap();
    assert_eq!(
        report.resumed_from, 10,
        "the report says its timings cover steps 10..20"
    );
    let bytes = |d: &Path| std::fs::read(d.join("model.safetensors")).unwrap();
    assert_eq!(bytes(&a), bytes(&b));
    assert_eq!(log(&a), log(&b));
    let mut other = opts(&b, true, 20);
    other.seed = 6;
    let err = train_ibc(&other, &|_, _, _| {}).err().unwrap().to_string();
    assert!(err.contains("other options"), "{err}");
    // The shard count decides the batch's random streams, so it is part of the run too.
    let mut other = opts(&b, true, 20);
    other.shards = 1;
    let err = train_ibc(&other, &|_, _, _| {}).err().unwrap().to_string();
    assert!(err.contains("shards"), "{err}");
}

/// Rollouts of both variants through `nrvlm-policy eval`: the run's config chooses the
/// model, + F reports Instruction Selection's accuracy, plain I-BC none, and the same
/// command gives the same episode results.
#[test]
fn eval_rolls_out_both_variants_through_the_command_line() {
    for fine_grained in [false, true] {
        let run = scratch().join(format!("eval-run-{fine_grained}"));
        train_ibc(&opts(&run, fine_grained, 20), &|_, _, _| {}).unwrap();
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
                "4",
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
        assert_eq!(report["model"], if fine_grained { "ibc-f" } else { "ibc" });
        assert_eq!(report["prompt_module"], false);
        let task = &report["tasks"][0];
        assert_eq!(task["episodes"], 1);
        let steps = task["selection_steps"].as_u64().unwrap();
        assert_eq!(steps > 0, fine_grained, "{task}");
        assert!(episodes.contains("\"actions\""));
        assert_eq!(eval("b").1, episodes, "the same command, the same rollouts");
    }
}

/// Mixed precision: + F trains in bf16 (f32 weights, finite falling loss) and the run
/// evaluates in f16 through the command line.
#[test]
fn half_precision_trains_and_evaluates() {
    let dir = scratch().join("bf16");
    let mut o = opts(&dir, true, 30);
    o.dtype = candle_core::DType::BF16;
    let report = train_ibc(&o, &|_, _, _| {}).unwrap();
    assert_eq!(report.compute_dtype.as_deref(), Some("bf16"));
    let lines = log(&dir);
    assert!(lines.iter().all(|l| l.loss.is_finite()));
    assert!(
        lines[2].loss < lines[0].loss,
        "{} -> {}",
        lines[0].loss,
        lines[2].loss
    );
    let weights =
        candle_core::safetensors::load(dir.join("model.safetensors"), &candle_core::Device::Cpu).unwrap();
    assert!(weights.values().all(|t| t.dtype() == candle_core::DType::F32));
    let code = main_with_args([
        "nrvlm-policy",
        "eval",
        "--run",
        p(&dir),
        "--data",
        p(dataset()),
        "--text-encoder",
        p(encoder()),
        "--max-steps",
        "2",
        "--dtype",
        "f16",
    ]);
    assert_eq!(code, 0);
}
