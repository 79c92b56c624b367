//! Parity with sacrebleu 2.6.0, nltk 3.10 and rouge-score 0.1.2 on the corpora in
//! `fixtures/parity.json` (made by `fixtures/make_fixtures.py`). Every value to 1e-9,
//! except bootstrap intervals (sacrebleu resamples in float32; see `significance`).

use std::sync::LazyLock;

use nrvlm_metrics::chrf::Chrf;
use nrvlm_metrics::numpy_rng::NumpyRng;
use nrvlm_metrics::significance::{bootstrap_ci, paired_test, PairedTestKind};
use nrvlm_metrics::tokenize::tercom::TercomOptions;
use nrvlm_metrics::tokenize::{tokenize_13a, tokenize_intl};
use nrvlm_metrics::{
    corpus_statistics, sum_statistics, Bleu, BleuTokenizer, Corpus, Metric, NltkBleu, Rouge, Smoothing, Ter,
};
use serde_json::Value;

static FIXTURES: LazyLock<Value> = LazyLock::new(|| {
    let text = include_str!("fixtures/parity.json");
    serde_json::from_str(text).expect("parity.json parses")
});

const TOL: f64 = 1e-9;

fn corpus(name: &str) -> Corpus {
    let c = &FIXTURES["corpora"][name];
    let hyps = c["hyps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    let refs = c["refs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|rs| {
            rs.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_str().unwrap().to_string())
                .collect()
        })
        .collect();
    Corpus {
        hypotheses: hyps,
        references: refs,
    }
}

