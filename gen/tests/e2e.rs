//! End to end: every backend on tiny random models (from a folder and from an offline hub
//! cache), the trained captioner against the baselines, determinism, resume, and bad input.
//! One small dataset is built once per test binary.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use nrvlm_metrics::cli::source_table::{build, TableArgs, TableFormat};
use nrvlm_sim::dataset::DatasetConfig;
use nrvlm_sim::record::RecordMode;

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

#[test]
fn device_and_dtype_choose_where_a_vlm_runs_or_say_what_is_missing() {
    let dir = scratch().join("placement");
    std::fs::create_dir_all(&dir).unwrap();
    let moondream = dir.join("moondream");
    ok(gen(
        &["tiny-model", "--arch", "moondream", "--out", p(&moondream)],
        &[],
    ));
    let qwen = dir.join("qwen3-vl");
    ok(gen(&["tiny-model", "--arch", "qwen3-vl", "--out", p(&qwen)], &[]));
    let tasks = ["--tasks", "push_button"];
    // bf16 weights and activations on the CPU (candle's CPU kernels have bf16 for
    // moondream's ops); the captions still come out, one per step.
    let f32_out = dir.join("f32.jsonl");
    ok(caption(
        "moondream",
        Some(&moondream),
        "image",
        "test",
        &f32_out,
        &tasks,
    ));
    let bf16_out = dir.join("bf16.jsonl");
    ok(caption(
        "moondream",
        Some(&moondream),
        "image",
        "test",
        &bf16_out,
        &[tasks[0], tasks[1], "--dtype", "bf16"],
    ));
    assert_eq!(records(&bf16_out).len(), records(&f32_out).len());
    // What this build lacks, a bad name, and our own model code off CPU f32: one line each.
    let nowhere = dir.join("never.jsonl");
    if !candle_core::utils::cuda_is_available() {
        fails(
            caption(
                "moondream",
                Some(&moondream),
                "image",
                "test",
                &nowhere,
                &["--device", "cuda:0"],
            ),
            "--features cuda",
        );
    }
    fails(
        caption(
            "moondream",
            Some(&moondream),
            "image",
            "test",
            &nowhere,
            &["--dtype", "f64"],
        ),
        "expected f32, bf16 or f16",
    );
    fails(
        caption(
            "qwen3-vl",
            Some(&qwen),
            "image",
            "test",
            &nowhere,
            &["--dtype", "f16"],
        ),
        "CPU in f32 only",
    );
    assert!(!nowhere.exists());
}

#[test]
fn caption_shards_merge_into_the_unsharded_output() {
    let dir = scratch().join("shards");
    std::fs::create_dir_all(&dir).unwrap();
    let whole = dir.join("whole.jsonl");
    ok(caption("retrieval", None, "video", "test", &whole, &[]));
    let shard = |i: usize| dir.join(format!("s{i}.jsonl"));
    for i in 0..3 {
        ok(caption(
            "retrieval",
            None,
            "video",
            "test",
            &shard(i),
            &["--shard", &format!("{i}/3")],
        ));
    }
    // Shards hold episodes i, i + 3, ...: together every episode once.
    let eps = |path: &Path| -> Vec<String> {
        let mut e: Vec<String> = records(path).into_iter().map(|r| r.episode).collect();
        e.dedup();
        e
    };
    let all = eps(&whole);
    assert_eq!(
        eps(&shard(1)),
        all.iter().skip(1).step_by(3).cloned().collect::<Vec<_>>()
    );
    let merged = dir.join("merged.jsonl");
    // In any order on the command line.
    let out = ok(gen(
        &[
            "merge",
            p(&shard(2)),
            p(&shard(0)),
            p(&shard(1)),
            "--out",
            p(&merged),
            "--format",
            "json",
        ],
        &[],
    ));
    assert_eq!(std::fs::read(&merged).unwrap(), std::fs::read(&whole).unwrap());
    let meta: serde_json::Value = serde_json::from_str(&out).unwrap();
    let whole_meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("whole.meta.json")).unwrap()).unwrap();
    for k in ["episodes", "steps", "queries", "episodes_chosen"] {
        assert_eq!(meta[k], whole_meta[k], "{k}");
    }
    assert_eq!(meta["shard"], serde_json::Value::Null);
    // A missing shard, a repeated one, an unsharded output and a shard made with other
    // options are refused, naming the file.
    fails(
        gen(&["merge", p(&shard(0)), p(&shard(1)), "--out", p(&merged)], &[]),
        "2 shards given, the run has 3",
    );
    fails(
        gen(
            &[
                "merge",
                p(&shard(0)),
                p(&shard(0)),
                p(&shard(1)),
                "--out",
                p(&merged),
            ],
            &[],
        ),
        "once each",
    );
    fails(
        gen(&["merge", p(&whole), "--out", p(&merged)], &[]),
        "made without --shard",
    );
    let other = dir.join("other.jsonl");
    ok(caption(
        "retrieval",
        None,
        "video",
        "test",
        &other,
        &["--shard", "1/3", "--seed", "9"],
    ));
    fails(
        gen(
            &[
                "merge",
                p(&shard(0)),
                p(&other),
                p(&shard(2)),
                "--out",
                p(&merged),
            ],
            &[],
        ),
        "another --seed",
    );
    // A shard resumes only as the same shard.
    fails(
        caption("retrieval", None, "video", "test", &shard(1), &["--shard", "2/3"]),
        "was made with --shard",
    );
}

