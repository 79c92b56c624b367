//! Embedding similarity: the cosine between sentence embeddings of a hypothesis and its
//! references, best over the references, as a score in [-100, 100] (in practice 0-100).
//!
//! The embeddings are sentence-transformers' for all-MiniLM-L6-v2 (mean pooling over the
//! sentence's tokens, L2 normalisation, at most 256 tokens), computed by
//! [`nrvlm_nn::text::TextEncoder`] (tested against that library to 1e-4). The model is
//! found the way the policy finds it: an explicit folder, else `NRVLM_MINILM_DIR`, else
//! the Hugging Face cache / hub. Unlike BLEU it sees meaning: "drag it back toward
//! yourself" is close to "pull the drawer open".
//!
//! Per segment the statistics are `[best cosine, 1]`; the corpus score is 100 x their
//! ratio (the mean best cosine), so bootstrap and paired tests work as for every metric.
//! An empty (or whitespace-only) hypothesis scores 0 rather than the cosine of the
//! encoder's empty sentence; a segment without references scores 0 too.

use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

use nrvlm_nn::text::{TextEncoder, SENTENCE_TRANSFORMERS_WORD_TOKENS};

use crate::error::{MetricsError, Result};
use crate::metric::{Corpus, Metric};
use crate::signature::{RefCount, Signature};

/// Sentence-embedding cosine similarity (see the module docs).
pub struct EmbeddingSimilarity {
    encoder: TextEncoder,
    /// The first 16 hex digits of the weights' sha256: the signature's `model` field.
    weights_sha: String,
    /// Unit embeddings of the texts seen so far.
    cache: Mutex<HashMap<String, Arc<Vec<f32>>>>,
}

fn nn_error(e: nrvlm_nn::NnError) -> MetricsError {
    MetricsError::Input {
        message: format!("embedding similarity: {e}"),
    }
}

impl EmbeddingSimilarity {
    /// The encoder in `explicit`, else `NRVLM_MINILM_DIR`, else the hub's
    /// `sentence-transformers/all-MiniLM-L6-v2`.
    pub fn locate(explicit: Option<&Path>) -> Result<Self> {
        let dir = nrvlm_nn::text::locate(explicit).map_err(nn_error)?;
        Self::load(&dir)
    }

    /// The encoder in `dir` (`config.json`, `tokenizer.json`, `model.safetensors`).
    pub fn load(dir: &Path) -> Result<Self> {
        let encoder = TextEncoder::load_frozen(dir)
            .map_err(nn_error)?
            .with_max_word_tokens(SENTENCE_TRANSFORMERS_WORD_TOKENS);
        let sha = nrvlm_nn::hub::sha256_file(&dir.join("model.safetensors")).map_err(nn_error)?;
        Ok(EmbeddingSimilarity {
            encoder,
            weights_sha: sha[..16].to_string(),
            cache: Mutex::new(HashMap::new()),
        })
    }

    /// Encodes every text not yet cached, in length-sorted batches (much faster than
    /// one by one; [`Metric::prepare`] does this for a corpus).
    pub fn prepare_texts(&self, texts: &[&str]) -> Result<()> {
        let missing: Vec<String> = {
            let cache = self.cache.lock().expect("cache lock");
            let mut seen = std::collections::BTreeSet::new();
            texts
                .iter()
                .filter(|t| !t.trim().is_empty() && !cache.contains_key(**t) && seen.insert(**t))
                .map(|t| t.to_string())
                .collect()
        };
        if missing.is_empty() {
            return Ok(());
        }
        // Batches of texts of one token length: no padding; the batch size still moves
        // an embedding by float rounding (the same inputs give the same bytes).
        let mut by_length: std::collections::BTreeMap<usize, Vec<(String, Vec<u32>)>> = Default::default();
        for text in missing {
            let ids = self.encoder.tokenize(&text).map_err(nn_error)?;
            by_length.entry(ids.len()).or_default().push((text, ids));
        }
        for group in by_length.into_values() {
            for chunk in group.chunks(64) {
                let ids: Vec<Vec<u32>> = chunk.iter().map(|(_, ids)| ids.clone()).collect();
                let rows = self
                    .encoder
                    .encode_ids(&ids, false)
                    .and_then(|t| Ok(t.to_vec2::<f32>()?))
                    .map_err(nn_error)?;
                let mut cache = self.cache.lock().expect("cache lock");
                for ((text, _), row) in chunk.iter().zip(rows) {
                    cache.insert(text.clone(), Arc::new(row));
                }
            }
        }
        Ok(())
    }

    /// The unit embedding of `text`, encoding it if it is not cached.
    fn embedding(&self, text: &str) -> Result<Arc<Vec<f32>>> {
        if let Some(e) = self.cache.lock().expect("cache lock").get(text) {
            return Ok(e.clone());
        }
        self.prepare_texts(&[text])?;
        Ok(self.cache.lock().expect("cache lock")[text].clone())
    }

