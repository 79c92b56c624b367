//! `score` (every metric in one table) and `coco` (pycocoevalcap BLEU and CIDEr-D).

use anyhow::Result;
use clap::Args;
use serde_json::json;

use super::commands::{evaluate, load};
use super::{segment_label, to_json, ConfidenceArgs, Format, FormatArgs, InputArgs};
use crate::chrf::Chrf;
use crate::coco::{self, coco_scores};
use crate::metric::{Corpus, Metric};
use crate::rouge::{RougeF, ROUGE_TYPES};
use crate::significance::ConfidenceInterval;
use crate::{Bleu, NltkBleu, Ter};
use nrvlm_core::Table;

#[derive(Debug, Clone, Args)]
pub struct CocoArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// Also report per-segment scores.
    #[arg(long)]
    pub per_segment: bool,
    #[command(flatten)]
    pub format: FormatArgs,
}

#[derive(Debug, Clone, Args)]
pub struct ScoreArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// Porter stemmer for ROUGE.
    #[arg(long)]
    pub stemmer: bool,
    #[command(flatten)]
    pub confidence: ConfidenceArgs,
    #[command(flatten)]
    pub format: FormatArgs,
}

pub fn coco(a: &CocoArgs) -> Result<String> {
    let loaded = load(&a.input)?;
    let corpus = &loaded.corpus;
    let scores = coco_scores(&corpus.hypotheses, &corpus.references)?;
    let signature = coco::signature(corpus.ref_count());
    Ok(match a.format.format {
        Format::Json => {
            let mut v = json!({
                "bleu": scores.bleu,
                "cider_d": scores.cider_d,
                "signature": signature.format(false),
            });
            if a.per_segment {
                v["segments"] = json!({"bleu": scores.bleu_segments, "cider_d": scores.cider_d_segments});
            }
            to_json(&v)
        }
        Format::Text => {
            let mut out = String::new();
            if a.per_segment {
                let mut t = Table::new(["segment", "BLEU-1", "BLEU-2", "BLEU-3", "BLEU-4", "CIDEr-D"]);
                for (i, (b, c)) in scores
                    .bleu_segments
                    .iter()
                    .zip(&scores.cider_d_segments)
                    .enumerate()
                {
                    let mut row = vec![segment_label(&loaded, i)];
                    row.extend(b.iter().map(|x| format!("{x:.2}")));
                    row.push(format!("{c:.2}"));
                    t.row(row);
                }
                out.push_str(&t.render());
                out.push('\n');
            }
            let mut t = Table::new(["metric", "score"]);
            for (k, b) in scores.bleu.iter().enumerate() {
                t.row([format!("BLEU-{}", k + 1), format!("{b:.2}")]);
            }
            t.row(["CIDEr-D".to_string(), format!("{:.2}", scores.cider_d)]);
            out.push_str(&t.render());
            out.push_str(&format!("signature: {signature}\n"));
            out.push_str("(whitespace tokens as given: coco-caption's PTB tokenisation is not applied)\n");
            out
        }
    })
}

/// One row of the `score` table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MetricRow {
    pub metric: String,
    pub score: f64,
    pub confidence: Option<ConfidenceInterval>,
    pub signature: String,
}

/// Every metric on one corpus: sacrebleu BLEU, nltk BLEU, chrF2, chrF2++, TER, ROUGE F,
/// and coco-caption BLEU-4 and CIDEr-D.
pub fn score_all(corpus: &Corpus, stemmer: bool, conf: &ConfidenceArgs) -> Result<Vec<MetricRow>> {
    let mut rows = Vec::new();
    let mut push = |label: &str, metric: &dyn Metric| -> Result<()> {
        let ev = evaluate(metric, corpus, conf)?;
        rows.push(MetricRow {
            metric: label.to_string(),
            score: ev.score,
            confidence: ev.ci,
            signature: ev.signature.format(false),
        });
        Ok(())
    };
    push("BLEU", &Bleu::default())?;
    push("chrF2", &Chrf::default())?;
    push("chrF2++", &Chrf::plus_plus())?;
    push("TER", &Ter::default())?;
    for t in ROUGE_TYPES {
        let m = RougeF::new(t, stemmer).expect("known rouge type");
        push(&format!("{} F", m.name()), &m)?;
    }
    let coco_sig = coco::signature(corpus.ref_count()).format(false);
    let c = coco_scores(&corpus.hypotheses, &corpus.references)?;
    for (metric, score) in [("BLEU-4 (coco)", c.bleu[3]), ("CIDEr-D", c.cider_d)] {
        rows.push(MetricRow {
            metric: metric.to_string(),
            score,
            confidence: None,
            signature: coco_sig.clone(),
        });
    }
    let nltk = NltkBleu::default();
    let nltk_score = nltk.corpus_bleu(&corpus.hypotheses, &corpus.references)?;
    rows.insert(
        1,
        MetricRow {
            metric: "BLEU (nltk)".to_string(),
            score: 100.0 * nltk_score,
            confidence: None,
            signature: nltk.signature(corpus.ref_count()).format(false),
        },
    );
    Ok(rows)
}

/// The `score` table as text.
pub fn render_rows(rows: &[MetricRow]) -> String {
    let with_ci = rows.iter().any(|r| r.confidence.is_some());
    let mut header = vec!["metric", "score"];
    if with_ci {
        header.push("95% CI");
    }
    header.push("signature");
    let mut t = Table::new(header);
    for r in rows {
        let mut row = vec![r.metric.clone(), format!("{:.2}", r.score)];
        if with_ci {
            row.push(
                r.confidence
                    .map_or_else(|| "-".to_string(), |c| format!("± {:.2}", c.half_width)),
            );
        }
        row.push(r.signature.clone());
        t.row(row);
    }
    t.render()
}

pub fn score(a: &ScoreArgs) -> Result<String> {
    let loaded = load(&a.input)?;
    let rows = score_all(&loaded.corpus, a.stemmer, &a.confidence)?;
    Ok(match a.format.format {
        Format::Json => to_json(&json!({ "segments": loaded.corpus.len(), "metrics": rows })),
        Format::Text => render_rows(&rows),
    })
}
