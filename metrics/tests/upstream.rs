//! Expected values ported from the reference libraries' own test suites:
//! sacrebleu `test/test_bleu.py`, `test_sentence_bleu.py`, `test_chrf.py`,
//! `test_ter.py`, and rouge-score `rouge_scorer_test.py`.

use nrvlm_metrics::chrf::Chrf;
use nrvlm_metrics::{corpus_score, Bleu, BleuTokenizer, Corpus, Metric, Rouge, Smoothing, Ter};

fn streams(hyps: &[&str], refs: &[&[&str]]) -> Corpus {
    Corpus::from_streams(
        hyps.iter().map(|s| s.to_string()).collect(),
        refs.iter()
            .map(|r| r.iter().map(|s| s.to_string()).collect())
            .collect(),
    )
}

fn sentence(metric: &dyn Metric, hyp: &str, refs: &[&str]) -> f64 {
    metric.score_from_statistics(&metric.segment_statistics(hyp, refs))
}

const README_HYPS: [&str; 3] = [
    "The dog bit the man.",
    "It wasn't surprising.",
    "The man had just bitten him.",
];
const README_REFS: [&[&str]; 2] = [
    &[
        "The dog bit the man.",
        "It was not unexpected.",
        "The man bit him first.",
    ],
    &[
        "The dog had bit the man.",
        "No one was surprised.",
        "The man had bitten the dog.",
    ],
];

#[test]
fn sacrebleu_test_corpus_bleu() {
    let c = streams(&README_HYPS, &README_REFS);
    let cases = [
        (BleuTokenizer::T13a, Smoothing::Exp, 48.530827),
        (BleuTokenizer::None, Smoothing::Exp, 49.1919566),
        (BleuTokenizer::Intl, Smoothing::Exp, 43.91623493),
        (BleuTokenizer::T13a, Smoothing::None, 48.530827),
    ];
    for (tokenizer, smoothing, expected) in cases {
        let bleu = Bleu {
            tokenizer,
            smoothing,
            ..Default::default()
        };
        assert!(
            (corpus_score(&bleu, &c) - expected).abs() < 1e-6,
            "{tokenizer} {smoothing}"
        );
    }
    let empty = streams(&["", "", ""], &README_REFS);
    assert_eq!(corpus_score(&Bleu::default(), &empty), 0.0);
}

/// `raw_corpus_bleu`: floor smoothing 0.01, no tokenisation, effective order.
fn raw_bleu(hyps: &[&str], refs: &[&str]) -> f64 {
    let bleu = Bleu {
        tokenizer: BleuTokenizer::None,
        smoothing: Smoothing::Floor(0.01),
        lowercase: false,
        effective_order: true,
    };
    corpus_score(&bleu, &streams(hyps, &[refs])) / 100.0
}

#[test]
fn sacrebleu_test_raw_and_effective_order() {
    // An older test_bleu.py expects 0.0038 for ["this is a test", "another test"] vs
    // ["ref1", "ref2"]; sacrebleu 2.6.0 returns 0 when no n-gram matches at all.
    assert_eq!(
        raw_bleu(&["this is a test", "another test"], &["ref1", "ref2"]),
        0.0
    );
    let cases: [(&[&str], &[&str], f64); 5] = [
        (&["this is a test"], &["this is a test"], 1.0),
        (&["this is a fest"], &["this is a test"], 0.223606797749979),
        (&["test"], &["a test"], 0.3678794411714425),
        (&["a test"], &["a test"], 1.0),
        (&["a little test"], &["a test"], 0.03218297948685433),
    ];
    for (h, r, expected) in cases {
        assert!((raw_bleu(h, r) - expected).abs() < 1e-8, "{h:?}");
    }
}

#[test]
fn sacrebleu_test_degenerate_statistics() {
    // (correct, total, sys_len, ref_len, floor value)
    type Case = ([f64; 4], [f64; 4], f64, f64, f64);
    let cases: [Case; 6] = [
        ([0.0; 4], [4.0, 4.0, 2.0, 1.0], 0.0, 1.0, 0.0),
        ([0.0; 4], [10.0, 11.0, 12.0, 0.0], 14.0, 10.0, 0.0),
        ([0.0; 4], [0.0; 4], 0.0, 0.0, 0.0),
        ([6.0, 5.0, 4.0, 0.0], [6.0, 5.0, 4.0, 3.0], 6.0, 6.0, 0.0),
        ([0.0; 4], [0.0; 4], 0.0, 0.0, 0.1),
        ([0.0; 4], [0.0; 4], 1.0, 5.0, 0.01),
    ];
    for (correct, total, sys_len, ref_len, offset) in cases {
        let mut stats = vec![sys_len, ref_len];
        stats.extend(correct);
        stats.extend(total);
        let bleu = Bleu {
            smoothing: Smoothing::Floor(offset),
            ..Default::default()
        };
        assert_eq!(bleu.compute(&stats).score, 0.0);
    }
}

