//! The frozen sentence encoder with a learnable soft prompt (P-tuning).
//!
//! all-MiniLM-L6-v2 is a BERT (its `config.json` is candle-transformers' BERT `Config`).
//! The embedding layer is rebuilt from the checkpoint's `embeddings.*` tensors and the
//! encoder ([`bert`]) runs on `[CLS] prompt_1..prompt_P tokens.. [SEP]`; candle's
//! own `BertEncoder` cannot be used because its LayerNorm passes no gradient. Every
//! checkpoint tensor is a plain `Tensor` (frozen); only the prompt is a `Var`. The
//! sentence feature is the mean of the last hidden states over the sentence's own
//! tokens (`[CLS]`, words, `[SEP]`; the prompt positions are left out), L2-normalised, as
//! sentence-transformers pools: with no prompt it is that library's embedding.

use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor, D};
use candle_nn::{Embedding, Module, VarBuilder};
use candle_transformers::models::bert::Config as BertConfig;
use tokenizers::Tokenizer;

use crate::error::{NnError, Result};
use crate::layers::LayerNorm;
use bert::Encoder;

pub mod bert;
pub mod tiny;
mod token_cache;

pub use token_cache::TokenCache;

/// The hub id of the encoder that stands in for the paper's CLIP text encoder.
pub const MINILM_HUB: &str = "hub:sentence-transformers/all-MiniLM-L6-v2";
/// The environment variable naming a local copy of it.
pub const MINILM_ENV: &str = "NRVLM_MINILM_DIR";
/// The policy cuts words beyond this (our instructions are short; it bounds padding).
pub const MAX_WORD_TOKENS: usize = 48;
/// sentence-transformers' `max_seq_length` for all-MiniLM-L6-v2: 256 tokens with
/// `[CLS]` and `[SEP]`, so 254 words; the embedding metric cuts there, as that library does.
pub const SENTENCE_TRANSFORMERS_WORD_TOKENS: usize = 254;

/// The folder `NRVLM_MINILM_DIR` names, if it holds the weights (tests that need the
/// real MiniLM run only then).
pub fn env_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(std::env::var_os(MINILM_ENV)?);
    dir.join("model.safetensors").is_file().then_some(dir)
}

/// The files of an encoder folder.
pub const ENCODER_FILES: [&str; 3] = ["config.json", "tokenizer.json", "model.safetensors"];

/// Where the text encoder comes from: `--text-encoder`, else `NRVLM_MINILM_DIR`, else the
/// HF cache / hub. Returns the folder holding [`ENCODER_FILES`].
pub fn locate(explicit: Option<&Path>) -> Result<PathBuf> {
    let spec = match explicit {
        Some(p) => p.display().to_string(),
        None => match std::env::var(MINILM_ENV) {
            Ok(dir) if !dir.is_empty() => dir,
            _ => MINILM_HUB.to_string(),
        },
    };
    let parsed = crate::hub::ModelSpec::parse(&spec)?;
    let files = crate::hub::resolve(&parsed, &ENCODER_FILES).map_err(|e| {
        NnError::Invalid(format!(
            "text encoder: {e} (pass --text-encoder DIR, set {MINILM_ENV}, or run \
             scripts/fetch-minilm.sh)"
        ))
    })?;
    Ok(files.dir)
}

/// The encoder's token embeddings, rebuilt from `embeddings.*`.
struct Embeddings {
    word: Embedding,
    position: Embedding,
    token_type: Embedding,
    norm: LayerNorm,
}

impl Embeddings {
    fn new(cfg: &BertConfig, vb: VarBuilder) -> Result<Self> {
        let emb = |name: &str, n: usize| -> Result<Embedding> {
            Ok(Embedding::new(
                vb.pp(name).get((n, cfg.hidden_size), "weight")?,
                cfg.hidden_size,
            ))
        };
        Ok(Embeddings {
            word: emb("word_embeddings", cfg.vocab_size)?,
            position: emb("position_embeddings", cfg.max_position_embeddings)?,
            token_type: emb("token_type_embeddings", cfg.type_vocab_size)?,
            norm: LayerNorm::new(cfg.hidden_size, cfg.layer_norm_eps, vb.pp("LayerNorm"))?,
        })
    }
}

/// MiniLM (or any BERT checkpoint of the same layout) plus a soft prompt.
pub struct TextEncoder {
    pub config: BertConfig,
    embeddings: Embeddings,
    encoder: Encoder,
    tokenizer: Tokenizer,
    /// `(P, hidden)`, the only trainable tensor; `None` when P = 0.
    prompt: Option<Tensor>,
    /// Word tokens kept per sentence (the rest are cut).
    max_word_tokens: usize,
    device: Device,
}