    /// The best cosine of `hypothesis` against `references` (0 when either side is empty).
    pub fn similarity(&self, hypothesis: &str, references: &[&str]) -> Result<f64> {
        let refs: Vec<&str> = references
            .iter()
            .copied()
            .filter(|r| !r.trim().is_empty())
            .collect();
        if hypothesis.trim().is_empty() || refs.is_empty() {
            return Ok(0.0);
        }
        let h = self.embedding(hypothesis)?;
        let mut best = f64::NEG_INFINITY;
        for r in refs {
            let e = self.embedding(r)?;
            let dot: f64 = h
                .iter()
                .zip(e.iter())
                .map(|(a, b)| f64::from(*a) * f64::from(*b))
                .sum();
            best = best.max(dot);
        }
        Ok(best)
    }
}

impl Metric for EmbeddingSimilarity {
    fn name(&self) -> String {
        "EmbSim".into()
    }

    /// # Panics
    /// If a text cannot be tokenised or encoded (an encoder failure, not an input
    /// property): call [`Metric::prepare`] first to get it as an error.
    fn segment_statistics(&self, hypothesis: &str, references: &[&str]) -> Vec<f64> {
        let s = self
            .similarity(hypothesis, references)
            .unwrap_or_else(|e| panic!("{e}"));
        vec![s, 1.0]
    }

    fn score_from_statistics(&self, statistics: &[f64]) -> f64 {
        match statistics {
            [sum, n] if *n > 0.0 => 100.0 * sum / n,
            _ => 0.0,
        }
    }

    /// Encodes every text of `corpus` not yet cached (scoring without it encodes texts
    /// one at a time as they come).
    fn prepare(&self, corpus: &Corpus) -> Result<()> {
        let texts: Vec<&str> = corpus
            .hypotheses
            .iter()
            .chain(corpus.references.iter().flatten())
            .map(String::as_str)
            .collect();
        self.prepare_texts(&texts)
    }

    fn signature(&self, nrefs: RefCount) -> Signature {
        Signature::new(nrefs, concat!("nrvlm-metrics-", env!("CARGO_PKG_VERSION")))
            .with("metric", "m", "embedding")
            .with("model", "mod", format!("sha256:{}", self.weights_sha))
            .with("pool", "p", "mean")
            .with("refs", "r", "max")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> (tempfile::TempDir, EmbeddingSimilarity) {
        let dir = tempfile::tempdir().unwrap();
        nrvlm_nn::text::tiny::write_tiny_bert(
            dir.path(),
            &[
                "grasp", "the", "handle", "pull", "drawer", "open", "push", "button",
            ],
            1,
        )
        .unwrap();
        let m = EmbeddingSimilarity::load(dir.path()).unwrap();
        (dir, m)
    }

    #[test]
    fn identical_text_scores_100_and_the_best_reference_counts() {
        let (_dir, m) = tiny();
        let same = m.similarity("grasp the handle", &["grasp the handle"]).unwrap();
        assert!((same - 1.0).abs() < 1e-5, "{same}");
        let other = m.similarity("grasp the handle", &["push button"]).unwrap();
        assert!(other < 0.999, "{other}");
        let best = m
            .similarity("grasp the handle", &["push button", "grasp the handle"])
            .unwrap();
        assert!((best - 1.0).abs() < 1e-5);
        assert_eq!(m.similarity("  ", &["grasp the handle"]).unwrap(), 0.0);
        assert_eq!(m.similarity("grasp", &[""]).unwrap(), 0.0);
    }

    #[test]
    fn corpus_score_is_the_mean_best_cosine_and_batching_changes_only_rounding() {
        let (_dir, m) = tiny();
        let corpus = Corpus {
            hypotheses: vec!["grasp the handle".into(), "pull the drawer open".into()],
            references: vec![
                vec!["grasp the handle".into(), "push button".into()],
                vec!["open the drawer".into()],
            ],
        };
        let lazy = crate::corpus_score(&m, &corpus);
        let (_dir2, m2) = tiny();
        m2.prepare(&corpus).unwrap();
        let prepared = crate::corpus_score(&m2, &corpus);
        assert!((lazy - prepared).abs() < 1e-4, "{lazy} {prepared}");
        let second = m
            .similarity("pull the drawer open", &["open the drawer"])
            .unwrap();
        assert!((lazy - 100.0 * (1.0 + second) / 2.0).abs() < 1e-3, "{lazy}");
        let sig = m.signature(corpus.ref_count()).to_string();
        assert!(
            sig.starts_with("nrefs:var|metric:embedding|model:sha256:"),
            "{sig}"
        );
    }

    #[test]
    fn a_missing_model_is_a_one_line_error() {
        let err = EmbeddingSimilarity::locate(Some(Path::new("/nonexistent/minilm")))
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("/nonexistent/minilm") && !err.contains('\n'),
            "{err}"
        );
    }
}
