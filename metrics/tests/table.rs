//! `nrvlm-metrics table`: rows per source and task group, scores equal to the single-metric
//! commands on the same steps, missing steps scored as empty, every output format.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nrvlm-metrics"))
        .args(args)
        .output()
        .unwrap()
}

fn jsonl(dir: &Path, name: &str, rows: &[(&str, u32, &str, &str)]) -> PathBuf {
    let path = dir.join(name);
    let text: String = rows
        .iter()
        .map(|(e, s, t, src)| {
            format!(
                "{}\n",
                serde_json::json!({"episode": e, "step": s, "text": t, "source": src})
            )
        })
        .collect();
    std::fs::write(&path, text).unwrap();
    path
}

fn json(out: &Output) -> Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

const A: &str = "open_drawer/variation0/test/episode0000";
const B: &str = "close_drawer/variation0/test/episode0000";

fn setup(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let refs = jsonl(
        dir,
        "refs.jsonl",
        &[
            (A, 0, "Move the gripper to the top drawer handle.", "reference"),
            (A, 0, "Reach for the handle of the top drawer.", "reference"),
            (A, 1, "Close the gripper on the handle.", "reference"),
            (A, 1, "Grasp the handle.", "reference"),
            (B, 0, "Push the middle drawer shut.", "reference"),
            (B, 0, "Close the middle drawer by pushing it.", "reference"),
        ],
    );
    let good = jsonl(
        dir,
        "good.jsonl",
        &[
            (A, 0, "Move the gripper to the top drawer handle.", "good-model"),
            (A, 1, "Grasp the handle.", "good-model"),
            (B, 0, "Push the middle drawer shut.", "good-model"),
        ],
    );
    // Step 1 of A is missing: scored as an empty instruction.
    let partial = jsonl(
        dir,
        "partial.jsonl",
        &[(A, 0, "Move to the drawer.", "partial-model")],
    );
    (refs, good, partial)
}

#[test]
fn rows_per_source_and_group_match_the_single_metric_commands() {
    let dir = tempfile::tempdir().unwrap();
    let (refs, good, partial) = setup(dir.path());
    let (r, g, pa) = (
        refs.to_str().unwrap(),
        good.to_str().unwrap(),
        partial.to_str().unwrap(),
    );
    let t = json(&run(&[
        "table",
        "--ref",
        r,
        "--hyp",
        g,
        "--hyp",
        pa,
        "--novel-tasks",
        "close_drawer",
        "--format",
        "json",
        "--confidence-n",
        "50",
    ]));
    let rows = t["rows"].as_array().unwrap();
    let find = |src: &str, group: &str| {
        rows.iter()
            .find(|x| x["source"] == src && x["group"] == group)
            .cloned()
    };
    let good_train = find("good-model", "train tasks").unwrap();
    assert_eq!(good_train["steps"], 2);
    assert!((good_train["bleu"]["score"].as_f64().unwrap() - 100.0).abs() < 1e-9);
    assert!((good_train["rouge_l"]["score"].as_f64().unwrap() - 100.0).abs() < 1e-9);
    assert_eq!(find("good-model", "novel tasks").unwrap()["steps"], 1);
    // The partial source covers only episode A: no novel row, one missing step.
    let partial_train = find("partial-model", "train tasks").unwrap();
    assert_eq!(partial_train["missing"], 1);
    assert!(find("partial-model", "novel tasks").is_none());

    // Same numbers as `bleu` / `bleu --flavor nltk` on the same two steps (empty for the missing one).
    let hyp = jsonl(
        dir.path(),
        "p2.jsonl",
        &[(A, 0, "Move to the drawer.", "x"), (A, 1, "", "x")],
    );
    let refs_a = jsonl(
        dir.path(),
        "refs-a.jsonl",
        &[
            (A, 0, "Move the gripper to the top drawer handle.", "reference"),
            (A, 0, "Reach for the handle of the top drawer.", "reference"),
            (A, 1, "Close the gripper on the handle.", "reference"),
            (A, 1, "Grasp the handle.", "reference"),
        ],
    );
    let (h, ra) = (hyp.to_str().unwrap(), refs_a.to_str().unwrap());
    let bleu = json(&run(&["bleu", "--hyp", h, "--ref", ra, "--format", "json"]));
    let nltk = json(&run(&[
        "bleu", "--flavor", "nltk", "--hyp", h, "--ref", ra, "--format", "json",
    ]));
    let close = |a: &Value, b: &Value| (a.as_f64().unwrap() - b.as_f64().unwrap()).abs() < 1e-9;
    assert!(
        close(&partial_train["bleu"]["score"], &bleu["score"]),
        "{partial_train} vs {bleu}"
    );
    assert!(
        close(&partial_train["nltk_bleu"]["score"], &nltk["score"]),
        "{partial_train} vs {nltk}"
    );
    for sig in ["BLEU", "BLEU (nltk)", "ROUGE-L F"] {
        assert!(t["signatures"][sig].as_str().unwrap().contains("bs:50"), "{sig}");
    }
}

#[test]
fn formats_and_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (refs, good, _) = setup(dir.path());
    let (r, g) = (refs.to_str().unwrap(), good.to_str().unwrap());
    let text = run(&["table", "--ref", r, "--hyp", g, "--confidence-n", "20"]);
    let text = String::from_utf8(text.stdout).unwrap();
    // No dataset.json and no --novel-tasks: one group.
    assert!(text.contains("all tasks") && text.contains("±"), "{text}");
    let md = String::from_utf8(
        run(&[
            "table",
            "--ref",
            r,
            "--hyp",
            g,
            "--format",
            "markdown",
            "--novel-tasks",
            "close_drawer",
            "--confidence-n",
            "20",
        ])
        .stdout,
    )
    .unwrap();
    assert!(
        md.starts_with("| source | tasks |") && md.contains("| good-model | novel tasks |"),
        "{md}"
    );
    let csv = String::from_utf8(
        run(&[
            "table",
            "--ref",
            r,
            "--hyp",
            g,
            "--format",
            "csv",
            "--confidence-n",
            "20",
        ])
        .stdout,
    )
    .unwrap();
    assert_eq!(csv.lines().count(), 2);
    assert!(csv.starts_with("source,tasks,steps,missing,bleu,bleu_ci"));
    // A hypothesis step without a reference names the file and line.
    let stray = jsonl(
        dir.path(),
        "stray.jsonl",
        &[("open_grill/variation0/test/episode0000", 0, "x", "s")],
    );
    let out = run(&["table", "--ref", r, "--hyp", stray.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("stray.jsonl:1") && err.contains("no reference"),
        "{err}"
    );
}
