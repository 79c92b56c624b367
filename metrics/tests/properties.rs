//! Property tests: no panic on arbitrary Unicode, scores in range, identity gives
//! the score the reference library gives.

use nrvlm_metrics::chrf::Chrf;
use nrvlm_metrics::{Bleu, BleuTokenizer, Metric, NltkBleu, Rouge, Smoothing, Ter};
use proptest::prelude::*;

fn sentence(metric: &dyn Metric, hyp: &str, refs: &[&str]) -> f64 {
    metric.score_from_statistics(&metric.segment_statistics(hyp, refs))
}

fn metrics() -> Vec<Box<dyn Metric>> {
    let mut v: Vec<Box<dyn Metric>> = Vec::new();
    for tokenizer in [
        BleuTokenizer::T13a,
        BleuTokenizer::Intl,
        BleuTokenizer::Char,
        BleuTokenizer::None,
    ] {
        for smoothing in [
            Smoothing::Exp,
            Smoothing::Floor(0.1),
            Smoothing::AddK(1.0),
            Smoothing::None,
        ] {
            v.push(Box::new(Bleu {
                tokenizer,
                smoothing,
                lowercase: false,
                effective_order: true,
            }));
        }
    }
    v.push(Box::new(Chrf::default()));
    v.push(Box::new(Chrf::plus_plus()));
    v
}

/// Arbitrary text mixing instruction words, punctuation, whitespace and any Unicode.
fn text() -> impl Strategy<Value = String> {
    prop_oneof![
        "\\PC{0,40}",
        "[a-zA-Z0-9 .,;:!?&'\"()\\-\n\t]{0,60}",
        proptest::collection::vec(
            prop_oneof![Just("open"), Just("the"), Just("drawer"), Just("."), Just("3-4")],
            0..12
        )
        .prop_map(|w| w.join(" ")),
    ]
}

proptest! {
    // A fixed seed keeps CI deterministic; change it locally to explore further.
    #![proptest_config(ProptestConfig {
        cases: 300,
        rng_seed: proptest::test_runner::RngSeed::Fixed(12345),
        ..ProptestConfig::default()
    })]

    #[test]
    fn bounded_scores_never_panic(hyp in text(), r1 in text(), r2 in text()) {
        let refs = [r1.as_str(), r2.as_str()];
        for m in metrics() {
            let s = sentence(m.as_ref(), &hyp, &refs);
            prop_assert!((0.0..=100.0 + 1e-9).contains(&s), "{} gave {s}", m.name());
        }
        for p in Rouge::new(true).score_segment(&hyp, &refs) {
            for x in [p.precision, p.recall, p.fmeasure] {
                prop_assert!((0.0..=100.0 + 1e-9).contains(&x));
            }
        }
        for k in 0..=7u8 {
            // nltk method 6 raises on a zero trigram precision, as nltk does.
            if let Ok(s) = NltkBleu::new(k).unwrap().sentence_bleu(&hyp, &refs) {
                prop_assert!(s >= 0.0 && s.is_finite());
            }
        }
        // TER is unbounded above (more edits than reference words), never negative.
        let t = sentence(&Ter::default(), &hyp, &refs);
        prop_assert!(t >= 0.0 && t.is_finite());
    }

    #[test]
    fn identity_scores(words in proptest::collection::vec("[a-z]{1,8}", 4..15)) {
        let s = words.join(" ");
        prop_assert!((sentence(&Bleu::default(), &s, &[&s]) - 100.0).abs() < 1e-9);
        prop_assert!((sentence(&Bleu::default().sentence(), &s, &[&s]) - 100.0).abs() < 1e-9);
        prop_assert!((sentence(&Chrf::plus_plus(), &s, &[&s]) - 100.0).abs() < 1e-9);
        prop_assert_eq!(sentence(&Ter::default(), &s, &[&s]), 0.0);
        for p in Rouge::new(false).score_segment(&s, &[&s]) {
            prop_assert!((p.fmeasure - 100.0).abs() < 1e-9);
        }
        let nltk = NltkBleu::default().sentence_bleu(&s, &[&s]).unwrap();
        prop_assert!((nltk - 1.0).abs() < 1e-12);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// The plain-text and JSONL readers on arbitrary bytes: an error or a corpus.
    #[test]
    fn readers_on_random_bytes_give_an_error_or_a_corpus(
        hyp in prop::collection::vec(any::<u8>(), 0..300),
        reference in prop::collection::vec(any::<u8>(), 0..300),
        jsonl in any::<bool>(),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let ext = if jsonl { "jsonl" } else { "txt" };
        let (h, r) = (dir.path().join(format!("h.{ext}")), dir.path().join(format!("r.{ext}")));
        std::fs::write(&h, &hyp).unwrap();
        std::fs::write(&r, &reference).unwrap();
        if let Ok(loaded) = nrvlm_metrics::input::load_corpus(&h, std::slice::from_ref(&r)) {
            let _ = nrvlm_metrics::input::check_segment_words(&loaded, &h, &[r], 1000);
            prop_assert_eq!(loaded.corpus.hypotheses.len(), loaded.corpus.references.len());
        }
    }
}