#[test]
fn sacrebleu_test_sentence_bleu() {
    let reference = "producţia de zahăr brut se exprimă în zahăr alb;";
    let system = "Producția de zahăr primă va fi exprimată în ceea ce privește zahărul alb;";
    let cases = [
        (Smoothing::Exp, false, BleuTokenizer::T13a, 8.493),
        (Smoothing::None, false, BleuTokenizer::T13a, 0.0),
        (Smoothing::Floor(0.1), false, BleuTokenizer::T13a, 4.51688),
        (Smoothing::Floor(0.5), false, BleuTokenizer::T13a, 10.10),
        (Smoothing::AddK(1.0), false, BleuTokenizer::T13a, 14.882),
        (Smoothing::AddK(2.0), false, BleuTokenizer::T13a, 21.389),
        (Smoothing::Exp, false, BleuTokenizer::None, 7.347),
        (Smoothing::Exp, false, BleuTokenizer::Intl, 8.493),
        (Smoothing::Exp, false, BleuTokenizer::Char, 40.8759),
        (Smoothing::Exp, true, BleuTokenizer::Char, 42.0267),
    ];
    for (smoothing, lowercase, tokenizer, expected) in cases {
        let bleu = Bleu {
            tokenizer,
            smoothing,
            lowercase,
            effective_order: true,
        };
        let got = sentence(&bleu, system, &[reference]);
        assert!((got - expected).abs() < 1e-3, "{smoothing} {tokenizer}: {got}");
    }
    for smoothing in [
        Smoothing::Exp,
        Smoothing::None,
        Smoothing::Floor(0.1),
        Smoothing::AddK(1.0),
    ] {
        let bleu = Bleu {
            smoothing,
            ..Bleu::default().sentence()
        };
        assert_eq!(sentence(&bleu, "this is a cat", &["okay thanks"]), 0.0);
    }
}

#[test]
fn sacrebleu_test_chrf() {
    let beta3 = Chrf {
        beta: 3,
        eps_smoothing: true,
        ..Default::default()
    };
    let cases: [(&[&str], &[&str], f64); 13] = [
        (&["abcdefg"], &["hijklmnop"], 0.0),
        (&["a"], &["b"], 0.0),
        (&[""], &["b"], 0.0),
        (&[""], &["ref"], 0.0),
        (&[""], &["reference"], 0.0),
        (&["aa"], &["ab"], 8.3333),
        (&["a", "b"], &["a", "c"], 8.3333),
        (&["a"], &["a"], 16.6667),
        (&["a b c"], &["a b c"], 50.0),
        (&["a b c"], &["abc"], 50.0),
        (
            &[" risk assessment must be made of those who are qualified and expertise in the sector - these are the scientists ."],
            &["risk assessment has to be undertaken by those who are qualified and expert in that area - that is the scientists ."],
            63.361730,
        ),
        (
            &[" Die    Beziehung zwischen  Obama und Netanjahu ist nicht gerade  freundlich. "],
            &["Das Verhältnis zwischen Obama und Netanyahu ist nicht gerade freundschaftlich."],
            64.1302698,
        ),
        (
            &["Niemand hat die Absicht, eine Mauer zu errichten"],
            &["Niemand hat die Absicht, eine Mauer zu errichten"],
            100.0,
        ),
    ];
    for (h, r, expected) in cases {
        let got = corpus_score(&beta3, &streams(h, &[r]));
        assert!((got - expected).abs() < 1e-4, "{h:?}: {got}");
    }
    let eff = Chrf {
        beta: 3,
        ..Default::default()
    };
    let cases: [(&[&str], &[&str], f64); 7] = [
        (&["a"], &["a"], 100.0),
        (&[""], &["reference"], 0.0),
        (&["a b c"], &["a b c"], 100.0),
        (&["a b c"], &["abc"], 100.0),
        (&[""], &["c"], 0.0),
        (&["a", "b"], &["a", "c"], 50.0),
        (&["aa"], &["ab"], 25.0),
    ];
    for (h, r, expected) in cases {
        let got = corpus_score(&eff, &streams(h, &[r]));
        assert!((got - expected).abs() < 1e-4, "{h:?}: {got}");
    }
    let keep_ws = Chrf {
        beta: 3,
        whitespace: true,
        ..Default::default()
    };
    let cases: [(&str, &str, f64); 2] = [
        (
            "Die Beziehung zwischen Obama und Netanjahu ist nicht gerade freundlich.",
            "Das Verhältnis zwischen Obama und Netanyahu ist nicht gerade freundschaftlich.",
            67.3481606,
        ),
        (
            "risk assessment must be made of those who are qualified and expertise in the sector - these are the scientists .",
            "risk assessment has to be undertaken by those who are qualified and expert in that area - that is the scientists .",
            65.2414427,
        ),
    ];
    for (h, r, expected) in cases {
        let got = corpus_score(&keep_ws, &streams(&[h], &[&[r]]));
        assert!((got - expected).abs() < 1e-4, "{h}: {got}");
    }
    let eps = Chrf {
        eps_smoothing: true,
        ..Default::default()
    };
    let sentences = [
        (
            "Co nás nejvíc trápí, protože lékaři si vybírají, kdo bude žít a kdo zemře.",
            "Nejvíce smutní jsme z toho, že musíme rozhodovat o tom, kdo bude žít a kdo zemře.",
            39.14078509,
        ),
        (
            "Nebo prostě nemají vybavení, které by jim pomohlo, uvedli lékaři.",
            "A někdy nemáme ani potřebný materiál, abychom jim pomohli, popsali lékaři.",
            31.22557079,
        ),
        (
            "Lapali po dechu, jejich životy skončily dřív, než skutečně začaly.",
            "Lapali po dechu a pak jejich život skončil - dřív, než skutečně mohl začít, připomněli.",
            57.15704367,
        ),
    ];
    for (h, r, expected) in sentences {
        let got = sentence(&eps, h, &[r]);
        assert!((got - expected).abs() < 1e-4, "{h}: {got}");
    }
}

