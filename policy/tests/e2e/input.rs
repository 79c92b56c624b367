//! Bad input to train and eval: one clear line, exit 2, nothing written.

use super::*;

#[test]
fn bad_input_is_a_clear_error() {
    let dir = scratch().join("bad");
    std::fs::create_dir_all(&dir).unwrap();
    // Unknown task, missing run, malformed instruction file: exit 2, no panic.
    assert_eq!(
        run(&[
            "eval",
            "--method",
            "expert",
            "--data",
            p(dataset()),
            "--tasks",
            "fly_to_the_moon"
        ]),
        2
    );
    assert_eq!(
        run(&["eval", "--run", p(&dir.join("nope")), "--data", p(dataset())]),
        2
    );
    let bad = dir.join("bad.jsonl");
    std::fs::write(&bad, "{\"episode\": 3}\n").unwrap();
    assert_eq!(
        run(&[
            "eval",
            "--run",
            p(trained()),
            "--data",
            p(dataset()),
            "--instructions",
            p(&bad),
            "--text-encoder",
            p(encoder()),
        ]),
        2
    );
    assert_eq!(run(&["table", p(&bad)]), 2);
    assert_eq!(
        run(&[
            "train",
            "--data",
            p(&dir.join("nothing")),
            "--out",
            p(&dir.join("r")),
            "--text-encoder",
            p(encoder())
        ]),
        2
    );
    // Runs whose result would be empty or not what was asked for are errors.
    let eval = |extra: &[&str]| {
        let mut args = vec![
            "eval",
            "--run",
            p(trained()),
            "--data",
            p(dataset()),
            "--text-encoder",
            p(encoder()),
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    assert_eq!(eval(&["--episodes-per-task", "0"]), 2);
    assert_eq!(eval(&["--max-steps", "0"]), 2);
    // --device / --dtype: a device this build lacks names its feature; dtypes are parsed.
    let place = |device: &str, dtype: &str| nrvlm_policy::cli::DeviceArgs {
        device: device.into(),
        dtype: dtype.into(),
    };
    assert!(place("cpu", "f32").device().unwrap().is_cpu());
    if !candle_core::utils::cuda_is_available() {
        let e = place("cuda:0", "f32").device().unwrap_err().to_string();
        assert!(e.contains("--features cuda"), "{e}");
    }
    assert_eq!(place("cpu", "bf16").dtype().unwrap(), candle_core::DType::BF16);
    let e = place("cpu", "f8").dtype().unwrap_err().to_string();
    assert!(e.contains("expected f32, bf16 or f16"), "{e}");
    assert!(place("tpu", "f32").device().is_err());
    assert_eq!(eval(&["--dtype", "int8"]), 2);
    assert_eq!(eval(&["--device", "metal:x"]), 2);
    assert_eq!(
        eval(&["--episodes-per-task", "1000"]),
        2,
        "1 test episode per task exists"
    );
    // Another split's instructions under --allow-missing leave every step empty.
    let train_refs = dataset().join("references/train.jsonl");
    let mut other = eval_opts(trained());
    other.instructions = Some(train_refs);
    other.allow_missing = true;
    other.no_rollouts = true;
    let err = nrvlm_policy::eval::evaluate(&other, &|_, _| {})
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("is it for another split"), "{err}");
    // A file missing some steps: counted in the report.
    let refs = nrvlm_core::records::read_records(&dataset().join("references/test.jsonl")).unwrap();
    let first = refs[0].1.clone();
    let partial: Vec<_> = refs
        .into_iter()
        .map(|(_, r)| r)
        .filter(|r| !(r.episode == first.episode && r.step == first.step))
        .collect();
    let partial_file = dir.join("partial.jsonl");
    nrvlm_core::records::write_records(&partial_file, &partial).unwrap();
    other.instructions = Some(partial_file);
    let (report, _) = nrvlm_policy::eval::evaluate(&other, &|_, _| {}).unwrap();
    assert_eq!(report.missing_instructions, 1);
    assert_eq!(report.episodes_per_task, 1, "the report says what ran");
}
