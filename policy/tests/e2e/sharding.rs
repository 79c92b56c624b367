//! `eval --shard` and `merge`, filming, and half precision against f32.

use super::*;

/// `eval --shard I/N` runs and `merge` give the whole run's report and the same episode
/// lines byte for byte; a missing, doubled or foreign shard is refused.
#[test]
fn shards_merge_into_the_whole_run_and_filming_changes_nothing() {
    let dir = scratch().join("shards");
    std::fs::create_dir_all(&dir).unwrap();
    let eval = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--run",
            p(trained()),
            "--data",
            p(dataset()),
            "--max-steps",
            "2",
            "--text-encoder",
            p(encoder()),
            "--out",
            p(out),
        ];
        args.extend_from_slice(extra);
        assert_eq!(run(&args), 0, "{args:?}");
    };
    let whole = dir.join("whole.json");
    eval(&whole, &[]);
    let shards: Vec<PathBuf> = (0..3).map(|i| dir.join(format!("s{i}.json"))).collect();
    for (i, s) in shards.iter().enumerate() {
        eval(s, &["--shard", &format!("{i}/3")]);
    }
    let merged = dir.join("merged.json");
    assert_eq!(
        run(&[
            "merge",
            p(&shards[2]),
            p(&shards[0]),
            p(&shards[1]),
            "--out",
            p(&merged)
        ]),
        0
    );
    let episodes = |r: &Path| std::fs::read(nrvlm_policy::table::episodes_path(r)).unwrap();
    assert_eq!(episodes(&whole), episodes(&merged));
    let strip = |r: &Path| {
        let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(r).unwrap()).unwrap();
        let o = v.as_object_mut().unwrap();
        o.remove("seconds");
        o.remove("provenance");
        v
    };
    assert_eq!(strip(&whole), strip(&merged));
    let shard0: serde_json::Value = serde_json::from_slice(&std::fs::read(&shards[0]).unwrap()).unwrap();
    assert_eq!(shard0["shard"], "0/3");
    // Filmed rollouts: one GIF per task (its first episode), front | wrist, and the same
    // results as without the cameras.
    let filmed = dir.join("filmed.json");
    eval(&filmed, &["--videos", "1"]);
    assert_eq!(episodes(&whole), episodes(&filmed));
    let whole_report: EvalReport = serde_json::from_slice(&std::fs::read(&whole).unwrap()).unwrap();
    let gifs: Vec<PathBuf> = std::fs::read_dir(dir.join("filmed.videos"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(gifs.len(), whole_report.tasks.len(), "{gifs:?}");
    for g in &gifs {
        let b = std::fs::read(g).unwrap();
        assert_eq!(&b[..6], b"GIF89a", "{}", g.display());
        let (w, h) = (u16::from_le_bytes([b[6], b[7]]), u16::from_le_bytes([b[8], b[9]]));
        assert_eq!(w, 2 * h, "front and wrist side by side: {w}x{h}");
    }
    assert_eq!(
        run(&[
            "eval",
            "--run",
            p(trained()),
            "--data",
            p(dataset()),
            "--videos",
            "1"
        ]),
        2
    );
    // Refused: a shard missing, one given twice, one of another evaluation.
    let bad = dir.join("bad.json");
    assert_eq!(run(&["merge", p(&shards[0]), p(&shards[1]), "--out", p(&bad)]), 2);
    assert_eq!(
        run(&[
            "merge",
            p(&shards[0]),
            p(&shards[0]),
            p(&shards[1]),
            p(&shards[2]),
            "--out",
            p(&bad)
        ]),
        2
    );
    let other = dir.join("other.json");
    eval(&other, &["--shard", "1/3", "--seed", "5"]);
    assert_eq!(
        run(&["merge", p(&shards[0]), p(&other), p(&shards[2]), "--out", p(&bad)]),
        2
    );
    assert_eq!(run(&["merge", p(&whole), "--out", p(&bad)]), 2);
    assert!(!bad.exists());
}

#[test]
fn half_precision_matches_f32_and_trains() {
    use candle_core::DType;
    use nrvlm_policy::data::{episodes, load_samples, InstructionSource};
    use nrvlm_policy::models::naturalvlm::ValSet;
    // The trained run's validation in bf16 and f16 against f32: same samples, the true
    // contact point, so only the compute dtype differs.
    let mut policy =
        nrvlm_policy::models::naturalvlm::Policy::load(trained(), Some(encoder()), &candle_core::Device::Cpu)
            .unwrap();
    let val_eps = episodes(dataset(), "val", &["open_drawer".into()]).unwrap();
    let refs = InstructionSource::references(&val_eps).unwrap();
    let cfg = &policy.config;
    let samples = load_samples(&val_eps, cfg.pointnet.points, cfg.min_height, 3, &|| {}).unwrap();
    let val = ValSet::new(&policy, &val_eps, &refs, samples, 3).unwrap();
    let full = val.run(&policy).unwrap();
    for dtype in [DType::BF16, DType::F16] {
        policy.set_compute_dtype(dtype);
        let half = val.run(&policy).unwrap();
        assert_eq!(half.samples, full.samples);
        let rel = (half.loss - full.loss).abs() / full.loss;
        assert!(rel < 0.05, "{dtype:?}: loss {} against {}", half.loss, full.loss);
        // bf16 keeps 8 bits of mantissa: a few per cent through the layers.
        let dp = (half.position_error_m - full.position_error_m).abs() / full.position_error_m;
        assert!(dp < 0.1, "{dtype:?}: position error {half:?} against {full:?}");
        assert!((half.selection_accuracy - full.selection_accuracy).abs() <= 0.25);
    }
    // Training in bf16 keeps f32 weights, logs finite losses and says so in its report.
    let out = scratch().join("run-bf16");
    let mut opts = train_opts(&out, true, 4);
    opts.dtype = DType::BF16;
    let report = train(&opts, &|_, _, _| {}).unwrap();
    assert_eq!(report.compute_dtype.as_deref(), Some("bf16"));
    let log = std::fs::read_to_string(out.join("train-log.jsonl")).unwrap();
    for line in log.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert!(v["loss"].as_f64().unwrap().is_finite(), "{line}");
    }
    let weights =
        candle_core::safetensors::load(out.join("model.safetensors"), &candle_core::Device::Cpu).unwrap();
    assert!(weights.values().all(|t| t.dtype() == DType::F32));
    // And an evaluation runs in either through the command line.
    for dtype in ["bf16", "f16"] {
        let code = run(&[
            "eval",
            "--run",
            p(trained()),
            "--data",
            p(dataset()),
            "--text-encoder",
            p(encoder()),
            "--max-steps",
            "2",
            "--dtype",
            dtype,
        ]);
        assert_eq!(code, 0, "{dtype}");
    }
}
