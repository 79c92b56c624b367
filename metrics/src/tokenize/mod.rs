//! Tokenizers, kept apart from the metrics that use them (as sacrebleu does).
//!
//! Each returns the tokenised line as one string; metrics split it on
//! Python whitespace.

mod intl;
pub mod tercom;
mod tok13a;

use std::fmt;
use std::str::FromStr;

use crate::error::MetricsError;

pub use intl::tokenize_intl;
pub use tok13a::tokenize_13a;

/// The BLEU tokenizers of sacrebleu that need no external model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BleuTokenizer {
    /// mteval-v13a, sacrebleu's default.
    #[default]
    T13a,
    /// mteval-v14 international (Unicode punctuation and symbols).
    Intl,
    /// Every character is a token.
    Char,
    /// The line as it is.
    None,
}

impl BleuTokenizer {
    /// The name sacrebleu prints in its signature.
    pub fn signature(self) -> &'static str {
        match self {
            BleuTokenizer::T13a => "13a",
            BleuTokenizer::Intl => "intl",
            BleuTokenizer::Char => "char",
            BleuTokenizer::None => "none",
        }
    }

    /// A string whose whitespace split gives the tokens of [`Self::tokenize`],
    /// skipping the final collapse (and any copy for `none`).
    pub fn tokenize_for_split(self, line: &str) -> std::borrow::Cow<'_, str> {
        match self {
            BleuTokenizer::T13a => tok13a::tokenize_13a_spaced(line).into(),
            BleuTokenizer::Intl => intl::tokenize_intl_spaced(line).into(),
            BleuTokenizer::Char => tokenize_char(line).into(),
            BleuTokenizer::None => line.into(),
        }
    }

    pub fn tokenize(self, line: &str) -> String {
        match self {
            BleuTokenizer::T13a => tokenize_13a(line),
            BleuTokenizer::Intl => tokenize_intl(line),
            BleuTokenizer::Char => tokenize_char(line),
            BleuTokenizer::None => line.to_string(),
        }
    }
}

impl FromStr for BleuTokenizer {
    type Err = MetricsError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "13a" => Ok(BleuTokenizer::T13a),
            "intl" => Ok(BleuTokenizer::Intl),
            "char" => Ok(BleuTokenizer::Char),
            "none" => Ok(BleuTokenizer::None),
            other => Err(MetricsError::UnknownOption {
                what: "tokenizer",
                value: other.to_string(),
                expected: "13a, intl, char, none",
            }),
        }
    }
}

impl fmt::Display for BleuTokenizer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.signature())
    }
}

/// sacrebleu `char`: `" ".join(line)`, every character separated by a space.
pub fn tokenize_char(line: &str) -> String {
    let mut out = String::with_capacity(line.len() * 2);
    for (i, c) in line.chars().enumerate() {
        if i > 0 {
            out.push(' ');
        }
        out.push(c);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn char_tokenizer_keeps_spaces_as_tokens_to_be_split() {
        assert_eq!(tokenize_char("ab c"), "a b   c");
    }

    #[test]
    fn unknown_tokenizer_is_an_error() {
        assert!("zh".parse::<BleuTokenizer>().is_err());
    }
}
