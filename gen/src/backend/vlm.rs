//! What the candle VLM backends share: image preprocessing, prompt tokenisation around the
//! image slot, and the sampling loop.

use candle_core::{Device, Tensor};
use candle_transformers::generation::LogitsProcessor;
use image::{imageops::FilterType, RgbImage};
use tokenizers::Tokenizer;

use crate::conversation::{truncate_at_stop, Family, IMAGE_SLOT};
use crate::error::{GenError, Result};
use crate::query::Decoding;

/// A (3, size, size) tensor: resized (bicubic, as CLIP processors), scaled to [0, 1], normalised.
pub fn image_tensor(
    img: &RgbImage,
    size: usize,
    mean: [f32; 3],
    std: [f32; 3],
    dev: &Device,
) -> Result<Tensor> {
    let resized = image::imageops::resize(img, size as u32, size as u32, FilterType::CatmullRom);
    let mut data = vec![0f32; 3 * size * size];
    for (x, y, p) in resized.enumerate_pixels() {
        for c in 0..3 {
            data[c * size * size + y as usize * size + x as usize] =
                (f32::from(p.0[c]) / 255.0 - mean[c]) / std[c];
        }
    }
    Ok(Tensor::from_vec(data, (3, size, size), dev)?)
}

/// The wrapped prompt split at the image slot, each side tokenised without special tokens.
pub fn tokenize_around_image(
    tok: &Tokenizer,
    family: Family,
    question: &str,
    video: bool,
) -> Result<(Vec<u32>, Vec<u32>)> {
    let prompt = family.wrap(question, video);
    let (before, after) = prompt.split_once(IMAGE_SLOT).unwrap_or(("", prompt.as_str()));
    let enc = |s: &str| -> Result<Vec<u32>> {
        if s.is_empty() {
            return Ok(Vec::new());
        }
        Ok(tok
            .encode(s, false)
            .map_err(|e| GenError::Invalid(format!("tokenising the prompt: {e}")))?
            .get_ids()
            .to_vec())
    };
    Ok((enc(before)?, enc(after)?))
}

/// How to sample an answer: the tokenizer, the stop tokens and strings, the decoding settings.
pub struct Sampler<'a> {
    pub tokenizer: &'a Tokenizer,
    pub family: Family,
    pub eos: &'a [u32],
    pub seed: u64,
    pub decoding: &'a Decoding,
}

impl Sampler<'_> {
    /// Samples up to `max_new_tokens` tokens: `first` holds the logits after the prompt, `next`
    /// feeds one token at the given position and returns the following logits. Stops at an end
    /// token or when the decoded text contains one of the family's stop strings.
    pub fn run(
        &self,
        first: Tensor,
        prompt_len: usize,
        mut next: impl FnMut(u32, usize) -> Result<Tensor>,
    ) -> Result<String> {
        let d = self.decoding;
        let mut lp = LogitsProcessor::new(self.seed, (d.temperature > 0.0).then_some(d.temperature), d.top_p);
        let mut logits = first;
        let mut out: Vec<u32> = Vec::new();
        let decode = |ids: &[u32]| -> Result<String> {
            self.tokenizer
                .decode(ids, true)
                .map_err(|e| GenError::Invalid(format!("decoding: {e}")))
        };
        let stops = self.family.stop_strings();
        for i in 0..d.max_new_tokens {
            let logits_f32 = logits.squeeze(0)?.to_dtype(candle_core::DType::F32)?;
            let id = lp.sample(&logits_f32)?;
            if self.eos.contains(&id) {
                break;
            }
            out.push(id);
            if stops.iter().any(|s| decode(&out).is_ok_and(|t| t.contains(s))) {
                break;
            }
            if i + 1 < d.max_new_tokens {
                logits = next(id, prompt_len + i)?;
            }
        }
        Ok(truncate_at_stop(&decode(&out)?, stops))
    }
}
