//! sacrebleu's `intl` tokenizer (mteval-v14 international).

use std::sync::LazyLock;

use regex::Regex;

use crate::pystr::collapse_whitespace;

static PUNCT_AFTER_NON_NUMBER: LazyLock<Regex> =
    LazyLock::new(|| Regex::new(r"(\P{N})(\p{P})").expect("valid regex"));
static PUNCT_BEFORE_NON_NUMBER: LazyLock<Regex> =
    LazyLock::new(|| Regex::new(r"(\p{P})(\P{N})").expect("valid regex"));
static SYMBOL: LazyLock<Regex> = LazyLock::new(|| Regex::new(r"(\p{S})").expect("valid regex"));

/// Tokenizes one line exactly as `TokenizerV14International` (no padding, so a
/// number followed by a period at the end of a line stays joined).
pub fn tokenize_intl(line: &str) -> String {
    collapse_whitespace(&tokenize_intl_spaced(line))
}

/// intl without the final whitespace collapse (same tokens when split).
pub(crate) fn tokenize_intl_spaced(line: &str) -> String {
    let s = PUNCT_AFTER_NON_NUMBER.replace_all(line, "$1 $2 ");
    let s = PUNCT_BEFORE_NON_NUMBER.replace_all(&s, " $1 $2");
    SYMBOL.replace_all(&s, " $1 ").into_owned()
}

#[cfg(test)]
mod tests {
    use super::tokenize_intl;

    #[test]
    fn keeps_final_number_period_joined() {
        assert_eq!(tokenize_intl("in 2019."), "in 2019.");
        assert_eq!(tokenize_intl("“Hi,” €5"), "“ Hi , ” € 5");
    }
}
