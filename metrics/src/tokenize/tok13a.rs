//! sacrebleu's `13a` tokenizer (mteval-v13a, the WMT standard).

use std::borrow::Cow;

use super::Tokens;
use crate::pystr::{py_space_len, MAY_START_SPACE};

/// ASCII characters split off on their own by the first 13a rule:
/// `{|}~`, `[\]^_` and backtick, space to `&`, `(` to `+`, `:` to `@`, and `/`.
#[inline(always)]
pub(crate) const fn is_13a_symbol(c: u8) -> bool {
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

/// The three period/comma/dash rules shared by 13a and tercom normalisation,
/// applied to a whole (already padded) string.
pub(crate) fn period_comma_dash_rules(s: &str) -> String {
    let mut rules = StreamingRules {
        rule2: None,
        rule3: None,
        rule4: None,
        out: Vec::with_capacity(s.len() + 16),
    };
    for &b in s.as_bytes() {
        rules.feed(b);
    }
    String::from_utf8(rules.finish()).expect("spaces are only inserted between whole characters")
}

/// Tokenizes one line exactly as `sacrebleu.tokenizers.tokenizer_13a.Tokenizer13a`:
/// its tokens ([`tokens_13a`]) joined by single spaces, as sacrebleu's final
/// `' '.join(line.split())` leaves them.
pub fn tokenize_13a(line: &str) -> String {
    tokens_13a(line).iter().collect::<Vec<_>>().join(" ")
}

/// The tokens of 13a (its output split on whitespace), found while the line is
/// rewritten, without splitting the output again.
///
/// The line is cut at Python whitespace first and each piece rewritten apart (padded
/// with a space on each side, as [`rewrite_chunk`] does). That gives the same tokens:
/// to rules 2-4 a whitespace character is, like the padding spaces, a non-digit that
/// is not a period, comma or dash, so every match that involves it is one a padding
/// space would make, and such a match only puts spaces beside it. A piece without a
/// byte some rule reacts to is one token as it is; a rewritten piece's tokens are
/// separated by the ASCII spaces the rules put in.
pub(crate) fn tokens_13a(line: &str) -> Tokens<'static> {
    let line = unescape_13a(line);
    let bytes = line.as_bytes();
    let mut out = Vec::with_capacity(bytes.len() + bytes.len() / 2 + 8);
    let mut spans = Vec::with_capacity(bytes.len() / 4 + 1);
    let mut i = 0;
    while i < bytes.len() {
        // One scan over the line does the whitespace split and finds the rules' bytes.
        match BYTE_CLASS[usize::from(bytes[i])] {
            ASCII_SPACE => {
                i += 1;
                continue;
            }
            SPACE_LEAD if py_space_len(bytes, i) > 0 => {
                i += py_space_len(bytes, i);
                continue;
            }
            _ => {}
        }
        let piece_start = i;
        let mut rewritten = false;
        loop {
            while i < bytes.len() && BYTE_CLASS[usize::from(bytes[i])] == OTHER {
                i += 1;
            }
            if i == bytes.len() {
                break;
            }
            match BYTE_CLASS[usize::from(bytes[i])] {
                SPECIAL_BYTE => rewritten = true,
                ASCII_SPACE => break,
                _ if py_space_len(bytes, i) > 0 => break,
                _ => {}
            }
            i += 1;
        }
        let piece = &bytes[piece_start..i];
        let start = out.len();
        if !rewritten {
            out.extend_from_slice(piece);
            spans.push((start, out.len()));
            continue;
        }
        out = rewrite_chunk(piece, out);
        // Pieces are short: a plain loop beats setting up a vectorised search.
        let mut token_start = start;
        for (k, &b) in out.iter().enumerate().skip(start) {
            if b == b' ' {
                if k > token_start {
                    spans.push((token_start, k));
                }
                token_start = k + 1;
            }
        }
        if out.len() > token_start {
            spans.push((token_start, out.len()));
        }
    }
    // The bytes are the line's own with ASCII spaces inserted between whole characters
    // (see StreamingRules), so they are UTF-8.
    debug_assert!(std::str::from_utf8(&out).is_ok());
    // SAFETY: valid UTF-8, as above (and checked in debug builds and by the tests).
    Tokens::from_parts(unsafe { String::from_utf8_unchecked(out) }, spans)
}

