//! `qwen3-vl`: Qwen3-VL on our own implementation ([`crate::models::qwen3_vl`]), image and video.
//!
//! The prompt is Qwen's chat template; an image is one `<|vision_start|><|image_pad|>...
//! <|vision_end|>` span, a video one span per temporal patch (two frames), each after its
//! timestamp (`<1.5 seconds>`), as Qwen3-VL's processor writes them; frames are sized by the
//! image processor (`preprocessor_config.json`) or the video processor
//! (`video_preprocessor_config.json`, one pixel budget for the whole clip). Position ids follow
//! upstream `get_rope_index`: text tokens advance (t, h, w) together; a visual span's tokens get
//! t = 0 and their merged-grid row and column, offset by the position where the span starts.

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use tokenizers::Tokenizer;

use super::Backend;
use crate::backend::vlm::Sampler;
use crate::conversation::{Family, IMAGE_SLOT};
use crate::error::{read_json, GenError, Result};
use crate::models::qwen3_vl::processor::{patches, ProcessorConfig};
use crate::models::qwen3_vl::text::{DeepStack, KvCache, TextModel};
use crate::models::qwen3_vl::vision::VisionModel;
use crate::models::qwen3_vl::Config;
use crate::query::{Decoding, Mode, Query};
use nrvlm_nn::hub::{self, ModelSpec};
use nrvlm_nn::Placement;

/// Default cap of the KV cache (prompt + answer), far below the 262,144 positions of the config.
pub const DEFAULT_CACHE_CAP: usize = 8192;

pub struct Qwen3VlBackend {
    device: Device,
    config: Config,
    vision: VisionModel,
    text: TextModel,
    tokenizer: Tokenizer,
    processor: ProcessorConfig,
    video_processor: ProcessorConfig,
    eos: Vec<u32>,
    cache_cap: usize,
    source: String,
}

/// Token ids and (t, h, w) positions of a prompt, with where the visual tokens are.
pub struct PromptLayout {
    pub ids: Vec<u32>,
    pub positions: Vec<[i64; 3]>,
    pub visual: Vec<u32>,
}

/// Builds the prompt: `before` ids, then per visual span an optional timestamp, vision start,
/// `tokens_per_span` pads laid out on a (h, w) grid, vision end; then `after` ids.
pub fn layout(
    before: &[u32],
    spans: &[(Vec<u32>, [usize; 2])],
    after: &[u32],
    start: u32,
    end: u32,
    pad: u32,
) -> PromptLayout {
    let mut l = PromptLayout {
        ids: Vec::new(),
        positions: Vec::new(),
        visual: Vec::new(),
    };
    let mut next: i64 = 0;
    let text = |l: &mut PromptLayout, ids: &[u32], next: &mut i64| {
        for &id in ids {
            l.ids.push(id);
            l.positions.push([*next; 3]);
            *next += 1;
        }
    };
    text(&mut l, before, &mut next);
    for (stamp, [h, w]) in spans {
        text(&mut l, stamp, &mut next);
        text(&mut l, &[start], &mut next);
        let base = next;
        for r in 0..*h {
            for c in 0..*w {
                l.visual.push(l.ids.len() as u32);
                l.ids.push(pad);
                l.positions.push([base, base + r as i64, base + c as i64]);
            }
        }
        next = base + (*h).max(*w) as i64;
        text(&mut l, &[end], &mut next);
    }
    text(&mut l, after, &mut next);
    l
}

