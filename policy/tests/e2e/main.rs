//! End to end: a tiny dataset (one train task, one novel task), a tiny random BERT, a
//! short training run, evaluation with the references, with a generated instruction
//! file and with the expert replay; determinism, resume, and bad input.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nrvlm_policy::cli::main_with_args;
use nrvlm_policy::eval::{evaluate, EvalOptions, EvalReport, Method};
use nrvlm_policy::models::naturalvlm::config::PolicyConfig;
use nrvlm_policy::models::naturalvlm::train::{train, Schedule, TrainOptions};
use nrvlm_sim::dataset::DatasetConfig;
use nrvlm_sim::record::RecordMode;

mod input;
mod sharding;

fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| tempfile::tempdir().unwrap().keep())
}

/// open_drawer (train) and close_drawer (novel), 12 episodes each (10 / 1 / 1).
fn dataset() -> &'static Path {
    static DATA: OnceLock<PathBuf> = OnceLock::new();
    DATA.get_or_init(|| {
        let out = scratch().join("ds");
        let tasks = ["open_drawer", "close_drawer"]
            .iter()
            .map(|t| nrvlm_sim::tasks::by_name(t).unwrap())
            .collect();
        let cfg = DatasetConfig {
            out: out.clone(),
            tasks,
            episodes_per_task: 12,
            seed: 0,
            refs_per_step: 3,
            record: RecordMode::Keyframes,
            splits: nrvlm_sim::dataset::SPLITS.to_vec(),
            shard: None,
            command: "policy e2e test".into(),
        };
        nrvlm_sim::dataset::build(&cfg, &|| {}).unwrap();
        out
    })
}

fn encoder() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch().join("tiny-bert");
        assert_eq!(
            run(&["tiny-encoder", "--data", p(dataset()), "--out", p(&dir)]),
            0
        );
        dir
    })
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn run(args: &[&str]) -> i32 {
    let mut all = vec!["nrvlm-policy"];
    all.extend_from_slice(args);
    main_with_args(all)
}

/// The prompt run uses the default frozen text features (the cached path); the
/// run without the prompt module trains a soft prompt through the encoder.
fn small_config(prompt: bool) -> PolicyConfig {
    let mut cfg = PolicyConfig {
        prompt_module: prompt,
        soft_prompt: if prompt { 0 } else { 4 },
        ..PolicyConfig::default()
    };
    cfg.pointnet.points = 256;
    let centroids = [64, 32, 8];
    for (l, c) in cfg.pointnet.levels.iter_mut().zip(centroids) {
        l.centroids = c;
    }
    cfg
}

fn train_opts(out: &Path, prompt: bool, steps: u64) -> TrainOptions {
    TrainOptions {
        data: dataset().to_path_buf(),
        out: out.to_path_buf(),
        config: small_config(prompt),
        schedule: Schedule {
            warmup: 4,
            stored_points: 512,
            val_every: 4,
            val_episodes_per_task: 1,
            ..Schedule::default()
        },
        shards: 2,
        stop_after: None,
        device: candle_core::Device::Cpu,
        dtype: candle_core::DType::F32,
        steps,
        batch: 4,
        seed: 7,
        learning_rate: 1e-3,
        text_encoder: encoder().to_path_buf(),
        tasks: vec!["open_drawer".into()],
        checkpoint_every: 4,
        log_every: 2,
    }
}

/// A trained run with the prompt module (shared by the tests).
fn trained() -> &'static Path {
    static RUN: OnceLock<PathBuf> = OnceLock::new();
    RUN.get_or_init(|| {
        let out = scratch().join("run");
        let report = train(&train_opts(&out, true, 24), &|_, _, _| {}).unwrap();
        assert_eq!(report.episodes, 10);
        assert!(report.samples >= 30, "{}", report.samples);
        out
    })
}

fn eval_opts(run: &Path) -> EvalOptions {
    EvalOptions {
        method: Method::Policy,
        run: Some(run.to_path_buf()),
        data: dataset().to_path_buf(),
        split: "test".into(),
        tasks: vec![],
        episodes_per_task: nrvlm_policy::data::PerTask::at_most(25),
        max_steps: 3,
        instructions: None,
        allow_missing: false,
        seed: 0,
        text_encoder: Some(encoder().to_path_buf()),
        no_rollouts: false,
        label: None,
        retry_ignoring_collisions: false,
        generic_goal: false,
        videos: None,
        device: candle_core::Device::Cpu,
        dtype: candle_core::DType::F32,
    }
}