fn system2(name: &str) -> Vec<String> {
    FIXTURES["corpora"][name]["system2"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn close(actual: f64, expected: f64, tol: f64, what: &str) {
    assert!(
        (actual - expected).abs() <= tol,
        "{what}: got {actual:.15}, sacrebleu/nltk/rouge-score give {expected:.15}"
    );
}

fn cases(kind: &str) -> &'static Vec<Value> {
    FIXTURES[kind].as_array().unwrap()
}

#[test]
fn bleu_matches_sacrebleu() {
    let cases = cases("bleu");
    assert!(cases.len() >= 60);
    for case in cases {
        let name = case["corpus"].as_str().unwrap();
        let corpus = corpus(name);
        let smoothing: Smoothing = case["smooth"].as_str().unwrap().parse().unwrap();
        let bleu = Bleu {
            tokenizer: case["tokenize"]
                .as_str()
                .unwrap()
                .parse::<BleuTokenizer>()
                .unwrap(),
            lowercase: case["lowercase"].as_bool().unwrap(),
            smoothing,
            effective_order: false,
        };
        let what = format!("{name} {}", case["formatted"]);
        let score = bleu.compute(&sum_statistics(&corpus_statistics(&bleu, &corpus)));
        close(score.score, f(&case["score"]), TOL, &what);
        close(score.bp, f(&case["bp"]), TOL, &what);
        assert_eq!(score.sys_len as u64, case["sys_len"].as_u64().unwrap(), "{what}");
        assert_eq!(score.ref_len as u64, case["ref_len"].as_u64().unwrap(), "{what}");
        for (p, e) in score
            .precisions
            .iter()
            .zip(case["precisions"].as_array().unwrap())
        {
            close(*p, f(e), TOL, &what);
        }
        let sig = bleu.signature(corpus.ref_count());
        assert_eq!(sig.format(false), case["signature"].as_str().unwrap());
        assert_eq!(sig.format(true), case["short_signature"].as_str().unwrap());
        let formatted = format!(
            "BLEU|{} = {:.2} {}",
            sig.format(false),
            score.score,
            score.verbose()
        );
        assert_eq!(formatted, case["formatted"].as_str().unwrap());
        let sentence = bleu.sentence();
        for (i, e) in case["sentence"].as_array().unwrap().iter().enumerate() {
            let (h, r) = corpus.segment(i);
            let s = sentence.score_from_statistics(&sentence.segment_statistics(h, &r));
            close(s, f(e), TOL, &format!("{what} sentence {i}"));
        }
    }
}

#[test]
fn nltk_bleu_matches_nltk() {
    for case in cases("nltk") {
        let name = case["corpus"].as_str().unwrap();
        let corpus = corpus(name);
        let method = case["method"].as_u64().unwrap() as u8;
        let bleu = NltkBleu::new(method).unwrap();
        let what = format!("{name} method{method}");
        let got = bleu.corpus_bleu(&corpus.hypotheses, &corpus.references);
        match case["corpus_bleu"].as_f64() {
            Some(e) => close(got.unwrap(), e, TOL, &what),
            None => assert!(got.is_err(), "{what}: nltk raised, we returned {got:?}"),
        }
        for (i, e) in case["sentence"].as_array().unwrap().iter().enumerate() {
            let (h, r) = corpus.segment(i);
            let got = bleu.sentence_bleu(h, &r);
            match e.as_f64() {
                Some(e) => close(got.unwrap(), e, TOL, &format!("{what} sentence {i}")),
                None => assert!(
                    got.is_err(),
                    "{what} sentence {i}: nltk raised, we returned {got:?}"
                ),
            }
        }
    }
}

#[test]
fn rouge_matches_rouge_score() {
    let types = ["rouge1", "rouge2", "rougeL", "rougeLsum"];
    for case in cases("rouge") {
        let name = case["corpus"].as_str().unwrap();
        let corpus = corpus(name);
        let stemmer = case["stemmer"].as_bool().unwrap();
        let rouge = Rouge::new(stemmer);
        for i in 0..corpus.len() {
            let (h, r) = corpus.segment(i);
            let got = rouge.score_segment(h, &r);
            for (k, t) in types.iter().enumerate() {
                let e = &case["segments"][t][i];
                let what = format!("{name} stem={stemmer} {t} segment {i}");
                close(got[k].precision, 100.0 * f(&e[0]), TOL, &what);
                close(got[k].recall, 100.0 * f(&e[1]), TOL, &what);
                close(got[k].fmeasure, 100.0 * f(&e[2]), TOL, &what);
            }
        }
    }
}

#[test]
fn chrf_matches_sacrebleu() {
    for case in cases("chrf") {
        let name = case["corpus"].as_str().unwrap();
        let corpus = corpus(name);
        let chrf = Chrf {
            word_order: case["word_order"].as_u64().unwrap() as usize,
            lowercase: case["lowercase"].as_bool().unwrap(),
            whitespace: case["whitespace"].as_bool().unwrap(),
            ..Default::default()
        };
        let what = format!("{name} {}", case["signature"]);
        assert_eq!(chrf.name(), case["name"].as_str().unwrap());
        close(
            chrf.score_from_statistics(&sum_statistics(&corpus_statistics(&chrf, &corpus))),
            f(&case["score"]),
            TOL,
            &what,
        );
        assert_eq!(
            chrf.signature(corpus.ref_count()).format(false),
            case["signature"].as_str().unwrap()
        );
        for (i, e) in case["sentence"].as_array().unwrap().iter().enumerate() {
            let (h, r) = corpus.segment(i);
            close(
                chrf.score_from_statistics(&chrf.segment_statistics(h, &r)),
                f(e),
                TOL,
                &format!("{what} sentence {i}"),
            );
        }
    }
}

#[test]
fn ter_matches_sacrebleu() {
    for case in cases("ter") {
        let name = case["corpus"].as_str().unwrap();
        let corpus = corpus(name);
        let ter = Ter {
            tokenizer: TercomOptions {
                case_sensitive: case["case_sensitive"].as_bool().unwrap(),
                normalized: case["normalized"].as_bool().unwrap(),
                no_punct: case["no_punct"].as_bool().unwrap(),
            },
        };
        let what = format!("{name} {}", case["signature"]);
        for (i, e) in case["sentence"].as_array().unwrap().iter().enumerate() {
            let (h, r) = corpus.segment(i);
            close(
                ter.score_from_statistics(&ter.segment_statistics(h, &r)),
                f(e),
                TOL,
                &format!("{what} sentence {i}"),
            );
        }
        close(
            ter.score_from_statistics(&sum_statistics(&corpus_statistics(&ter, &corpus))),
            f(&case["score"]),
            TOL,
            &what,
        );
        assert_eq!(
            ter.signature(corpus.ref_count()).format(false),
            case["signature"].as_str().unwrap()
        );
    }
}

#[test]
fn tokenizers_match_sacrebleu() {
    for pair in FIXTURES["tokenizers"]["13a"].as_array().unwrap() {
        assert_eq!(
            tokenize_13a(pair[0].as_str().unwrap()),
            pair[1].as_str().unwrap(),
            "13a of {}",
            pair[0]
        );
    }
    for pair in FIXTURES["tokenizers"]["intl"].as_array().unwrap() {
        assert_eq!(
            tokenize_intl(pair[0].as_str().unwrap()),
            pair[1].as_str().unwrap(),
            "intl of {}",
            pair[0]
        );
    }
}

#[test]
fn numpy_generator_matches_numpy() {
    let np = &FIXTURES["numpy"];
    let mut rng = NumpyRng::new(12345);
    for e in np["raw_u64"].as_array().unwrap() {
        assert_eq!(rng.next_u64().to_string(), e.as_str().unwrap());
    }
    let as_usize = |v: &Value| -> Vec<usize> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap() as usize)
            .collect()
    };
    assert_eq!(NumpyRng::new(12345).choice(7, 50), as_usize(&np["choice_7x50"]));
    assert_eq!(
        NumpyRng::new(99).choice(300_000, 20),
        as_usize(&np["choice_300000x20"])
    );
    let bools: Vec<usize> = NumpyRng::new(12345)
        .bools(100)
        .into_iter()
        .map(usize::from)
        .collect();
    assert_eq!(bools, as_usize(&np["bools_100"]));
}