impl Qwen3VlBackend {
    pub fn load(model: &str, place: &Placement) -> Result<Qwen3VlBackend> {
        super::cpu_f32_only("qwen3-vl", place)?;
        let spec = ModelSpec::parse(model)?;
        let files = hub::resolve(&spec, &["config.json", "tokenizer.json"])?;
        let weights = hub::weight_files(&files)?;
        let config: Config = read_json(&files.path("config.json"))?;
        let processor_config = |file: &str, default: ProcessorConfig| -> Result<ProcessorConfig> {
            Ok(match hub::resolve(&spec, &[file]) {
                Ok(f) => ProcessorConfig::from_json(&read_json(&f.path(file))?, default),
                Err(_) => default,
            })
        };
        let processor = processor_config("preprocessor_config.json", ProcessorConfig::default())?;
        let video_processor =
            processor_config("video_preprocessor_config.json", ProcessorConfig::video_default())?;
        let tokenizer = crate::tokenizer::load(&files.path("tokenizer.json"))?;
        let eos: Vec<u32> = ["<|im_end|>", "<|endoftext|>"]
            .iter()
            .filter_map(|t| tokenizer.token_to_id(t))
            .collect();
        let dev = place.device.clone();
        super::check::weights_fit(&files.path("config.json"), &weights, |vb| {
            VisionModel::new(&config.vision_config, vb.pp("model.visual"))?;
            TextModel::new(&config, vb)
        })?;
        // SAFETY: the weight files are not modified while mapped.
        let vb = unsafe { VarBuilder::from_mmaped_safetensors(&weights, DType::F32, &dev)? };
        let err = |e: candle_core::Error| GenError::Model {
            model: spec.display(),
            message: format!("loading weights: {}", nrvlm_nn::candle_message(&e)),
        };
        let vision = VisionModel::new(&config.vision_config, vb.pp("model.visual")).map_err(err)?;
        let text = TextModel::new(&config, vb.clone()).map_err(err)?;
        let cache_cap = DEFAULT_CACHE_CAP.min(config.text_config.max_position_embeddings);
        let source = format!("qwen3-vl:{}", files.source_id(&weights[0])?);
        Ok(Qwen3VlBackend {
            device: dev.clone(),
            config,
            vision,
            text,
            tokenizer,
            processor,
            video_processor,
            eos,
            cache_cap,
            source,
        })
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    fn encode(&self, s: &str) -> Result<Vec<u32>> {
        crate::tokenizer::encode(&self.tokenizer, s)
    }

    /// Runs the prompt: `patches` (rows, C*tp*p*p) on `grid` through the vision tower, the
    /// token layout `before | spans | after` (one span for an image; one per temporal patch,
    /// each after its timestamp `stamps[t]`, for a video), the visual tokens in place of the
    /// pads, and the text model with DeepStack. Returns the hidden states of every position.
    pub fn prefill(
        &self,
        patches: &Tensor,
        grid: [usize; 3],
        before: &[u32],
        stamps: &[Vec<u32>],
        after: &[u32],
    ) -> Result<Prefill> {
        let dev = self.device.clone();
        let video = !stamps.is_empty();
        let (embeds, deep) = self.vision.forward(patches, grid)?;
        let m = self.config.vision_config.spatial_merge_size;
        let [gt, gh, gw] = grid;
        let span_grid = [gh / m, gw / m];
        let spans: Vec<(Vec<u32>, [usize; 2])> = if video {
            stamps.iter().map(|s| (s.clone(), span_grid)).collect()
        } else {
            vec![(Vec::new(), span_grid)]
        };
        let pad = if video {
            self.config.video_token_id
        } else {
            self.config.image_token_id
        };
        let l = layout(
            before,
            &spans,
            after,
            self.config.vision_start_token_id,
            self.config.vision_end_token_id,
            pad,
        );
        let n_visual = l.visual.len();
        if embeds.dim(0)? != n_visual || (video && stamps.len() != gt) {
            return Err(GenError::Invalid(format!(
                "{} visual embeddings ({gt} temporal patches) for {n_visual} placeholder tokens",
                embeds.dim(0)?
            )));
        }
        let ids = Tensor::new(l.ids.as_slice(), &dev)?;
        let x = self.text.embed(&ids)?;
        let vis_idx = Tensor::new(l.visual.as_slice(), &dev)?;
        // Replace the pads' embeddings with the visual tokens.
        let pads = x.index_select(&vis_idx, 0)?;
        let x = x.index_add(&vis_idx, &(embeds.to_dtype(x.dtype())? - pads)?, 0)?;
        let mut cache = self.text.new_cache(self.cache_cap);
        let hidden = self.text.forward(
            &x.unsqueeze(0)?,
            &l.positions,
            &mut cache,
            Some(&DeepStack {
                positions: &l.visual,
                features: &deep,
            }),
        )?;
        let next_position = l
            .positions
            .iter()
            .map(|p| p[0].max(p[1]).max(p[2]))
            .max()
            .unwrap_or(-1)
            + 1;
        Ok(Prefill {
            hidden,
            cache,
            next_position,
            layout: l,
        })
    }

    /// Logits (1, L, vocab) of hidden states.
    pub fn logits(&self, hidden: &Tensor) -> Result<Tensor> {
        Ok(self.text.logits(hidden)?)
    }
}

/// The prompt's pass: hidden states of every position, the cache after it, the position the
/// first generated token takes, and the token layout.
pub struct Prefill {
    pub hidden: Tensor,
    pub cache: KvCache,
    pub next_position: i64,
    pub layout: PromptLayout,
}

impl Backend for Qwen3VlBackend {
    fn name(&self) -> &'static str {
        "qwen3-vl"
    }