#[test]
fn training_writes_a_run_whose_losses_fall() {
    let run = trained();
    for f in [
        "config.json",
        "lexicon.json",
        "model.safetensors",
        "train.json",
        "train-log.jsonl",
    ] {
        assert!(run.join(f).is_file(), "{f}");
    }
    let log = std::fs::read_to_string(run.join("train-log.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = log.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 12);
    // Each batch is a fresh i.i.d. draw, so single lines are noisy: compare thirds.
    let mean = |ls: &[serde_json::Value]| {
        ls.iter().map(|l| l["loss"].as_f64().unwrap()).sum::<f64>() / ls.len() as f64
    };
    let (first, last) = (mean(&lines[..4]), mean(&lines[8..]));
    assert!(last < first, "loss {first} -> {last}");
    // Validation every 4 steps, on the val split's one episode (too few samples for its
    // loss to fall reliably in 24 steps; its figures are in range).
    let val: Vec<&serde_json::Value> = lines.iter().filter_map(|l| l.get("val")).collect();
    assert_eq!(val.len(), 6);
    for v in &val {
        assert!(v["samples"].as_u64().unwrap() > 0);
        assert!(v["loss"].as_f64().unwrap().is_finite());
        let acc = v["selection_accuracy"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&acc));
        let deg = v["rotation_error_deg"].as_f64().unwrap();
        assert!((0.0..=180.0).contains(&deg), "{deg}");
        let m = v["position_error_m"].as_f64().unwrap();
        assert!(m > 0.0 && m < 3.0, "{m}");
    }
    // The schedule warmed up, then decayed.
    let lr: Vec<f64> = lines
        .iter()
        .map(|l| l["learning_rate"].as_f64().unwrap())
        .collect();
    assert!(lr[0] < lr[1] && lr[11] < lr[1], "{lr:?}");
    // The lexicon knows the demos' verbs.
    let lexicon: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("lexicon.json")).unwrap()).unwrap();
    let verbs: Vec<&str> = lexicon["verbs"]["labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert!(verbs.contains(&"grasp") && verbs.contains(&"pull"), "{verbs:?}");
}

#[test]
fn eval_with_references_reports_every_task_and_episode() {
    let (report, episodes) = evaluate(&eval_opts(trained()), &|_, _| {}).unwrap();
    assert_eq!(report.tasks.len(), 2);
    assert_eq!(episodes.len(), 2);
    for e in &episodes {
        assert!(!e.actions.is_empty() && e.actions.len() <= 3);
        assert!(e.success || e.failure.is_some());
        assert!(e.selection_steps > 0);
        assert!(e
            .actions
            .iter()
            .all(|a| a.selected_step.is_some_and(|s| s < e.selection_steps)));
    }
    let novel = report.tasks.iter().find(|t| t.task == "close_drawer").unwrap();
    assert_eq!(novel.split, "novel");
    assert!(novel.instruction_following.is_some());
    assert!(report.average.success_rate.is_some());
    // The same evaluation again gives the same actions.
    let (_, again) = evaluate(&eval_opts(trained()), &|_, _| {}).unwrap();
    assert_eq!(
        serde_json::to_string(&episodes).unwrap(),
        serde_json::to_string(&again).unwrap()
    );
}