impl TextEncoder {
    /// Loads the frozen encoder from `dir` and takes the prompt (`prompt_len` x hidden) from
    /// `trainable` (a VarMap-backed builder, so it trains).
    pub fn load(dir: &Path, prompt_len: usize, trainable: VarBuilder) -> Result<Self> {
        let config: BertConfig = crate::error::read_json(&dir.join("config.json"))?;
        let weights = dir.join("model.safetensors");
        // Safe: the file is only read; a concurrent writer would be a user error.
        let frozen =
            unsafe { VarBuilder::from_mmaped_safetensors(&[&weights], DType::F32, trainable.device())? };
        let frozen = if frozen.contains_tensor("bert.embeddings.word_embeddings.weight") {
            frozen.pp("bert")
        } else {
            frozen
        };
        let mut tokenizer = Tokenizer::from_file(dir.join("tokenizer.json")).map_err(|e| NnError::Model {
            model: dir.join("tokenizer.json").display().to_string(),
            message: e.to_string(),
        })?;
        // The checkpoint's file pads every sentence to 128; batches are padded here.
        tokenizer.with_padding(None);
        tokenizer
            .with_truncation(None)
            .map_err(|e| NnError::Invalid(format!("tokenizer: {e}")))?;
        Self::from_parts(config, frozen, tokenizer, prompt_len, trainable)
    }

    pub fn from_parts(
        config: BertConfig,
        frozen: VarBuilder,
        tokenizer: Tokenizer,
        prompt_len: usize,
        trainable: VarBuilder,
    ) -> Result<Self> {
        let embeddings = Embeddings::new(&config, frozen.pp("embeddings"))
            .map_err(|e| NnError::Invalid(format!("text encoder embeddings: {e}")))?;
        let encoder = Encoder::new(&config, frozen.pp("encoder"))?;
        let prompt = if prompt_len > 0 {
            let init = candle_nn::Init::Randn {
                mean: 0.0,
                stdev: 0.02,
            };
            Some(trainable.get_with_hints((prompt_len, config.hidden_size), "soft_prompt", init)?)
        } else {
            None
        };
        Ok(TextEncoder {
            config,
            embeddings,
            encoder,
            tokenizer,
            prompt,
            max_word_tokens: MAX_WORD_TOKENS,
            device: trainable.device().clone(),
        })
    }

    /// The frozen encoder alone (no soft prompt) on the CPU, as a sentence embedder.
    pub fn load_frozen(dir: &Path) -> Result<Self> {
        let varmap = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        Self::load(dir, 0, vb)
    }

    /// Keeps `n` word tokens per sentence instead of [`MAX_WORD_TOKENS`].
    pub fn with_max_word_tokens(mut self, n: usize) -> Self {
        self.max_word_tokens = n.max(1);
        self
    }

    pub fn hidden_size(&self) -> usize {
        self.config.hidden_size
    }

    pub fn prompt_len(&self) -> usize {
        self.prompt.as_ref().map_or(0, |p| p.dims()[0])
    }

    /// Token ids of a sentence: `[CLS] words.. [SEP]`, words cut at [`MAX_WORD_TOKENS`]
    /// (or what [`Self::with_max_word_tokens`] set).
    pub fn tokenize(&self, text: &str) -> Result<Vec<u32>> {
        let enc = self
            .tokenizer
            .encode(text, true)
            .map_err(|e| NnError::Invalid(format!("tokenizing {text:?}: {e}")))?;
        let mut ids = enc.get_ids().to_vec();
        if ids.len() > self.max_word_tokens + 2 {
            let sep = *ids.last().expect("non-empty");
            ids.truncate(self.max_word_tokens + 1);
            ids.push(sep);
        }
        if ids.len() < 2 {
            return Err(NnError::Invalid(format!(
                "the text encoder's tokenizer adds no [CLS]/[SEP] to {text:?}"
            )));
        }
        Ok(ids)
    }

    /// Sentence features `(N, hidden)`, L2-normalised, with the soft prompt.
    pub fn encode(&self, texts: &[String]) -> Result<Tensor> {
        let ids: Vec<Vec<u32>> = texts.iter().map(|t| self.tokenize(t)).collect::<Result<_>>()?;
        self.encode_ids(&ids, true)
    }

