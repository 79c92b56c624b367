//! `nrvlm-sim` as scripts call it: JSON outputs with the documented fields, and bad
//! input as one line on stderr, exit code 2, nothing on stdout and nothing half-written.

use std::process::{Command, Output};

fn sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nrvlm-sim"))
        .args(args)
        .output()
        .unwrap()
}

fn json(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn assert_one_line_error(out: &Output, needle: &str) {
    assert_eq!(
        out.status.code(),
        Some(2),
        "stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(
        out.stdout.is_empty(),
        "stdout: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains(needle), "{err}");
}

#[test]
fn tasks_lists_the_registry_as_json() {
    let v = json(&sim(&["tasks", "--format", "json"]));
    let tasks = v.as_array().unwrap();
    assert_eq!(tasks.len(), 15);
    for t in tasks {
        assert!(t["name"].is_string() && t["variations"].as_u64().unwrap() >= 1);
        assert!(["train", "novel"].contains(&t["split"].as_str().unwrap()));
        assert_eq!(
            t["descriptions"].as_array().unwrap().len() as u64,
            t["variations"].as_u64().unwrap()
        );
    }
}

#[test]
fn demo_replay_gif_and_render_work_end_to_end() {
    let out = tempfile::TempDir::new().unwrap();
    let root = out.path().join("data");
    let v = json(&sim(&[
        "demo",
        "--task",
        "close_drawer",
        "--variation",
        "2",
        "--seed",
        "5",
        "--out",
        root.to_str().unwrap(),
        "--gif",
        "--format",
        "json",
    ]));
    assert_eq!(v["success"], true);
    let dir = std::path::PathBuf::from(v["episode_dir"].as_str().unwrap());
    assert!(dir.ends_with("close_drawer/variation2/train/episode0000"));
    assert!(v["steps"].as_u64().unwrap() >= 2 && v["keyframes"].is_array());
    let gif = std::fs::read(dir.join("front.gif")).unwrap();
    assert!(gif.starts_with(b"GIF89a"));
    let r = json(&sim(&["replay", dir.to_str().unwrap(), "--format", "json"]));
    assert_eq!(
        (r["success"].clone(), r["matches_recording"].clone()),
        (true.into(), true.into())
    );
    // The recorded steps' facts, one record per step, as the grounded metric reads them.
    let facts_path = out.path().join("facts.jsonl");
    let f = sim(&[
        "facts",
        "--data",
        root.to_str().unwrap(),
        "--split",
        "train",
        "--out",
        facts_path.to_str().unwrap(),
    ]);
    assert!(f.status.success(), "{}", String::from_utf8_lossy(&f.stderr));
    let facts = nrvlm_metrics::grounded::read_facts(&facts_path).unwrap();
    assert_eq!(facts.len() as u64, v["steps"].as_u64().unwrap());
    assert!(facts
        .values()
        .all(|f| f.episode == "close_drawer/variation2/train/episode0000" && !f.verb.is_empty()));
    assert!(facts.values().any(|f| f.object.ends_with("drawer")), "{facts:?}");
    let missing = sim(&[
        "facts",
        "--data",
        root.to_str().unwrap(),
        "--split",
        "test",
        "--out",
        facts_path.to_str().unwrap(),
    ]);
    assert_one_line_error(&missing, "no test episodes");
    let views = out.path().join("views");
    let o = sim(&[
        "render",
        "--task",
        "turn_tap",
        "--variation",
        "1",
        "--seed",
        "0",
        "--out",
        views.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    for cam in ["front", "left_shoulder", "right_shoulder", "wrist"] {
        assert!(views.join(format!("{cam}.png")).exists());
    }
}

#[test]
fn check_reports_the_expert_success_rate() {
    let v = json(&sim(&[
        "check",
        "--task",
        "push_button",
        "--variation",
        "3",
        "--episodes",
        "3",
        "--seed",
        "0",
        "--format",
        "json",
    ]));
    assert_eq!(v["task"], "push_button");
    assert_eq!(v["episodes"], 3);
    assert_eq!(v["successes"], 3);
    assert_eq!(v["rate"], 1.0);
    assert!(v["failures"].as_array().unwrap().is_empty());
}

#[test]
fn bad_input_is_one_line_exit_2_and_writes_nothing() {
    let out = tempfile::TempDir::new().unwrap();
    let root = out.path().join("data");
    let r = root.to_str().unwrap();
    assert_one_line_error(
        &sim(&["demo", "--task", "fly", "--seed", "1", "--out", r]),
        "unknown task 'fly'",
    );
    assert_one_line_error(
        &sim(&[
            "demo",
            "--task",
            "open_drawer",
            "--variation",
            "9",
            "--seed",
            "1",
            "--out",
            r,
        ]),
        "no variation 9",
    );
    assert_one_line_error(
        &sim(&["demo", "--task", "open_drawer", "--seed", "one", "--out", r]),
        "--seed",
    );
    assert_one_line_error(
        &sim(&["check", "--task", "nope", "--episodes", "2", "--seed", "0"]),
        "unknown task",
    );
    // Counts past their limits are refused before any work (they were OOM-killed).
    assert_one_line_error(
        &sim(&["check", "--task", "push_button", "--episodes", "4294967295"]),
        "--episodes 4294967295 is over the limit of 100000",
    );
    assert_one_line_error(&sim(&["sanity", "--episodes", "99999999"]), "over the limit");
    for (flag, value, needle) in [
        (
            "--episodes-per-task",
            "99999999999999",
            "--episodes-per-task 99999999999999 is over the limit",
        ),
        ("--refs-per-step", "99", "--refs-per-step 99 is over the limit"),
        ("--episodes-per-task", "0", "at least 1"),
    ] {
        assert_one_line_error(&sim(&["dataset", "--out", r, flag, value]), needle);
    }
    assert!(!root.exists(), "a failed demo created {}", root.display());
    // An output path under a regular file cannot be created.
    let file = out.path().join("file");
    std::fs::write(&file, "x").unwrap();
    let under = file.join("sub");
    assert_one_line_error(
        &sim(&[
            "demo",
            "--task",
            "open_drawer",
            "--seed",
            "1",
            "--out",
            under.to_str().unwrap(),
        ]),
        "file",
    );
    // A corrupt episode folder.
    let bad = out.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(bad.join("episode.json"), "{\"format\": 3").unwrap();
    assert_one_line_error(&sim(&["replay", bad.to_str().unwrap()]), "episode.json");
    assert_one_line_error(
        &sim(&["replay", out.path().join("missing").to_str().unwrap()]),
        "missing",
    );
    assert_one_line_error(&sim(&["gif", bad.to_str().unwrap()]), "episode.json");
    // A folder of episodes with a corrupt one lists it and fails.
    let listed = sim(&["replay", out.path().to_str().unwrap()]);
    assert_eq!(listed.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&listed.stdout).contains("bad"));
    assert!(String::from_utf8_lossy(&listed.stderr).contains("1 of 1 episodes did not replay"));
}
