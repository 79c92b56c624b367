//! An episode folder's `episode.json` (and its image check), as every reader sees it.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("episode.json"), data).unwrap();
    std::fs::write(dir.path().join("low_dim.jsonl"), b"").unwrap();
    if let Ok((meta, _)) = nrvlm_sim::episode::read_episode(dir.path()) {
        let _ = nrvlm_sim::episode::verify_images(dir.path(), &meta);
    }
    let _ = nrvlm_sim::dataset::reader::RecordedEpisode::read(dir.path());
});
