//! `bleu`, `rouge`, `chrf` and `ter`.

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use rayon::prelude::*;
use serde_json::{json, Value};

use super::{segment_label, to_json, ConfidenceArgs, Format, FormatArgs, InputArgs};
use crate::chrf::Chrf;
use crate::input::{check_segment_words, load_corpus, LoadedCorpus};
use crate::metric::{corpus_statistics, segment_scores, sum_statistics, Corpus, Metric};
use crate::rouge::{Prf, Rouge, ROUGE_TYPES};
use crate::significance::{bootstrap_ci, ConfidenceInterval};
use crate::tokenize::tercom::TercomOptions;
use crate::{Bleu, BleuTokenizer, NltkBleu, Signature, Smoothing, Ter};
use nrvlm_core::Table;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Flavor {
    /// sacrebleu 2.6.0 (`BLEU()`, `sentence_bleu` per segment).
    Sacrebleu,
    /// nltk 3.10 `corpus_bleu` / `sentence_bleu` on whitespace tokens.
    Nltk,
}

/// Inputs and outputs shared by `bleu`, `chrf` and `ter`.
#[derive(Debug, Clone, Args)]
pub struct ScoringArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// Also report one sentence score per segment.
    #[arg(long)]
    pub per_segment: bool,
    #[command(flatten)]
    pub confidence: ConfidenceArgs,
    /// text: sacrebleu's score line; json: score, signature, interval, segments;
    /// sacrebleu-json: sacrebleu's own `-f json` object, key for key.
    #[arg(long, value_enum, default_value_t = ScoreFormat::Text)]
    pub format: ScoreFormat,
    /// Decimals of the score in --format sacrebleu-json (sacrebleu's `-w`).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(0..=10))]
    pub width: u8,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ScoreFormat {
    Text,
    Json,
    SacrebleuJson,
}

/// sacrebleu's `Score.format(is_json=True)`: name, score and the interval rounded to
/// `width` decimals, the signature, BLEU's verbose line, then each signature field as a
/// string; printed as `json.dumps(indent=1, ensure_ascii=False)`.
fn sacrebleu_json(
    name: &str,
    score: f64,
    signature: &Signature,
    ci: Option<ConfidenceInterval>,
    verbose: &str,
    width: u8,
) -> String {
    let w = usize::from(width);
    let rounded = |x: f64| -> Value {
        let text = format!("{x:.w$}");
        match serde_json::Number::from_f64(text.parse::<f64>().unwrap_or(x)) {
            Some(n) => Value::Number(n),
            None => Value::Null,
        }
    };
    let sig = signature.format(false);
    let mut v = serde_json::Map::new();
    v.insert("name".into(), json!(name));
    v.insert("score".into(), rounded(score));
    v.insert("signature".into(), json!(sig));
    if let Some(ci) = ci {
        v.insert("confidence_mean".into(), rounded(ci.mean));
        v.insert("confidence_var".into(), rounded(ci.half_width));
        v.insert(
            "confidence".into(),
            json!(format!("μ = {:.w$} ± {:.w$}", ci.mean, ci.half_width)),
        );
    }
    if !verbose.is_empty() {
        v.insert("verbose_score".into(), json!(verbose));
    }
    for field in sig.split('|') {
        if let Some((key, value)) = field.split_once(':') {
            v.insert(key.into(), json!(value));
        }
    }
    let mut out = Vec::new();
    let formatter = serde_json::ser::PrettyFormatter::with_indent(b" ");
    let mut ser = serde_json::Serializer::with_formatter(&mut out, formatter);
    serde::Serialize::serialize(&Value::Object(v), &mut ser).expect("a JSON value serialises");
    out.push(b'\n');
    String::from_utf8(out).expect("serde_json writes UTF-8")
}

