//! `nrvlm-sim export` and `import`: each export loaded back by its toolkit's reader
//! (`scripts/check_export.py`: LeRobot's `LeRobotDataset` when lerobot is installed, RLBench's
//! `get_stored_demos` steps with the standard library or numpy) and compared with the source
//! episodes (frames, actions, instructions, depth, masks); our own parquet reader on the
//! LeRobot files; the import of spans, steps and LeRobot subtasks; bad input and atomicity.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use nrvlm_core::records::{read_records, InstructionRecord};
use nrvlm_sim::dataset::reader::{list_split, RecordedEpisode};
use nrvlm_sim::dataset::{build, DatasetConfig, EPISODE_REFERENCES};
use nrvlm_sim::episode::{read_depth_png, read_episode, read_mask_png};
use nrvlm_sim::export::parquet::{floats, long, read_rows, string};
use nrvlm_sim::export::{self, import, ExportFormat, ExportOptions};
use nrvlm_sim::record::RecordMode;
use nrvlm_sim::tasks;
use serde_json::Value;

/// A dataset of 3 push_button episodes with every frame imaged, built once.
fn dataset() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let cfg = DatasetConfig {
            out: dir.path().to_path_buf(),
            tasks: vec![tasks::by_name("push_button").unwrap()],
            episodes_per_task: 3,
            seed: 5,
            refs_per_step: 3,
            record: RecordMode::All,
            splits: nrvlm_sim::dataset::SPLITS.to_vec(),
            shard: None,
            command: "test".into(),
        };
        build(&cfg, &|| {}).unwrap();
        dir
    })
    .path()
}

fn all_episodes() -> Vec<RecordedEpisode> {
    ["train", "val", "test"]
        .iter()
        .flat_map(|s| list_split(dataset(), s, &[]).unwrap())
        .collect()
}

fn options(format: ExportFormat, out: &Path) -> ExportOptions {
    ExportOptions {
        data: dataset().to_path_buf(),
        out: out.to_path_buf(),
        format,
        splits: vec!["train".into(), "val".into(), "test".into()],
        tasks: vec![],
        instructions: None,
        annotator: None,
        images: true,
    }
}

/// Each step's first reference (what the export takes by default).
fn first_refs(ep: &RecordedEpisode) -> Vec<String> {
    let mut by_step: BTreeMap<u32, String> = BTreeMap::new();
    for (_, r) in read_records(&ep.dir.join(EPISODE_REFERENCES)).unwrap() {
        by_step.entry(r.step).or_insert(r.text);
    }
    by_step.into_values().collect()
}

