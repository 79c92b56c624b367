//! Bad input and sizes past their limits: one line, exit 2, before the work.

use super::*;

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
