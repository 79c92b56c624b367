//! `compare`: paired significance tests, as sacrebleu's `--paired-bs` / `--paired-ar`.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use super::{to_json, Format, FormatArgs};
use crate::chrf::Chrf;
use crate::input::{check_segment_words, load_corpus, load_system, LoadedCorpus};
use crate::metric::{corpus_statistics, Metric};
use crate::rouge::RougeF;
use crate::significance::{
    paired_test, PairedTestKind, DEFAULT_AR_TRIALS, DEFAULT_BOOTSTRAP_SAMPLES, DEFAULT_SEED,
};
use crate::{Bleu, Ter};
use nrvlm_core::Table;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TestArg {
    /// Paired bootstrap resampling (default 1000 resamples).
    Bs,
    /// Approximate randomization (default 10000 trials).
    Ar,
}

#[derive(Debug, Clone, Args)]
pub struct CompareArgs {
    /// The baseline system's hypotheses.
    #[arg(long, value_name = "A")]
    pub baseline: PathBuf,
    /// A system to test against the baseline (repeat for several).
    #[arg(long = "system", value_name = "B", required = true)]
    pub systems: Vec<PathBuf>,
    /// References (repeat for several).
    #[arg(long = "ref", value_name = "REF", required = true)]
    pub refs: Vec<PathBuf>,
    /// Which paired test.
    #[arg(long, value_enum, default_value_t = TestArg::Bs)]
    pub test: TestArg,
    /// Resamples (bs) or trials (ar); default 1000 for bs, 10000 for ar.
    #[arg(long, value_name = "N")]
    pub samples: Option<usize>,
    /// Seed (numpy `default_rng`, as SACREBLEU_SEED).
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Comma-separated metrics: bleu, chrf, chrf++, ter, rouge1, rouge2, rougeL, rougeLsum,
    /// embedding (all-MiniLM-L6-v2 cosine; see --text-encoder).
    #[arg(long, value_delimiter = ',', default_value = "bleu,chrf,ter")]
    pub metrics: Vec<String>,
    /// The sentence encoder of `embedding` (else NRVLM_MINILM_DIR, the HF cache, the hub).
    #[arg(long, value_name = "DIR")]
    pub text_encoder: Option<PathBuf>,
    /// Refuse segments of more words than this (TER and ROUGE-L take time and memory
    /// quadratic in a segment's length).
    #[arg(long, value_name = "N", default_value_t = crate::input::DEFAULT_MAX_SEGMENT_WORDS)]
    pub max_segment_words: usize,
    #[command(flatten)]
    pub format: FormatArgs,
}

fn metric_named(name: &str, text_encoder: Option<&std::path::Path>) -> Result<Box<dyn Metric>> {
    Ok(match name {
        "embedding" => Box::new(crate::EmbeddingSimilarity::locate(text_encoder)?),
        "bleu" => Box::new(Bleu::default()),
        "chrf" => Box::new(Chrf::default()),
        "chrf++" => Box::new(Chrf::plus_plus()),
        "ter" => Box::new(Ter::default()),
        other => match RougeF::new(other, false) {
            Some(m) => Box::new(m),
            None => bail!(
                "unknown metric '{other}' (expected one of: bleu, chrf, chrf++, ter, rouge1, rouge2, rougeL, rougeLsum, embedding)"
            ),
        },
    })
}

