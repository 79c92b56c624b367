//! The real all-MiniLM-L6-v2 through our embedding layer and candle's encoder, against
//! sentence-transformers' features computed by transformers (`fixtures/minilm.json`,
//! made by `fixtures/make_minilm_fixture.py`). Runs when the weights are present
//! (`NRVLM_MINILM_DIR`, as CI sets it); says it was skipped otherwise.

use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use nrvlm_nn::text::{TextEncoder, MINILM_ENV};

#[test]
fn minilm_without_prompt_matches_sentence_transformers() {
    let Some(dir) = nrvlm_nn::text::env_dir() else {
        eprintln!("skipped: set {MINILM_ENV} to the all-MiniLM-L6-v2 folder to run this test");
        return;
    };
    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("fixtures/minilm.json")).expect("fixture parses");
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    let enc = TextEncoder::load(&dir, 0, vb).unwrap();
    let sentences: Vec<String> = fixture["sentences"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect();
    for (s, ids) in sentences.iter().zip(fixture["input_ids"].as_array().unwrap()) {
        let expected: Vec<u32> = ids
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as u32)
            .collect();
        assert_eq!(enc.tokenize(s).unwrap(), expected, "{s}");
    }
    let got = enc.encode(&sentences).unwrap().to_vec2::<f32>().unwrap();
    let mut worst = 0f64;
    for (g, e) in got.iter().zip(fixture["embeddings"].as_array().unwrap()) {
        for (a, b) in g.iter().zip(e.as_array().unwrap()) {
            worst = worst.max((f64::from(*a) - b.as_f64().unwrap()).abs());
        }
    }
    assert!(worst < 1e-4, "largest difference {worst}");
}

#[test]
fn minilm_with_a_soft_prompt_still_gives_unit_features() {
    let Some(dir) = nrvlm_nn::text::env_dir() else {
        eprintln!("skipped: set {MINILM_ENV} to the all-MiniLM-L6-v2 folder to run this test");
        return;
    };
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    let enc = TextEncoder::load(&dir, 20, vb).unwrap();
    let f = enc.encode(&["Grasp the handle.".to_string()]).unwrap();
    assert_eq!(f.dims(), &[1, 384]);
    let n = f.sqr().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap();
    assert!((n - 1.0).abs() < 1e-5);
}
