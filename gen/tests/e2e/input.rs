//! Bad input (one line, exit 2, no output), `prompts` and `bench`.

use super::*;

#[test]
fn bad_input_is_one_line_exit_2_and_no_output() {
    let dir = scratch().join("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("x.jsonl");
    fails(
        caption("gpt5", None, "video", "test", &out, &[]),
        "unknown backend 'gpt5'",
    );
    let empty_model = dir.join("empty-model");
    std::fs::create_dir_all(&empty_model).unwrap();
    std::fs::write(empty_model.join("config.json"), "{}").unwrap();
    fails(
        caption("llava", Some(&empty_model), "image", "test", &out, &[]),
        "missing tokenizer.json",
    );
    fails(
        caption(
            "nrvlm",
            Some(&dir.join("no-such-dir")),
            "video",
            "test",
            &out,
            &[],
        ),
        "no such folder",
    );
    // Weights that do not fit the config: the tensor and both shapes are named.
    let wrong = dir.join("wrong-shapes");
    ok(gen(&["tiny-model", "--arch", "llava", "--out", p(&wrong)], &[]));
    let cfg_path = wrong.join("config.json");
    let mut cfg: serde_json::Value = serde_json::from_slice(&std::fs::read(&cfg_path).unwrap()).unwrap();
    cfg["text_config"]["hidden_size"] = serde_json::json!(48);
    std::fs::write(&cfg_path, serde_json::to_vec(&cfg).unwrap()).unwrap();
    fails(
        caption("llava", Some(&wrong), "image", "test", &out, &[]),
        "does not fit the weights: the config makes",
    );
    // Sizes candle-transformers would panic on (unwrap of a missing layer, a division by
    // a zero head count, a rotary width past the head) are refused naming the field.
    for (arch, section, field, value, needle) in [
        (
            "llava",
            "text_config",
            "num_hidden_layers",
            3,
            "text_config.num_hidden_layers: 3 layers, but the weights hold 2",
        ),
        (
            "llava",
            "text_config",
            "num_attention_heads",
            0,
            "text_config.num_attention_heads: must be at least 1",
        ),
        (
            "llava",
            "vision_config",
            "num_hidden_layers",
            5,
            "vision_config.num_hidden_layers: 5 layers",
        ),
        (
            "moondream",
            "phi_config",
            "rotary_dim",
            12,
            "phi_config.rotary_dim: 12 is more than",
        ),
        (
            "moondream",
            "phi_config",
            "n_head",
            0,
            "phi_config.n_head: must be at least 1",
        ),
        (
            "moondream",
            "vision_config",
            "num_heads",
            0,
            "vision_config.num_heads: must be at least 1",
        ),
    ] {
        let model = dir.join(format!("bad-{arch}-{field}"));
        ok(gen(&["tiny-model", "--arch", arch, "--out", p(&model)], &[]));
        let cfg_path = model.join("config.json");
        let mut cfg: serde_json::Value = serde_json::from_slice(&std::fs::read(&cfg_path).unwrap()).unwrap();
        cfg[section][field] = serde_json::json!(value);
        std::fs::write(&cfg_path, serde_json::to_vec(&cfg).unwrap()).unwrap();
        fails(caption(arch, Some(&model), "image", "test", &out, &[]), needle);
    }
    let bad_template = dir.join("bad.txt");
    std::fs::write(&bad_template, "Describe {colour} in {steps_length} steps").unwrap();
    let with_template =
        |mode: &str, template: &str| caption("template", None, mode, "test", &out, &["--template", template]);
    fails(with_template("image", p(&bad_template)), "{colour}");
    // An image-mode template in video mode, and a per-step template in image mode.
    fails(with_template("video", TEMPLATE_IMAGE), "{step_index}");
    fails(with_template("image", TEMPLATE_VIDEO), "has no value here");
    fails(
        caption("template", None, "video", "test", &out, &["--tasks", "fly_away"]),
        "unknown task 'fly_away'",
    );
    fails(
        caption("template", None, "video", "test", &out, &["--frames", "100000"]),
        "--frames 100000 is over the limit of 64",
    );
    fails(
        caption("template", None, "video", "test", &out, &["--top-p", "1.5"]),
        "--top-p must be in (0, 1]",
    );
    fails(
        gen(
            &[
                "train",
                "--data",
                p(dataset()),
                "--out",
                p(&dir.join("nan")),
                "--lr",
                "NaN",
            ],
            &[],
        ),
        "--lr must be",
    );
    fails(
        gen(
            &[
                "train",
                "--data",
                p(dataset()),
                "--out",
                p(&dir.join("nan")),
                "--lr",
                "1e30",
            ],
            &[],
        ),
        "--lr must be",
    );
    assert!(!dir.join("nan").exists());
    assert!(!dir.join("x.meta.json").exists(), "a failed run left a meta file");
    assert!(!out.exists(), "a failed run left output");

    // An episode folder recorded without frames.
    let ds = dir.join("no-frames");
    let src = dataset().join("push_button/variation0/test/episode0000");
    let dst = ds.join("push_button/variation0/test/episode0000");
    std::fs::create_dir_all(&dst).unwrap();
    for f in ["episode.json", "low_dim.jsonl"] {
        std::fs::copy(src.join(f), dst.join(f)).unwrap();
    }
    let mut meta: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dst.join("episode.json")).unwrap()).unwrap();
    meta["image_frames"] = serde_json::json!({});
    std::fs::write(dst.join("episode.json"), serde_json::to_vec(&meta).unwrap()).unwrap();
    let args = [
        "caption",
        "--data",
        p(&ds),
        "--split",
        "test",
        "--backend",
        "template",
        "--mode",
        "video",
        "--template",
        TEMPLATE_VIDEO,
        "--out",
        p(&out),
    ];
    // The default camera is the task's own view, and the message says so.
    fails(gen(&args, &[]), "that --camera auto reads");
    let mut front = args.to_vec();
    front.extend(["--camera", "front"]);
    fails(gen(&front, &[]), "no front frames recorded (cameras");
    assert!(!out.exists());
}

#[test]
fn prompts_lists_templates_and_placeholders() {
    let text = ok(gen(&["prompts"], &[]));
    assert!(text.contains("prompts/image-steps.txt") && text.contains("{steps_length}"));
    assert!(text.contains("Question: {question}"), "{text}");
    let json: serde_json::Value =
        serde_json::from_str(&ok(gen(&["prompts", "--format", "json"], &[]))).unwrap();
    assert!(json["templates"].as_array().unwrap().len() >= 3);
}

#[test]
fn bench_prints_instructions_per_second_per_backend() {
    let text = ok(gen(
        &[
            "bench",
            "--data",
            p(dataset()),
            "--backend",
            "template,retrieval",
            "--template",
            TEMPLATE_VIDEO,
            "--tasks",
            "push_button",
        ],
        &[],
    ));
    assert!(
        text.contains("instructions/s") && text.contains("template") && text.contains("retrieval"),
        "{text}"
    );
}