pub fn compare(a: &CompareArgs) -> Result<String> {
    let metrics: Vec<Box<dyn Metric>> = a
        .metrics
        .iter()
        .map(|m| metric_named(m, a.text_encoder.as_deref()))
        .collect::<Result<_>>()?;
    let (kind, trials) = match a.test {
        TestArg::Bs => (PairedTestKind::Bs, a.samples.unwrap_or(DEFAULT_BOOTSTRAP_SAMPLES)),
        TestArg::Ar => (PairedTestKind::Ar, a.samples.unwrap_or(DEFAULT_AR_TRIALS)),
    };
    if !(1..=super::MAX_RESAMPLES).contains(&trials) {
        bail!("--samples must be between 1 and {}", super::MAX_RESAMPLES);
    }
    // Every file is read once per system: none of them can be stdin.
    if let Some(p) = std::iter::once(&a.baseline)
        .chain(&a.systems)
        .chain(&a.refs)
        .find(|p| p.as_path() == std::path::Path::new("-"))
    {
        bail!(
            "{}: compare reads its files more than once, so none can be standard input",
            p.display()
        );
    }
    let baseline = load_corpus(&a.baseline, &a.refs)?;
    check_segment_words(&baseline, &a.baseline, &a.refs, a.max_segment_words)?;
    let mut systems = Vec::with_capacity(a.systems.len());
    for s in &a.systems {
        let corpus = load_system(&baseline, s, &a.refs)?;
        let loaded = LoadedCorpus {
            corpus,
            keys: baseline.keys.clone(),
        };
        check_segment_words(&loaded, s, &a.refs, a.max_segment_words)?;
        systems.push(loaded.corpus);
    }
    for m in &metrics {
        m.prepare(&baseline.corpus)?;
        for system in &systems {
            m.prepare(system)?;
        }
    }
    let progress = if nrvlm_core::log::quiet() {
        ProgressBar::hidden()
    } else {
        ProgressBar::new((metrics.len() * systems.len()) as u64)
    };
    progress.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} {elapsed}").expect("valid template"),
    );
    progress.set_message(format!(
        "paired {}",
        if kind == PairedTestKind::Bs {
            "bootstrap"
        } else {
            "AR"
        }
    ));

    let nrefs = baseline.corpus.ref_count();
    let mut table = Table::new(["system", "metric", "score", "μ", "± 95% CI", "p-value"]);
    let mut json_systems = Vec::new();
    let mut signatures = serde_json::Map::new();
    let baseline_stats: Vec<Vec<Vec<f64>>> = metrics
        .iter()
        .map(|m| corpus_statistics(m.as_ref(), &baseline.corpus))
        .collect();
    let mut baseline_rows = Vec::new();
    for (si, system) in systems.iter().enumerate() {
        let mut results = serde_json::Map::new();
        for (mi, metric) in metrics.iter().enumerate() {
            let sys_stats = corpus_statistics(metric.as_ref(), system);
            let r = paired_test(
                metric.as_ref(),
                &baseline_stats[mi],
                &sys_stats,
                kind,
                trials,
                a.seed,
            );
            let sig = metric.signature(nrefs);
            let sig = match kind {
                PairedTestKind::Bs => sig.with_bootstrap(trials, Some(a.seed)),
                PairedTestKind::Ar => sig.with_approximate_randomization(trials, Some(a.seed)),
            };
            signatures.insert(metric.name(), json!(sig.format(false)));
            if si == 0 {
                baseline_rows.push((metric.name(), r.baseline_score, r.baseline_ci));
            }
            let (mean, ci) = r.system_ci.map_or(("-".to_string(), "-".to_string()), |c| {
                (format!("{:.2}", c.mean), format!("{:.2}", c.half_width))
            });
            table.row([
                a.systems[si].display().to_string(),
                metric.name(),
                format!("{:.2}", r.system_score),
                mean,
                ci,
                format!("{:.4}{}", r.p_value, if r.p_value < 0.05 { " *" } else { "" }),
            ]);
            results.insert(metric.name(), json!(r));
            progress.inc(1);
        }
        json_systems.push(json!({ "system": a.systems[si].display().to_string(), "metrics": results }));
    }
    progress.finish_and_clear();

    Ok(match a.format.format {
        Format::Json => to_json(&json!({
            "test": kind,
            "trials": trials,
            "seed": a.seed,
            "segments": baseline.corpus.len(),
            "baseline": a.baseline.display().to_string(),
            "baseline_scores": baseline_rows.iter().map(|(n, s, ci)| json!({"metric": n, "score": s, "confidence": ci})).collect::<Vec<_>>(),
            "systems": json_systems,
            "signatures": signatures,
        })),
        Format::Text => {
            let mut base = Table::new(["baseline", "metric", "score", "μ", "± 95% CI"]);
            for (name, score, ci) in &baseline_rows {
                let (mean, half) = ci.map_or(("-".to_string(), "-".to_string()), |c| {
                    (format!("{:.2}", c.mean), format!("{:.2}", c.half_width))
                });
                base.row([
                    a.baseline.display().to_string(),
                    name.clone(),
                    format!("{score:.2}"),
                    mean,
                    half,
                ]);
            }
            let mut out = base.render();
            out.push('\n');
            out.push_str(&table.render());
            out.push_str(
                "* p < 0.05 (p = (#{trial difference > observed} + 1) / (trials + 1), as sacrebleu)\n",
            );
            for (name, sig) in &signatures {
                out.push_str(&format!("{name}: {}\n", sig.as_str().unwrap_or_default()));
            }
            out
        }
    })
}
