//! The dataset command's contract: 10:1:1 splits with cycled variations, a manifest
//! and per-split synthetic references that match the episodes, bytes that do not
//! depend on threads or shards, resuming a killed run, and `stats`.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use common::all_files;
use nrvlm_core::records::read_records;
use nrvlm_sim::dataset::{build, stats, DatasetConfig, EPISODE_REFERENCES};
use nrvlm_sim::episode::read_episode;
use nrvlm_sim::record::RecordMode;
use nrvlm_sim::tasks;

fn config(out: &Path, shard: Option<(usize, usize)>) -> DatasetConfig {
    DatasetConfig {
        out: out.to_path_buf(),
        tasks: vec![
            tasks::by_name("push_button").unwrap(),
            tasks::by_name("close_drawer").unwrap(),
        ],
        episodes_per_task: 3,
        seed: 11,
        refs_per_step: 3,
        record: RecordMode::None,
        splits: nrvlm_sim::dataset::SPLITS.to_vec(),
        shard,
        command: "test".into(),
    }
}

/// Checks `dataset.json` against the schema in ARCHITECTURE.md.
fn validate_manifest(m: &serde_json::Value, tasks: usize) {
    for key in ["format", "version", "command"] {
        assert!(m[key].is_string(), "manifest {key}");
    }
    for key in [
        "seed",
        "episodes_per_task",
        "episodes",
        "variations",
        "train_task_variations",
        "refs_per_step",
        "expert_failures_resampled",
    ] {
        assert!(m[key].is_u64(), "manifest {key}");
    }
    assert_eq!(m["synthetic_references"], true);
    for split in ["train", "val", "test"] {
        assert!(m["splits"][split].is_u64() && m["references"][split].is_string());
    }
    assert_eq!(m["evaluation"]["split"], "test");
    let list = m["tasks"].as_array().unwrap();
    assert_eq!(list.len(), tasks);
    for t in list {
        assert!(t["name"].is_string() && ["train", "novel"].contains(&t["split"].as_str().unwrap()));
        assert_eq!(t["never_for_training"].as_bool().unwrap(), t["split"] == "novel");
        let v = t["variations"].as_u64().unwrap() as usize;
        let d = t["descriptions"].as_array().unwrap();
        assert_eq!(d.len(), v);
        assert!(d.iter().all(|x| x.as_array().unwrap().len() >= 3));
    }
}

#[test]
fn a_small_dataset_of_all_fifteen_tasks_validates() {
    let dir = tempfile::TempDir::new().unwrap();
    let cfg = DatasetConfig {
        tasks: tasks::ALL.to_vec(),
        ..config(dir.path(), None)
    };
    let report = build(&cfg, &|| {}).unwrap();
    assert_eq!((report.planned, report.made), (45, 45));
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("dataset.json")).unwrap()).unwrap();
    validate_manifest(&manifest, 15);
    assert_eq!(manifest["variations"], 82);
    assert_eq!(manifest["train_task_variations"], 46);
    let mut episodes = BTreeSet::new();
    for split in ["train", "val", "test"] {
        for (_, r) in read_records(&dir.path().join(format!("references/{split}.jsonl"))).unwrap() {
            assert_eq!(r.source, "reference");
            assert!(r.annotator.as_deref().unwrap().starts_with("synth-"));
            episodes.insert(r.episode);
        }
    }
    assert_eq!(episodes.len(), 45);
    for e in &episodes {
        let (meta, low_dim) = read_episode(&dir.path().join(e)).unwrap();
        assert!(meta.success, "{e}: {:?}", meta.failure);
        assert_eq!(low_dim.len(), meta.frames);
        assert_eq!(meta.steps.len(), meta.keyframes.len());
        assert_eq!(
            nrvlm_sim::episode::episode_path(&meta.task, meta.variation, &meta.split, meta.index),
            *e
        );
    }
}

