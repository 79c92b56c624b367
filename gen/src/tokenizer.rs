//! Word-level tokenizers trained with the `tokenizers` crate, and the detokenisation our
//! decoders use (no space before punctuation).

use std::path::Path;

use tokenizers::models::wordlevel::{WordLevel, WordLevelTrainer};
use tokenizers::pre_tokenizers::whitespace::Whitespace;
use tokenizers::{AddedToken, Tokenizer};

use crate::error::{GenError, Result};

pub const PAD: &str = "[PAD]";
pub const UNK: &str = "[UNK]";
pub const BOS: &str = "[BOS]";
pub const EOS: &str = "[EOS]";

fn tk_err(what: &str) -> impl FnOnce(tokenizers::Error) -> GenError + '_ {
    move |e| GenError::Invalid(format!("{what}: {e}"))
}

/// Trains a word-level vocabulary (Whitespace pre-tokenizer: words and punctuation runs) on
/// `texts`; `specials` come first, in order, with ids 0, 1, ...
pub fn train_word_level<'a>(
    texts: impl Iterator<Item = &'a str> + Send,
    specials: &[&str],
    min_frequency: u64,
) -> Result<Tokenizer> {
    let specials: Vec<AddedToken> = specials
        .iter()
        .map(|s| AddedToken::from(s.to_string(), true))
        .collect();
    let mut trainer = WordLevelTrainer::builder()
        .min_frequency(min_frequency)
        .show_progress(false)
        .special_tokens(specials.clone())
        .build()
        .map_err(|e| GenError::Invalid(format!("tokenizer trainer: {e}")))?;
    let model = WordLevel::builder()
        .unk_token(UNK.to_string())
        .build()
        .map_err(tk_err("word-level model"))?;
    let mut tokenizer = Tokenizer::new(model);
    tokenizer.with_pre_tokenizer(Some(Whitespace {}));
    let mut wrapped: tokenizers::models::TrainerWrapper = std::mem::take(&mut trainer).into();
    tokenizer
        .train(&mut wrapped, texts)
        .map_err(tk_err("training the tokenizer"))?;
    tokenizer.add_special_tokens(&specials);
    Ok(tokenizer)
}

pub fn load(path: &Path) -> Result<Tokenizer> {
    Tokenizer::from_file(path).map_err(|e| GenError::Model {
        model: path.display().to_string(),
        message: format!("reading tokenizer: {e}"),
    })
}

pub fn save(tokenizer: &Tokenizer, path: &Path) -> Result<()> {
    let json = tokenizer
        .to_string(true)
        .map_err(|e| GenError::Invalid(format!("serialising tokenizer: {e}")))?;
    Ok(nrvlm_core::fs::write_atomic(path, json.as_bytes())?)
}

pub fn token_id(tokenizer: &Tokenizer, token: &str) -> Result<u32> {
    tokenizer
        .token_to_id(token)
        .ok_or_else(|| GenError::Invalid(format!("tokenizer has no token {token}")))
}

pub fn encode(tokenizer: &Tokenizer, text: &str) -> Result<Vec<u32>> {
    Ok(tokenizer
        .encode(text, false)
        .map_err(tk_err("encoding"))?
        .get_ids()
        .to_vec())
}

/// Decodes ids (skipping special tokens) and joins words the way text is written.
pub fn decode(tokenizer: &Tokenizer, ids: &[u32]) -> Result<String> {
    let mut words = Vec::new();
    for &id in ids {
        if let Some(tok) = tokenizer.id_to_token(id) {
            if tok.starts_with('[') && tok.ends_with(']') && tok.len() > 2 || tok.starts_with("<|") {
                continue;
            }
            words.push(tok);
        }
    }
    Ok(detokenize(&words))
}

/// Joins tokens with spaces except before closing punctuation and after opening brackets.
pub fn detokenize(words: &[String]) -> String {
    let mut out = String::new();
    for w in words {
        let closing = w
            .chars()
            .all(|c| matches!(c, '.' | ',' | ';' | ':' | '!' | '?' | ')' | ']' | '%' | '\''));
        // "drawer ' s" -> "drawer's": nothing after an apostrophe either.
        if !out.is_empty() && !closing && !out.ends_with(['(', '[', '\'']) {
            out.push(' ');
        }
        out.push_str(w);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trains_encodes_and_decodes() {
        let texts = [
            "Grasp the handle.",
            "Pull the handle, slowly.",
            "Grasp it.",
            "the drawer's knob",
        ];
        let tok = train_word_level(texts.iter().copied(), &[PAD, UNK, BOS, EOS], 1).unwrap();
        assert_eq!(token_id(&tok, PAD).unwrap(), 0);
        assert_eq!(token_id(&tok, EOS).unwrap(), 3);
        let ids = encode(&tok, "Pull the handle.").unwrap();
        assert_eq!(ids.len(), 4);
        assert_eq!(decode(&tok, &ids).unwrap(), "Pull the handle.");
        let ids = encode(&tok, "the drawer's knob").unwrap();
        assert_eq!(decode(&tok, &ids).unwrap(), "the drawer's knob");
        let unk = encode(&tok, "Twist").unwrap();
        assert_eq!(unk, [token_id(&tok, UNK).unwrap()]);
        let again = train_word_level(texts.iter().copied(), &[PAD, UNK, BOS, EOS], 1).unwrap();
        assert_eq!(tok.to_string(false).unwrap(), again.to_string(false).unwrap());
    }
}