/// sacrebleu prints per-segment scores as text lines even with `-f json`; this tool
/// keeps them in `--format json`.
fn check_sacrebleu_json(common: &ScoringArgs) -> Result<()> {
    if common.format == ScoreFormat::SacrebleuJson && common.per_segment {
        bail!("--per-segment is not available with --format sacrebleu-json (sacrebleu prints segments as text); use --format json");
    }
    Ok(())
}

#[derive(Debug, Clone, Args)]
pub struct BleuArgs {
    #[command(flatten)]
    pub common: ScoringArgs,
    /// sacrebleu tokenizer: 13a (default), intl, char, none.
    #[arg(long, value_name = "TOK")]
    pub tokenize: Option<String>,
    /// Lower-case before tokenising (sacrebleu `-lc`).
    #[arg(long)]
    pub lowercase: bool,
    /// sacrebleu smoothing: exp (default), floor (0.1), add-k (1), none.
    #[arg(long, value_name = "METHOD")]
    pub smooth: Option<String>,
    /// Which library's BLEU to reproduce.
    #[arg(long, value_enum, default_value_t = Flavor::Sacrebleu)]
    pub flavor: Flavor,
    /// nltk SmoothingFunction method, 0-7 (with --flavor nltk).
    #[arg(long, value_name = "K")]
    pub nltk_smoothing: Option<u8>,
}

#[derive(Debug, Clone, Args)]
pub struct RougeArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// Porter-stem tokens longer than 3 characters (rouge-score `use_stemmer=True`).
    #[arg(long)]
    pub stemmer: bool,
    /// Also report precision/recall/F per segment.
    #[arg(long)]
    pub per_segment: bool,
    #[command(flatten)]
    pub format: FormatArgs,
}

#[derive(Debug, Clone, Args)]
pub struct ChrfArgs {
    #[command(flatten)]
    pub common: ScoringArgs,
    /// Word n-gram order: 0 for chrF, 2 for chrF++.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=6))]
    pub word_order: u8,
    /// Lower-case first.
    #[arg(long)]
    pub lowercase: bool,
}

#[derive(Debug, Clone, Args)]
pub struct TerArgs {
    #[command(flatten)]
    pub common: ScoringArgs,
    /// Keep case (sacrebleu lower-cases for TER by default).
    #[arg(long)]
    pub case_sensitive: bool,
    /// Apply tercom's western normalisation (punctuation split, 's split).
    #[arg(long)]
    pub normalized: bool,
    /// Remove punctuation.
    #[arg(long)]
    pub no_punct: bool,
}

pub(super) fn load(input: &InputArgs) -> Result<LoadedCorpus> {
    let t = std::time::Instant::now();
    let loaded = load_corpus(&input.hyp, &input.refs)?;
    tracing::debug!(
        ms = t.elapsed().as_secs_f64() * 1e3,
        segments = loaded.corpus.hypotheses.len(),
        "read"
    );
    let t = std::time::Instant::now();
    check_segment_words(&loaded, &input.hyp, &input.refs, input.max_segment_words)?;
    tracing::debug!(ms = t.elapsed().as_secs_f64() * 1e3, "segment length check");
    Ok(loaded)
}

fn ci_json(ci: Option<(ConfidenceInterval, &ConfidenceArgs)>) -> Value {
    match ci {
        Some((ci, a)) => json!({
            "mean": ci.mean, "half_width": ci.half_width, "samples": a.confidence_n, "seed": a.seed
        }),
        None => Value::Null,
    }
}

/// sacrebleu's `Score.format`: `NAME|sig = 12.34 (μ = 12.30 ± 1.10) verbose`.
fn score_line(
    name: &str,
    sig: &Signature,
    score: f64,
    ci: Option<ConfidenceInterval>,
    verbose: &str,
) -> String {
    let mut s = format!("{name}|{sig} = {score:.2}");
    if let Some(ci) = ci {
        s.push_str(&format!(" (μ = {:.2} ± {:.2})", ci.mean, ci.half_width));
    }
    if !verbose.is_empty() {
        s.push(' ');
        s.push_str(verbose);
    }
    s.push('\n');
    s
}