#[test]
fn sacrebleu_test_ter() {
    let cases: [(&[&str], &[&str], f64); 5] = [
        (&["aaaa bbbb cccc dddd"], &["aaaa bbbb cccc dddd"], 0.0),
        (&["dddd eeee ffff"], &["aaaa bbbb cccc"], 1.0),
        (&[""], &["a"], 1.0),
        (&["d e f g h a b c"], &["a b c d e f g h"], 1.0 / 8.0),
        (
            &[
                "wählen Sie \" Bild neu berechnen , \" um beim Ändern der Bildgröße Pixel hinzuzufügen oder zu entfernen , damit das Bild ungefähr dieselbe Größe aufweist wie die andere Größe .",
                "wenn Sie alle Aufgaben im aktuellen Dokument aktualisieren möchten , wählen Sie im Menü des Aufgabenbedienfelds die Option \" Alle Aufgaben aktualisieren . \"",
                "klicken Sie auf der Registerkarte \" Optionen \" auf die Schaltfläche \" Benutzerdefiniert \" und geben Sie Werte für \" Fehlerkorrektur-Level \" und \" Y / X-Verhältnis \" ein .",
                "Sie können beispielsweise ein Dokument erstellen , das ein Auto über die Bühne enthält .",
                "wählen Sie im Dialogfeld \" Neu aus Vorlage \" eine Vorlage aus und klicken Sie auf \" Neu . \"",
            ],
            &[
                "wählen Sie \" Bild neu berechnen , \" um beim Ändern der Bildgröße Pixel hinzuzufügen oder zu entfernen , damit die Darstellung des Bildes in einer anderen Größe beibehalten wird .",
                "wenn Sie alle Aufgaben im aktuellen Dokument aktualisieren möchten , wählen Sie im Menü des Aufgabenbedienfelds die Option \" Alle Aufgaben aktualisieren . \"",
                "klicken Sie auf der Registerkarte \" Optionen \" auf die Schaltfläche \" Benutzerdefiniert \" und geben Sie für \" Fehlerkorrektur-Level \" und \" Y / X-Verhältnis \" niedrigere Werte ein .",
                "Sie können beispielsweise ein Dokument erstellen , das ein Auto enthalt , das sich über die Bühne bewegt .",
                "wählen Sie im Dialogfeld \" Neu aus Vorlage \" eine Vorlage aus und klicken Sie auf \" Neu . \"",
            ],
            0.136,
        ),
    ];
    for (h, r, expected) in cases {
        let got = corpus_score(&Ter::default(), &streams(h, &[r]));
        assert!((got - 100.0 * expected).abs() < 1e-3, "{h:?}: {got}");
    }
}

#[test]
fn rouge_score_test_lsum() {
    let lsum = |r: &Rouge, target: &str, prediction: &str| r.score_segment(prediction, &[target])[3];
    let plain = Rouge::new(false);
    let s = lsum(&plain, "w1 w2 w3 w4 w5", "w1 w2 w6 w7 w8\nw1 w3 w8 w9 w5");
    assert!((s.recall - 80.0).abs() < 1e-9);
    assert!((s.precision - 40.0).abs() < 1e-9);
    assert!((s.fmeasure - 53.333).abs() < 1e-3);
    let stem = Rouge::new(true);
    let s = lsum(
        &stem,
        "First sentence.\nSecond Sentence.",
        "Second sentence.\nFirst Sentence.",
    );
    assert!((s.fmeasure - 100.0).abs() < 1e-6);
    let s = lsum(
        &stem,
        "First sentence. Second Sentence.",
        "Second sentence. First Sentence.",
    );
    assert!((s.fmeasure - 50.0).abs() < 1e-6);
}
