//! The dataset readers on random bytes and on nearly valid files (a value replaced by
//! one of another type, or removed): `episode.json`, `low_dim.jsonl` and `dataset.json`
//! give an error or a result, never a panic, through every reader the other crates call.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nrvlm_core::testing::mutated;
use nrvlm_sim::dataset::reader::{first_frame_number, recorded_views, step_frame_numbers, RecordedEpisode};
use nrvlm_sim::dataset::{build, damaged_episodes, DatasetConfig, Manifest};
use nrvlm_sim::episode::{read_episode, verify_images};
use nrvlm_sim::record::RecordMode;
use proptest::prelude::*;

/// One task, three episodes with images, built once.
fn dataset() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::TempDir::new().unwrap();
        let cfg = DatasetConfig {
            out: dir.path().to_path_buf(),
            tasks: vec![nrvlm_sim::tasks::by_name("push_button").unwrap()],
            episodes_per_task: 3,
            seed: 2,
            refs_per_step: 2,
            record: RecordMode::Keyframes,
            splits: nrvlm_sim::dataset::SPLITS.to_vec(),
            shard: None,
            command: "readers test".into(),
        };
        build(&cfg, &|| {}).unwrap();
        dir
    })
    .path()
}

fn episode_dir() -> PathBuf {
    dataset().join("push_button/variation0/train/episode0000")
}

fn valid_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn first_low_dim_record() -> serde_json::Value {
    let text = std::fs::read_to_string(episode_dir().join("low_dim.jsonl")).unwrap();
    serde_json::from_str(text.lines().next().unwrap()).unwrap()
}

/// A copy of the first episode with `file` replaced by `bytes`.
fn episode_with(file: &str, bytes: &[u8]) -> tempfile::TempDir {
    let copy = tempfile::TempDir::new().unwrap();
    let src = episode_dir();
    for entry in std::fs::read_dir(&src).unwrap() {
        let p = entry.unwrap().path();
        let to = copy.path().join(p.file_name().unwrap());
        if p.is_dir() {
            std::fs::create_dir(&to).unwrap();
            for f in std::fs::read_dir(&p).unwrap() {
                let f = f.unwrap().path();
                std::fs::copy(&f, to.join(f.file_name().unwrap())).unwrap();
            }
        } else {
            std::fs::copy(&p, &to).unwrap();
        }
    }
    std::fs::write(copy.path().join(file), bytes).unwrap();
    copy
}

/// Everything the other crates read of an episode.
fn read_all(dir: &Path) {
    let Ok((meta, _)) = read_episode(dir) else { return };
    let _ = verify_images(dir, &meta);
    let Ok(ep) = RecordedEpisode::read(dir) else {
        return;
    };
    for step in 0..ep.steps() {
        let _ = step_frame_numbers(&ep, "front", step, 8);
    }
    if let Ok(frame) = first_frame_number(&ep, "front") {
        if let Ok(views) = recorded_views(&ep, frame, None, true) {
            let _ = views.fuse();
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn episode_json_of_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        let copy = episode_with("episode.json", &bytes);
        read_all(copy.path());
    }

    #[test]
    fn episode_json_nearly_valid(v in mutated(valid_json(&episode_dir().join("episode.json")), 4)) {
        let copy = episode_with("episode.json", v.to_string().as_bytes());
        read_all(copy.path());
    }

    #[test]
    fn low_dim_records_nearly_valid(
        v in mutated(first_low_dim_record(), 3),
        line in prop::collection::vec(any::<u8>(), 0..120),
    ) {
        let text = std::fs::read_to_string(episode_dir().join("low_dim.jsonl")).unwrap();
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        lines[0] = v.to_string();
        lines.push(String::from_utf8_lossy(&line).into_owned());
        let copy = episode_with("low_dim.jsonl", lines.join("\n").as_bytes());
        read_all(copy.path());
    }

    #[test]
    fn dataset_json_nearly_valid(v in mutated(valid_json(&dataset().join("dataset.json")), 3)) {
        let dir = tempfile::TempDir::new().unwrap();
        std::fs::write(dir.path().join("dataset.json"), v.to_string()).unwrap();
        if let Ok(m) = Manifest::read(dir.path()) {
            let _ = damaged_episodes(dataset(), &m);
        }
    }

    #[test]
    fn dataset_json_of_random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..300)) {
        let dir = tempfile::TempDir::new().unwrap();
        std::fs::write(dir.path().join("dataset.json"), &bytes).unwrap();
        let _ = Manifest::read(dir.path());
    }
}
