//! End-to-end tests of the `nrvlm-metrics` binary: outputs, schemas and bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;
use tempfile::TempDir;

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

#[test]
fn bad_input_fails_cleanly() {
    let d = TempDir::new().unwrap();
    let (h, r1, _) = readme_files(d.path());
    let short = write(d.path(), "short.txt", b"one line\n");
    assert_clean_failure(
        &run(&["bleu", "--hyp", s(&h), "--ref", s(&short)]),
        "has 1 segments but",
    );
    assert_clean_failure(
        &run(&["bleu", "--hyp", "/nonexistent/h.txt", "--ref", s(&r1)]),
        "/nonexistent/h.txt",
    );
    let bad = write(d.path(), "bad.txt", b"ok\n\xff\xfe\nok\n");
    assert_clean_failure(
        &run(&["rouge", "--hyp", s(&bad), "--ref", s(&r1)]),
        "bad.txt:2: invalid UTF-8",
    );
    let malformed = write(
        d.path(),
        "m.jsonl",
        b"{\"episode\":\"a\",\"step\":0,\"text\":\"x\",\"source\":\"s\"}\n{\"episode\": oops}\n",
    );
    assert_clean_failure(
        &run(&["chrf", "--hyp", s(&malformed), "--ref", s(&malformed)]),
        "m.jsonl:2:",
    );
    let missing = write(
        d.path(),
        "mf.jsonl",
        b"{\"episode\":\"a\",\"step\":0,\"source\":\"s\"}\n",
    );
    assert_clean_failure(
        &run(&["ter", "--hyp", s(&missing), "--ref", s(&missing)]),
        "missing field `text`",
    );
    let blank = write(
        d.path(),
        "b.jsonl",
        b"{\"episode\":\"a\",\"step\":0,\"text\":\"x\",\"source\":\"s\"}\n\n",
    );
    assert_clean_failure(
        &run(&["bleu", "--hyp", s(&blank), "--ref", s(&blank)]),
        "b.jsonl:2: empty line",
    );
    assert_clean_failure(
        &run(&["bleu", "--hyp", s(&h), "--ref", s(&r1), "--tokenize", "zh"]),
        "unknown tokenizer 'zh'",
    );
    assert_clean_failure(
        &run(&["bleu", "--hyp", s(&h), "--ref", s(&r1), "--smooth", "bogus"]),
        "unknown smoothing",
    );
    assert_clean_failure(
        &run(&[
            "bleu",
            "--hyp",
            s(&h),
            "--ref",
            s(&r1),
            "--flavor",
            "nltk",
            "--nltk-smoothing",
            "9",
        ]),
        "0..7",
    );
    assert_clean_failure(&run(&["bleu", "--hyp", s(&h)]), "--ref");
    assert_clean_failure(
        &run(&[
            "compare",
            "--baseline",
            s(&h),
            "--system",
            s(&h),
            "--ref",
            s(&r1),
            "--metrics",
            "meteor",
        ]),
        "unknown metric 'meteor'",
    );
    let other = write(
        d.path(),
        "o.jsonl",
        b"{\"episode\":\"b\",\"step\":0,\"text\":\"x\",\"source\":\"s\"}\n",
    );
    let hyp = write(
        d.path(),
        "hh.jsonl",
        b"{\"episode\":\"a\",\"step\":0,\"text\":\"x\",\"source\":\"s\"}\n",
    );
    assert_clean_failure(
        &run(&["bleu", "--hyp", s(&hyp), "--ref", s(&other)]),
        "reference for episode 'b' step 0 has no hypothesis",
    );
    assert_clean_failure(
        &run(&["bleu", "--hyp", s(&hyp), "--ref", s(&r1)]),
        "all be plain text or all be .jsonl",
    );
    let dup = write(d.path(), "dup.jsonl", b"{\"episode\":\"a\",\"step\":0,\"text\":\"x\",\"source\":\"s\"}\n{\"episode\":\"a\",\"step\":0,\"text\":\"y\",\"source\":\"s\"}\n");
    assert_clean_failure(
        &run(&["bleu", "--hyp", s(&dup), "--ref", s(&hyp)]),
        "dup.jsonl:2: duplicate record",
    );
    let empty = write(d.path(), "empty.txt", b"");
    assert_clean_failure(
        &run(&["bleu", "--hyp", s(&empty), "--ref", s(&empty)]),
        "no segments",
    );
}

#[test]
fn sizes_past_their_limits_are_refused_before_the_work() {
    let d = TempDir::new().unwrap();
    let long = "open the drawer ".repeat(400); // 1,200 words: TER was OOM-killed on such lines
    let hyp = write(d.path(), "long.txt", format!("a b c\n{long}\n").as_bytes());
    let refs = write(d.path(), "ref.txt", b"a b c\nopen the drawer\n");
    for cmd in ["ter", "rouge", "score", "bleu"] {
        assert_clean_failure(
            &run(&[cmd, "--hyp", s(&hyp), "--ref", s(&refs)]),
            "long.txt line 2: 1200 words, over the limit of 1000 words per segment",
        );
    }
    assert_clean_failure(
        &run(&[
            "compare",
            "--baseline",
            s(&refs),
            "--system",
            s(&hyp),
            "--ref",
            s(&refs),
        ]),
        "long.txt line 2: 1200 words",
    );
    // The reference side is checked too, and the limit can be raised.
    assert_clean_failure(
        &run(&["ter", "--hyp", s(&refs), "--ref", s(&hyp)]),
        "long.txt line 2",
    );
    let raised = run(&[
        "ter",
        "--hyp",
        s(&hyp),
        "--ref",
        s(&refs),
        "--max-segment-words",
        "2000",
    ]);
    assert!(
        raised.status.success(),
        "{}",
        String::from_utf8_lossy(&raised.stderr)
    );
    assert_clean_failure(
        &run(&[
            "bleu",
            "--hyp",
            s(&refs),
            "--ref",
            s(&refs),
            "--confidence",
            "--confidence-n",
            "99999999999",
        ]),
        "--confidence-n",
    );
    assert_clean_failure(
        &run(&[
            "compare",
            "--baseline",
            s(&refs),
            "--system",
            s(&refs),
            "--ref",
            s(&refs),
            "--samples",
            "2000000",
        ]),
        "--samples must be between 1 and 1000000",
    );
}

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