    /// The frozen encoder's features, without the soft prompt (constants: detached).
    pub fn encode_plain(&self, texts: &[String]) -> Result<Tensor> {
        let ids: Vec<Vec<u32>> = texts.iter().map(|t| self.tokenize(t)).collect::<Result<_>>()?;
        Ok(self.encode_ids(&ids, false)?.detach())
    }

    /// [`Self::encode_plain`] of many texts as host rows, in chunks of similar length
    /// (padding costs as much as words); `progress(done)` after each chunk.
    pub fn encode_plain_rows(&self, texts: &[String], progress: &dyn Fn(usize)) -> Result<Vec<Vec<f32>>> {
        let ids: Vec<Vec<u32>> = texts.iter().map(|t| self.tokenize(t)).collect::<Result<_>>()?;
        let mut order: Vec<usize> = (0..ids.len()).collect();
        order.sort_by_key(|&i| ids[i].len());
        let mut rows = vec![Vec::new(); ids.len()];
        let mut done = 0;
        for chunk in order.chunks(64) {
            let batch: Vec<Vec<u32>> = chunk.iter().map(|&i| ids[i].clone()).collect();
            let out = self.encode_ids(&batch, false)?.to_vec2::<f32>()?;
            for (&i, row) in chunk.iter().zip(out) {
                rows[i] = row;
            }
            done += chunk.len();
            progress(done);
        }
        Ok(rows)
    }

    pub fn encode_ids(&self, ids: &[Vec<u32>], with_prompt: bool) -> Result<Tensor> {
        let n = ids.len();
        if n == 0 {
            return Ok(Tensor::zeros((0, self.hidden_size()), DType::F32, &self.device)?);
        }
        let (out, pool_t) = self.hidden_states(ids, with_prompt)?;
        let summed = out.broadcast_mul(&pool_t)?.sum(1)?;
        let counts = pool_t.sum(1)?;
        let mean = summed.broadcast_div(&counts)?;
        let norm = mean
            .sqr()?
            .sum_keepdim(D::Minus1)?
            .sqrt()?
            .clamp(1e-12, f64::MAX)?;
        Ok(mean.broadcast_div(&norm)?)
    }

    /// The frozen encoder's last hidden states per token (no soft prompt; detached),
    /// `[CLS] words.. [SEP]` cut or padded to `tokens`: `(N, tokens, hidden)` and an
    /// additive mask `(N, tokens)`, 0 for a real token and -1e4 for padding (PerAct's
    /// language tokens; sentence-transformers' `output_value="token_embeddings"`).
    pub fn encode_tokens(&self, texts: &[String], tokens: usize) -> Result<(Tensor, Tensor)> {
        let n = texts.len();
        let h = self.hidden_size();
        if n == 0 || tokens == 0 {
            return Ok((
                Tensor::zeros((n, tokens, h), DType::F32, &self.device)?,
                Tensor::zeros((n, tokens), DType::F32, &self.device)?,
            ));
        }
        let ids: Vec<Vec<u32>> = texts.iter().map(|t| self.tokenize(t)).collect::<Result<_>>()?;
        let (out, _) = self.hidden_states(&ids, false)?;
        let len = out.dim(1)?;
        let out = if len >= tokens {
            out.narrow(1, 0, tokens)?
        } else {
            Tensor::cat(
                &[
                    &out,
                    &Tensor::zeros((n, tokens - len, h), DType::F32, &self.device)?,
                ],
                1,
            )?
        };
        let real: Vec<f32> = ids
            .iter()
            .flat_map(|s| (0..tokens).map(move |j| f32::from(u8::from(j < s.len()))))
            .collect();
        let real = Tensor::from_vec(real, (n, tokens), &self.device)?;
        // Padding positions hold zeros (the encoder's states there are meaningless).
        let out = out.broadcast_mul(&real.unsqueeze(2)?)?.detach();
        Ok((out, ((real - 1.0)? * 1e4)?))
    }