#[test]
fn a_small_dataset_has_its_manifest_references_and_episodes() {
    let dir = tempfile::TempDir::new().unwrap();
    let report = build(&config(dir.path(), None), &|| {}).unwrap();
    assert_eq!((report.planned, report.made, report.skipped), (6, 6, 0));
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("dataset.json")).unwrap()).unwrap();
    validate_manifest(&manifest, 2);
    assert_eq!(
        manifest["splits"],
        serde_json::json!({"train": 1, "val": 1, "test": 1})
    );
    assert_eq!(manifest["tasks"][1]["name"], "close_drawer");
    assert_eq!(
        manifest["tasks"][1]["descriptions"][2].as_array().unwrap().len(),
        3
    );
    for split in ["train", "val", "test"] {
        let records = read_records(&dir.path().join(format!("references/{split}.jsonl"))).unwrap();
        let mut by_step: BTreeMap<(String, u32), BTreeSet<String>> = BTreeMap::new();
        for (_, r) in &records {
            assert_eq!(r.source, "reference");
            assert!(r.annotator.as_deref().unwrap().starts_with("synth-"));
            assert!(r.episode.contains(&format!("/{split}/")));
            assert!(!r.text.trim().is_empty());
            by_step
                .entry((r.episode.clone(), r.step))
                .or_default()
                .insert(r.annotator.clone().unwrap());
        }
        // Every step of every episode of the split has three distinct annotators.
        let episodes: BTreeSet<&String> = by_step.keys().map(|k| &k.0).collect();
        assert_eq!(episodes.len(), 2);
        for e in episodes {
            let (meta, _) = read_episode(&dir.path().join(e)).unwrap();
            assert!(meta.success);
            for s in &meta.steps {
                assert_eq!(by_step[&(e.clone(), s.index)].len(), 3, "{e} step {}", s.index);
            }
        }
    }
    let s = stats(dir.path()).unwrap();
    assert_eq!(s.episodes["test"]["push_button"], 1);
    assert!(s.steps_per_episode.min >= 2.0 && s.words_per_instruction.mean > 3.0);
    assert!(s.annotators >= 3 && s.self_bleu > 0.0 && s.self_bleu < 100.0);
    // Every step is counted once under its verb and task, and the figures are the
    // recorded gripper path's: a press moves the gripper down onto the button, a push
    // into the open drawer moves it forward (+x) by more than the 6 cm that closes it.
    let steps: usize = all_files(dir.path())
        .keys()
        .filter_map(|k| k.strip_suffix("/episode.json"))
        .map(|ep| read_episode(&dir.path().join(ep)).unwrap().0.steps.len())
        .sum();
    let counted: usize = s.motions.values().flat_map(|t| t.values()).map(|m| m.steps).sum();
    assert!(steps > 0);
    assert_eq!(counted, steps);
    let press = s.motions["press"]["push_button"];
    assert!(press.mean[2] < 0.0 && press.mean_length > 0.0, "{press:?}");
    let push = s.motions["push"]["close_drawer"];
    assert!(
        push.mean[0] > 0.06 && push.max_length >= push.mean_length,
        "{push:?}"
    );
}

#[test]
fn one_split_alone_is_the_full_builds_split_and_grows_into_the_full_build() {
    let whole = tempfile::TempDir::new().unwrap();
    build(&config(whole.path(), None), &|| {}).unwrap();
    let expected = all_files(whole.path());

    let part = tempfile::TempDir::new().unwrap();
    let only_test = DatasetConfig {
        splits: vec!["test"],
        ..config(part.path(), None)
    };
    let r = build(&only_test, &|| {}).unwrap();
    assert_eq!((r.planned, r.made), (2, 2));
    let got = all_files(part.path());
    let episodes: Vec<&String> = got.keys().filter(|k| k.contains("/episode")).collect();
    assert!(!episodes.is_empty());
    for k in episodes {
        assert!(k.contains("/test/"), "{k} is not a test episode");
        assert_eq!(got.get(k), expected.get(k), "{k} differs from the full build's");
    }
    assert_eq!(got["references/test.jsonl"], expected["references/test.jsonl"]);
    assert!(got["references/train.jsonl"].is_empty());
    let m: serde_json::Value = serde_json::from_slice(&got["dataset.json"]).unwrap();
    validate_manifest(&m, 2);
    assert_eq!(
        (m["splits"]["train"].as_u64(), m["splits"]["test"].as_u64()),
        (Some(0), Some(1))
    );
    assert_eq!(m["episodes"], 2);
    assert_eq!(m["tasks"][0]["episodes"]["train"], 0);
    stats(part.path()).unwrap();
    let err = nrvlm_sim::dataset::reader::list_split(part.path(), "train", &[]).unwrap_err();
    assert!(err.to_string().contains("no train episodes"), "{err}");

    // Adding the other splits resumes into exactly the full build; dropping one is refused.
    let r = build(&config(part.path(), None), &|| {}).unwrap();
    assert_eq!((r.made, r.skipped), (4, 2));
    assert_eq!(all_files(part.path()), expected);
    let err = build(&only_test, &|| {}).unwrap_err().to_string();
    assert!(
        err.contains("was built with --splits train,val,test, this run has --splits test"),
        "{err}"
    );
    assert_eq!(all_files(part.path()), expected);

    assert!(nrvlm_sim::dataset::parse_splits(&["val".into(), "x".into()]).is_err());
    assert_eq!(
        nrvlm_sim::dataset::parse_splits(&["test".into(), "train".into(), "test".into()]).unwrap(),
        vec!["train", "test"]
    );
}