fn segments_table(loaded: &LoadedCorpus, scores: &[f64]) -> String {
    let mut t = Table::new(["segment", "score"]);
    for (i, s) in scores.iter().enumerate() {
        t.row([segment_label(loaded, i), format!("{s:.2}")]);
    }
    t.render()
}

/// Score, optional interval and signature of any `Metric`.
pub(super) struct Evaluated {
    pub score: f64,
    pub statistics: Vec<f64>,
    pub ci: Option<ConfidenceInterval>,
    pub signature: Signature,
}

pub(super) fn evaluate(metric: &dyn Metric, corpus: &Corpus, conf: &ConfidenceArgs) -> Result<Evaluated> {
    let t = std::time::Instant::now();
    let stats = corpus_statistics(metric, corpus);
    let total = sum_statistics(&stats);
    tracing::debug!(ms = t.elapsed().as_secs_f64() * 1e3, "tokenize and count");
    let mut signature = metric.signature(corpus.ref_count());
    let ci = if conf.confidence {
        if conf.confidence_n < 1 {
            bail!("--confidence-n must be at least 1");
        }
        signature = signature.with_bootstrap(conf.confidence_n, Some(conf.seed));
        Some(bootstrap_ci(metric, &stats, conf.confidence_n, conf.seed))
    } else {
        None
    };
    Ok(Evaluated {
        score: metric.score_from_statistics(&total),
        statistics: total,
        ci,
        signature,
    })
}

pub fn bleu(a: &BleuArgs) -> Result<String> {
    match a.flavor {
        Flavor::Sacrebleu => sacrebleu_bleu(a),
        Flavor::Nltk => nltk_bleu(a),
    }
}

fn sacrebleu_bleu(a: &BleuArgs) -> Result<String> {
    check_sacrebleu_json(&a.common)?;
    if a.nltk_smoothing.is_some() {
        bail!("--nltk-smoothing applies to --flavor nltk only");
    }
    let bleu = Bleu {
        tokenizer: a.tokenize.as_deref().unwrap_or("13a").parse::<BleuTokenizer>()?,
        lowercase: a.lowercase,
        smoothing: a.smooth.as_deref().unwrap_or("exp").parse::<Smoothing>()?,
        effective_order: false,
    };
    let loaded = load(&a.common.input)?;
    let corpus = &loaded.corpus;
    let ev = evaluate(&bleu, corpus, &a.common.confidence)?;
    let score = bleu.compute(&ev.statistics);
    let segments = a
        .common
        .per_segment
        .then(|| segment_scores(&bleu.sentence(), corpus));
    let report = BleuReport {
        score: score.score,
        precisions: score.precisions.clone(),
        bp: score.bp,
        sys_len: score.sys_len,
        ref_len: score.ref_len,
        verbose: score.verbose(),
        signature: ev.signature,
        ci: ev.ci,
        segments,
    };
    let t = std::time::Instant::now();
    let out = report.render(&loaded, a);
    tracing::debug!(ms = t.elapsed().as_secs_f64() * 1e3, "render");
    Ok(out)
}

/// What `bleu` prints, whichever flavour computed it.
struct BleuReport {
    score: f64,
    precisions: Vec<f64>,
    bp: f64,
    sys_len: usize,
    ref_len: usize,
    /// sacrebleu's text after the score (`68.2/45.6/... (BP = ...)`).
    verbose: String,
    signature: Signature,
    ci: Option<ConfidenceInterval>,
    segments: Option<Vec<f64>>,
}