/// [`BYTE_CLASS`]: a byte no rule reacts to and no whitespace starts with.
const OTHER: u8 = 0;
/// [`BYTE_CLASS`]: a byte some rule reacts to ([`SPECIAL`], not whitespace).
const SPECIAL_BYTE: u8 = 1;
/// [`BYTE_CLASS`]: ASCII whitespace.
const ASCII_SPACE: u8 = 2;
/// [`BYTE_CLASS`]: a byte that starts a non-ASCII whitespace character or another one.
const SPACE_LEAD: u8 = 3;
/// What each byte is to [`tokens_13a`]'s scan.
const BYTE_CLASS: [u8; 256] = {
    let mut t = [OTHER; 256];
    let mut b = 0;
    while b < 256 {
        t[b] = if MAY_START_SPACE[b] && b < 0x80 {
            ASCII_SPACE
        } else if MAY_START_SPACE[b] {
            SPACE_LEAD
        } else if SPECIAL[b] {
            SPECIAL_BYTE
        } else {
            OTHER
        };
        b += 1;
    }
    t
};

/// Rules 1-4 on one space-free chunk, padded with a space on each side, appended to `out`.
fn rewrite_chunk(chunk: &[u8], out: Vec<u8>) -> Vec<u8> {
    let mut rules = StreamingRules {
        rule2: None,
        rule3: None,
        rule4: None,
        out,
    };
    rules.feed(b' ');
    for &c in chunk {
        if is_13a_symbol(c) {
            rules.feed(b' ');
            rules.feed(c);
            rules.feed(b' ');
        } else {
            rules.feed(c);
        }
    }
    rules.feed(b' ');
    rules.finish()
}

/// Bytes some 13a rule reacts to: symbols, digits, period, comma, dash.
const SPECIAL: [bool; 256] = {
    let mut t = [false; 256];
    let mut b = 0;
    while b < 256 {
        let c = b as u8;
        t[b] = is_13a_symbol(c) || c.is_ascii_digit() || matches!(c, b'.' | b',' | b'-');
        b += 1;
    }
    t
};

/// The language-independent part of 13a: `<skipped>`, `-\n`, `\n` and the four entities.
fn unescape_13a(line: &str) -> Cow<'_, str> {
    // Most lines hold none of the three bytes these rules start with: one scan tells.
    if memchr::memchr3(b'<', b'\n', b'&', line.as_bytes()).is_none() {
        return Cow::Borrowed(line);
    }
    let mut line = replace_all(Cow::Borrowed(line), "<skipped>", "");
    if line.contains('\n') {
        line = line.replace("-\n", "").replace('\n', " ").into();
    }
    for (entity, text) in [("&quot;", "\""), ("&amp;", "&"), ("&lt;", "<"), ("&gt;", ">")] {
        line = replace_all(line, entity, text);
    }
    line
}

/// `line.replace(pattern, with)`, one after the other as Python's `str.replace` calls
/// are, for a `pattern` whose first byte occurs nowhere else in it (so matches cannot
/// overlap); found from that byte's occurrences, and no copy without a match.
fn replace_all<'a>(line: Cow<'a, str>, pattern: &str, with: &str) -> Cow<'a, str> {
    let (bytes, first) = (line.as_bytes(), pattern.as_bytes()[0]);
    debug_assert!(!pattern.as_bytes()[1..].contains(&first));
    let mut matches =
        memchr::memchr_iter(first, bytes).filter(|&i| bytes[i..].starts_with(pattern.as_bytes()));
    let Some(found) = matches.next() else {
        return line;
    };
    let mut out = String::with_capacity(line.len());
    let mut copied = 0;
    for i in std::iter::once(found).chain(matches) {
        out.push_str(&line[copied..i]);
        out.push_str(with);
        copied = i + pattern.len();
    }
    out.push_str(&line[copied..]);
    out.into()
}

/// The three two-character rules of 13a (period/comma after a non-digit, period/comma
/// before a non-digit, dash after a digit) as a pipeline of streaming substitutions.
///
/// A streaming `re.sub` for a two-character pattern holds one pending character: the
/// next character either completes a match with it (both are replaced and consumed)
/// or releases it. That is exactly Python's left-to-right, non-overlapping scan, so the
/// pipeline equals running the three `re.sub` passes one after another (the test
/// module keeps that reference), without the intermediate strings.
///
/// It works on UTF-8 bytes, which is exact because in every rule one of the two
/// characters is ASCII: a space is never put inside a multi-byte character, and a
/// non-ASCII character, all of whose bytes are >= 0x80, acts as one "other" character.
struct StreamingRules {
    rule2: Option<u8>,
    rule3: Option<u8>,
    rule4: Option<u8>,
    out: Vec<u8>,
}

impl StreamingRules {
    /// `([^0-9])([\.,])` -> `\1 \2 `
    #[inline(always)]
    fn feed(&mut self, b: u8) {
        match self.rule2.take() {
            Some(a) if !is_digit(a) && is_period_or_comma(b) => {
                self.feed3(a);
                self.feed3(b' ');
                self.feed3(b);
                self.feed3(b' ');
            }
            Some(a) => {
                self.feed3(a);
                self.rule2 = Some(b);
            }
            None => self.rule2 = Some(b),
        }
    }

