//! sacrebleu's `13a` tokenizer (mteval-v13a, the WMT standard).

use super::substitute_pairs;
use crate::pystr::collapse_whitespace;

/// ASCII characters split off on their own by the first 13a rule:
/// `{|}~`, `[\]^_` and backtick, space to `&`, `(` to `+`, `:` to `@`, and `/`.
fn is_13a_symbol(c: char) -> bool {
    matches!(c, '{'..='~' | '['..='`' | ' '..='&' | '('..='+' | ':'..='@' | '/')
}

fn is_digit(c: char) -> bool {
    c.is_ascii_digit()
}

fn is_period_or_comma(c: char) -> bool {
    c == '.' || c == ','
}

/// Tokenizes one line exactly as `sacrebleu.tokenizers.tokenizer_13a.Tokenizer13a`.
pub fn tokenize_13a(line: &str) -> String {
    let mut line = line
        .replace("<skipped>", "")
        .replace("-\n", "")
        .replace('\n', " ");
    if line.contains('&') {
        line = line
            .replace("&quot;", "\"")
            .replace("&amp;", "&")
            .replace("&lt;", "<")
            .replace("&gt;", ">");
    }
    let mut padded = String::with_capacity(line.len() * 2 + 2);
    padded.push(' ');
    for c in line.chars() {
        if is_13a_symbol(c) {
            padded.push(' ');
            padded.push(c);
            padded.push(' ');
        } else {
            padded.push(c);
        }
    }
    padded.push(' ');
    // Period and comma unless preceded by a digit.
    let s = substitute_pairs(
        &padded,
        |a| !is_digit(a),
        is_period_or_comma,
        |out, a, b| {
            out.push(a);
            out.push(' ');
            out.push(b);
            out.push(' ');
        },
    );
    // Period and comma unless followed by a digit.
    let s = substitute_pairs(
        &s,
        is_period_or_comma,
        |b| !is_digit(b),
        |out, a, b| {
            out.push(' ');
            out.push(a);
            out.push(' ');
            out.push(b);
        },
    );
    // Dash preceded by a digit.
    let s = substitute_pairs(
        &s,
        is_digit,
        |b| b == '-',
        |out, a, b| {
            out.push(a);
            out.push(' ');
            out.push(b);
            out.push(' ');
        },
    );
    collapse_whitespace(&s)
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
