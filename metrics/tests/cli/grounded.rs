//! `grounded`: each field scored against the step facts; its bad input.

use super::*;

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
