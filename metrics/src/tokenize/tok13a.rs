//! sacrebleu's `13a` tokenizer (mteval-v13a, the WMT standard).

use super::{substitute_pairs, PairSpacing};
use crate::pystr::collapse_whitespace;

/// ASCII characters split off on their own by the first 13a rule:
/// `{|}~`, `[\]^_` and backtick, space to `&`, `(` to `+`, `:` to `@`, and `/`.
pub(crate) fn is_13a_symbol(c: u8) -> bool {
    matches!(c, b'{'..=b'~' | b'['..=b'`' | b' '..=b'&' | b'('..=b'+' | b':'..=b'@' | b'/')
}

fn is_digit(c: u8) -> bool {
    c.is_ascii_digit()
}

fn is_period_or_comma(c: u8) -> bool {
    c == b'.' || c == b','
}

/// Pads `line` with a space on each side and surrounds each 13a symbol with spaces.
pub(crate) fn pad_symbols(line: &str) -> String {
    let mut padded = Vec::with_capacity(line.len() * 2 + 2);
    padded.push(b' ');
    for &c in line.as_bytes() {
        if is_13a_symbol(c) {
            padded.extend_from_slice(&[b' ', c, b' ']);
        } else {
            padded.push(c);
        }
    }
    padded.push(b' ');
    String::from_utf8(padded).expect("only ASCII spaces were added")
}

/// The three period/comma/dash rules shared by 13a and tercom normalisation.
/// Each rule is skipped when the character it needs is absent (it would change nothing).
pub(crate) fn split_periods_commas_dashes(s: &str) -> String {
    let mut s = std::borrow::Cow::Borrowed(s);
    if s.bytes().any(is_period_or_comma) {
        // Period and comma unless preceded by a digit.
        s = substitute_pairs(&s, |a| !is_digit(a), is_period_or_comma, PairSpacing::After).into();
        // Period and comma unless followed by a digit.
        s = substitute_pairs(&s, is_period_or_comma, |b| !is_digit(b), PairSpacing::Before).into();
    }
    if s.contains('-') {
        // Dash preceded by a digit.
        s = substitute_pairs(&s, is_digit, |b| b == b'-', PairSpacing::After).into();
    }
    s.into_owned()
}

/// Tokenizes one line exactly as `sacrebleu.tokenizers.tokenizer_13a.Tokenizer13a`.
pub fn tokenize_13a(line: &str) -> String {
    let mut line = std::borrow::Cow::Borrowed(line);
    if line.contains("<skipped>") {
        line = line.replace("<skipped>", "").into();
    }
    if line.contains('\n') {
        line = line.replace("-\n", "").replace('\n', " ").into();
    }
    if line.contains('&') {
        line = line
            .replace("&quot;", "\"")
            .replace("&amp;", "&")
            .replace("&lt;", "<")
            .replace("&gt;", ">")
            .into();
    }
    collapse_whitespace(&split_periods_commas_dashes(&pad_symbols(&line)))
}

#[cfg(test)]
mod tests {
    use super::tokenize_13a;

    #[test]
    fn splits_as_mteval_13a() {
        assert_eq!(
            tokenize_13a("robot-arm 3-4 90.5 degrees,"),
            "robot-arm 3 - 4 90.5 degrees ,"
        );
        assert_eq!(tokenize_13a("U.S. (yes)!"), "U . S . ( yes ) !");
        assert_eq!(tokenize_13a("a &amp; b&quot;"), "a & b \"");
    }
}
