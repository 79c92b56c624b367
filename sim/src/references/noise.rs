//! The slips of a careless annotator: a typo, a missing article, left and right swapped.
//! Words that name the step's action or object are never misspelt (a misspelt action
//! word would make the reference wrong rather than careless).

use crate::rng::Rng;

/// One typo in a word of `text` that is at least four letters long and not in
/// `protected`: two neighbouring letters swapped, a letter dropped or doubled.
pub fn typo(text: &str, protected: &[String], rng: &mut Rng) -> String {
    let words: Vec<&str> = text.split(' ').collect();
    let candidates: Vec<usize> = words
        .iter()
        .enumerate()
        .filter(|(_, w)| {
            let core: String = w.chars().filter(|c| c.is_ascii_alphabetic()).collect();
            let core = core.to_lowercase();
            // A protected word in any form: "twists" and "twisting" for "twist".
            let stem = |p: &str| p[..p.len().saturating_sub(1).max(3).min(p.len())].to_lowercase();
            core.len() >= 4
                && core.len() == w.trim_end_matches(['.', ',', '?', '!']).len()
                && !protected.iter().any(|p| core.starts_with(&stem(p)))
        })
        .map(|(i, _)| i)
        .collect();
    if candidates.is_empty() {
        return text.to_string();
    }
    let i = candidates[rng.below_scaled(candidates.len())];
    let word = words[i];
    let letters = word.trim_end_matches(['.', ',', '?', '!']);
    let tail = &word[letters.len()..];
    let chars: Vec<char> = letters.chars().collect();
    // Keep the first letter: people rarely misspell it.
    let k = 1 + rng.below_scaled(chars.len() - 2);
    let mut out = chars.clone();
    match rng.below_scaled(3) {
        // Swapping two equal letters would change nothing: drop one instead.
        0 if chars[k] != chars[k + 1] => out.swap(k, k + 1),
        1 => {
            out.remove(k);
        }
        _ => out.insert(k, chars[k]),
    }
    let misspelt: String = out.into_iter().collect();
    let mut words: Vec<String> = words.iter().map(|w| w.to_string()).collect();
    words[i] = format!("{misspelt}{tail}");
    words.join(" ")
}

/// `text` without one of its "the"s.
pub fn drop_article(text: &str, rng: &mut Rng) -> String {
    let words: Vec<&str> = text.split(' ').collect();
    let articles: Vec<usize> = words
        .iter()
        .enumerate()
        .filter(|(_, w)| w.eq_ignore_ascii_case("the"))
        .map(|(i, _)| i)
        .collect();
    if articles.is_empty() {
        return text.to_string();
    }
    let drop = articles[rng.below_scaled(articles.len())];
    let kept: Vec<&str> = words
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != drop)
        .map(|(_, w)| *w)
        .collect();
    let out = kept.join(" ");
    if drop == 0 {
        super::lexicon::capitalise(&out)
    } else {
        out
    }
}

/// "left" and "right" swapped (a slip of the annotator's own orientation).
pub fn swap_sides(text: &str) -> String {
    text.split(' ')
        .map(|w| {
            if let Some(rest) = w.strip_prefix("left") {
                format!("right{rest}")
            } else if let Some(rest) = w.strip_prefix("right") {
                format!("left{rest}")
            } else if let Some(rest) = w.strip_prefix("Left") {
                format!("Right{rest}")
            } else if let Some(rest) = w.strip_prefix("Right") {
                format!("Left{rest}")
            } else {
                w.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_typo_changes_one_unprotected_word() {
        let protected = vec!["grasp".to_string(), "handle".to_string()];
        for seed in 0..50 {
            let t = typo(
                "Grasp the handle of the wooden drawer.",
                &protected,
                &mut Rng::new(seed),
            );
            assert!(t.starts_with("Grasp the handle of the "), "{t}");
            assert_ne!(t, "Grasp the handle of the wooden drawer.");
            assert!(t.ends_with('.'), "{t}");
        }
        assert_eq!(typo("grasp it", &protected, &mut Rng::new(1)), "grasp it");
    }

    #[test]
    fn articles_and_sides() {
        let t = drop_article("Pull the drawer on the left.", &mut Rng::new(3));
        assert_eq!(t.matches("the").count(), 1, "{t}");
        assert_eq!(
            swap_sides("turn the left tap, not the right-hand one"),
            "turn the right tap, not the left-hand one"
        );
    }
}
