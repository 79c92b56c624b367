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
    ] {
        assert!(text.contains(needle), "missing {needle} in\n{text}");
    }
}

#[test]
fn demo_json_and_out_agree_with_the_library() {
    let dir = tempfile::TempDir::new().unwrap();
    let out = nrvlm(&["demo", "--json", "--out", dir.path().to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let printed: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let written: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("demo-scores.json")).unwrap()).unwrap();
    assert_eq!(printed, written);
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