#[test]
fn caption_resumes_skipping_finished_episodes() {
    let dir = scratch().join("resume");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("gen.jsonl");
    ok(caption("retrieval", None, "video", "test", &out, &[]));
    let full = std::fs::read(&out).unwrap();
    let recs = records(&out);
    let last = recs.last().unwrap().episode.clone();
    let kept: Vec<_> = recs.iter().filter(|r| r.episode != last).cloned().collect();
    nrvlm_core::records::write_records(&out, &kept).unwrap();
    ok(caption("retrieval", None, "video", "test", &out, &[]));
    assert_eq!(std::fs::read(&out).unwrap(), full);
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("gen.meta.json")).unwrap()).unwrap();
    assert_eq!(
        meta["resumed_episodes"].as_u64().unwrap() as usize,
        meta["episodes"].as_u64().unwrap() as usize - 1
    );
    // Another backend writing into the same file is refused.
    fails(caption("template", None, "video", "test", &out, &[]), "made by");
    // So is the same backend with options that change the records, naming the option.
    let kept = std::fs::read(&out).unwrap();
    nrvlm_core::records::write_records(&out, &recs[..1]).unwrap();
    for (flag, value) in [
        ("--seed", "7"),
        ("--temperature", "0.5"),
        ("--template", TEMPLATE_VIDEO_OTHER),
        ("--frames", "4"),
    ] {
        fails(
            caption("retrieval", None, "video", "test", &out, &[flag, value]),
            &format!("was made with {flag}"),
        );
    }
    std::fs::write(&out, kept).unwrap();
    // Records without their meta file cannot be checked, so they are not resumed.
    std::fs::remove_file(dir.join("gen.meta.json")).unwrap();
    fails(
        caption("retrieval", None, "video", "test", &out, &[]),
        "is missing",
    );
}

#[test]
fn image_mode_answers_are_split_into_steps() {
    let dir = scratch().join("image");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("template.jsonl");
    ok(caption("template", None, "image", "test", &out, &[]));
    let recs = records(&out);
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("template.meta.json")).unwrap()).unwrap();
    assert_eq!(meta["steps"].as_u64().unwrap() as usize, recs.len());
    assert_eq!(meta["missing_steps"], 0);
    assert_eq!(recs[0].text, nrvlm_gen::backend::template::SENTENCES[0]);
}