fn metric_by_name(name: &str) -> Box<dyn Metric> {
    match name {
        "BLEU" => Box::new(Bleu::default()),
        "chrF2" => Box::new(Chrf::default()),
        "TER" => Box::new(Ter::default()),
        other => panic!("unknown metric {other}"),
    }
}

/// Same resampled segments as sacrebleu; it sums them in float32, we in f64
/// (observed differences are below 4e-6).
const CI_TOL: f64 = 1e-5;

#[test]
fn bootstrap_ci_matches_sacrebleu() {
    for case in cases("ci") {
        let corpus = corpus(case["corpus"].as_str().unwrap());
        let metric = metric_by_name(case["metric"].as_str().unwrap());
        let stats = corpus_statistics(metric.as_ref(), &corpus);
        let ci = bootstrap_ci(metric.as_ref(), &stats, 1000, 12345);
        let what = format!("{} {}", case["corpus"], case["metric"]);
        close(ci.mean, f(&case["mean"]), CI_TOL, &what);
        close(ci.half_width, f(&case["ci"]), CI_TOL, &what);
        let sig = metric
            .signature(corpus.ref_count())
            .with_bootstrap(1000, Some(12345));
        assert_eq!(sig.format(false), case["signature"].as_str().unwrap());
    }
}

#[test]
fn paired_tests_match_sacrebleu() {
    for case in cases("paired") {
        let name = case["corpus"].as_str().unwrap();
        let corpus = corpus(name);
        let system = corpus.with_hypotheses(system2(name));
        let kind = match case["test"].as_str().unwrap() {
            "bs" => PairedTestKind::Bs,
            _ => PairedTestKind::Ar,
        };
        let trials = case["trials"].as_u64().unwrap() as usize;
        for (metric_name, expected) in case["metrics"].as_object().unwrap() {
            let metric = metric_by_name(metric_name);
            let bl = corpus_statistics(metric.as_ref(), &corpus);
            let sy = corpus_statistics(metric.as_ref(), &system);
            let r = paired_test(metric.as_ref(), &bl, &sy, kind, trials, 12345);
            let what = format!("{name} {kind:?} {metric_name}");
            close(r.baseline_score, f(&expected["baseline_score"]), TOL, &what);
            close(r.system_score, f(&expected["system_score"]), TOL, &what);
            close(r.p_value, f(&expected["p_value"]), TOL, &what);
            if let Some(ci) = r.system_ci {
                close(ci.mean, f(&expected["system_mean"]), CI_TOL, &what);
                close(ci.half_width, f(&expected["system_ci"]), CI_TOL, &what);
                let bl_ci = r.baseline_ci.unwrap();
                close(bl_ci.mean, f(&expected["baseline_mean"]), CI_TOL, &what);
                close(bl_ci.half_width, f(&expected["baseline_ci"]), CI_TOL, &what);
            }
            let sig = metric.signature(corpus.ref_count());
            let sig = match kind {
                PairedTestKind::Bs => sig.with_bootstrap(trials, Some(12345)),
                PairedTestKind::Ar => sig.with_approximate_randomization(trials, Some(12345)),
            };
            assert_eq!(
                sig.format(false),
                expected["signature"].as_str().unwrap(),
                "{what}"
            );
        }
    }
}

#[test]
fn coco_bleu_and_cider_d_match_pycocoevalcap() {
    for case in cases("coco") {
        let name = case["corpus"].as_str().unwrap();
        let corpus = corpus(name);
        let got = nrvlm_metrics::coco::coco_scores(&corpus.hypotheses, &corpus.references);
        let Some(cider) = case["cider"].as_f64() else {
            assert!(got.is_err(), "{name}: pycocoevalcap failed, we returned {got:?}");
            continue;
        };
        let got = got.unwrap();
        for k in 0..4 {
            close(
                got.bleu[k],
                100.0 * f(&case["bleu"][k]),
                TOL,
                &format!("{name} Bleu_{}", k + 1),
            );
        }
        for (i, seg) in case["bleu_segments"].as_array().unwrap().iter().enumerate() {
            for k in 0..4 {
                close(
                    got.bleu_segments[i][k],
                    100.0 * f(&seg[k]),
                    TOL,
                    &format!("{name} segment {i} Bleu_{}", k + 1),
                );
            }
        }
        close(got.cider_d, 100.0 * cider, TOL, &format!("{name} CIDEr-D"));
        for (i, e) in case["cider_segments"].as_array().unwrap().iter().enumerate() {
            close(
                got.cider_d_segments[i],
                100.0 * f(e),
                TOL,
                &format!("{name} segment {i} CIDEr-D"),
            );
        }
    }
}
