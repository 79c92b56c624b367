//! What the ablation tests stand on: a tiny dataset, a tiny random BERT, a briefly
//! trained policy, tiny generators, a hand-written instruction file and the CLI runner;
//! each built once per test binary (tests run in parallel).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use nrvlm_policy::models::naturalvlm::config::PolicyConfig;
use nrvlm_policy::models::naturalvlm::train::{train, Schedule, TrainOptions};
use nrvlm_sim::dataset::DatasetConfig;
use nrvlm_sim::record::RecordMode;
use serde_json::Value;

pub fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| tempfile::tempdir().unwrap().keep())
}

pub fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

pub fn nrvlm(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nrvlm"))
        .args(args)
        .output()
        .expect("nrvlm runs")
}

pub fn ok(args: &[&str]) -> String {
    let out = nrvlm(args);
    assert!(
        out.status.success(),
        "nrvlm {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// 12 episodes per task: 10 train (variations cycled), 1 val, 1 test.
pub fn dataset() -> &'static Path {
    static DATA: OnceLock<PathBuf> = OnceLock::new();
    DATA.get_or_init(|| {
        let out = scratch().join("ds");
        let cfg = DatasetConfig {
            out: out.clone(),
            tasks: ["open_drawer", "close_drawer"]
                .iter()
                .map(|t| nrvlm_sim::tasks::by_name(t).unwrap())
                .collect(),
            episodes_per_task: 12,
            seed: 0,
            refs_per_step: 3,
            record: RecordMode::Keyframes,
            splits: nrvlm_sim::dataset::SPLITS.to_vec(),
            shard: None,
            command: "ablate e2e test".into(),
        };
        nrvlm_sim::dataset::build(&cfg, &|| {}).unwrap();
        out
    })
}

pub fn encoder() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch().join("tiny-bert");
        ok(&["policy", "tiny-encoder", "--data", p(dataset()), "--out", p(&dir)]);
        dir
    })
}

/// A policy trained for a few steps on open_drawer (small PointNet++).
pub fn run() -> &'static Path {
    static RUN: OnceLock<PathBuf> = OnceLock::new();
    RUN.get_or_init(|| {
        let out = scratch().join("run");
        let mut config = PolicyConfig::default();
        config.pointnet.points = 256;
        for (l, c) in config.pointnet.levels.iter_mut().zip([64, 32, 8]) {
            l.centroids = c;
        }
        let opts = TrainOptions {
            data: dataset().to_path_buf(),
            out: out.clone(),
            config,
            schedule: Schedule {
                warmup: 2,
                stored_points: 512,
                val_every: 100,
                val_episodes_per_task: 1,
                ..Schedule::default()
            },
            shards: 1,
            stop_after: None,
            device: nrvlm_nn::Device::Cpu,
            dtype: nrvlm_nn::DType::F32,
            steps: 6,
            batch: 4,
            seed: 3,
            learning_rate: 1e-3,
            text_encoder: encoder().to_path_buf(),
            tasks: vec!["open_drawer".into()],
            checkpoint_every: 6,
            log_every: 3,
        };
        train(&opts, &|_, _, _| {}).unwrap();
        out
    })
}

pub fn tiny(arch: &str) -> PathBuf {
    let dir = scratch().join(format!("tiny-{arch}"));
    if !dir.join("config.json").exists() {
        ok(&[
            "gen",
            "tiny-model",
            "--arch",
            arch,
            "--mode",
            "video",
            "--out",
            p(&dir),
        ]);
    }
    dir
}

/// The arguments every ablation here shares: the train split (two episodes per task, so
/// two variations for the wrong-variation control), three actions per episode.
pub fn base(out: &Path) -> Vec<String> {
    [
        "ablate",
        "--data",
        p(dataset()),
        "--run",
        p(run()),
        "--out",
        p(out),
        "--split",
        "train",
        "--episodes-per-task",
        "2",
        "--max-steps",
        "3",
        "--confidence-n",
        "50",
        "--text-encoder",
        p(encoder()),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

pub fn ablate(out: &Path, sources: &[&str], extra: &[&str]) -> Output {
    let mut args = base(out);
    for s in sources {
        args.push("--source".into());
        args.push(s.to_string());
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    nrvlm(&refs)
}

pub fn report(out: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(out.join("ablation.json")).unwrap()).unwrap()
}

/// A hand-written instruction file for the chosen episodes: every step "do it".
/// Written once: tests run in parallel, and a second write would truncate
/// the file under a reader.
pub fn hand_file() -> PathBuf {
    static PATH: OnceLock<PathBuf> = OnceLock::new();
    PATH.get_or_init(write_hand_file).clone()
}

pub fn write_hand_file() -> PathBuf {
    let path = scratch().join("hand.jsonl");
    let mut lines = String::new();
    for task in ["open_drawer", "close_drawer"] {
        let eps = nrvlm_sim::dataset::reader::list_split(dataset(), "train", &[task.to_string()]).unwrap();
        let mut eps: Vec<_> = eps.iter().collect();
        eps.sort_by_key(|e| e.meta.index);
        for ep in eps.iter().take(2) {
            for k in 0..ep.steps() {
                lines.push_str(&format!(
                    "{{\"episode\": \"{}\", \"step\": {k}, \"text\": \"grab the handle and pull\", \"source\": \"hand\"}}\n",
                    ep.id
                ));
            }
        }
    }
    std::fs::write(&path, lines).unwrap();
    path
}

// Independent statistics: plain formulas, not the toolkit's.
pub const ALL_KINDS: &[&str] = &[
    "refs=references",
    "a05=references:synth-a05",
    "a11=references:synth-a11",
    "hand=file:HAND",
    "template=template",
    "retrieval=retrieval",
    "captioner=captioner:CAPTIONER",
    "llava=vlm:llava:LLAVA",
    "shuffle=control:shuffle",
    "wrong-variation=control:wrong-variation",
    "wrong-task=control:wrong-task",
    "empty=control:empty",
    "drop-0.5=degrade:word-dropout:0.5",
    "drop-1=degrade:word-dropout:1",
    "noun-0.5=degrade:noun-swap:0.5",
    "verb-0.5=degrade:verb-swap:0.5",
    "order-1=degrade:order-swap:1",
    "para-0.5=degrade:paraphrase:0.5",
];

pub fn all_kinds() -> Vec<String> {
    let (hand, cap, llava) = (hand_file(), tiny("nrvlm"), tiny("llava"));
    ALL_KINDS
        .iter()
        .map(|s| {
            s.replace("HAND", p(&hand))
                .replace("CAPTIONER", p(&cap))
                .replace("LLAVA", p(&llava))
        })
        .collect()
}