impl BleuReport {
    fn render(&self, loaded: &LoadedCorpus, a: &BleuArgs) -> String {
        match a.common.format {
            ScoreFormat::SacrebleuJson => sacrebleu_json(
                "BLEU",
                self.score,
                &self.signature,
                self.ci,
                &self.verbose,
                a.common.width,
            ),
            ScoreFormat::Json => {
                let mut v = json!({
                    "name": "BLEU",
                    "score": self.score,
                    "precisions": self.precisions,
                    "bp": self.bp,
                    "sys_len": self.sys_len,
                    "ref_len": self.ref_len,
                    "signature": self.signature.format(false),
                    "short_signature": self.signature.format(true),
                });
                if let Some(ci) = self.ci {
                    v["confidence"] = ci_json(Some((ci, &a.common.confidence)));
                }
                if let Some(s) = &self.segments {
                    v["segments"] = json!(s);
                }
                to_json(&v)
            }
            ScoreFormat::Text => {
                let mut out = String::new();
                if let Some(s) = &self.segments {
                    out.push_str(&segments_table(loaded, s));
                }
                out.push_str(&score_line(
                    "BLEU",
                    &self.signature,
                    self.score,
                    self.ci,
                    &self.verbose,
                ));
                out
            }
        }
    }
}

fn nltk_bleu(a: &BleuArgs) -> Result<String> {
    if a.tokenize.is_some() || a.smooth.is_some() || a.lowercase {
        bail!("--tokenize, --smooth and --lowercase apply to --flavor sacrebleu only (nltk uses whitespace tokens)");
    }
    if a.common.confidence.confidence {
        bail!("--confidence is not available for --flavor nltk (its corpus smoothing is not a sum over segments)");
    }
    if a.common.format == ScoreFormat::SacrebleuJson {
        bail!("--format sacrebleu-json describes sacrebleu's BLEU; --flavor nltk has --format json");
    }
    let nltk = NltkBleu::new(a.nltk_smoothing.unwrap_or(0))?;
    let loaded = load(&a.common.input)?;
    let corpus = &loaded.corpus;
    let score = nltk.corpus_score(&corpus.hypotheses, &corpus.references)?;
    let segments = if a.common.per_segment {
        let scores: Result<Vec<f64>> = (0..corpus.len())
            .into_par_iter()
            .map(|i| {
                let (h, r) = corpus.segment(i);
                nltk.sentence_bleu(h, &r)
                    .map(|s| 100.0 * s)
                    .with_context(|| segment_label(&loaded, i))
            })
            .collect();
        Some(scores?)
    } else {
        None
    };
    let prec: Vec<String> = score.precisions.iter().map(|p| format!("{p:.1}")).collect();
    let report = BleuReport {
        score: 100.0 * score.bleu,
        verbose: format!(
            "{} (BP = {:.3} hyp_len = {} ref_len = {})",
            prec.join("/"),
            score.bp,
            score.sys_len,
            score.ref_len
        ),
        precisions: score.precisions,
        bp: score.bp,
        sys_len: score.sys_len,
        ref_len: score.ref_len,
        signature: nltk.signature(corpus.ref_count()),
        ci: None,
        segments,
    };
    Ok(report.render(&loaded, a))
}

/// Per-segment ROUGE scores (all four variants) and their means.
fn rouge_scores(rouge: &Rouge, corpus: &Corpus) -> (Vec<Vec<Prf>>, Vec<Prf>) {
    let per: Vec<Vec<Prf>> = (0..corpus.len())
        .into_par_iter()
        .map(|i| {
            let (h, r) = corpus.segment(i);
            rouge.score_segment(h, &r)
        })
        .collect();
    let n = per.len().max(1) as f64;
    let means = (0..ROUGE_TYPES.len())
        .map(|k| {
            let mut m = Prf::default();
            for seg in &per {
                m.precision += seg[k].precision;
                m.recall += seg[k].recall;
                m.fmeasure += seg[k].fmeasure;
            }
            Prf {
                precision: m.precision / n,
                recall: m.recall / n,
                fmeasure: m.fmeasure / n,
            }
        })
        .collect();
    (per, means)
}

