//! Python `str` semantics that the reference libraries rely on.
//!
//! sacrebleu and nltk split on Python whitespace (`str.split()`), which is
//! Unicode `White_Space` plus the ASCII separators U+001C..U+001F.

/// Python's `str.isspace()` for one character.
pub fn is_py_space(c: char) -> bool {
    c.is_whitespace() || ('\u{1c}'..='\u{1f}').contains(&c)
}

/// Python's `str.split()` with no arguments.
pub fn py_split(s: &str) -> PySplit<'_> {
    PySplit {
        rest: s,
        ascii: s.is_ascii(),
    }
}

/// Iterator of [`py_split`]: a byte scan for ASCII text, a char scan otherwise.
#[derive(Clone, Debug)]
pub struct PySplit<'a> {
    rest: &'a str,
    ascii: bool,
}

/// Python whitespace among ASCII bytes: `\t\n\v\f\r`, `\x1c`-`\x1f` and space.
const ASCII_PY_SPACE: [bool; 256] = {
    let mut t = [false; 256];
    let mut b = 0;
    while b < 256 {
        t[b] = matches!(b as u8, b' ' | b'\t'..=b'\r' | 0x1c..=0x1f);
        b += 1;
    }
    t
};

fn is_ascii_py_space(b: u8) -> bool {
    ASCII_PY_SPACE[usize::from(b)]
}

/// Bytes that may start a Python whitespace character: the ASCII ones and the lead
/// bytes of the others (see [`py_space_len`]).
pub(crate) const MAY_START_SPACE: [bool; 256] = {
    let mut t = ASCII_PY_SPACE;
    t[0xC2] = true;
    t[0xE1] = true;
    t[0xE2] = true;
    t[0xE3] = true;
    t
};

/// Bytes of the Python whitespace character that starts at `bytes[i]` (0: none). Past
/// ASCII, Python's whitespace is U+0085, U+00A0, U+1680, U+2000-U+200A, U+2028, U+2029,
/// U+202F, U+205F and U+3000, recognised here from their UTF-8 bytes; a continuation
/// byte never starts a match, so a scan over valid UTF-8 cannot split a character.
#[inline(always)]
pub(crate) fn py_space_len(bytes: &[u8], i: usize) -> usize {
    let b = bytes[i];
    if b < 0x80 {
        return usize::from(is_ascii_py_space(b));
    }
    let next = |k: usize| bytes.get(i + k).copied();
    match (b, next(1), next(2)) {
        (0xC2, Some(0x85 | 0xA0), _) => 2,
        (0xE1, Some(0x9A), Some(0x80)) => 3,
        (0xE2, Some(0x80), Some(0x80..=0x8A | 0xA8 | 0xA9 | 0xAF)) => 3,
        (0xE2, Some(0x81), Some(0x9F)) => 3,
        (0xE3, Some(0x80), Some(0x80)) => 3,
        _ => 0,
    }
}

impl<'a> Iterator for PySplit<'a> {
    type Item = &'a str;

    #[inline]
    fn next(&mut self) -> Option<&'a str> {
        let s = self.rest;
        let bytes = s.as_bytes();
        let (start, end) = if self.ascii {
            let start = bytes.iter().position(|&b| !is_ascii_py_space(b))?;
            let len = bytes[start..].iter().position(|&b| is_ascii_py_space(b));
            (start, len.map_or(bytes.len(), |l| start + l))
        } else {
            let mut start = 0;
            while start < bytes.len() {
                match py_space_len(bytes, start) {
                    0 => break,
                    k => start += k,
                }
            }
            if start == bytes.len() {
                self.rest = "";
                return None;
            }
            // To the next byte that may start a space, then check it is one.
            let mut end = start + 1;
            loop {
                match bytes[end..].iter().position(|&b| MAY_START_SPACE[usize::from(b)]) {
                    None => {
                        end = bytes.len();
                        break;
                    }
                    Some(p) => {
                        end += p;
                        if py_space_len(bytes, end) > 0 {
                            break;
                        }
                        end += 1;
                    }
                }
            }
            (start, end)
        };
        self.rest = &s[end..];
        Some(&s[start..end])
    }
}

/// Python's `str.rstrip()` with no arguments.
pub fn py_rstrip(s: &str) -> &str {
    let mut rest = s;
    // Most segments end in a letter or a full stop: one char tells.
    while let Some(c) = rest.chars().next_back() {
        if !is_py_space(c) {
            break;
        }
        rest = &rest[..rest.len() - c.len_utf8()];
    }
    rest
}

/// `' '.join(s.split())`: collapse Python whitespace runs to one space, trim both ends.
pub fn collapse_whitespace(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for tok in py_split(s) {
        if !out.is_empty() {
            out.push(' ');
        }
        out.push_str(tok);
    }
    out
}

/// Python's `str.lower()` (full Unicode mapping, final sigma included).
pub fn py_lower(s: &str) -> String {
    if s.is_ascii() {
        s.to_ascii_lowercase()
    } else {
        s.to_lowercase()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_like_python() {
        let s = "a\u{1c}b\u{a0}c  d\u{3000}";
        assert_eq!(py_split(s).collect::<Vec<_>>(), vec!["a", "b", "c", "d"]);
        assert_eq!(py_rstrip("x \u{1f}\n"), "x");
        assert_eq!(collapse_whitespace("  a   b "), "a b");
    }

    /// The byte scan knows every Python whitespace character, and no other.
    #[test]
    fn byte_scan_matches_the_char_test_on_every_char() {
        let mut buf = [0u8; 4];
        for c in (0..=0x10FFFFu32).filter_map(char::from_u32) {
            let bytes = c.encode_utf8(&mut buf).as_bytes();
            let len = py_space_len(bytes, 0);
            assert_eq!(len > 0, is_py_space(c), "U+{:04X}", c as u32);
            if len > 0 {
                assert_eq!(len, bytes.len(), "U+{:04X}", c as u32);
            }
            // No continuation byte starts a match.
            for i in 1..bytes.len() {
                assert_eq!(py_space_len(bytes, i), 0, "U+{:04X} byte {i}", c as u32);
            }
        }
        let s = "é\u{2009}x\u{2028}\u{205f}ü ß\u{85}";
        assert_eq!(
            py_split(s).collect::<Vec<_>>(),
            s.split(is_py_space).filter(|t| !t.is_empty()).collect::<Vec<_>>()
        );
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig {
            cases: 3000,
            rng_seed: proptest::test_runner::RngSeed::Fixed(29),
            ..proptest::prelude::ProptestConfig::default()
        })]
        /// The byte scan splits as the char test does, next to lookalikes (another
        /// character with a space's lead byte, control bytes).
        #[test]
        fn split_equals_the_char_split(
            s in "([a-z]{0,9}|[ \t\n\u{0}\u{1b}\u{1c}\u{1f}!]|[\u{85}\u{a0}\u{a1}\u{1680}\u{1681}\u{2000}-\u{200b}\u{2028}\u{2029}\u{202f}\u{205f}\u{3000}\u{3001}“…é]){0,24}"
        ) {
            let expected: Vec<&str> = s.split(is_py_space).filter(|t| !t.is_empty()).collect();
            proptest::prop_assert_eq!(py_split(&s).collect::<Vec<_>>(), expected);
        }
    }

    #[test]
    fn lowers_final_sigma() {
        // Python: 'ΟΔΟΣ'.lower() == 'οδος' with a final sigma (U+03C2).
        assert_eq!(py_lower("ΟΔΟΣ"), "οδο\u{3c2}");
    }
}