    /// The encoder's output `(N, L, hidden)` and the pooling weights `(N, L, 1)` (1 on the
    /// sentence's own tokens).
    fn hidden_states(&self, ids: &[Vec<u32>], with_prompt: bool) -> Result<(Tensor, Tensor)> {
        let n = ids.len();
        let prompt = if with_prompt { self.prompt.as_ref() } else { None };
        let p = prompt.map_or(0, |t| t.dims()[0]);
        let words = ids.iter().map(Vec::len).max().unwrap_or(2);
        let len = words + p;
        if len > self.config.max_position_embeddings {
            return Err(NnError::Invalid(format!(
                "{len} tokens exceed the text encoder's {} positions",
                self.config.max_position_embeddings
            )));
        }
        // Sequence layout: [CLS] prompt.. rest.. padding; `pool` marks the sentence tokens.
        let mut flat = vec![0u32; n * words];
        let mut mask = vec![0f32; n * len];
        let mut pool = vec![0f32; n * len];
        for (i, s) in ids.iter().enumerate() {
            flat[i * words..i * words + s.len()].copy_from_slice(s);
            for j in 0..len {
                let in_prompt = j >= 1 && j <= p;
                let word = if j == 0 {
                    Some(0)
                } else if in_prompt {
                    None
                } else {
                    Some(j - p)
                };
                let real = word.is_none_or(|w| w < s.len());
                if real {
                    mask[i * len + j] = 1.0;
                    if !in_prompt {
                        pool[i * len + j] = 1.0;
                    }
                }
            }
        }
        let ids_t = Tensor::from_vec(flat, (n, words), &self.device)?;
        let word_emb = self.embeddings.word.forward(&ids_t)?;
        let tokens = match prompt {
            Some(prompt) => {
                let cls = word_emb.narrow(1, 0, 1)?;
                let rest = word_emb.narrow(1, 1, words - 1)?;
                let prompt = prompt.unsqueeze(0)?.broadcast_as((n, p, self.hidden_size()))?;
                Tensor::cat(&[&cls, &prompt, &rest], 1)?
            }
            None => word_emb,
        };
        let positions = Tensor::arange(0u32, len as u32, &self.device)?;
        let pos = self.embeddings.position.forward(&positions)?.unsqueeze(0)?;
        let types = Tensor::zeros(len, DType::U32, &self.device)?;
        let typ = self.embeddings.token_type.forward(&types)?.unsqueeze(0)?;
        let hidden = tokens.broadcast_add(&pos)?.broadcast_add(&typ)?;
        let hidden = self.embeddings.norm.forward(&hidden)?;
        let mask_t = Tensor::from_vec(mask, (n, len), &self.device)?;
        // (B, 1, 1, L) additive mask, as BertModel builds it: (1 - m) * f32::MIN.
        let additive = ((1.0 - mask_t)? * f64::from(f32::MIN))?
            .unsqueeze(1)?
            .unsqueeze(1)?;
        let out = self.encoder.forward(&hidden, &additive)?;
        let pool_t = Tensor::from_vec(pool, (n, len, 1), &self.device)?;
        Ok((out, pool_t))
    }
}

impl TextEncoder {
    /// The frozen word-embedding table (tests check that no gradient reaches it).
    pub fn word_embeddings(&self) -> &Tensor {
        self.embeddings.word.embeddings()
    }