#[test]
fn shards_threads_and_resumes_give_the_same_bytes() {
    let whole = tempfile::TempDir::new().unwrap();
    build(&config(whole.path(), None), &|| {}).unwrap();
    let expected = all_files(whole.path());

    // Two shards on one thread each, then the assembling run.
    let sharded = tempfile::TempDir::new().unwrap();
    for k in 0..2 {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        let r = pool
            .install(|| build(&config(sharded.path(), Some((k, 2))), &|| {}))
            .unwrap();
        assert_eq!(r.in_shard, 3);
        assert!(!r.assembled);
    }
    assert!(!sharded.path().join("dataset.json").exists());
    let last = build(&config(sharded.path(), None), &|| {}).unwrap();
    assert_eq!((last.made, last.skipped), (0, 6));
    assert_eq!(all_files(sharded.path()), expected);

    // A "killed" run: one episode lost its references, another is gone.
    let plan = nrvlm_sim::dataset::plan(&config(whole.path(), None).tasks, 3);
    std::fs::remove_file(plan[0].dir(whole.path()).join(EPISODE_REFERENCES)).unwrap();
    std::fs::remove_dir_all(plan[4].dir(whole.path())).unwrap();
    let resumed = build(&config(whole.path(), None), &|| {}).unwrap();
    // The episode that only lost its references is not recorded again.
    assert_eq!((resumed.made, resumed.skipped), (1, 5));
    assert_eq!(all_files(whole.path()), expected);
}

#[test]
fn a_resume_verifies_images_removes_stale_temporaries_and_refuses_other_options() {
    let dir = tempfile::TempDir::new().unwrap();
    let cfg = DatasetConfig {
        tasks: vec![tasks::by_name("push_button").unwrap()],
        record: RecordMode::Keyframes,
        ..config(dir.path(), None)
    };
    build(&cfg, &|| {}).unwrap();
    let expected = all_files(dir.path());
    let plan = nrvlm_sim::dataset::plan(&cfg.tasks, 3);
    let image = |k: usize, kind: &str| {
        let d = plan[k].dir(dir.path()).join(format!("front_{kind}"));
        let mut files: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        files[0].clone()
    };
    // One image deleted, one replaced by garbage, one truncated.
    std::fs::remove_file(image(0, "rgb")).unwrap();
    std::fs::write(image(1, "depth"), b"garbage").unwrap();
    let t = image(2, "mask");
    let bytes = std::fs::read(&t).unwrap();
    std::fs::write(&t, &bytes[..bytes.len() - 5]).unwrap();
    // What a killed process of this machine left (no process has this pid).
    let tag = nrvlm_core::fs::temp_tag();
    let dead = format!(".episode0009.{}-4194000", tag.rsplit_once('-').unwrap().0);
    let split_dir = plan[0].dir(dir.path()).parent().unwrap().to_path_buf();
    std::fs::create_dir(split_dir.join(&dead)).unwrap();

    let err = stats(dir.path()).unwrap_err().to_string();
    assert!(err.contains("3 of 3 episodes are missing or damaged"), "{err}");
    let r = build(&cfg, &|| {}).unwrap();
    assert_eq!(
        (r.made, r.repaired, r.skipped, r.stale_temps_removed),
        (3, 3, 0, 1)
    );
    assert!(!split_dir.join(&dead).exists());
    assert_eq!(all_files(dir.path()), expected);
    stats(dir.path()).unwrap();

    // Options that change the bytes are refused, naming the option; nothing changes.
    for (other, flag) in [
        (
            DatasetConfig {
                seed: 12,
                ..cfg.clone()
            },
            "--seed",
        ),
        (
            DatasetConfig {
                episodes_per_task: 2,
                ..cfg.clone()
            },
            "--episodes-per-task",
        ),
        (
            DatasetConfig {
                refs_per_step: 4,
                ..cfg.clone()
            },
            "--refs-per-step",
        ),
        (config(dir.path(), None), "--tasks"),
    ] {
        let err = build(&other, &|| {}).unwrap_err().to_string();
        assert!(err.contains(&format!("was built with {flag}")), "{err}");
    }
    assert_eq!(all_files(dir.path()), expected);
}