    /// `([\.,])([^0-9])` -> ` \1 \2`
    #[inline(always)]
    fn feed3(&mut self, b: u8) {
        match self.rule3.take() {
            Some(a) if is_period_or_comma(a) && !is_digit(b) => {
                self.feed4(b' ');
                self.feed4(a);
                self.feed4(b' ');
                self.feed4(b);
            }
            Some(a) => {
                self.feed4(a);
                self.rule3 = Some(b);
            }
            None => self.rule3 = Some(b),
        }
    }

    /// `([0-9])(-)` -> `\1 \2 `
    #[inline(always)]
    fn feed4(&mut self, b: u8) {
        match self.rule4.take() {
            Some(a) if is_digit(a) && b == b'-' => self.out.extend_from_slice(&[a, b' ', b, b' ']),
            Some(a) => {
                self.out.push(a);
                self.rule4 = Some(b);
            }
            None => self.rule4 = Some(b),
        }
    }

    /// Flushes the pending characters and returns the output buffer.
    fn finish(mut self) -> Vec<u8> {
        if let Some(a) = self.rule2.take() {
            self.feed3(a);
        }
        if let Some(a) = self.rule3.take() {
            self.feed4(a);
        }
        if let Some(a) = self.rule4.take() {
            self.out.push(a);
        }
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pystr::collapse_whitespace;
    use proptest::prelude::*;

    /// `re.sub` of a two-character pattern, `after` giving `\1 \2 ` and otherwise ` \1 \2`.
    fn substitute_pairs(
        line: &str,
        first: impl Fn(u8) -> bool,
        second: impl Fn(u8) -> bool,
        after: bool,
    ) -> String {
        let bytes = line.as_bytes();
        let mut out = Vec::new();
        let mut i = 0;
        while i < bytes.len() {
            if i + 1 < bytes.len() && first(bytes[i]) && second(bytes[i + 1]) {
                if after {
                    out.extend_from_slice(&[bytes[i], b' ', bytes[i + 1], b' ']);
                } else {
                    out.extend_from_slice(&[b' ', bytes[i], b' ', bytes[i + 1]]);
                }
                i += 2;
            } else {
                out.push(bytes[i]);
                i += 1;
            }
        }
        String::from_utf8(out).unwrap()
    }

    /// The three rules as three full `re.sub` passes (the reference for the pipeline).
    fn multi_pass(line: &str) -> String {
        let s = pad_symbols(&unescape_13a(line));
        let s = substitute_pairs(&s, |a| !is_digit(a), is_period_or_comma, true);
        let s = substitute_pairs(&s, is_period_or_comma, |b| !is_digit(b), false);
        let s = substitute_pairs(&s, is_digit, |b| b == b'-', true);
        collapse_whitespace(&s)
    }

    proptest! {
        // A fixed seed keeps CI deterministic; change it locally to explore further.
        #![proptest_config(ProptestConfig {
            cases: 3000,
            rng_seed: proptest::test_runner::RngSeed::Fixed(13),
            ..ProptestConfig::default()
        })]
        #[test]
        fn streaming_equals_sequential_passes(line in "[a1.,\\- é(\t&<;/']{0,30}") {
            prop_assert_eq!(tokenize_13a(&line), multi_pass(&line));
        }

        #[test]
        fn tokens_are_the_split_of_the_sequential_passes(
            line in "([a1.,\\- é(\t&<;/'\n\u{a0}\u{2009}\u{3000}\u{2028}\u{85}“…\u{1c}]|&amp;|&quot;|<skipped>){0,30}"
        ) {
            let expected: Vec<String> = crate::pystr::py_split(&multi_pass(&line)).map(String::from).collect();
            let tokens = tokens_13a(&line);
            prop_assert_eq!(tokens.iter().collect::<Vec<_>>(), expected);
        }

    }

    #[test]
    fn splits_as_mteval_13a() {
        assert_eq!(
            tokenize_13a("robot-arm 3-4 90.5 degrees,"),
            "robot-arm 3 - 4 90.5 degrees ,"
        );
        assert_eq!(tokenize_13a("U.S. (yes)!"), "U . S . ( yes ) !");
        assert_eq!(tokenize_13a("a &amp; b&quot;"), "a & b \"");
        // One entity after the other, as sacrebleu's chain of str.replace calls.
        assert_eq!(
            tokenize_13a("&amp;lt; &amp;quot; &amp;amp;&&gt;"),
            "< & quot ; & amp ; & >"
        );
        assert_eq!(tokenize_13a("<skip<skipped>ped>x"), "< skipped > x");
    }
}
