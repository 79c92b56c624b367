//! Our Qwen3-VL against Hugging Face transformers: the same tiny random weights (regenerated
//! here from seed 0 and checked by sha256), the same 32x32 image and prompt, and transformers'
//! patches and logits at every position, recorded by `fixtures/make_qwen3_vl_fixture.py`.

use candle_core::{Device, Tensor};
use nrvlm_gen::backend::qwen3_vl::Qwen3VlBackend;
use nrvlm_gen::models::qwen3_vl::processor::{patches, ProcessorConfig};
use serde_json::Value;

fn fixture() -> Value {
    serde_json::from_str(include_str!("fixtures/qwen3_vl_tiny.json")).unwrap()
}

fn floats(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

fn max_diff(ours: &[Vec<f32>], theirs: &Value) -> f32 {
    let theirs = theirs.as_array().unwrap();
    assert_eq!(ours.len(), theirs.len());
    let mut worst = 0f32;
    for (a, b) in ours.iter().zip(theirs) {
        for (x, y) in a.iter().zip(floats(b)) {
            worst = worst.max((x - y).abs());
        }
    }
    worst
}

fn ints(v: &Value) -> Vec<u32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u32)
        .collect()
}

/// Runs transformers' patches through our prefill and returns the worst logit difference.
fn worst_logit_difference(
    backend: &Qwen3VlBackend,
    fx: &Value,
    grid: [usize; 3],
    pixels: &[f32],
    stamps: &[Vec<u32>],
    ids_key: &str,
    logits_key: &str,
) -> f32 {
    let rows = grid.iter().product::<usize>();
    let px = Tensor::from_vec(pixels.to_vec(), (rows, pixels.len() / rows), &Device::Cpu).unwrap();
    let pre = backend
        .prefill(&px, grid, &ints(&fx["before"]), stamps, &ints(&fx["after"]))
        .unwrap();
    assert_eq!(pre.layout.ids, ints(&fx[ids_key]));
    let logits: Vec<Vec<f32>> = backend
        .logits(&pre.hidden)
        .unwrap()
        .squeeze(0)
        .unwrap()
        .to_vec2()
        .unwrap();
    max_diff(&logits, &fx[logits_key])
}

#[test]
fn tiny_qwen3_vl_matches_transformers() {
    let fx = fixture();
    let dir = tempfile::tempdir().unwrap();
    nrvlm_gen::tiny::write_tiny_model("qwen3-vl", dir.path(), 0, nrvlm_gen::query::Mode::Video).unwrap();
    let sha = nrvlm_nn::hub::sha256_file(&dir.path().join("model.safetensors")).unwrap();
    assert_eq!(
        sha,
        fx["weights_sha256"].as_str().unwrap(),
        "tiny weights changed: regenerate the fixture"
    );
    let backend =
        Qwen3VlBackend::load(dir.path().to_str().unwrap(), &nrvlm_nn::Placement::default()).unwrap();
    let cfg = backend.config().clone();

    // The processor: no resizing at 32x32, so the patch order and normalisation must agree.
    let [h, w] = [0, 1].map(|i| fx["image_size"][i].as_u64().unwrap() as u32);
    let raw: Vec<u8> = fx["image"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as u8)
        .collect();
    let img = image::RgbImage::from_raw(w, h, raw).unwrap();
    let pc = ProcessorConfig {
        min_pixels: 256,
        max_pixels: 1024,
        ..Default::default()
    };
    let (ours, grid) = patches(&[img], &cfg.vision_config, &pc, false);
    let theirs = floats(&fx["pixel_values"]);
    assert_eq!(
        grid.to_vec(),
        ints(&fx["grid"]).iter().map(|&x| x as usize).collect::<Vec<_>>()
    );
    assert_eq!(ours.len(), theirs.len());
    let worst = ours
        .iter()
        .zip(&theirs)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(worst < 1e-5, "patches differ by {worst}");

    // The model: logits at every prompt position.
    let worst = worst_logit_difference(&backend, &fx, grid, &theirs, &[], "input_ids", "logits");
    eprintln!("image prompt: worst logit difference from transformers {worst:e}");
    assert!(
        worst < 1e-4,
        "image logits differ from transformers by up to {worst}"
    );

    // A 4-frame video: the video processor's clip-wide pixel budget, two temporal patches,
    // each span after its timestamp tokens.
    let frames: Vec<image::RgbImage> = fx["video_frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let raw: Vec<u8> = f
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_u64().unwrap() as u8)
                .collect();
            image::RgbImage::from_raw(w, h, raw).unwrap()
        })
        .collect();
    let (ours, grid) = patches(&frames, &cfg.vision_config, &pc, true);
    let theirs = floats(&fx["video_pixel_values"]);
    assert_eq!(
        grid.to_vec(),
        ints(&fx["video_grid"])
            .iter()
            .map(|&x| x as usize)
            .collect::<Vec<_>>()
    );
    // Frames are downscaled here (bicubic in PIL, Catmull-Rom in `image`): close, not equal.
    let worst = ours
        .iter()
        .zip(&theirs)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(worst < 0.1, "video patches differ by {worst}");
    let stamps: Vec<Vec<u32>> = fx["video_stamps"].as_array().unwrap().iter().map(ints).collect();
    let worst = worst_logit_difference(
        &backend,
        &fx,
        grid,
        &theirs,
        &stamps,
        "video_input_ids",
        "video_logits",
    );
    eprintln!("video prompt: worst logit difference from transformers {worst:e}");
    assert!(
        worst < 1e-4,
        "video logits differ from transformers by up to {worst}"
    );
}