#[test]
fn bad_input_is_one_line_exit_2_and_no_output() {
    let dir = scratch().join("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("x.jsonl");
    fails(
        caption("gpt5", None, "video", "test", &out, &[]),
        "unknown backend 'gpt5'",
    );
    let empty_model = dir.join("empty-model");
    std::fs::create_dir_all(&empty_model).unwrap();
    std::fs::write(empty_model.join("config.json"), "{}").unwrap();
    fails(
        caption("llava", Some(&empty_model), "image", "test", &out, &[]),
        "missing tokenizer.json",
    );
    fails(
        caption(
            "nrvlm",
            Some(&dir.join("no-such-dir")),
            "video",
            "test",
            &out,
            &[],
        ),
        "no such folder",
    );
    // Weights that do not fit the config: the tensor and both shapes are named.
    let wrong = dir.join("wrong-shapes");
    ok(gen(&["tiny-model", "--arch", "llava", "--out", p(&wrong)], &[]));
    let cfg_path = wrong.join("config.json");
    let mut cfg: serde_json::Value = serde_json::from_slice(&std::fs::read(&cfg_path).unwrap()).unwrap();
    cfg["text_config"]["hidden_size"] = serde_json::json!(48);
    std::fs::write(&cfg_path, serde_json::to_vec(&cfg).unwrap()).unwrap();
    fails(
        caption("llava", Some(&wrong), "image", "test", &out, &[]),
        "does not fit the weights: the config makes",
    );
    // Sizes candle-transformers would panic on (unwrap of a missing layer, a division by
    // a zero head count, a rotary width past the head) are refused naming the field.
    for (arch, section, field, value, needle) in [
        (
            "llava",
            "text_config",
            "num_hidden_layers",
            3,
            "text_config.num_hidden_layers: 3 layers, but the weights hold 2",
        ),
        (
            "llava",
            "text_config",
            "num_attention_heads",
            0,
            "text_config.num_attention_heads: must be at least 1",
        ),
        (
            "llava",
            "vision_config",
            "num_hidden_layers",
            5,
            "vision_config.num_hidden_layers: 5 layers",
        ),
        (
            "moondream",
            "phi_config",
            "rotary_dim",
            12,
            "phi_config.rotary_dim: 12 is more than",
        ),
        (
            "moondream",
            "phi_config",
            "n_head",
            0,
            "phi_config.n_head: must be at least 1",
        ),
        (
            "moondream",
            "vision_config",
            "num_heads",
            0,
            "vision_config.num_heads: must be at least 1",
        ),
    ] {
        let model = dir.join(format!("bad-{arch}-{field}"));
        ok(gen(&["tiny-model", "--arch", arch, "--out", p(&model)], &[]));
        let cfg_path = model.join("config.json");
        let mut cfg: serde_json::Value = serde_json::from_slice(&std::fs::read(&cfg_path).unwrap()).unwrap();
        cfg[section][field] = serde_json::json!(value);
        std::fs::write(&cfg_path, serde_json::to_vec(&cfg).unwrap()).unwrap();
        fails(caption(arch, Some(&model), "image", "test", &out, &[]), needle);
    }
    let bad_template = dir.join("bad.txt");
    std::fs::write(&bad_template, "Describe {colour} in {steps_length} steps").unwrap();
    let with_template =
        |mode: &str, template: &str| caption("template", None, mode, "test", &out, &["--template", template]);
    fails(with_template("image", p(&bad_template)), "{colour}");
    // An image-mode template in video mode, and a per-step template in image mode.
    fails(with_template("video", TEMPLATE_IMAGE), "{step_index}");
    fails(with_template("image", TEMPLATE_VIDEO), "has no value here");
    fails(
        caption("template", None, "video", "test", &out, &["--tasks", "fly_away"]),
        "unknown task 'fly_away'",
    );
    fails(
        caption("template", None, "video", "test", &out, &["--frames", "100000"]),
        "--frames 100000 is over the limit of 64",
    );
    fails(
        caption("template", None, "video", "test", &out, &["--top-p", "1.5"]),
        "--top-p must be in (0, 1]",
    );
    fails(
        gen(
            &[
                "train",
                "--data",
                p(dataset()),
                "--out",
                p(&dir.join("nan")),
                "--lr",
                "NaN",
            ],
            &[],
        ),
        "--lr must be",
    );
    fails(
        gen(
            &[
                "train",
                "--data",
                p(dataset()),
                "--out",
                p(&dir.join("nan")),
                "--lr",
                "1e30",
            ],
            &[],
        ),
        "--lr must be",
    );
    assert!(!dir.join("nan").exists());
    assert!(!dir.join("x.meta.json").exists(), "a failed run left a meta file");
    assert!(!out.exists(), "a failed run left output");

    // An episode folder recorded without frames.
    let ds = dir.join("no-frames");
    let src = dataset().join("push_button/variation0/test/episode0000");
    let dst = ds.join("push_button/variation0/test/episode0000");
    std::fs::create_dir_all(&dst).unwrap();
    for f in ["episode.json", "low_dim.jsonl"] {
        std::fs::copy(src.join(f), dst.join(f)).unwrap();
    }
    let mut meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dst.join("episode.json")).unwrap()).unwrap();
    meta["image_frames"] = serde_json::json!({});
    std::fs::write(dst.join("episode.json"), serde_json::to_vec(&meta).unwrap()).unwrap();
    let args = [
        "caption",
        "--data",
        p(&ds),
        "--split",
        "test",
        "--backend",
        "template",
        "--mode",
        "video",
        "--template",
        TEMPLATE_VIDEO,
        "--out",
        p(&out),
    ];
    // The default camera is the task's own view, and the message says so.
    fails(gen(&args, &[]), "that --camera auto reads");
    let mut front = args.to_vec();
    front.extend(["--camera", "front"]);
    fails(gen(&front, &[]), "no front frames recorded (cameras");
    assert!(!out.exists());
}

#[test]
fn prompts_lists_templates_and_placeholders() {
    let text = ok(gen(&["prompts"], &[]));
    assert!(text.contains("prompts/image-steps.txt") && text.contains("{steps_length}"));
    assert!(text.contains("Question: {question}"), "{text}");
    let json: serde_json::Value =
        serde_json::from_str(&ok(gen(&["prompts", "--format", "json"], &[]))).unwrap();
    assert!(json["templates"].as_array().unwrap().len() >= 3);
}

#[test]
fn bench_prints_instructions_per_second_per_backend() {
    let text = ok(gen(
        &[
            "bench",
            "--data",
            p(dataset()),
            "--backend",
            "template,retrieval",
            "--template",
            TEMPLATE_VIDEO,
            "--tasks",
            "push_button",
        ],
        &[],
    ));
    assert!(
        text.contains("instructions/s") && text.contains("template") && text.contains("retrieval"),
        "{text}"
    );
}
