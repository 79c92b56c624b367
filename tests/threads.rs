//! `nrvlm policy` runs candle's CPU kernels on the calling thread
//! (`nrvlm_nn::device::ops_on_calling_thread`) for speed; this checks what that must not
//! change: a training run gives the same weights whether candle's kernel pool is off
//! (`CANDLE_NUM_THREADS=1`, the default) or on (`CANDLE_NUM_THREADS=2`, set by a user),
//! for the NaturalVLM policy and a baseline, each with two data-parallel shards.

use std::path::{Path, PathBuf};
use std::process::Command;

use nrvlm_sim::dataset::DatasetConfig;
use nrvlm_sim::record::RecordMode;

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn nrvlm(args: &[&str], candle_threads: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_nrvlm"))
        .args(args)
        .env("CANDLE_NUM_THREADS", candle_threads)
        .output()
        .expect("nrvlm runs");
    assert!(
        out.status.success(),
        "nrvlm {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn training_bytes_do_not_depend_on_candles_kernel_threads() {
    let scratch = tempfile::tempdir().unwrap();
    let data = scratch.path().join("ds");
    nrvlm_sim::dataset::build(
        &DatasetConfig {
            out: data.clone(),
            tasks: vec![nrvlm_sim::tasks::by_name("push_button").unwrap()],
            episodes_per_task: 6,
            seed: 0,
            refs_per_step: 2,
            record: RecordMode::Keyframes,
            splits: nrvlm_sim::dataset::SPLITS.to_vec(),
            shard: None,
            command: "threads test".into(),
        },
        &|| {},
    )
    .unwrap();
    let encoder = scratch.path().join("bert");
    nrvlm(
        &["policy", "tiny-encoder", "--data", p(&data), "--out", p(&encoder)],
        "1",
    );
    for method in ["naturalvlm", "peract"] {
        let weights: Vec<Vec<u8>> = ["1", "2"]
            .into_iter()
            .map(|threads| {
                let out: PathBuf = scratch.path().join(format!("{method}-{threads}"));
                let mut args = vec![
                    "policy",
                    "-q",
                    "train",
                    "--method",
                    method,
                    "--data",
                    p(&data),
                    "--tasks",
                    "push_button",
                    "--out",
                    p(&out),
                    "--steps",
                    "3",
                    "--batch",
                    "8",
                    "--warmup",
                    "1",
                    "--shards",
                    "2",
                    "--seed",
                    "4",
                    "--text-encoder",
                    p(&encoder),
                ];
                if method == "peract" {
                    args.extend(["--voxels", "16", "--points", "2048"]);
                } else {
                    args.extend(["--points", "512"]);
                }
                nrvlm(&args, threads);
                std::fs::read(out.join("model.safetensors")).unwrap()
            })
            .collect();
        assert!(!weights[0].is_empty());
        assert!(weights[0] == weights[1], "{method}: the weights differ");
    }
}
