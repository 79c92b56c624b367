//! `nrvlm plot`: each kind of input gives its figure as PNG and SVG; the numbers drawn
//! are the ones computed here from the input; bad input is one line and writes nothing.

use std::path::Path;
use std::process::{Command, Output};

fn nrvlm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nrvlm"))
        .args(args)
        .output()
        .unwrap()
}

fn write(path: &Path, text: &str) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, text).unwrap();
}

/// A PNG's width and height from its IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{} is not a PNG", path.display());
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

/// The text nodes of an SVG, trimmed.
fn svg_texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            let body = &t[t.find('>')? + 1..];
            Some(body[..body.find("</text>")?].trim().to_string())
        })
        .collect()
}

fn eval_report(label: &str, tasks: &[(usize, usize, usize, usize)], peract: bool) -> String {
    let tasks: Vec<serde_json::Value> = tasks
        .iter()
        .enumerate()
        .map(|(i, &(successes, episodes, correct, steps))| {
            serde_json::json!({"task": format!("task{i}"), "split": "train", "episodes": episodes,
                "successes": successes, "success_rate": successes as f64 / episodes as f64,
                "selection_steps": steps, "selection_correct": correct,
                "instruction_following": correct as f64 / steps as f64})
        })
        .collect();
    serde_json::json!({"format": "nrvlm-policy-eval/1", "label": label,
        "retry_ignoring_collisions": peract, "tasks": tasks})
    .to_string()
}

#[test]
fn every_input_kind_is_drawn_with_its_numbers() {
    let d = tempfile::tempdir().unwrap();
    let log = d.path().join("my-run/train-log.jsonl");
    let mut lines = String::new();
    for step in 1..=30 {
        lines.push_str(&format!("{{\"step\":{step},\"loss\":{}}}\n", 10.0 / step as f64));
        if step % 10 == 0 {
            lines.push_str(&format!(
                "{{\"step\":{step},\"loss\":{},\"val\":{{\"loss\":{}}}}}\n",
                10.0 / step as f64,
                11.0 / step as f64
            ));
        }
    }
    write(&log, &lines);
    let captioner = d.path().join("cap/train-log.jsonl");
    write(
        &captioner,
        "{\"epoch\":0,\"step\":5,\"train_loss\":2.0,\"val_loss\":2.5}\n{\"epoch\":1,\"step\":10,\"train_loss\":1.0,\"val_loss\":1.5}\n",
    );
    // 20/50 and 31/50 pooled: the figure must say 40.0 and 62.0 (the means of the task rates
    // would be 39.2 and 60.8).
    let ours = d.path().join("ours.json");
    write(
        &ours,
        &eval_report("ours-label", &[(7, 20, 11, 20), (13, 30, 20, 30)], false),
    );
    let peract = d.path().join("peract.json");
    write(&peract, &eval_report("ours-label", &[(20, 25, 25, 25)], true));
    let table = d.path().join("quality.json");
    write(
        &table,
        &serde_json::json!({"rows": [
            {"source": "template", "group": "train tasks", "bleu": {"score": 12.34, "confidence": {"mean": 12.3, "half_width": 1.0}},
             "rouge_l": {"score": 30.5, "confidence": null}},
            {"source": "captioner", "group": "novel tasks", "bleu": {"score": 7.25}, "rouge_l": {"score": 25.0}}]})
        .to_string(),
    );
    let out = d.path().join("figs");
    let files = [&log, &captioner, &ours, &peract, &table];
    let mut args = vec!["plot"];
    args.extend(files.iter().map(|p| p.to_str().unwrap()));
    args.extend(["--out", out.to_str().unwrap(), "--format", "json"]);
    let o = nrvlm(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let listed: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let written: Vec<&str> = listed["written"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for stem in [
        "my-run-training",
        "cap-training",
        "quality-scores",
        "eval-success",
    ] {
        for ext in ["png", "svg"] {
            let p = out.join(format!("{stem}.{ext}"));
            assert!(
                written.contains(&p.to_str().unwrap()),
                "{} not listed in {written:?}",
                p.display()
            );
            assert!(p.is_file());
        }
        let (w, h) = png_size(&out.join(format!("{stem}.png")));
        assert!(w >= 400 && h >= 200, "{stem}: {w}x{h}");
    }
    assert_eq!(written.len(), 8);
    let svg = |stem: &str| svg_texts(&std::fs::read_to_string(out.join(format!("{stem}.svg"))).unwrap());
    let evals = svg("eval-success");
    for text in [
        "ours-label",
        "ours-label (PerAct protocol)",
        "40.0",
        "62.0",
        "80.0",
        "100.0",
    ] {
        assert!(
            evals.iter().any(|t| t == text),
            "eval figure lacks {text}: {evals:?}"
        );
    }
    let scores = svg("quality-scores");
    for text in [
        "template (train tasks)",
        "captioner (novel tasks)",
        "12.3",
        "30.5",
        "7.2",
        "25.0",
        "BLEU",
        "ROUGE-L F",
    ] {
        assert!(
            scores.iter().any(|t| t == text),
            "scores figure lacks {text}: {scores:?}"
        );
    }
    assert!(svg("my-run-training").iter().any(|t| t == "validation loss"));
}

#[test]
fn bad_input_is_one_line_and_writes_nothing() {
    let d = tempfile::tempdir().unwrap();
    let good = d.path().join("run/train-log.jsonl");
    write(&good, "{\"step\":1,\"loss\":1.0}\n");
    let no_loss = d.path().join("bad/train-log.jsonl");
    write(&no_loss, "{\"step\":1,\"loss\":1.0}\n{\"step\":2}\n");
    let unknown = d.path().join("other.json");
    write(&unknown, "{\"hello\": 1}");
    let broken = d.path().join("broken.json");
    write(&broken, "{\n\"format\": \"nrvlm-policy-eval/1\",\n");
    let out = d.path().join("figs");
    for (bad, says) in [
        (&no_loss, "line 2: field 'loss' is missing".to_string()),
        (&unknown, "not a file `nrvlm plot` draws".to_string()),
        (&broken, "not JSON".to_string()),
        (&d.path().join("missing.json"), "reading".to_string()),
    ] {
        let o = nrvlm(&[
            "plot",
            good.to_str().unwrap(),
            bad.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.contains(bad.to_str().unwrap()) && err.contains(&says),
            "{err}"
        );
        assert!(o.stdout.is_empty());
        assert!(!out.exists(), "a failed plot wrote {}", out.display());
    }
}