/// Runs the checker; `None` (after saying why) when its Python or library is missing.
fn check_with_python(python: &str, kind: &str, dir: &Path) -> Option<Value> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/check_export.py");
    let out = match Command::new(python).arg(&script).arg(kind).arg(dir).output() {
        Ok(o) => o,
        Err(e) => {
            eprintln!("skipped the {kind} reader check: cannot run {python}: {e}");
            return None;
        }
    };
    if out.status.code() == Some(3) {
        eprintln!(
            "skipped the {kind} reader check: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
        return None;
    }
    assert!(
        out.status.success(),
        "{kind} reader failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).unwrap())
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn rlbench_export_loads_as_rlbench_reads_it() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("rlbench");
    let calls = std::sync::Mutex::new(Vec::new());
    let summary = export::export(&options(ExportFormat::Rlbench, &out), &|d, t| {
        calls.lock().unwrap().push((d, t))
    })
    .unwrap();
    let episodes = all_episodes();
    assert_eq!(summary.episodes, episodes.len());
    // Progress: the total once loaded, then every episode once (in any order across threads).
    let mut calls = calls.into_inner().unwrap();
    let n = episodes.len() as u64;
    assert_eq!(calls[0], (0, n));
    calls.sort();
    assert_eq!(calls, (0..=n).map(|d| (d, n)).collect::<Vec<_>>());
    let Some(read) = check_with_python("python3", "rlbench", &out) else {
        return;
    };
    let by_id: BTreeMap<&str, &RecordedEpisode> = episodes.iter().map(|e| (e.id.as_str(), e)).collect();
    let read_eps = read["episodes"].as_array().unwrap();
    assert_eq!(read_eps.len(), episodes.len());
    for r in read_eps {
        let ep = by_id[r["episode"].as_str().unwrap()];
        let (meta, low_dim) = read_episode(&ep.dir).unwrap();
        assert_eq!(r["frames"].as_u64().unwrap() as usize, meta.frames);
        assert_eq!(f64s(&r["joint_positions0"]), low_dim[0].joint_positions.to_vec());
        let pose: Vec<f64> = low_dim[0]
            .gripper_pose
            .position
            .iter()
            .chain(&low_dim[0].gripper_pose.quaternion)
            .copied()
            .collect();
        assert_eq!(f64s(&r["gripper_pose0"]), pose);
        let opened: Vec<f64> = low_dim
            .iter()
            .map(|l| if l.gripper_open { 1.0 } else { 0.0 })
            .collect();
        assert_eq!(f64s(&r["gripper_open"]), opened);
        let descriptions: Vec<&str> = r["descriptions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|d| d.as_str().unwrap())
            .collect();
        assert_eq!(descriptions, meta.descriptions);
        assert_eq!(r["variation_number"].as_u64().unwrap() as usize, meta.variation);
        // The centre pixel of frame 0's front depth and mask.
        let depth = read_depth_png(&ep.dir.join("front_depth/0000.png")).unwrap();
        let d = depth.data[64 * depth.width as usize + 64];
        let want = if d > 0.0 {
            f64::from(d)
        } else {
            export::rlbench::FAR
        };
        let got = r["front_depth_m_center"].as_f64().unwrap();
        assert!((got - want).abs() < 1e-5, "depth {got} vs {want}");
        let mask = read_mask_png(&ep.dir.join("front_mask/0000.png")).unwrap();
        assert_eq!(
            r["front_mask_center"].as_u64().unwrap(),
            u64::from(mask.data[64 * mask.width as usize + 64])
        );
    }
    // The step instructions beside the demo.
    let first = &read_eps[0];
    let doc: Value = serde_json::from_slice(
        &std::fs::read(
            out.join(first["path"].as_str().unwrap())
                .join("step_instructions.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let texts: Vec<String> = doc["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["text"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(texts, first_refs(by_id[first["episode"].as_str().unwrap()]));
}

#[test]
fn lerobot_export_reads_back_frame_by_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("lerobot");
    let summary = export::export(&options(ExportFormat::Lerobot, &out), &|_, _| {}).unwrap();
    let episodes = all_episodes();
    let total: usize = episodes.iter().map(|e| e.meta.frames).sum();
    assert_eq!(summary.frames, total);

    let info: Value = serde_json::from_slice(&std::fs::read(out.join("meta/info.json")).unwrap()).unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["fps"], 20);
    assert_eq!(info["total_frames"].as_u64().unwrap() as usize, total);
    assert_eq!(info["splits"]["train"], "0:1");
    assert_eq!(
        info["features"]["observation.images.front"]["shape"],
        serde_json::json!([128, 128, 3])
    );

    // Our reader: every frame, in order, with its state, action and subtask.
    let frames = read_rows(&out.join("data/chunk-000/file-000.parquet")).unwrap();
    assert_eq!(frames.len(), total);
    let subtasks: BTreeMap<i64, String> = read_rows(&out.join("meta/subtasks.parquet"))
        .unwrap()
        .iter()
        .map(|r| {
            (
                long(r, "subtask_index").unwrap(),
                string(r, "__index_level_0__").unwrap(),
            )
        })
        .collect();
    let mut row = 0;
    for (ei, ep) in episodes.iter().enumerate() {
        let (meta, low_dim) = read_episode(&ep.dir).unwrap();
        let refs = first_refs(ep);
        for f in 0..meta.frames {
            let r = &frames[row];
            assert_eq!(long(r, "episode_index"), Some(ei as i64));
            assert_eq!(long(r, "frame_index"), Some(f as i64));
            let state = floats(r, "observation.state").unwrap();
            assert_eq!(state[0], f64::from(low_dim[f].joint_positions[0] as f32));
            let next = (f + 1).min(meta.frames - 1);
            let action = floats(r, "action").unwrap();
            assert_eq!(action[3], f64::from(low_dim[next].joint_positions[3] as f32));
            assert_eq!(action[7], if low_dim[next].gripper_open { 1.0 } else { 0.0 });
            let step = meta.steps.iter().rposition(|s| s.start_frame <= f).unwrap();
            assert_eq!(long(r, "step_index"), Some(step as i64));
            assert_eq!(subtasks[&long(r, "subtask_index").unwrap()], refs[step]);
            row += 1;
        }
    }

    // LeRobot's own reader, where it is installed (NRVLM_LEROBOT_PYTHON names its Python).
    let python = std::env::var("NRVLM_LEROBOT_PYTHON").unwrap_or_else(|_| "python3".into());
    let Some(read) = check_with_python(&python, "lerobot", &out) else {
        return;
    };
    assert_eq!(read["frames"].as_u64().unwrap() as usize, total);
    assert_eq!(read["fps"], 20);
    for (ep, r) in episodes.iter().zip(read["episodes"].as_array().unwrap()) {
        let (meta, low_dim) = read_episode(&ep.dir).unwrap();
        assert_eq!(r["id"], ep.id.as_str());
        assert_eq!(r["length"].as_u64().unwrap() as usize, meta.frames);
        assert_eq!(r["task"], meta.description.as_str());
        assert_eq!(
            f64s(&r["state0"])[1],
            f64::from(low_dim[0].joint_positions[1] as f32)
        );
        assert_eq!(
            f64s(&r["action0"])[1],
            f64::from(low_dim[1].joint_positions[1] as f32)
        );
        assert_eq!(r["image_shape"], serde_json::json!([3, 128, 128]));
        let mut runs = first_refs(ep);
        runs.dedup();
        let got: Vec<String> = r["subtask_runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s.as_str().unwrap().to_string())
            .collect();
        assert_eq!(got, runs);
    }
}

fn by_id() -> BTreeMap<String, RecordedEpisode> {
    import::dataset_episodes(dataset()).unwrap()
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn import_maps_steps_and_spans_and_round_trips_a_lerobot_export() {
    let tmp = tempfile::tempdir().unwrap();
    let eps = by_id();
    let ep = eps.values().next().unwrap();
    let steps = &ep.meta.steps;
    let n = steps.len();
    // Annotator "a" labels by step number; "b" by frame spans that cover two steps each and
    // spill a frame into the next; "c" by time spans.
    let mut csv = String::from("episode,annotator,step,start_frame,end_frame,start_time,end_time,text\n");
    for (k, _) in steps.iter().enumerate() {
        csv.push_str(&format!("{},a,{k},,,,,\"step {k}, by number\"\n", ep.id));
    }
    for k in (0..n).step_by(2) {
        let start = steps[k].start_frame;
        let end = steps.get(k + 2).map_or(ep.meta.frames, |s| s.start_frame + 1);
        csv.push_str(&format!("{},b,,{start},{end},,,span {k}\n", ep.id));
    }
    let dt = ep.meta.control_dt;
    for (k, s) in steps.iter().enumerate() {
        let end = steps.get(k + 1).map_or(ep.meta.frames, |s| s.start_frame);
        csv.push_str(&format!(
            "{},c,,,,{},{},time {k}\n",
            ep.id,
            s.start_frame as f64 * dt,
            end as f64 * dt
        ));
    }
    let file = write(tmp.path(), "ann.csv", &csv);
    let anns = import::read_annotations(&file).unwrap();
    let records = import::to_records(&anns, &eps, "human", "import").unwrap();
    let of = |who: &str| -> Vec<String> {
        records
            .iter()
            .filter(|r| r.annotator.as_deref() == Some(who))
            .map(|r| r.text.clone())
            .collect()
    };
    assert_eq!(
        of("a"),
        (0..n).map(|k| format!("step {k}, by number")).collect::<Vec<_>>()
    );
    assert_eq!(
        of("b"),
        (0..n).map(|k| format!("span {}", k - k % 2)).collect::<Vec<_>>()
    );
    assert_eq!(of("c"), (0..n).map(|k| format!("time {k}")).collect::<Vec<_>>());

    // The same through the CLI, to a file, as JSONL input too.
    let jsonl = write(
        tmp.path(),
        "ann.jsonl",
        &(0..n)
            .map(|k| format!("{{\"episode\":\"{}\",\"step\":{k},\"text\":\"t{k}\"}}\n", ep.id))
            .collect::<String>(),
    );
    let out = tmp.path().join("imported.jsonl");
    let run = Command::new(env!("CARGO_BIN_EXE_nrvlm-sim"))
        .args([
            "import",
            jsonl.to_str().unwrap(),
            "--data",
            dataset().to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let got: Vec<InstructionRecord> = read_records(&out).unwrap().into_iter().map(|(_, r)| r).collect();
    assert_eq!(got.len(), n);
    assert!(got
        .iter()
        .all(|r| r.source == "human" && r.annotator.as_deref() == Some("import")));

    // Export to LeRobot (no images), import its subtasks back: the instructions it wrote.
    let lr = tmp.path().join("lr");
    let mut opts = options(ExportFormat::Lerobot, &lr);
    opts.images = false;
    export::export(&opts, &|_, _| {}).unwrap();
    let back = import::to_records(&import::read_annotations(&lr).unwrap(), &eps, "human", "lerobot").unwrap();
    let mut want: Vec<(String, u32, String)> = Vec::new();
    for e in all_episodes() {
        for (k, t) in first_refs(&e).into_iter().enumerate() {
            want.push((e.id.clone(), k as u32, t));
        }
    }
    want.sort();
    let mut have: Vec<(String, u32, String)> =
        back.into_iter().map(|r| (r.episode, r.step, r.text)).collect();
    have.sort();
    // Equal consecutive instructions merge into one run, which maps back onto each step.
    assert_eq!(have, want);
}

#[test]
fn bad_input_is_one_line_naming_what_is_wrong_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let eps = by_id();
    let id = eps.keys().next().unwrap().clone();
    let bad = |name: &str, text: &str| -> String {
        let f = write(tmp.path(), name, text);
        match import::read_annotations(&f).and_then(|a| import::to_records(&a, &eps, "human", "x")) {
            Ok(_) => panic!("{name} was accepted"),
            Err(e) => e.to_string(),
        }
    };
    let e = bad(
        "unknown.csv",
        "episode,step,text\nnope/variation0/test/episode0000,0,x\n",
    );
    assert!(
        e.contains("unknown.csv:2") && e.contains("unknown episode 'nope"),
        "{e}"
    );
    let e = bad("range.csv", &format!("episode,step,text\n{id},99,x\n"));
    assert!(
        e.contains("range.csv:2") && e.contains("step 99 out of range"),
        "{e}"
    );
    let e = bad("number.csv", &format!("episode,step,text\n{id},two,x\n"));
    assert!(e.contains("number.csv:2") && e.contains("field 'step'"), "{e}");
    let e = bad(
        "both.jsonl",
        &format!("{{\"episode\":\"{id}\",\"step\":0,\"start_frame\":0,\"end_frame\":3,\"text\":\"x\"}}\n"),
    );
    assert!(e.contains("both.jsonl:1") && e.contains("exactly one of"), "{e}");
    let e = bad(
        "gap.csv",
        &format!("episode,start_frame,end_frame,text\n{id},0,1,x\n"),
    );
    assert!(e.contains("no annotation by x covers step 1"), "{e}");
    assert!(!e.contains('\n'));

    // An export whose instructions miss a step, and one onto an existing folder.
    let partial = write(
        tmp.path(),
        "partial.jsonl",
        &format!("{{\"episode\":\"{id}\",\"step\":0,\"text\":\"x\",\"source\":\"s\"}}\n"),
    );
    let out = tmp.path().join("never");
    let mut opts = options(ExportFormat::Lerobot, &out);
    opts.instructions = Some(partial);
    let e = export::export(&opts, &|_, _| {}).unwrap_err().to_string();
    assert!(
        e.contains("partial.jsonl") && e.contains("no instruction for"),
        "{e}"
    );
    assert!(!out.exists());
    let e = export::export(&options(ExportFormat::Rlbench, tmp.path()), &|_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("already exists"), "{e}");
    // Nothing half-written was left beside the outputs.
    let leftovers: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".partial-"))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn a_keyframes_only_dataset_exports_without_images_or_says_how_to_record_them() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("ds");
    let cfg = DatasetConfig {
        out: data.clone(),
        tasks: vec![tasks::by_name("push_button").unwrap()],
        episodes_per_task: 3,
        seed: 5,
        refs_per_step: 3,
        record: RecordMode::Keyframes,
        splits: nrvlm_sim::dataset::SPLITS.to_vec(),
        shard: None,
        command: "test".into(),
    };
    build(&cfg, &|| {}).unwrap();
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_nrvlm-sim"))
            .args(["export", "--data", data.to_str().unwrap()])
            .args(args)
            .output()
            .unwrap()
    };
    let out = tmp.path().join("rl");
    let r = run(&["--format", "rlbench", "--out", out.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("--record all") && err.contains("camera"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!out.exists());
    let lr = tmp.path().join("lr");
    let r = run(&[
        "--format",
        "lerobot",
        "--no-images",
        "--out",
        lr.to_str().unwrap(),
        "--summary",
        "json",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let s: Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(s["episodes"], 3);
    assert_eq!(s["cameras"], serde_json::json!([]));
    let info: Value = serde_json::from_slice(&std::fs::read(lr.join("meta/info.json")).unwrap()).unwrap();
    assert!(info["features"].get("observation.images.front").is_none());
}
