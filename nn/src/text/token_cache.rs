//! The frozen encoder's token states of texts a trainer asks for again and again (PerAct's
//! goals and step references: a few thousand texts over a run of 256,000 samples).

use std::collections::HashMap;
use std::sync::Mutex;

use candle_core::Tensor;

use super::TextEncoder;
use crate::error::Result;

/// Token states and masks (as [`TextEncoder::encode_tokens`]) kept per text. Each text is
/// encoded alone the first time it is asked for, so its states never depend on the batch
/// that asked first (no padding from other texts): a run's bytes stay the same whichever
/// data-parallel shard gets there first.
#[derive(Default)]
pub struct TokenCache {
    kept: Mutex<HashMap<(usize, String), (Tensor, Tensor)>>,
}

impl TokenCache {
    pub fn new() -> Self {
        Self::default()
    }

    /// `(N, tokens, hidden)` states and `(N, tokens)` additive mask of `texts`.
    pub fn encode(&self, encoder: &TextEncoder, texts: &[String], tokens: usize) -> Result<(Tensor, Tensor)> {
        let missing: Vec<String> = {
            let kept = self.kept.lock().expect("token cache lock");
            let mut seen = std::collections::HashSet::new();
            texts
                .iter()
                .filter(|t| !kept.contains_key(&(tokens, (*t).clone())) && seen.insert(t.as_str()))
                .cloned()
                .collect()
        };
        // Encoded outside the lock, so shards wait only for the map.
        for text in missing {
            let encoded = encoder.encode_tokens(std::slice::from_ref(&text), tokens)?;
            self.kept
                .lock()
                .expect("token cache lock")
                .insert((tokens, text), encoded);
        }
        let kept = self.kept.lock().expect("token cache lock");
        let rows: Vec<&(Tensor, Tensor)> = texts.iter().map(|t| &kept[&(tokens, t.clone())]).collect();
        if rows.is_empty() {
            return encoder.encode_tokens(texts, tokens);
        }
        let states: Vec<&Tensor> = rows.iter().map(|r| &r.0).collect();
        let masks: Vec<&Tensor> = rows.iter().map(|r| &r.1).collect();
        Ok((Tensor::cat(&states, 0)?, Tensor::cat(&masks, 0)?))
    }

    /// How many texts it holds.
    pub fn len(&self) -> usize {
        self.kept.lock().expect("token cache lock").len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kept_states_are_each_texts_own_whatever_it_was_asked_with() {
        let dir = std::env::temp_dir().join(format!("nrvlm-token-cache-{}", std::process::id()));
        let words = ["push", "the", "red", "button", "open", "drawer", "now", "please"];
        crate::text::tiny::write_tiny_bert(&dir, &words, 0).unwrap();
        let encoder = TextEncoder::load_frozen(&dir).unwrap();
        let texts: Vec<String> = [
            "push the red button",
            "open the drawer now please",
            "push the red button",
        ]
        .map(String::from)
        .to_vec();
        let cache = TokenCache::new();
        let (states, mask) = cache.encode(&encoder, &texts, 6).unwrap();
        assert_eq!(states.dims(), &[3, 6, encoder.hidden_size()]);
        assert_eq!(mask.dims(), &[3, 6]);
        assert_eq!(cache.len(), 2);
        // Each row is the text encoded alone, and the cache answers with the same bytes.
        for (i, t) in texts.iter().enumerate() {
            let (alone, alone_mask) = encoder.encode_tokens(std::slice::from_ref(t), 6).unwrap();
            let row = states.narrow(0, i, 1).unwrap();
            assert_eq!(
                row.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
                alone.flatten_all().unwrap().to_vec1::<f32>().unwrap()
            );
            assert_eq!(
                mask.narrow(0, i, 1)
                    .unwrap()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap(),
                alone_mask.flatten_all().unwrap().to_vec1::<f32>().unwrap()
            );
        }
        let (again, _) = cache.encode(&encoder, &texts[1..], 6).unwrap();
        assert_eq!(
            again.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            states
                .narrow(0, 1, 2)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
