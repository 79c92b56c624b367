//! End to end: every backend on tiny random models (from a folder and from an offline hub
//! cache), the trained captioner against the baselines, determinism, resume, and bad input.
//! One small dataset is built once per test binary.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use nrvlm_metrics::cli::source_table::{build, TableArgs, TableFormat};
use nrvlm_sim::dataset::DatasetConfig;
use nrvlm_sim::record::RecordMode;

mod captions;
mod input;

const TEMPLATE_IMAGE: &str = "prompts/image-steps.txt";
const TEMPLATE_VIDEO: &str = "prompts/video-step-history.txt";
const TEMPLATE_VIDEO_OTHER: &str = "prompts/video-step.txt";

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| tempfile::tempdir().unwrap().keep())
}

/// Three train tasks and one novel task, 24 episodes each (20 / 2 / 2).
fn dataset() -> &'static Path {
    static DATA: OnceLock<PathBuf> = OnceLock::new();
    DATA.get_or_init(|| {
        let out = scratch().join("ds");
        let tasks = ["open_drawer", "push_button", "turn_tap", "close_drawer"]
            .iter()
            .map(|t| nrvlm_sim::tasks::by_name(t).unwrap())
            .collect();
        let cfg = DatasetConfig {
            out: out.clone(),
            tasks,
            episodes_per_task: 24,
            seed: 0,
            refs_per_step: 3,
            record: RecordMode::Keyframes,
            splits: nrvlm_sim::dataset::SPLITS.to_vec(),
            shard: None,
            command: "gen e2e test".into(),
        };
        nrvlm_sim::dataset::build(&cfg, &|| {}).unwrap();
        out
    })
}

