//! End-to-end: `nrvlm demo` and the `nrvlm metrics` passthrough.

use std::process::Command;

use nrvlm_metrics::input::load_corpus;
use nrvlm_metrics::{corpus_score, Bleu};

fn nrvlm(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_nrvlm"))
        .args(args)
        .output()
        .expect("nrvlm runs")
}

#[test]
fn demo_prints_the_table_for_every_source() {
    let out = nrvlm(&["demo"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    for needle in [
        "human annotator a2",
        "captioner-terse",
        "captioner-verbose",
        "BLEU",
        "ROUGE-L F",
        "TER",
        "generate:",
        "nrvlm:data/models/nrvlm-video",
        "novel tasks",
    ] {
        assert!(text.contains(needle), "missing {needle} in\n{text}");
    }
}

#[test]
fn demo_json_and_out_agree_with_the_library() {
    let dir = tempfile::TempDir::new().unwrap();
    let out = nrvlm(&["demo", "--format", "json", "--out", dir.path().to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let written: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("demo-scores.json")).unwrap()).unwrap();
    assert_eq!(printed, written);
    // The generate stage: both sources, train and novel rows, files under --out.
    let rows = printed["generated"]["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4, "{rows:?}");
    for r in rows {
        assert!(r["steps"].as_u64().unwrap() > 0);
        assert!(dir.path().join(r["file"].as_str().unwrap()).is_file(), "{r}");
    }
    // The policy stage runs when the MiniLM text encoder is there (CI sets
    // NRVLM_MINILM_DIR), and says why it was skipped otherwise.
    let encoder = std::env::var("NRVLM_MINILM_DIR")
        .ok()
        .filter(|d| std::path::Path::new(d).join("model.safetensors").is_file());
    // Its figures, as `nrvlm plot` draws them: the sources' scores always, success and IF
    // per source when the policy ran.
    let figures = dir.path().join("figures");
    let mut expected = vec!["generated-scores"];
    if encoder.is_some() {
        expected.push("eval-success");
    }
    for stem in expected {
        for ext in ["png", "svg"] {
            assert!(
                figures.join(format!("{stem}.{ext}")).is_file(),
                "no figures/{stem}.{ext}"
            );
        }
    }
    if encoder.is_some() {
        assert_eq!(
            printed["stages"],
            serde_json::json!(["simulate", "generate", "policy", "ablate", "score"])
        );
        let reports = printed["policy"]["reports"].as_array().unwrap();
        assert_eq!(reports.len(), 3);
        for r in reports {
            assert_eq!(r["tasks"].as_array().unwrap().len(), 15, "{r}");
            let following = r["average"]["instruction_following"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&following));
        }
        // The ablate stage: its sources, and the report and figures under --out.
        let sources = printed["ablation"]["sources"].as_array().unwrap();
        assert_eq!(sources.len(), 4);
        assert_eq!(sources[1]["spec"], "control:empty");
        assert_eq!(sources[1]["bleu"].as_f64().unwrap(), 0.0);
        let ablation = dir.path().join("ablation");
        let written: serde_json::Value =
            serde_json::from_slice(&std::fs::read(ablation.join("ablation.json")).unwrap()).unwrap();
        assert_eq!(written["plan"]["episodes"].as_array().unwrap().len(), 15);
        // The references source is the policy stage's references row, episode for episode.
        assert_eq!(
            written["sources"][0]["success"]["rate"].as_f64().unwrap(),
            reports[0]["average"]["success_rate"].as_f64().unwrap()
        );
        for f in [
            "success-vs-bleu.png",
            "success-vs-bleu.svg",
            "dose-response.png",
            "task-heatmap.svg",
        ] {
            assert!(ablation.join(f).is_file(), "{f}");
        }
    } else {
        eprintln!("policy stage skipped: NRVLM_MINILM_DIR is not set to the MiniLM folder");
        assert_eq!(
            printed["stages"],
            serde_json::json!(["simulate", "generate", "score"])
        );
        assert!(printed["policy"]["skipped"].is_string());
        assert!(printed["ablation"]["skipped"].is_string());
    }
    // The terse captioner's BLEU, recomputed here from the bundled files (annotator a1 only).
    let refs_dir = tempfile::TempDir::new().unwrap();
    let a1: String = include_str!("../data/demo/references.jsonl")
        .lines()
        .filter(|l| l.contains("\"annotator\": \"a1\"") || l.contains("\"annotator\":\"a1\""))
        .map(|l| format!("{l}\n"))
        .collect();
    let a1_path = refs_dir.path().join("a1.jsonl");
    std::fs::write(&a1_path, a1).unwrap();
    let loaded = load_corpus(
        std::path::Path::new("data/demo/captioner-terse.jsonl"),
        &[a1_path],
    )
    .unwrap();
    let expected = corpus_score(&Bleu::default(), &loaded.corpus);
    let terse = &printed["sources"][1];
    assert_eq!(terse["source"], "captioner-terse");
    assert_eq!(terse["metrics"][0]["metric"], "BLEU");
    assert_eq!(terse["metrics"][0]["score"].as_f64().unwrap(), expected);
}

#[test]
fn metrics_passthrough_and_clean_errors() {
    let out = nrvlm(&[
        "metrics",
        "bleu",
        "--hyp",
        "/nonexistent",
        "--ref",
        "/nonexistent",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(out.stdout.is_empty());
    assert_eq!(String::from_utf8_lossy(&out.stderr).trim_end().lines().count(), 1);
    let out = nrvlm(&["metrics", "--help"]);
    assert!(out.status.success());
}

#[test]
fn demo_simulates_one_expert_episode_per_task_and_writes_them_with_out() {
    let dir = tempfile::TempDir::new().unwrap();
    // The policy stage is checked above; --no-policy keeps this test short.
    let out = nrvlm(&[
        "demo",
        "--json",
        "--no-policy",
        "--seed",
        "7",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["stages"], serde_json::json!(["simulate", "generate", "score"]));
    assert_eq!(v["policy"]["skipped"], "--no-policy");
    let episodes = v["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), nrvlm_sim::tasks::ALL.len());
    for (i, e) in episodes.iter().enumerate() {
        assert_eq!(e["seed"], 7 + i as u64);
        assert_eq!(e["success"], true, "{e}");
        let episode_dir = std::path::PathBuf::from(e["episode_dir"].as_str().unwrap());
        assert!(episode_dir.starts_with(dir.path().join("episodes")));
        assert!(episode_dir.join("episode.json").exists() && episode_dir.join("front.gif").exists());
    }
    // Without --out nothing is written and the same episodes and generated scores come out.
    let plain = nrvlm(&["demo", "--format", "json", "--no-policy", "--seed", "7"]);
    let p: serde_json::Value = serde_json::from_slice(&plain.stdout).unwrap();
    for (a, b) in p["episodes"].as_array().unwrap().iter().zip(episodes) {
        assert_eq!(
            (&a["frames"], &a["success"], &a["keyframes"]),
            (&b["frames"], &b["success"], &b["keyframes"])
        );
        assert!(a["episode_dir"].is_null());
    }
    assert_eq!(p["generated"], v["generated"]);
}

#[test]
fn the_sim_passthrough_lists_the_tasks() {
    let out = nrvlm(&["sim", "tasks", "--format", "json"]);
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v[0]["name"], "close_box");
    let bad = nrvlm(&["sim", "demo", "--task", "nope", "--seed", "1", "--out", "/tmp/x"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(bad.stdout.is_empty());
}