#[test]
fn a_generated_instruction_file_replaces_the_references() {
    let dir = scratch().join("generated");
    std::fs::create_dir_all(&dir).unwrap();
    // A generator's output file: one record per step of every test episode (what
    // `nrvlm-gen caption` writes; the policy crate does not depend on the generators).
    let out = dir.join("template.jsonl");
    let mut records = Vec::new();
    for ep in nrvlm_sim::dataset::reader::list_split(dataset(), "test", &[]).unwrap() {
        for (i, step) in ep.meta.steps.iter().enumerate() {
            records.push(nrvlm_core::InstructionRecord {
                episode: ep.id.clone(),
                step: i as u32,
                text: format!("{} the {}", step.verb, step.part),
                source: "template".into(),
                annotator: None,
            });
        }
    }
    nrvlm_core::records::write_records(&out, &records).unwrap();
    let mut opts = eval_opts(trained());
    opts.instructions = Some(out.clone());
    opts.no_rollouts = true;
    let (report, _) = evaluate(&opts, &|_, _| {}).unwrap();
    assert!(
        report.instructions.contains("template"),
        "{}",
        report.instructions
    );
    assert!(!report.rollouts && report.average.success_rate.is_none());
    assert!(report.average.instruction_following.is_some());

    // A file that lacks a step is an error naming it, unless --allow-missing.
    let text = std::fs::read_to_string(&out).unwrap();
    let cut: String = text.lines().skip(1).map(|l| format!("{l}\n")).collect();
    let partial = dir.join("partial.jsonl");
    std::fs::write(&partial, cut).unwrap();
    opts.instructions = Some(partial.clone());
    let err = evaluate(&opts, &|_, _| {}).err().unwrap().to_string();
    assert!(err.contains("partial.jsonl") && err.contains("step 0"), "{err}");
    opts.allow_missing = true;
    assert!(evaluate(&opts, &|_, _| {}).is_ok());
}

#[test]
fn selection_reads_the_instructions_content() {
    // Selection scores each instruction by its text and its position in the list: the
    // same list reversed changes the scores (the content enters them).
    use nrvlm_policy::data::{episodes, InstructionSource};
    use nrvlm_policy::models::naturalvlm::run::encode_episode;
    use nrvlm_policy::models::naturalvlm::BatchInput;
    let policy =
        nrvlm_policy::models::naturalvlm::Policy::load(trained(), Some(encoder()), &candle_core::Device::Cpu)
            .unwrap();
    let eps = episodes(dataset(), "test", &["open_drawer".to_string()]).unwrap();
    let ep = &eps[0];
    let refs = InstructionSource::references(std::slice::from_ref(ep)).unwrap();
    let ins = refs.for_episode(ep, 0, false, "refs").unwrap();
    let mut reversed = ins.clone();
    reversed.reverse();
    let samples = nrvlm_policy::data::load_samples(std::slice::from_ref(ep), 256, 0.005, 0, &|| {}).unwrap();
    let obs: Vec<_> = samples.iter().map(|s| &s.observation).collect();
    let weights = |list: &[String]| -> Vec<Vec<f32>> {
        let t = encode_episode(&policy, &ep.meta.description, list).unwrap();
        let n = obs.len();
        let fwd = policy
            .forward(&BatchInput {
                observations: &obs,
                texts: &t.table.texts,
                goal: &vec![t.goal; n],
                instructions: &vec![t.instructions.clone(); n],
                progress: &(0..n).collect::<Vec<_>>(),
                encoded: Some(&t.encoded),
                teacher: None,
            })
            .unwrap();
        fwd.selection.logits.to_vec2::<f32>().unwrap()
    };
    let (a, b) = (weights(&ins), weights(&reversed));
    let diff = a
        .iter()
        .flatten()
        .zip(b.iter().flatten())
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    // The tiny random BERT's sentence features are close to one another, so the change
    // is small; were the content left out of the scores it would be exactly zero.
    assert!(diff > 1e-6, "{diff}");
}

#[test]
fn the_expert_replay_solves_every_episode() {
    let mut opts = eval_opts(trained());
    opts.method = Method::Expert;
    opts.run = None;
    opts.max_steps = 25;
    let (report, episodes) = evaluate(&opts, &|_, _| {}).unwrap();
    assert_eq!(report.average.success_rate, Some(1.0), "{episodes:?}");
}

#[test]
fn training_is_deterministic_and_resume_matches_an_uninterrupted_run() {
    for prompt in [false, true] {
        resume_matches(prompt);
    }
}

