//! End-to-end tests of the `nrvlm-metrics` binary: outputs, schemas and bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use tempfile::TempDir;

mod grounded;
mod input;
mod streams;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_nrvlm-metrics"))
}

fn run(args: &[&str]) -> Output {
    bin().args(args).output().expect("binary runs")
}

fn write(dir: &Path, name: &str, contents: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, contents).unwrap();
    p
}

fn json_of(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

/// sacrebleu's README example (test_bleu.py expects 48.530827).
fn readme_files(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    (
        write(
            dir,
            "hyp.txt",
            b"The dog bit the man.\nIt wasn't surprising.\nThe man had just bitten him.\n",
        ),
        write(
            dir,
            "r1.txt",
            b"The dog bit the man.\nIt was not unexpected.\nThe man bit him first.\n",
        ),
        write(
            dir,
            "r2.txt",
            b"The dog had bit the man.\nNo one was surprised.\nThe man had bitten the dog.\n",
        ),
    )
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn bleu_json_schema_and_sacrebleu_readme_value() {
    let d = TempDir::new().unwrap();
    let (h, r1, r2) = readme_files(d.path());
    let v = json_of(&run(&[
        "bleu",
        "--hyp",
        s(&h),
        "--ref",
        s(&r1),
        "--ref",
        s(&r2),
        "--format",
        "json",
        "--per-segment",
    ]));
    assert!((v["score"].as_f64().unwrap() - 48.530827).abs() < 1e-6);
    assert_eq!(v["precisions"].as_array().unwrap().len(), 4);
    assert!(v["bp"].is_f64());
    assert_eq!(v["sys_len"], 17);
    assert_eq!(v["ref_len"], 18);
    assert_eq!(
        v["signature"],
        "nrefs:2|case:mixed|eff:no|tok:13a|smooth:exp|version:2.6.0"
    );
    assert_eq!(v["segments"].as_array().unwrap().len(), 3);
    // The tokenizer choice reaches the signature.
    let v = json_of(&run(&[
        "bleu",
        "--hyp",
        s(&h),
        "--ref",
        s(&r1),
        "--tokenize",
        "none",
        "--format",
        "json",
    ]));
    assert!(v["signature"].as_str().unwrap().contains("tok:none"));
}

#[test]
fn text_output_is_sacrebleu_line() {
    let d = TempDir::new().unwrap();
    let (h, r1, r2) = readme_files(d.path());
    let out = run(&["bleu", "--hyp", s(&h), "--ref", s(&r1), "--ref", s(&r2)]);
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.starts_with("BLEU|nrefs:2|case:mixed|eff:no|tok:13a|smooth:exp|version:2.6.0 = 48.53 "));
    // `sacrebleu r1.txt r2.txt -i hyp.txt -f text --confidence -w 2` prints exactly this line.
    let out = run(&[
        "bleu",
        "--hyp",
        s(&h),
        "--ref",
        s(&r1),
        "--ref",
        s(&r2),
        "--confidence",
    ]);
    assert_eq!(
        String::from_utf8(out.stdout).unwrap(),
        "BLEU|nrefs:2|bs:1000|seed:12345|case:mixed|eff:no|tok:13a|smooth:exp|version:2.6.0 = 48.53 \
         (μ = 46.96 ± 46.75) 82.4/50.0/45.5/37.5 (BP = 0.943 ratio = 0.944 hyp_len = 17 ref_len = 18)\n"
    );
}

#[test]
fn rouge_chrf_ter_schemas() {
    let d = TempDir::new().unwrap();
    let (h, r1, _) = readme_files(d.path());
    let v = json_of(&run(&[
        "rouge",
        "--hyp",
        s(&h),
        "--ref",
        s(&r1),
        "--per-segment",
        "--format",
        "json",
    ]));
    for t in ["rouge1", "rouge2", "rougeL", "rougeLsum"] {
        for k in ["precision", "recall", "fmeasure"] {
            let x = v[t][k].as_f64().unwrap();
            assert!((0.0..=100.0).contains(&x));
        }
        assert_eq!(v["segments"][t].as_array().unwrap().len(), 3);
    }
    let v = json_of(&run(&[
        "chrf",
        "--hyp",
        s(&h),
        "--ref",
        s(&r1),
        "--word-order",
        "2",
        "--format",
        "json",
    ]));
    assert_eq!(v["name"], "chrF2++");
    assert!(v["signature"].as_str().unwrap().contains("nw:2"));
    let v = json_of(&run(&[
        "ter",
        "--hyp",
        s(&h),
        "--ref",
        s(&r1),
        "--format",
        "json",
        "--confidence",
    ]));
    assert!(v["score"].as_f64().unwrap() > 0.0);
    assert!(v["signature"]
        .as_str()
        .unwrap()
        .starts_with("nrefs:1|bs:1000|seed:12345|"));
    assert!(v["confidence"]["half_width"].as_f64().unwrap() >= 0.0);
}

#[test]
fn jsonl_joins_on_episode_and_step_with_several_references() {
    let d = TempDir::new().unwrap();
    let (h, r1, r2) = readme_files(d.path());
    let hyps = [
        "The dog bit the man.",
        "It wasn't surprising.",
        "The man had just bitten him.",
    ];
    let refs = [
        ["The dog bit the man.", "The dog had bit the man."],
        ["It was not unexpected.", "No one was surprised."],
        ["The man bit him first.", "The man had bitten the dog."],
    ];
    // Hypotheses out of order, references interleaved: the join must not care.
    let mut hj = String::new();
    for i in [2usize, 0, 1] {
        hj += &format!(
            "{{\"episode\":\"t/0/train/{i}\",\"step\":{i},\"text\":{:?},\"source\":\"m\"}}\n",
            hyps[i]
        );
    }
    let mut rj = String::new();
    for k in 0..2 {
        for (i, r) in refs.iter().enumerate() {
            rj += &format!(
                "{{\"episode\":\"t/0/train/{i}\",\"step\":{i},\"text\":{:?},\"source\":\"reference\",\"annotator\":\"a{k}\"}}\n",
                r[k]
            );
        }
    }
    let hp = write(d.path(), "h.jsonl", hj.as_bytes());
    let rp = write(d.path(), "r.jsonl", rj.as_bytes());
    let from_jsonl = json_of(&run(&[
        "bleu",
        "--hyp",
        s(&hp),
        "--ref",
        s(&rp),
        "--format",
        "json",
    ]));
    let from_text = json_of(&run(&[
        "bleu",
        "--hyp",
        s(&h),
        "--ref",
        s(&r1),
        "--ref",
        s(&r2),
        "--format",
        "json",
    ]));
    assert_eq!(from_jsonl["score"], from_text["score"]);
    assert_eq!(from_jsonl["signature"], from_text["signature"]);
}

#[test]
fn compare_reports_p_values() {
    let d = TempDir::new().unwrap();
    let (h, r1, r2) = readme_files(d.path());
    let sys = write(
        d.path(),
        "sys.txt",
        b"The dog bit a man.\nIt was surprising.\nThe man bit him.\n",
    );
    for test in ["bs", "ar"] {
        let v = json_of(&run(&[
            "compare",
            "--baseline",
            s(&h),
            "--system",
            s(&sys),
            "--ref",
            s(&r1),
            "--ref",
            s(&r2),
            "--test",
            test,
            "--samples",
            "200",
            "--format",
            "json",
        ]));
        let m = &v["systems"][0]["metrics"]["BLEU"];
        let p = m["p_value"].as_f64().unwrap();
        assert!(p > 0.0 && p <= 1.0, "{test}: {p}");
        assert!(v["signatures"]["BLEU"]
            .as_str()
            .unwrap()
            .contains(&format!("{test}:200|seed:12345")));
    }
}

#[test]
fn same_seed_same_bytes() {
    let d = TempDir::new().unwrap();
    let (h, r1, _) = readme_files(d.path());
    let args = [
        "score",
        "--hyp",
        s(&h),
        "--ref",
        s(&r1),
        "--confidence",
        "--format",
        "json",
    ];
    assert_eq!(run(&args).stdout, run(&args).stdout);
}

/// Bad input: one line on stderr, exit code 2, nothing on stdout.
fn assert_clean_failure(out: &Output, needle: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(
        out.stdout.is_empty(),
        "stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert_eq!(stderr.trim_end().lines().count(), 1, "not one line: {stderr}");
    assert!(stderr.contains(needle), "expected '{needle}' in: {stderr}");
}

/// `--format sacrebleu-json` prints what `sacrebleu -f json` prints, byte for byte
/// (fixture from sacrebleu 2.6.0: fixtures/make_sacrebleu_json_fixture.py).
#[test]
fn sacrebleu_json_is_sacrebleus_own_output() {
    let fixture: Value =
        serde_json::from_str(include_str!("../fixtures/sacrebleu-json.json")).expect("fixture parses");
    let d = TempDir::new().unwrap();
    let lines = |v: &Value| -> String {
        let mut s: String = v
            .as_array()
            .unwrap()
            .iter()
            .map(|l| l.as_str().unwrap())
            .collect::<Vec<_>>()
            .join("\n");
        s.push('\n');
        s
    };
    let hyp = write(d.path(), "hyp.txt", lines(&fixture["hypotheses"]).as_bytes());
    let refs: Vec<PathBuf> = (0..2)
        .map(|k| {
            write(
                d.path(),
                &format!("r{k}.txt"),
                lines(&fixture["references"][k]).as_bytes(),
            )
        })
        .collect();
    let cases = fixture["cases"].as_array().unwrap();
    assert!(cases.len() >= 10);
    for case in cases {
        let mut args = vec![case["command"].as_str().unwrap(), "--hyp", s(&hyp)];
        for r in refs.iter().take(case["references"].as_u64().unwrap() as usize) {
            args.extend(["--ref", s(r)]);
        }
        args.extend(["--format", "sacrebleu-json"]);
        args.extend(
            case["options"]
                .as_array()
                .unwrap()
                .iter()
                .map(|o| o.as_str().unwrap()),
        );
        let out = run(&args);
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(
            String::from_utf8(out.stdout).unwrap(),
            case["stdout"].as_str().unwrap(),
            "nrvlm-metrics {} against sacrebleu {:?}",
            args.join(" "),
            case["sacrebleu"]
        );
    }
    // sacrebleu prints segments as text even with -f json: refused, not mixed.
    let out = run(&[
        "bleu",
        "--hyp",
        s(&hyp),
        "--ref",
        s(&refs[0]),
        "--format",
        "sacrebleu-json",
        "--per-segment",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(out.stdout.is_empty());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--per-segment"));
}