fn gen(args: &[&str], envs: &[(&str, &Path)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_nrvlm-gen"));
    cmd.current_dir(root()).args(args).env_remove("HF_HUB_OFFLINE");
    for (k, v) in envs {
        cmd.env(k, v);
    }
    cmd.output().unwrap()
}

fn ok(out: Output) -> String {
    assert!(
        out.status.success(),
        "failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Fails with exit code 2 and a one-line message containing `needle`.
fn fails(out: Output, needle: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {err}");
    assert_eq!(err.trim().lines().count(), 1, "not one line: {err}");
    assert!(err.contains(needle), "expected '{needle}' in: {err}");
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn records(path: &Path) -> Vec<nrvlm_core::InstructionRecord> {
    nrvlm_core::records::read_records(path)
        .unwrap()
        .into_iter()
        .map(|(_, r)| r)
        .collect()
}

fn caption(
    backend: &str,
    model: Option<&Path>,
    mode: &str,
    split: &str,
    out: &Path,
    extra: &[&str],
) -> Output {
    let template = if mode == "image" {
        TEMPLATE_IMAGE
    } else {
        TEMPLATE_VIDEO
    };
    let mut args = vec![
        "caption",
        "--data",
        p(dataset()),
        "--split",
        split,
        "--backend",
        backend,
        "--mode",
        mode,
        "--template",
        template,
        "--out",
        p(out),
        "--max-new-tokens",
        "12",
    ];
    if let Some(m) = model {
        args.extend(["--model", p(m)]);
    }
    // `extra` flags replace the defaults above (clap refuses repeated flags).
    let mut i = 0;
    while i < extra.len() {
        match args.iter().position(|a| *a == extra[i]) {
            Some(at) if i + 1 < extra.len() => args[at + 1] = extra[i + 1],
            _ => args.extend(&extra[i..(i + 2).min(extra.len())]),
        }
        i += 2;
    }
    gen(&args, &[])
}

#[test]
fn every_backend_runs_from_a_folder_and_from_an_offline_hub_cache() {
    let dir = scratch().join("tiny");
    let cache = scratch().join("hf-cache");
    let commit = "0123456789abcdef0123456789abcdef01234567";
    for arch in ["llava", "moondream", "qwen3-vl", "nrvlm"] {
        let model = dir.join(arch);
        ok(gen(&["tiny-model", "--arch", arch, "--out", p(&model)], &[]));
        let modes: &[&str] = if arch == "nrvlm" {
            &["video"]
        } else {
            &["image", "video"]
        };
        for mode in modes {
            let out = dir.join(format!("{arch}-{mode}.jsonl"));
            ok(caption(
                arch,
                Some(&model),
                mode,
                "test",
                &out,
                &["--tasks", "push_button,close_drawer"],
            ));
            let recs = records(&out);
            assert!(!recs.is_empty());
            assert!(recs
                .iter()
                .all(|r| r.source.starts_with(&format!("{arch}:")) && r.source.contains("sha256:")));
            let meta: serde_json::Value =
                serde_json::from_slice(&std::fs::read(dir.join(format!("{arch}-{mode}.meta.json"))).unwrap())
                    .unwrap();
            assert_eq!(meta["steps"].as_u64().unwrap() as usize, recs.len());
            assert_eq!(meta["mode"], *mode);
            let command = meta["provenance"]["command"].as_str().unwrap();
            assert!(
                command.starts_with("nrvlm-gen caption --data ")
                    && command.contains(&format!("--backend {arch} ")),
                "{command}"
            );
            assert_eq!(meta["provenance"]["tool"], "nrvlm-gen");
        }
        // The same files laid out as a hub cache, read with HF_HUB_OFFLINE=1 and no network.
        let files: Vec<String> = std::fs::read_dir(&model)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .collect();
        let names: Vec<&str> = files.iter().map(String::as_str).collect();
        let repo = format!("tiny-random/{arch}");
        nrvlm_nn::hub::install_into_cache(&cache, &repo, commit, &model, &names).unwrap();
        let out = dir.join(format!("{arch}-hub.jsonl"));
        let spec = format!("hub:{repo}");
        let mode = modes[0];
        let template = if mode == "image" {
            TEMPLATE_IMAGE
        } else {
            TEMPLATE_VIDEO
        };
        let args = [
            "caption",
            "--data",
            p(dataset()),
            "--split",
            "test",
            "--tasks",
            "push_button",
            "--backend",
            arch,
            "--model",
            &spec,
            "--mode",
            mode,
            "--template",
            template,
            "--out",
            p(&out),
            "--max-new-tokens",
            "8",
        ];
        let offline = [
            ("HF_HUB_OFFLINE", Path::new("1")),
            ("HF_HUB_CACHE", cache.as_path()),
        ];
        ok(gen(&args, &offline));
        let recs = records(&out);
        assert!(
            recs.iter().all(|r| r.source == format!("{arch}:{repo}@{commit}")),
            "{:?}",
            recs[0].source
        );
    }
    // A model the cache does not have: a clear error, no network, no output.
    let out = dir.join("missing.jsonl");
    let args = [
        "caption",
        "--data",
        p(dataset()),
        "--split",
        "test",
        "--backend",
        "llava",
        "--model",
        "hub:nobody/nothing",
        "--mode",
        "image",
        "--template",
        TEMPLATE_IMAGE,
        "--out",
        p(&out),
    ];
    fails(
        gen(
            &args,
            &[
                ("HF_HUB_OFFLINE", Path::new("1")),
                ("HF_HUB_CACHE", cache.as_path()),
            ],
        ),
        "HF_HUB_OFFLINE",
    );
    assert!(!out.exists());
}

fn score(refs: &[PathBuf], hyps: &[PathBuf]) -> nrvlm_metrics::cli::source_table::SourceTable {
    build(&TableArgs {
        refs: refs.to_vec(),
        hyps: hyps.to_vec(),
        dataset: Some(dataset().join("dataset.json")),
        novel_tasks: Vec::new(),
        format: TableFormat::Json,
        confidence_n: 100,
        seed: 1,
        facts: Vec::new(),
        lexicon: None,
        embedding: false,
        text_encoder: None,
    })
    .unwrap()
}

#[test]
fn trained_captioner_beats_template_and_retrieval_on_held_out_train_task_steps() {
    let model = scratch().join("captioner");
    let report = ok(gen(
        &[
            "train",
            "--data",
            p(dataset()),
            "--out",
            p(&model),
            "--epochs",
            "40",
            "--seed",
            "0",
            "--format",
            "json",
        ],
        &[],
    ));
    let report: serde_json::Value = serde_json::from_str(&report).unwrap();
    assert_eq!(report["epochs"], 40);
    for f in [
        "config.json",
        "model.safetensors",
        "tokenizer.json",
        "train-log.jsonl",
    ] {
        assert!(model.join(f).is_file(), "{f}");
    }
    let log = std::fs::read_to_string(model.join("train-log.jsonl")).unwrap();
    let losses: Vec<f64> = log
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["train_loss"]
                .as_f64()
                .unwrap()
        })
        .collect();
    assert_eq!(losses.len(), 40);
    assert!(losses[39] < 0.5 * losses[0], "loss did not fall: {losses:?}");

    // Held out: the val and test splits.
    let dir = scratch().join("compare");
    std::fs::create_dir_all(&dir).unwrap();
    let mut hyps = Vec::new();
    for backend in ["template", "retrieval", "nrvlm"] {
        let mut all = Vec::new();
        for split in ["val", "test"] {
            let out = dir.join(format!("{backend}-{split}.jsonl"));
            let m = (backend == "nrvlm").then_some(model.as_path());
            ok(caption(
                backend,
                m,
                "video",
                split,
                &out,
                &["--max-new-tokens", "40", "--template", "prompts/video-step.txt"],
            ));
            all.extend(records(&out));
        }
        let merged = dir.join(format!("{backend}.jsonl"));
        nrvlm_core::records::write_records(&merged, &all).unwrap();
        hyps.push(merged);
    }
    let refs = ["val", "test"].map(|s| dataset().join("references").join(format!("{s}.jsonl")));
    let table = score(&refs, &hyps);
    let train_row = |source: &str| {
        table
            .rows
            .iter()
            .find(|r| r.source.starts_with(source) && r.group == "train tasks")
            .unwrap_or_else(|| panic!("no train-task row for {source}"))
    };
    let (template, retrieval, nrvlm) = (train_row("template"), train_row("retrieval"), train_row("nrvlm"));
    assert!(nrvlm.steps >= 40, "{} held-out steps", nrvlm.steps);
    for other in [template, retrieval] {
        assert!(
            nrvlm.bleu.score > other.bleu.score,
            "BLEU {} vs {} {}",
            nrvlm.bleu.score,
            other.source,
            other.bleu.score
        );
        assert!(
            nrvlm.rouge_l.score > other.rouge_l.score,
            "ROUGE-L {} vs {} {}",
            nrvlm.rouge_l.score,
            other.source,
            other.rouge_l.score
        );
    }
    assert!(table.rows.iter().any(|r| r.group == "novel tasks"));
}

#[test]
fn same_seed_same_checkpoint_bytes_and_captions_and_resume_matches() {
    let dir = scratch().join("determinism");
    let train = |out: &Path, epochs: &str| {
        ok(gen(
            &[
                "train",
                "--data",
                p(dataset()),
                "--out",
                p(out),
                "--epochs",
                epochs,
                "--seed",
                "5",
                "--hidden",
                "32",
                "--layers",
                "1",
            ],
            &[],
        ));
    };
    let (a, b, c) = (dir.join("a"), dir.join("b"), dir.join("c"));
    train(&a, "2");
    train(&b, "2");
    let bytes = |d: &Path| std::fs::read(d.join("model.safetensors")).unwrap();
    assert_eq!(bytes(&a), bytes(&b), "same seed, different weights");
    // Interrupted after one epoch and resumed: the same bytes as the uninterrupted run.
    train(&c, "1");
    assert_ne!(bytes(&c), bytes(&a));
    // A resume with an option that shapes the model is refused, naming it.
    fails(
        gen(
            &[
                "train",
                "--data",
                p(dataset()),
                "--out",
                p(&c),
                "--epochs",
                "2",
                "--seed",
                "5",
                "--hidden",
                "32",
                "--layers",
                "2",
            ],
            &[],
        ),
        "has --layers 1, this command --layers 2",
    );
    train(&c, "2");
    assert_eq!(bytes(&c), bytes(&a), "resumed training differs");
    assert_eq!(
        std::fs::read(c.join("train-log.jsonl"))
            .unwrap()
            .iter()
            .filter(|&&b| b == b'\n')
            .count(),
        2
    );

    // Sampled captions with a seed: the same bytes twice, other bytes with another seed.
    let cap = |out: &Path, seed: &str| {
        ok(caption(
            "nrvlm",
            Some(&a),
            "video",
            "test",
            out,
            &["--temperature", "0.8", "--seed", seed],
        ));
        std::fs::read(out).unwrap()
    };
    let (x, y, z) = (
        cap(&dir.join("x.jsonl"), "3"),
        cap(&dir.join("y.jsonl"), "3"),
        cap(&dir.join("z.jsonl"), "4"),
    );
    assert_eq!(x, y);
    assert_ne!(x, z);
    // Another frame count than the model was trained on is refused, not resampled.
    fails(
        caption(
            "nrvlm",
            Some(&a),
            "video",
            "test",
            &dir.join("w.jsonl"),
            &["--frames", "4"],
        ),
        "was trained on 8 frames per step",
    );
    assert!(!dir.join("w.jsonl").exists() && !dir.join("w.meta.json").exists());
}