pub fn rouge(a: &RougeArgs) -> Result<String> {
    let loaded = load(&a.input)?;
    let corpus = &loaded.corpus;
    let rouge = Rouge::new(a.stemmer);
    let (per, means) = rouge_scores(&rouge, corpus);
    let signature = rouge.signature(corpus.ref_count());
    Ok(match a.format.format {
        Format::Json => {
            let mut v = json!({});
            for (k, t) in ROUGE_TYPES.iter().enumerate() {
                v[*t] = json!(means[k]);
            }
            v["signature"] = json!(signature.format(false));
            if a.per_segment {
                let mut segs = json!({});
                for (k, t) in ROUGE_TYPES.iter().enumerate() {
                    let rows: Vec<[f64; 3]> = per
                        .iter()
                        .map(|s| [s[k].precision, s[k].recall, s[k].fmeasure])
                        .collect();
                    segs[*t] = json!(rows);
                }
                v["segments"] = segs;
            }
            to_json(&v)
        }
        Format::Text => {
            let mut out = String::new();
            if a.per_segment {
                let mut t = Table::new(["segment", "rouge1 F", "rouge2 F", "rougeL F", "rougeLsum F"]);
                for (i, s) in per.iter().enumerate() {
                    let mut row = vec![segment_label(&loaded, i)];
                    row.extend(s.iter().map(|p| format!("{:.2}", p.fmeasure)));
                    t.row(row);
                }
                out.push_str(&t.render());
                out.push('\n');
            }
            let mut t = Table::new(["metric", "precision", "recall", "F"]);
            for (k, name) in ROUGE_TYPES.iter().enumerate() {
                let m = means[k];
                t.row([
                    name.to_string(),
                    format!("{:.2}", m.precision),
                    format!("{:.2}", m.recall),
                    format!("{:.2}", m.fmeasure),
                ]);
            }
            out.push_str(&t.render());
            out.push_str(&format!("signature: {signature}\n"));
            out
        }
    })
}

fn simple_metric(metric: &dyn Metric, common: &ScoringArgs) -> Result<String> {
    check_sacrebleu_json(common)?;
    let (input, per_segment, conf, format) = (
        &common.input,
        common.per_segment,
        &common.confidence,
        common.format,
    );
    let loaded = load(input)?;
    let corpus = &loaded.corpus;
    let ev = evaluate(metric, corpus, conf)?;
    let segments = per_segment.then(|| segment_scores(metric, corpus));
    let name = metric.name();
    Ok(match format {
        ScoreFormat::SacrebleuJson => sacrebleu_json(&name, ev.score, &ev.signature, ev.ci, "", common.width),
        ScoreFormat::Json => {
            let mut v = json!({
                "name": name,
                "score": ev.score,
                "signature": ev.signature.format(false),
                "short_signature": ev.signature.format(true),
            });
            if let Some(ci) = ev.ci {
                v["confidence"] = ci_json(Some((ci, conf)));
            }
            if let Some(s) = segments {
                v["segments"] = json!(s);
            }
            to_json(&v)
        }
        ScoreFormat::Text => {
            let mut out = String::new();
            if let Some(s) = &segments {
                out.push_str(&segments_table(&loaded, s));
            }
            out.push_str(&score_line(&name, &ev.signature, ev.score, ev.ci, ""));
            out
        }
    })
}

pub fn chrf(a: &ChrfArgs) -> Result<String> {
    let chrf = Chrf {
        word_order: usize::from(a.word_order),
        lowercase: a.lowercase,
        ..Default::default()
    };
    simple_metric(&chrf, &a.common)
}

pub fn ter(a: &TerArgs) -> Result<String> {
    let ter = Ter {
        tokenizer: TercomOptions {
            normalized: a.normalized,
            no_punct: a.no_punct,
            case_sensitive: a.case_sensitive,
        },
    };
    simple_metric(&ter, &a.common)
}
