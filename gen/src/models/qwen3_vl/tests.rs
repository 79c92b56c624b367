//! The properties candle-transformers 0.11.1's Qwen3-VL lacks: a causal prompt pass, a cache
//! that gives the same logits as a full pass, and positions read per (t, h, w) axis.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};

use super::text::TextModel;
use super::vision::VisionModel;
use super::Config;

fn tiny_config() -> Config {
    serde_json::from_value(serde_json::json!({
        "image_token_id": 60, "video_token_id": 61, "vision_start_token_id": 62, "vision_end_token_id": 63,
        "text_config": {
            "head_dim": 8, "vocab_size": 64, "hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 2,
            "num_attention_heads": 4, "num_key_value_heads": 2, "hidden_act": "silu", "max_position_embeddings": 256,
            "rms_norm_eps": 1e-6, "tie_word_embeddings": true, "rope_theta": 5000000.0,
            "rope_scaling": {"mrope_interleaved": true, "mrope_section": [2, 1, 1]}
        },
        "vision_config": {
            "depth": 2, "hidden_size": 16, "out_hidden_size": 32, "hidden_act": "gelu_pytorch_tanh",
            "intermediate_size": 32, "num_heads": 2, "patch_size": 4, "spatial_merge_size": 2,
            "temporal_patch_size": 2, "num_position_embeddings": 16, "deepstack_visual_indexes": [0]
        }
    }))
    .unwrap()
}

fn models() -> (Config, TextModel, VisionModel) {
    let cfg = tiny_config();
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
    let vision = VisionModel::new(&cfg.vision_config, vb.pp("model.visual")).unwrap();
    let text = TextModel::new(&cfg, vb).unwrap();
    nrvlm_nn::init::init_varmap(&varmap, 3).unwrap();
    (cfg, text, vision)
}

fn all_logits(text: &TextModel, ids: &[u32], positions: &[[i64; 3]]) -> Vec<Vec<f32>> {
    let e = text
        .embed(&Tensor::new(ids, &Device::Cpu).unwrap())
        .unwrap()
        .unsqueeze(0)
        .unwrap();
    let mut cache = text.new_cache(256);
    let h = text.forward(&e, positions, &mut cache, None).unwrap();
    text.logits(&h).unwrap().squeeze(0).unwrap().to_vec2().unwrap()
}

fn linear_positions(n: usize) -> Vec<[i64; 3]> {
    (0..n as i64).map(|i| [i; 3]).collect()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn prompt_pass_is_causal() {
    let (_, text, _) = models();
    let a = all_logits(&text, &[5, 9, 13, 2, 7, 30], &linear_positions(6));
    let b = all_logits(&text, &[5, 9, 13, 40, 41, 42], &linear_positions(6));
    for t in 0..3 {
        assert!(max_diff(&a[t], &b[t]) < 1e-5, "position {t} saw a later token");
    }
    assert!(
        max_diff(&a[3], &b[3]) > 1e-4,
        "the changed token itself must matter"
    );
}

#[test]
fn cached_decoding_matches_the_full_pass() {
    let (_, text, _) = models();
    let ids = [5u32, 9, 13, 2, 7];
    let pos = linear_positions(5);
    let full = all_logits(&text, &ids, &pos);
    let dev = Device::Cpu;
    let mut cache = text.new_cache(256);
    let e = text
        .embed(&Tensor::new(&ids[..3], &dev).unwrap())
        .unwrap()
        .unsqueeze(0)
        .unwrap();
    text.forward(&e, &pos[..3], &mut cache, None).unwrap();
    for i in 3..5 {
        let e = text
            .embed(&Tensor::new(&ids[i..i + 1], &dev).unwrap())
            .unwrap()
            .unsqueeze(0)
            .unwrap();
        let h = text.forward(&e, &pos[i..i + 1], &mut cache, None).unwrap();
        let last: Vec<f32> = text
            .last_logits(&h)
            .unwrap()
            .squeeze(0)
            .unwrap()
            .to_vec1()
            .unwrap();
        assert!(max_diff(&last, &full[i]) < 1e-4, "step {i}: cached logits differ");
    }
    assert_eq!(cache.len(), 5);
}

#[test]
fn cache_cap_is_an_error_not_an_allocation() {
    let (_, text, _) = models();
    let e = text
        .embed(&Tensor::new(&[1u32, 2, 3], &Device::Cpu).unwrap())
        .unwrap()
        .unsqueeze(0)
        .unwrap();
    let mut cache = text.new_cache(2);
    let err = text
        .forward(&e, &linear_positions(3), &mut cache, None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("at most 2 tokens"), "{err}");
}

#[test]
fn each_position_axis_changes_the_output() {
    let (_, text, _) = models();
    let ids = [5u32, 9, 13];
    let base = all_logits(&text, &ids, &[[0, 0, 0], [1, 1, 1], [2, 2, 2]]);
    for axis in 0..3 {
        let mut pos = [[0, 0, 0], [1, 1, 1], [2, 2, 2]];
        pos[2][axis] = 7;
        let moved = all_logits(&text, &ids, &pos);
        assert!(max_diff(&base[2], &moved[2]) > 1e-5, "axis {axis} is ignored");
    }
}

#[test]
fn vision_tower_merges_patches_and_emits_deepstack_features() {
    let (cfg, _, vision) = models();
    let vc = &cfg.vision_config;
    // 4 frames of 16x16: grid [2, 4, 4], 8 merged tokens.
    let frames: Vec<image::RgbImage> = (0..4)
        .map(|i| image::RgbImage::from_pixel(16, 16, image::Rgb([i * 40, 0, 0])))
        .collect();
    let pc = super::processor::ProcessorConfig {
        min_pixels: 256,
        max_pixels: 256,
        ..Default::default()
    };
    let (px, grid) = super::processor::patches(&frames, vc, &pc, false);
    assert_eq!(grid, [2, 4, 4]);
    assert_eq!(px.len(), 32 * 96);
    let t = Tensor::from_vec(px, (32, 96), &Device::Cpu).unwrap();
    let (tokens, deep) = vision.forward(&t, grid).unwrap();
    assert_eq!(tokens.dims(), [8, 32]);
    assert_eq!(deep.len(), 1);
    assert_eq!(deep[0].dims(), [8, 32]);
}