    fn source(&self) -> String {
        self.source.clone()
    }

    fn family(&self) -> Option<Family> {
        Some(Family::Qwen)
    }

    fn generate(&mut self, q: &Query, d: &Decoding) -> Result<String> {
        let dev = self.device.clone();
        let video = q.mode == Mode::Video;
        let vc = &self.config.vision_config;
        let pc = if video {
            &self.video_processor
        } else {
            &self.processor
        };
        let (pixels, grid) = patches(q.frames, vc, pc, video);
        let rows = grid.iter().product::<usize>();
        let pixels = Tensor::from_vec(pixels.clone(), (rows, pixels.len() / rows), &dev)?;
        let prompt = Family::Qwen.wrap(q.question, video);
        let (before, after) = prompt.split_once(IMAGE_SLOT).unwrap_or((prompt.as_str(), ""));
        let before = before.strip_suffix("<|vision_start|>").unwrap_or(before);
        let after = after.strip_prefix("<|vision_end|>").unwrap_or(after);
        // A video's temporal patch t covers frames 2t and 2t + 1: its timestamp is their mean.
        let stamps: Vec<Vec<u32>> = if video {
            (0..grid[0])
                .map(|t| {
                    let times: Vec<f64> = (0..vc.temporal_patch_size)
                        .filter_map(|k| q.times.get(t * vc.temporal_patch_size + k).copied())
                        .collect();
                    let mean = times.iter().sum::<f64>() / times.len().max(1) as f64;
                    self.encode(&format!("<{mean:.1} seconds>"))
                })
                .collect::<Result<_>>()?
        } else {
            Vec::new()
        };
        let mut pre = self.prefill(
            &pixels,
            grid,
            &self.encode(before)?,
            &stamps,
            &self.encode(after)?,
        )?;
        let first = self.text.last_logits(&pre.hidden)?;
        let (text, next_pos, cache) = (&self.text, pre.next_position, &mut pre.cache);
        Sampler {
            tokenizer: &self.tokenizer,
            family: Family::Qwen,
            eos: &self.eos,
            seed: q.seed,
            decoding: d,
        }
        .run(first, 0, |id, i| {
            let e = text.embed(&Tensor::new(&[id], &dev)?)?.unsqueeze(0)?;
            let p = next_pos + i as i64;
            let h = text.forward(&e, &[[p; 3]], cache, None)?;
            Ok(text.last_logits(&h)?)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::layout;

    #[test]
    fn positions_follow_get_rope_index() {
        // text(2) | start | 2x3 grid | end | text(1)
        let l = layout(&[1, 2], &[(vec![], [2, 3])], &[9], 50, 51, 60);
        assert_eq!(l.ids, [1, 2, 50, 60, 60, 60, 60, 60, 60, 51, 9]);
        assert_eq!(l.positions[0], [0, 0, 0]);
        assert_eq!(l.positions[2], [2, 2, 2]);
        assert_eq!(l.positions[3], [3, 3, 3]);
        assert_eq!(l.positions[5], [3, 3, 5]);
        assert_eq!(l.positions[8], [3, 4, 5]);
        // After the span: max(h, w) = 3 positions later.
        assert_eq!(l.positions[9], [6, 6, 6]);
        assert_eq!(l.positions[10], [7, 7, 7]);
        assert_eq!(l.visual, [3, 4, 5, 6, 7, 8]);
    }
}
