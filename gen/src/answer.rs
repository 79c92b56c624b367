//! Splitting an image-mode answer ("1. ... 2. ...") into per-step instructions.
//!
//! Rules: a step starts where a line (or, when the answer is one line, any point after
//! whitespace) begins with a number followed by `.`, `)` or `:` (also "Step N:"). Steps are taken
//! by their number: step N of the answer is instruction N-1; a number outside 1..=steps is
//! dropped (counted as extra), a repeated number keeps the first. Text before the first number
//! is ignored. An answer with no numbers at all is split into lines (one per step) if it has
//! several, otherwise it fills step 1. Whitespace inside an item is collapsed to single spaces.

use regex::Regex;

/// Per-step texts (empty where the answer had none) and what did not fit.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct ParsedAnswer {
    pub steps: Vec<String>,
    pub missing: usize,
    pub extra: usize,
}

fn clean(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

pub fn parse_numbered(answer: &str, steps: usize) -> ParsedAnswer {
    let marker = Regex::new(r"(?mi)(?:^|\s)(?:step\s*)?(\d{1,3})\s*[.):]\s").expect("valid regex");
    let text = format!("{answer} ");
    let marks: Vec<(usize, usize, usize)> = marker
        .captures_iter(&text)
        .map(|c| {
            let m = c.get(0).unwrap();
            (m.start(), m.end(), c[1].parse().unwrap_or(0))
        })
        .collect();
    let mut out = vec![String::new(); steps];
    let mut filled = vec![false; steps];
    let mut extra = 0;
    if marks.is_empty() {
        let lines: Vec<String> = answer.lines().map(clean).filter(|l| !l.is_empty()).collect();
        for (i, l) in lines.into_iter().enumerate() {
            if i < steps {
                out[i] = l;
                filled[i] = true;
            } else {
                extra += 1;
            }
        }
    } else {
        for (i, &(_, end, n)) in marks.iter().enumerate() {
            let stop = marks.get(i + 1).map_or(text.len(), |m| m.0);
            let item = clean(&text[end..stop]);
            if n >= 1 && n <= steps && !filled[n - 1] {
                out[n - 1] = item;
                filled[n - 1] = true;
            } else {
                extra += 1;
            }
        }
    }
    let missing = out.iter().filter(|s| s.is_empty()).count();
    ParsedAnswer {
        steps: out,
        missing,
        extra,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbered_lines() {
        let p = parse_numbered(
            "Sure:\n1. Reach the handle.\n2) Grasp it.\n3: Pull.\n4. Extra.",
            3,
        );
        assert_eq!(p.steps, ["Reach the handle.", "Grasp it.", "Pull."]);
        assert_eq!((p.missing, p.extra), (0, 1));
    }

    #[test]
    fn inline_numbers_and_step_prefix() {
        let p = parse_numbered("1. reach 2. grasp", 3);
        assert_eq!(p.steps, ["reach", "grasp", ""]);
        assert_eq!(p.missing, 1);
        let p = parse_numbered("Step 2: grasp\nStep 1: reach", 2);
        assert_eq!(p.steps, ["reach", "grasp"]);
    }

    #[test]
    fn decimals_inside_text_are_not_markers() {
        let p = parse_numbered("1. move 0.5 m up\n2. stop", 2);
        assert_eq!(p.steps, ["move 0.5 m up", "stop"]);
    }

    #[test]
    fn no_numbers() {
        assert_eq!(parse_numbered("a\nb", 3).steps, ["a", "b", ""]);
        let p = parse_numbered("", 2);
        assert_eq!((p.missing, p.extra), (2, 0));
    }
}
