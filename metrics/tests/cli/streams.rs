//! Standard input, the `coco` schema, ROUGE-Lsum's sentence split from JSONL newlines.

use super::*;

#[test]
fn stdin_can_be_read_once() {
    let out = Command::new(env!("CARGO_BIN_EXE_nrvlm-metrics"))
        .args(["bleu", "--hyp", "-", "--ref", "-"])
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    assert_clean_failure(&out, "standard input can be read once");
    let d = TempDir::new().unwrap();
    let refs = write(d.path(), "ref.txt", b"a b c\n");
    assert_clean_failure(
        &run(&[
            "compare",
            "--baseline",
            "-",
            "--system",
            s(&refs),
            "--ref",
            s(&refs),
        ]),
        "none can be standard input",
    );
}

#[test]
fn coco_schema() {
    let d = TempDir::new().unwrap();
    let (h, r1, r2) = readme_files(d.path());
    let v = json_of(&run(&[
        "coco",
        "--hyp",
        s(&h),
        "--ref",
        s(&r1),
        "--ref",
        s(&r2),
        "--per-segment",
        "--format",
        "json",
    ]));
    assert_eq!(v["bleu"].as_array().unwrap().len(), 4);
    assert!(v["cider_d"].as_f64().unwrap() > 0.0);
    assert_eq!(v["segments"]["bleu"].as_array().unwrap().len(), 3);
    assert_eq!(v["segments"]["cider_d"].as_array().unwrap().len(), 3);
    assert!(v["signature"]
        .as_str()
        .unwrap()
        .ends_with("version:pycocoevalcap-1.2"));
}

#[test]
fn jsonl_newlines_split_sentences_for_rouge_lsum() {
    let d = TempDir::new().unwrap();
    let h = write(
        d.path(),
        "h.jsonl",
        br#"{"episode":"e/0/train/0","step":0,"text":"First sentence.\nSecond Sentence.","source":"m"}
"#,
    );
    let r = write(
        d.path(),
        "r.jsonl",
        br#"{"episode":"e/0/train/0","step":0,"text":"Second sentence.\nFirst Sentence.","source":"reference"}
"#,
    );
    let v = json_of(&run(&[
        "rouge",
        "--hyp",
        s(&h),
        "--ref",
        s(&r),
        "--format",
        "json",
    ]));
    assert!((v["rougeLsum"]["fmeasure"].as_f64().unwrap() - 100.0).abs() < 1e-9);
    assert!(v["rougeL"]["fmeasure"].as_f64().unwrap() < 100.0);
}

#[test]
fn hypotheses_from_stdin() {
    use std::io::Write;
    let d = TempDir::new().unwrap();
    let (h, r1, _) = readme_files(d.path());
    let mut child = bin()
        .args(["bleu", "--hyp", "-", "--ref", s(&r1), "--format", "json"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(&std::fs::read(&h).unwrap())
        .unwrap();
    let from_stdin = json_of(&child.wait_with_output().unwrap());
    let from_file = json_of(&run(&[
        "bleu",
        "--hyp",
        s(&h),
        "--ref",
        s(&r1),
        "--format",
        "json",
    ]));
    assert_eq!(from_stdin, from_file);
}