/// A run of 8 steps, and one stopped after its checkpoint at step 4 then resumed: the
/// schedule spans the run's steps, so the stopped one is the first half of the same run
/// (`--steps` is part of the options).
fn resume_matches(prompt: bool) {
    let a = scratch().join(format!("det-a-{prompt}"));
    let b = scratch().join(format!("det-b-{prompt}"));
    assert_eq!(
        train(&train_opts(&a, prompt, 8), &|_, _, _| {})
            .unwrap()
            .resumed_from,
        0
    );
    let mut first_half = train_opts(&b, prompt, 8);
    first_half.stop_after = Some(4);
    train(&first_half, &|_, _, _| {}).unwrap();
    assert!(
        !b.join("train.json").is_file(),
        "an interrupted run writes no report"
    );
    let report = train(&train_opts(&b, prompt, 8), &|_, _, _| {}).unwrap();
    assert_eq!(
        report.resumed_from, 4,
        "the report says its timings cover steps 4..8"
    );
    let bytes = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    assert_eq!(bytes(&a, "model.safetensors"), bytes(&b, "model.safetensors"));
    // The logs agree but for the timings.
    let log = |d: &Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(d.join("train-log.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                v.as_object_mut().unwrap().remove("samples_per_s");
                v
            })
            .collect()
    };
    assert_eq!(log(&a), log(&b));
    assert_eq!(log(&a).len(), 4);
    // Other options on the same folder are refused.
    let mut other = train_opts(&b, prompt, 10);
    other.seed = 8;
    let err = train(&other, &|_, _, _| {}).err().unwrap().to_string();
    assert!(err.contains("other options"), "{err}");
}

#[test]
fn table_and_controls_through_the_command_line() {
    let dir = scratch().join("cli");
    std::fs::create_dir_all(&dir).unwrap();
    let report = dir.join("eval.json");
    let code = run(&[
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
        p(&report),
        "--label",
        "ours",
    ]);
    assert_eq!(code, 0);
    assert!(dir.join("eval.episodes.jsonl").is_file());
    let parsed: EvalReport = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(parsed.label, "ours");
    // The report says what wrote it: the command as given, quoted for a shell.
    let provenance = parsed.provenance.expect("eval reports carry their provenance");
    assert_eq!(provenance.tool, "nrvlm-policy");
    assert_eq!(provenance.version, env!("CARGO_PKG_VERSION"));
    assert!(
        provenance
            .command
            .starts_with(&format!("nrvlm-policy eval --run {}", p(trained())))
            && provenance.command.ends_with("--label ours"),
        "{}",
        provenance.command
    );
    assert_eq!(
        run(&[
            "table",
            p(&report),
            p(&report),
            "--format",
            "markdown",
            "--failures"
        ]),
        0
    );
    for mode in ["shuffle", "wrong-task"] {
        let out = dir.join(format!("{mode}.jsonl"));
        assert_eq!(
            run(&[
                "perturb",
                "--data",
                p(dataset()),
                "--mode",
                mode,
                "--out",
                p(&out)
            ]),
            0
        );
        let mut opts = eval_opts(trained());
        opts.instructions = Some(out);
        opts.no_rollouts = true;
        evaluate(&opts, &|_, _| {}).unwrap();
    }
    // A degradation at level 0 gives back the references' texts; at a level it reads.
    let degraded = |mode: &str, level: &str| {
        let out = dir.join(format!("{mode}-{level}.jsonl"));
        let code = run(&[
            "perturb",
            "--data",
            p(dataset()),
            "--mode",
            mode,
            "--level",
            level,
            "--out",
            p(&out),
        ]);
        (code, out)
    };
    let texts = |path: &std::path::Path| -> Vec<String> {
        let mut t: Vec<String> = nrvlm_core::records::read_records(path)
            .unwrap()
            .into_iter()
            .map(|(_, r)| r.text)
            .collect();
        t.sort();
        t
    };
    let (code, zero) = degraded("word-dropout", "0");
    assert_eq!(code, 0);
    let refs: Vec<_> = nrvlm_policy::data::episodes(dataset(), "test", &[]).unwrap();
    let source = nrvlm_policy::data::InstructionSource::references(&refs).unwrap();
    let mut want: Vec<String> = source.texts.values().flatten().cloned().collect();
    want.sort();
    assert_eq!(texts(&zero), want);
    let (code, half) = degraded("word-dropout", "0.5");
    assert_eq!(code, 0);
    assert_ne!(texts(&half), want);
    let mut opts = eval_opts(trained());
    opts.instructions = Some(half);
    opts.no_rollouts = true;
    evaluate(&opts, &|_, _| {}).unwrap();
    // Bad levels and flags: exit 2, nothing written.
    for (mode, level) in [("noun-swap", "1.5"), ("shuffle", "0.5")] {
        let (code, out) = degraded(mode, level);
        assert_eq!(code, 2, "{mode} {level}");
        assert!(!out.exists());
    }
}
