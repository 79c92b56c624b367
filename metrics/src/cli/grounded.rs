//! `nrvlm-metrics grounded`: grounded step accuracy of instruction JSONL against the
//! steps' facts (`nrvlm-sim facts` writes them), per field with Wilson 95% intervals.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;
use serde::Serialize;

use super::{Format, FormatArgs};
use crate::grounded::{read_facts, score_records, GroundedCounts, Grounding};
use crate::rates::wilson;
use nrvlm_core::records::read_records;
use nrvlm_core::Table;

/// The JSON output's schema version.
pub const GROUNDED_FORMAT: &str = "nrvlm-grounded/1";

#[derive(Debug, Clone, Args)]
pub struct GroundedArgs {
    /// Instruction JSONL to score (each record is scored; several per step allowed).
    #[arg(long, value_name = "HYP")]
    pub hyp: PathBuf,
    /// Step facts JSONL of the same episodes (`nrvlm-sim facts --data DS --out FILE`).
    #[arg(long, value_name = "FACTS")]
    pub facts: PathBuf,
    /// A grounding lexicon (default: the bundled data/grounding-lexicon.json).
    #[arg(long, value_name = "FILE")]
    pub lexicon: Option<PathBuf>,
    /// Also list each record's answers (JSON only).
    #[arg(long)]
    pub per_step: bool,
    #[command(flatten)]
    pub format: FormatArgs,
}

/// One field's score with its Wilson interval (percentages).
#[derive(Debug, Clone, Serialize)]
pub struct FieldScore {
    pub field: &'static str,
    pub score: f64,
    pub low: f64,
    pub high: f64,
    pub hits: usize,
    pub asked: usize,
}

/// Every field of a count, in report order.
pub fn field_scores(counts: &GroundedCounts) -> Vec<FieldScore> {
    counts
        .fields()
        .into_iter()
        .map(|(field, c)| {
            let (low, high) = wilson(c.hits, c.asked);
            FieldScore {
                field,
                score: c.score(),
                low: 100.0 * low,
                high: 100.0 * high,
                hits: c.hits,
                asked: c.asked,
            }
        })
        .collect()
}

/// The grounding of a lexicon argument (the bundled one by default).
pub fn load_grounding(lexicon: Option<&std::path::Path>) -> Result<Grounding> {
    Ok(match lexicon {
        Some(path) => Grounding::from_file(path)?,
        None => Grounding::bundled(),
    })
}

pub fn grounded(a: &GroundedArgs) -> Result<String> {
    let grounding = load_grounding(a.lexicon.as_deref())?;
    let facts = read_facts(&a.facts)?;
    let records: Vec<_> = read_records(&a.hyp)?.into_iter().map(|(_, r)| r).collect();
    if records.is_empty() {
        bail!("{}: no records", a.hyp.display());
    }
    let (counts, per_record) = score_records(&grounding, &records, &facts)?;
    let scores = field_scores(&counts);
    let signature = grounding.signature().format(false);
    Ok(match a.format.format {
        Format::Json => {
            let mut v = serde_json::json!({
                "format": GROUNDED_FORMAT,
                "instructions": records.len(),
                "fields": scores,
                "signature": signature,
            });
            if a.per_step {
                v["per_step"] = serde_json::json!(records
                    .iter()
                    .zip(&per_record)
                    .map(|(r, g)| serde_json::json!({
                        "episode": r.episode, "step": r.step, "grounded": g.grounded(), "answers": g,
                    }))
                    .collect::<Vec<_>>());
            }
            super::to_json(&v)
        }
        Format::Text => {
            let mut table = Table::new(["field", "score", "95% CI", "hits", "asked"]);
            for s in &scores {
                table.row(vec![
                    s.field.to_string(),
                    format!("{:.2}", s.score),
                    format!("{:.1}-{:.1}", s.low, s.high),
                    s.hits.to_string(),
                    s.asked.to_string(),
                ]);
            }
            format!(
                "{}\n{} instructions; Wilson 95% intervals. Signature: {signature}\n",
                table.render(),
                records.len()
            )
        }
    })
}