    /// The soft prompt, if any.
    pub fn soft_prompt(&self) -> Option<&Tensor> {
        self.prompt.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_nn::VarMap;

    fn tiny(dir: &Path) {
        tiny::write_tiny_bert(dir, &["grasp", "the", "handle", "pull", "drawer", "open"], 3).unwrap();
    }

    fn encoder(dir: &Path, prompt: usize, varmap: &VarMap) -> TextEncoder {
        let vb = VarBuilder::from_varmap(varmap, DType::F32, &Device::Cpu);
        TextEncoder::load(dir, prompt, vb.pp("text")).unwrap()
    }

    #[test]
    fn features_are_unit_rows_and_padding_does_not_change_them() {
        let dir = tempfile::tempdir().unwrap();
        tiny(dir.path());
        let varmap = VarMap::new();
        let enc = encoder(dir.path(), 4, &varmap);
        let short = "grasp the handle".to_string();
        let long = "pull the drawer open the drawer the handle".to_string();
        let both = enc.encode(&[short.clone(), long]).unwrap();
        assert_eq!(both.dims(), &[2, tiny::HIDDEN]);
        let norms = both.sqr().unwrap().sum(1).unwrap().to_vec1::<f32>().unwrap();
        assert!(norms.iter().all(|n| (n - 1.0).abs() < 1e-5));
        // A sentence's feature does not depend on what it is batched with (padding is masked).
        let alone = enc.encode(&[short]).unwrap();
        let diff = (both.get(0).unwrap() - alone.get(0).unwrap())
            .unwrap()
            .abs()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(diff < 1e-5, "{diff}");
        assert_eq!(enc.tokenize("grasp the handle").unwrap(), vec![2, 4, 5, 6, 3]);
    }

    #[test]
    fn token_features_are_the_sentence_tokens_padded_and_masked() {
        let dir = tempfile::tempdir().unwrap();
        tiny(dir.path());
        let varmap = VarMap::new();
        let enc = encoder(dir.path(), 0, &varmap);
        let texts = ["grasp the handle".to_string(), "pull".to_string()];
        let (tokens, mask) = enc.encode_tokens(&texts, 4).unwrap();
        assert_eq!(tokens.dims(), &[2, 4, tiny::HIDDEN]);
        // [CLS] grasp the handle [SEP] cut to 4; [CLS] pull [SEP] padded by one.
        assert_eq!(
            mask.to_vec2::<f32>().unwrap(),
            vec![vec![0.0, 0.0, 0.0, 0.0], vec![0.0, 0.0, 0.0, -1e4]]
        );
        let pad = tokens
            .get(1)
            .unwrap()
            .get(3)
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap();
        assert_eq!(pad.to_scalar::<f32>().unwrap(), 0.0);
        // A text's tokens do not depend on its batch (the encoder masks padding), and the
        // mean of its real tokens' states, normalised, is its sentence feature.
        let (alone, _) = enc.encode_tokens(&texts[1..], 3).unwrap();
        let max_diff = |a: &Tensor, b: &Tensor| -> f32 {
            (a - b)
                .unwrap()
                .abs()
                .unwrap()
                .max_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
        };
        let own = alone.get(0).unwrap();
        let d = max_diff(&tokens.get(1).unwrap().narrow(0, 0, 3).unwrap(), &own);
        assert!(d < 1e-5, "{d}");
        let mean = own.mean(0).unwrap();
        let norm = mean.sqr().unwrap().sum_all().unwrap().sqrt().unwrap();
        let mean = mean.broadcast_div(&norm).unwrap();
        let feature = enc.encode_plain(&texts[1..]).unwrap().get(0).unwrap();
        let d = max_diff(&mean, &feature);
        assert!(d < 1e-5, "{d}");
    }

    #[test]
    fn gradients_reach_the_soft_prompt_and_not_the_frozen_encoder() {
        let dir = tempfile::tempdir().unwrap();
        tiny(dir.path());
        let varmap = VarMap::new();
        let enc = encoder(dir.path(), 4, &varmap);
        // The only trainable tensor of the text encoder is the prompt.
        let names: Vec<String> = varmap.data().lock().unwrap().keys().cloned().collect();
        assert_eq!(names, vec!["text.soft_prompt".to_string()]);
        // Seeded, as training does (candle's own init draws from an unseeded RNG).
        crate::init::init_varmap(&varmap, 7).unwrap();
        let out = enc
            .encode(&["grasp the handle".to_string(), "pull".to_string()])
            .unwrap();
        // Not a constant target: the rows come out of a LayerNorm (zero mean), so the
        // sum of their entries is 0 whatever the prompt, and its gradient is round-off.
        let (n, h) = out.dims2().unwrap();
        let target = Tensor::arange(0f32, (n * h) as f32, &Device::Cpu)
            .unwrap()
            .reshape((n, h))
            .unwrap();
        let loss = (out * target).unwrap().sum_all().unwrap();
        let grads = loss.backward().unwrap();
        let g = grads
            .get(enc.soft_prompt().unwrap())
            .expect("the prompt gets a gradient");
        let g_sum = g.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(
            g_sum > 1e-4,
            "gradient of the prompt: {g_sum} (round-off, not a gradient)"
        );
        assert!(grads.get(enc.word_embeddings()).is_none());
        // Changing the prompt changes the features.
        let before = enc.encode(&["grasp".to_string()]).unwrap();
        let var = varmap.data().lock().unwrap()["text.soft_prompt"].clone();
        // Not a constant shift: LayerNorm removes those.
        let (p, h) = var.as_tensor().dims2().unwrap();
        let ramp = Tensor::arange(0f32, (p * h) as f32, &Device::Cpu)
            .unwrap()
            .reshape((p, h))
            .unwrap();
        var.set(&(ramp * 0.1).unwrap().sin().unwrap()).unwrap();
        let after = enc.encode(&["grasp".to_string()]).unwrap();
        let d = (before - after)
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(d > 1e-3);
    }

    #[test]
    fn a_missing_encoder_folder_is_a_clear_error() {
        let err = locate(Some(Path::new("/nonexistent/minilm")))
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("/nonexistent/minilm") && err.contains("--text-encoder"),
            "{err}"
        );
    }
}