/// Two steps' facts and a hypothesis for each: one names everything, one names the
/// wrong drawer.
fn grounded_files(dir: &Path) -> (PathBuf, PathBuf) {
    let facts = write(
        dir,
        "facts.jsonl",
        br#"{"episode":"open_drawer/variation0/test/episode0000","step":0,"verb":"grasp","object":"bottom drawer","part":"handle","open_before":true,"open_after":false,"holding":false}
{"episode":"open_drawer/variation0/test/episode0000","step":1,"verb":"pull","object":"bottom drawer","part":"handle","open_before":false,"open_after":false,"holding":true}
"#,
    );
    let hyp = write(
        dir,
        "hyp.jsonl",
        br#"{"episode":"open_drawer/variation0/test/episode0000","step":0,"text":"grab the lowest drawer's knob","source":"x"}
{"episode":"open_drawer/variation0/test/episode0000","step":1,"text":"pull the top drawer's handle","source":"x"}
"#,
    );
    (facts, hyp)
}

#[test]
fn grounded_scores_each_field_against_the_facts() {
    let dir = TempDir::new().unwrap();
    let (facts, hyp) = grounded_files(dir.path());
    let v = json_of(&run(&[
        "grounded",
        "--hyp",
        s(&hyp),
        "--facts",
        s(&facts),
        "--format",
        "json",
    ]));
    assert_eq!(v["format"], "nrvlm-grounded/1");
    assert_eq!(v["instructions"], 2);
    let field = |name: &str| {
        v["fields"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["field"] == name)
            .unwrap()
            .clone()
    };
    // The second step names the top drawer: its attributes (and so the step) are wrong.
    assert_eq!(
        (
            field("grounded")["hits"].as_u64(),
            field("grounded")["asked"].as_u64()
        ),
        (Some(1), Some(2))
    );
    assert_eq!(
        (
            field("attributes")["hits"].as_u64(),
            field("attributes")["asked"].as_u64()
        ),
        (Some(1), Some(2))
    );
    assert_eq!(
        (
            field("gripper")["hits"].as_u64(),
            field("gripper")["asked"].as_u64()
        ),
        (Some(1), Some(1))
    );
    assert_eq!(field("action")["score"].as_f64(), Some(100.0));
    let low = field("grounded")["low"].as_f64().unwrap();
    assert!(low > 0.0 && low < 50.0, "{low}");
    assert!(v["signature"]
        .as_str()
        .unwrap()
        .contains("metric:grounded|lexicon:"));

    // The same rows in the Table II shape, against references.
    let refs = write(
        dir.path(),
        "refs.jsonl",
        br#"{"episode":"open_drawer/variation0/test/episode0000","step":0,"text":"grasp the bottom handle","source":"reference"}
{"episode":"open_drawer/variation0/test/episode0000","step":1,"text":"pull the bottom drawer","source":"reference"}
"#,
    );
    let v = json_of(&run(&[
        "table",
        "--ref",
        s(&refs),
        "--hyp",
        s(&hyp),
        "--facts",
        s(&facts),
        "--novel-tasks",
        "close_drawer",
        "--format",
        "json",
        "--confidence-n",
        "10",
    ]));
    let row = &v["rows"][0];
    assert_eq!(row["grounded"][0]["field"], "grounded");
    assert_eq!(row["grounded"][0]["score"].as_f64(), Some(50.0));
    assert!(v["signatures"]["grounded"].is_string());
}

#[test]
fn grounded_bad_input_fails_cleanly() {
    let dir = TempDir::new().unwrap();
    let (facts, hyp) = grounded_files(dir.path());
    let other = write(
        dir.path(),
        "other.jsonl",
        br#"{"episode":"close_box/variation0/test/episode0000","step":0,"text":"x","source":"x"}
"#,
    );
    assert_clean_failure(
        &run(&["grounded", "--hyp", s(&other), "--facts", s(&facts)]),
        "no step facts for episode 'close_box/variation0/test/episode0000' step 0",
    );
    let broken = write(dir.path(), "broken.jsonl", b"{\"episode\":\"e\",\"step\":0}\n");
    assert_clean_failure(
        &run(&["grounded", "--hyp", s(&hyp), "--facts", s(&broken)]),
        "broken.jsonl:1: not a step-facts record",
    );
    let lexicon = write(
        dir.path(),
        "lex.json",
        b"{\"format\":\"nrvlm-grounding-lexicon/0\"}",
    );
    assert_clean_failure(
        &run(&[
            "grounded",
            "--hyp",
            s(&hyp),
            "--facts",
            s(&facts),
            "--lexicon",
            s(&lexicon),
        ]),
        "lex.json",
    );
}

/// `--format sacrebleu-json` prints what `sacrebleu -f json` prints, byte for byte
/// (fixture from sacrebleu 2.6.0: fixtures/make_sacrebleu_json_fixture.py).
#[test]
fn sacrebleu_json_is_sacrebleus_own_output() {
    let fixture: Value =
        serde_json::from_str(include_str!("fixtures/sacrebleu-json.json")).expect("fixture parses");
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
