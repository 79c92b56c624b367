//! A dataset's manifest, `dataset.json`, and the episode check it drives.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("dataset.json"), data).unwrap();
    if let Ok(m) = nrvlm_sim::dataset::Manifest::read(dir.path()) {
        let _ = nrvlm_sim::dataset::damaged_episodes(dir.path(), &m);
    }
});
