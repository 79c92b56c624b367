//! A VLM's `config.json` beside tiny random weights of its architecture (the first byte
//! picks it): candle-transformers must never see a config it would panic on.
#![no_main]
use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;

const ARCHS: [&str; 4] = ["llava", "moondream", "qwen3-vl", "nrvlm"];

fn models() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("nrvlm-fuzz-models-{}", std::process::id()));
        for arch in ARCHS {
            nrvlm_gen::tiny::write_tiny_model(arch, &dir.join(arch), 0, nrvlm_gen::query::Mode::Video).unwrap();
        }
        dir
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&pick, config)) = data.split_first() else { return };
    let arch = ARCHS[pick as usize % ARCHS.len()];
    let dir = tempfile::tempdir().unwrap();
    for f in std::fs::read_dir(models().join(arch)).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, dir.path().join(f.file_name().unwrap())).unwrap();
    }
    std::fs::write(dir.path().join("config.json"), config).unwrap();
    let _ = nrvlm_gen::backend::open(arch, dir.path().to_str(), std::path::Path::new("."));
});
