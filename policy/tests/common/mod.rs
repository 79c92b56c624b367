//! Fixtures shared by the baselines' tests: a scratch folder, a tiny push_button dataset
//! (6 episodes: 4 train / 1 val / 1 test) and a tiny random BERT made from it.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nrvlm_policy::cli::main_with_args;
use nrvlm_sim::dataset::DatasetConfig;
use nrvlm_sim::record::RecordMode;

pub fn scratch() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| tempfile::tempdir().unwrap().keep())
}

pub fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// push_button, 6 episodes (4 / 1 / 1).
pub fn dataset() -> &'static Path {
    static DATA: OnceLock<PathBuf> = OnceLock::new();
    DATA.get_or_init(|| {
        let out = scratch().join("ds");
        let cfg = DatasetConfig {
            out: out.clone(),
            tasks: vec![nrvlm_sim::tasks::by_name("push_button").unwrap()],
            episodes_per_task: 6,
            seed: 0,
            refs_per_step: 3,
            record: RecordMode::Keyframes,
            splits: nrvlm_sim::dataset::SPLITS.to_vec(),
            shard: None,
            command: "baseline test".into(),
        };
        nrvlm_sim::dataset::build(&cfg, &|| {}).unwrap();
        out
    })
}

pub fn encoder() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch().join("tiny-bert");
        let code = main_with_args([
            "nrvlm-policy",
            "tiny-encoder",
            "--data",
            p(dataset()),
            "--out",
            p(&dir),
        ]);
        assert_eq!(code, 0);
        dir
    })
}
