//! sacrebleu's tercom tokenizer for TER (western normalisation; no Asian support).

use super::tok13a::{pad_symbols, period_comma_dash_rules};
use crate::pystr::{collapse_whitespace, py_lower};

/// Options of `sacrebleu.tokenizers.tokenizer_ter.TercomTokenizer`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TercomOptions {
    pub normalized: bool,
    pub no_punct: bool,
    pub case_sensitive: bool,
}

/// Tokenizes one line as `TercomTokenizer(normalized, no_punct, asian_support=False, case_sensitive)`.
pub fn tokenize_tercom(sent: &str, opts: TercomOptions) -> String {
    if sent.is_empty() {
        return String::new();
    }
    let mut s = if opts.case_sensitive {
        sent.to_string()
    } else {
        py_lower(sent)
    };
    if opts.normalized {
        s = normalize_western(&s);
    }
    if opts.no_punct {
        s.retain(|c| !matches!(c, '.' | ',' | '?' | ':' | ';' | '!' | '"' | '(' | ')'));
    }
    collapse_whitespace(&s)
}

fn normalize_western(sent: &str) -> String {
    let s = sent
        .replace("\n-", "")
        .replace('\n', " ")
        .replace("&quot;", "\"")
        .replace("&amp;", "&")
        .replace("&lt;", "<")
        .replace("&gt;", ">");
    let mut s = pad_symbols(&s).replace("'s ", " 's ");
    // `'s$` can never match after the padding; kept for fidelity with the regex list.
    if s.ends_with("'s") {
        s.truncate(s.len() - 2);
        s.push_str(" 's");
    }
    period_comma_dash_rules(&s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_only_lowercases_and_splits() {
        let o = TercomOptions::default();
        assert_eq!(tokenize_tercom("Open  the Drawer.", o), "open the drawer.");
    }

    #[test]
    fn normalized_splits_punctuation() {
        let o = TercomOptions {
            normalized: true,
            ..Default::default()
        };
        assert_eq!(tokenize_tercom("It's 3-4 cm.", o), "it 's 3 - 4 cm .");
    }
}
