//! Where a VLM runs (`--device`, `--dtype`), caption shards and their merge, resume, image-mode answers.

use super::*;

#[test]
fn device_and_dtype_choose_where_a_vlm_runs_or_say_what_is_missing() {
    let dir = scratch().join("placement");
    std::fs::create_dir_all(&dir).unwrap();
    let moondream = dir.join("moondream");
    ok(gen(
        &["tiny-model", "--arch", "moondream", "--out", p(&moondream)],
        &[],
    ));
    let qwen = dir.join("qwen3-vl");
    ok(gen(&["tiny-model", "--arch", "qwen3-vl", "--out", p(&qwen)], &[]));
    let tasks = ["--tasks", "push_button"];
    // bf16 weights and activations on the CPU (candle's CPU kernels have bf16 for
    // moondream's ops); the captions still come out, one per step.
    let f32_out = dir.join("f32.jsonl");
    ok(caption(
        "moondream",
        Some(&moondream),
        "image",
        "test",
        &f32_out,
        &tasks,
    ));
    let bf16_out = dir.join("bf16.jsonl");
    ok(caption(
        "moondream",
        Some(&moondream),
        "image",
        "test",
        &bf16_out,
        &[tasks[0], tasks[1], "--dtype", "bf16"],
    ));
    assert_eq!(records(&bf16_out).len(), records(&f32_out).len());
    // What this build lacks, a bad name, and our own model code off CPU f32: one line each.
    let nowhere = dir.join("never.jsonl");
    if !candle_core::utils::cuda_is_available() {
        fails(
            caption(
                "moondream",
                Some(&moondream),
                "image",
                "test",
                &nowhere,
                &["--device", "cuda:0"],
            ),
            "--features cuda",
        );
    }
    fails(
        caption(
            "moondream",
            Some(&moondream),
            "image",
            "test",
            &nowhere,
            &["--dtype", "f64"],
        ),
        "expected f32, bf16 or f16",
    );
    fails(
        caption(
            "qwen3-vl",
            Some(&qwen),
            "image",
            "test",
            &nowhere,
            &["--dtype", "f16"],
        ),
        "CPU in f32 only",
    );
    assert!(!nowhere.exists());
}

#[test]
fn caption_shards_merge_into_the_unsharded_output() {
    let dir = scratch().join("shards");
    std::fs::create_dir_all(&dir).unwrap();
    let whole = dir.join("whole.jsonl");
    ok(caption("retrieval", None, "video", "test", &whole, &[]));
    let shard = |i: usize| dir.join(format!("s{i}.jsonl"));
    for i in 0..3 {
        ok(caption(
            "retrieval",
            None,
            "video",
            "test",
            &shard(i),
            &["--shard", &format!("{i}/3")],
        ));
    }
    // Shards hold episodes i, i + 3, ...: together every episode once.
    let eps = |path: &Path| -> Vec<String> {
        let mut e: Vec<String> = records(path).into_iter().map(|r| r.episode).collect();
        e.dedup();
        e
    };
    let all = eps(&whole);
    assert_eq!(
        eps(&shard(1)),
        all.iter().skip(1).step_by(3).cloned().collect::<Vec<_>>()
    );
    let merged = dir.join("merged.jsonl");
    // In any order on the command line.
    let out = ok(gen(
        &[
            "merge",
            p(&shard(2)),
            p(&shard(0)),
            p(&shard(1)),
            "--out",
            p(&merged),
            "--format",
            "json",
        ],
        &[],
    ));
    assert_eq!(std::fs::read(&merged).unwrap(), std::fs::read(&whole).unwrap());
    let meta: serde_json::Value = serde_json::from_str(&out).unwrap();
    let whole_meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("whole.meta.json")).unwrap()).unwrap();
    for k in ["episodes", "steps", "queries", "episodes_chosen"] {
        assert_eq!(meta[k], whole_meta[k], "{k}");
    }
    assert_eq!(meta["shard"], serde_json::Value::Null);
    // A missing shard, a repeated one, an unsharded output and a shard made with other
    // options are refused, naming the file.
    fails(
        gen(&["merge", p(&shard(0)), p(&shard(1)), "--out", p(&merged)], &[]),
        "2 shards given, the run has 3",
    );
    fails(
        gen(
            &[
                "merge",
                p(&shard(0)),
                p(&shard(0)),
                p(&shard(1)),
                "--out",
                p(&merged),
            ],
            &[],
        ),
        "once each",
    );
    fails(
        gen(&["merge", p(&whole), "--out", p(&merged)], &[]),
        "made without --shard",
    );
    let other = dir.join("other.jsonl");
    ok(caption(
        "retrieval",
        None,
        "video",
        "test",
        &other,
        &["--shard", "1/3", "--seed", "9"],
    ));
    fails(
        gen(
            &[
                "merge",
                p(&shard(0)),
                p(&other),
                p(&shard(2)),
                "--out",
                p(&merged),
            ],
            &[],
        ),
        "another --seed",
    );
    // A shard resumes only as the same shard.
    fails(
        caption("retrieval", None, "video", "test", &shard(1), &["--shard", "2/3"]),
        "was made with --shard",
    );
}

#[test]
fn caption_resumes_skipping_finished_episodes() {
    let dir = scratch().join("resume");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("gen.jsonl");
    ok(caption("retrieval", None, "video", "test", &out, &[]));
    let full = std::fs::read(&out).unwrap();
    let recs = records(&out);
    let last = recs.last().unwrap().episode.clone();
    let kept: Vec<_> = recs.iter().filter(|r| r.episode != last).cloned().collect();
    nrvlm_core::records::write_records(&out, &kept).unwrap();
    ok(caption("retrieval", None, "video", "test", &out, &[]));
    assert_eq!(std::fs::read(&out).unwrap(), full);
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("gen.meta.json")).unwrap()).unwrap();
    assert_eq!(
        meta["resumed_episodes"].as_u64().unwrap() as usize,
        meta["episodes"].as_u64().unwrap() as usize - 1
    );
    // Another backend writing into the same file is refused.
    fails(caption("template", None, "video", "test", &out, &[]), "made by");
    // So is the same backend with options that change the records, naming the option.
    let kept = std::fs::read(&out).unwrap();
    nrvlm_core::records::write_records(&out, &recs[..1]).unwrap();
    for (flag, value) in [
        ("--seed", "7"),
        ("--temperature", "0.5"),
        ("--template", TEMPLATE_VIDEO_OTHER),
        ("--frames", "4"),
    ] {
        fails(
            caption("retrieval", None, "video", "test", &out, &[flag, value]),
            &format!("was made with {flag}"),
        );
    }
    std::fs::write(&out, kept).unwrap();
    // Records without their meta file cannot be checked, so they are not resumed.
    std::fs::remove_file(dir.join("gen.meta.json")).unwrap();
    fails(
        caption("retrieval", None, "video", "test", &out, &[]),
        "is missing",
    );
}

#[test]
fn image_mode_answers_are_split_into_steps() {
    let dir = scratch().join("image");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("template.jsonl");
    ok(caption("template", None, "image", "test", &out, &[]));
    let recs = records(&out);
    let meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("template.meta.json")).unwrap()).unwrap();
    assert_eq!(meta["steps"].as_u64().unwrap() as usize, recs.len());
    assert_eq!(meta["missing_steps"], 0);
    assert_eq!(recs[0].text, nrvlm_gen::backend::template::SENTENCES[0]);
}
