//! The generator's readers on random and nearly valid input: question templates, and
//! each model's `config.json` (a value replaced by one of another type, or removed)
//! beside its weights. An error or a loaded model, never a panic (candle-transformers
//! unwraps and divides by what the config says, so the configs are checked first).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nrvlm_core::testing::mutated;
use nrvlm_gen::query::Mode;
use nrvlm_gen::template::{PromptValues, Template};
use proptest::prelude::*;
use proptest::strategy::ValueTree;

/// Tiny random models of every architecture, written once.
fn models() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::TempDir::new().unwrap();
        for arch in ["llava", "moondream", "qwen3-vl", "nrvlm"] {
            nrvlm_gen::tiny::write_tiny_model(arch, &dir.path().join(arch), 0, Mode::Video).unwrap();
        }
        dir
    })
    .path()
}

fn config_of(arch: &str) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(models().join(arch).join("config.json")).unwrap()).unwrap()
}

/// A copy of `arch`'s tiny model with `config` as its config.json.
fn with_config(arch: &str, config: &[u8]) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::TempDir::new().unwrap();
    let to = dir.path().join(arch);
    std::fs::create_dir(&to).unwrap();
    for f in std::fs::read_dir(models().join(arch)).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, to.join(f.file_name().unwrap())).unwrap();
    }
    std::fs::write(to.join("config.json"), config).unwrap();
    (dir, to)
}

fn open(arch: &str, folder: &Path) {
    let _ = nrvlm_gen::backend::open(
        arch,
        Some(folder.to_str().unwrap()),
        Path::new("."),
        &nrvlm_nn::Placement::default(),
    );
}

/// A config whose sizes pass every check of its own but do not fit its weights (a wider
/// MLP) is refused with the config file and the first tensor that does not fit named,
/// where candle-transformers would panic.
#[test]
fn a_config_that_does_not_fit_its_weights_is_named() {
    for (arch, pointer) in [
        ("llava", "/text_config/intermediate_size"),
        ("moondream", "/vision_config/hidden_features"),
        ("qwen3-vl", "/text_config/intermediate_size"),
    ] {
        let mut config = config_of(arch);
        let size = config.pointer_mut(pointer).unwrap();
        *size = serde_json::json!(size.as_u64().unwrap() * 2);
        let (_keep, folder) = with_config(arch, config.to_string().as_bytes());
        let message = match nrvlm_gen::backend::open(
            arch,
            Some(folder.to_str().unwrap()),
            Path::new("."),
            &nrvlm_nn::Placement::default(),
        ) {
            Ok(_) => panic!("{arch}: a config that does not fit its weights loaded"),
            Err(e) => e.to_string(),
        };
        assert!(
            message.contains("config.json")
                && message.contains("does not fit the weights")
                && message.contains("the weights hold"),
            "{arch}: {message}"
        );
        assert!(!message.contains('\n'), "{arch}: {message}");
    }
}

fn arch() -> impl Strategy<Value = &'static str> {
    prop::sample::select(vec!["llava", "moondream", "qwen3-vl", "nrvlm"])
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn templates_of_any_text_load_and_fill_or_fail(text in "(\\{[a-z_]{0,20}\\}?|[^{}]{0,10}|\\{\\{|\\}\\}){0,8}") {
        if let Ok(t) = Template::from_text(Path::new("t.txt"), text) {
            for step in [None, Some(0), Some(99)] {
                let _ = t.fill(&PromptValues {
                    high_level_sentence: "open the drawer".into(),
                    steps_length: 3,
                    step_index: step,
                    previous_instructions: step.map(|_| vec!["grasp the handle".into()]),
                    task: "open_drawer".into(),
                    frames: 8,
                });
            }
        }
    }

}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn model_configs_nearly_valid(arch in arch(), seed in any::<u64>()) {
        // One mutation per case, drawn from the arch's own valid config.
        let mut runner = proptest::test_runner::TestRunner::new_with_rng(
            ProptestConfig::default(),
            proptest::test_runner::TestRng::from_seed(
                proptest::test_runner::RngAlgorithm::ChaCha,
                &{
                    let mut s = [0u8; 32];
                    s[..8].copy_from_slice(&seed.to_le_bytes());
                    s
                },
            ),
        );
        let v = mutated(config_of(arch), 3).new_tree(&mut runner).unwrap().current();
        let (_keep, folder) = with_config(arch, v.to_string().as_bytes());
        open(arch, &folder);
    }

    #[test]
    fn model_configs_of_random_bytes(arch in arch(), bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        let (_keep, folder) = with_config(arch, &bytes);
        open(arch, &folder);
    }
}
