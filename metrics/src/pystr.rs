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

impl<'a> Iterator for PySplit<'a> {
    type Item = &'a str;

    #[inline]
    fn next(&mut self) -> Option<&'a str> {
        let s = self.rest;
        let (start, end) = if self.ascii {
            let bytes = s.as_bytes();
            let start = bytes.iter().position(|&b| !is_ascii_py_space(b))?;
            let len = bytes[start..].iter().position(|&b| is_ascii_py_space(b));
            (start, len.map_or(bytes.len(), |l| start + l))
        } else {
            let start = s.find(|c| !is_py_space(c))?;
            let len = s[start..].find(is_py_space);
            (start, len.map_or(s.len(), |l| start + l))
        };
        self.rest = &s[end..];
        Some(&s[start..end])
    }
}

/// Python's `str.rstrip()` with no arguments.
pub fn py_rstrip(s: &str) -> &str {
    s.trim_end_matches(is_py_space)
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

    #[test]
    fn lowers_final_sigma() {
        // Python: 'ΟΔΟΣ'.lower() == 'οδος' with a final sigma (U+03C2).
        assert_eq!(py_lower("ΟΔΟΣ"), "οδο\u{3c2}");
    }
}
