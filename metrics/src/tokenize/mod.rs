//! Tokenizers, kept apart from the metrics that use them (as sacrebleu does).
//!
//! Each returns the tokenised line as one string; [`BleuTokenizer::tokens`] gives the
//! same split on Python whitespace ([`Tokens`]), which is what the metrics count.

mod intl;
pub mod tercom;
mod tok13a;

use std::borrow::Cow;
use std::fmt;
use std::str::FromStr;

use crate::error::MetricsError;
use crate::pystr::py_split;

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

    /// The tokens of [`Self::tokenize`], as the whitespace split of its output (13a finds
    /// them while it rewrites the line; the others split their output).
    pub fn tokens(self, line: &str) -> Tokens<'_> {
        match self {
            BleuTokenizer::T13a => tok13a::tokens_13a(line),
            BleuTokenizer::Intl => Tokens::split(intl::tokenize_intl_spaced(line)),
            BleuTokenizer::Char => Tokens::split(tokenize_char(line)),
            BleuTokenizer::None => Tokens::split(line),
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

/// A tokenized line: a text and the byte ranges of its tokens in it (Python's
/// whitespace split of a tokenizer's output, without the collapse to one string).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Tokens<'a> {
    text: Cow<'a, str>,
    spans: Vec<(usize, usize)>,
}

impl<'a> Tokens<'a> {
    /// The tokens of `text` split on Python whitespace (`str.split()`).
    pub fn split(text: impl Into<Cow<'a, str>>) -> Self {
        let text = text.into();
        let mut spans = Vec::with_capacity(text.len() / 4 + 1);
        push_split_spans(&text, 0, &mut spans);
        Tokens { text, spans }
    }

    /// Tokens whose spans were found by a tokenizer (each a range of `text` on char
    /// boundaries).
    pub(crate) fn from_parts(text: String, spans: Vec<(usize, usize)>) -> Tokens<'static> {
        debug_assert!(spans
            .iter()
            .all(|&(a, b)| a < b && text.is_char_boundary(a) && text.is_char_boundary(b)));
        Tokens {
            text: text.into(),
            spans,
        }
    }

    /// The same tokens, owning their text.
    pub fn into_owned(self) -> Tokens<'static> {
        Tokens {
            text: Cow::Owned(self.text.into_owned()),
            spans: self.spans,
        }
    }

    pub fn len(&self) -> usize {
        self.spans.len()
    }

    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    /// The tokens in order.
    pub fn iter(&self) -> impl Iterator<Item = &str> + '_ {
        self.spans.iter().map(|&(a, b)| &self.text[a..b])
    }

    /// The tokens' bytes in order (no char-boundary checks, for hashing).
    pub(crate) fn byte_iter(&self) -> impl Iterator<Item = &[u8]> + '_ {
        let bytes = self.text.as_bytes();
        self.spans.iter().map(move |&(a, b)| &bytes[a..b])
    }
}

/// Appends the byte ranges of `text`'s whitespace tokens, offset by `base`.
fn push_split_spans(text: &str, base: usize, spans: &mut Vec<(usize, usize)>) {
    let origin = text.as_ptr() as usize;
    for token in py_split(text) {
        // Every token is a slice of `text`: its offset is the pointers' difference.
        let start = base + (token.as_ptr() as usize - origin);
        spans.push((start, start + token.len()));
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

    /// `tokens` splits what `tokenize` returns, for every tokenizer.
    #[test]
    fn tokens_are_the_split_of_the_tokenized_line() {
        let lines = [
            "",
            "   ",
            "Grasp the cup, then lift it 3-4 cm.",
            "a\u{a0}b\u{2009}(c)\u{3000}d\te &amp; f&quot;<skipped>é.",
            "x-\ny\nz 1.5,2 “quoted”…",
        ];
        for tokenizer in [
            BleuTokenizer::T13a,
            BleuTokenizer::Intl,
            BleuTokenizer::Char,
            BleuTokenizer::None,
        ] {
            for line in lines {
                let expected: Vec<String> = py_split(&tokenizer.tokenize(line)).map(String::from).collect();
                let tokens = tokenizer.tokens(line);
                assert_eq!(
                    tokens.iter().collect::<Vec<_>>(),
                    expected,
                    "{tokenizer} on {line:?}"
                );
                assert_eq!(tokens.len(), expected.len());
            }
        }
    }

    #[test]
    fn unknown_tokenizer_is_an_error() {
        assert!("zh".parse::<BleuTokenizer>().is_err());
    }
}
