//! `nrvlm-metrics table`: the paper's Table II shape, one row per (source, task group), with
//! sacrebleu corpus BLEU, nltk corpus BLEU and rouge-score ROUGE-L F (and, asked for, MiniLM
//! embedding similarity), each with a bootstrap 95% interval over steps.
//!
//! Each hypothesis file is scored on the reference steps of the episodes it covers; a step of a
//! covered episode with no hypothesis record counts as an empty instruction (`missing`).

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use serde::Serialize;

use super::commands::evaluate;
use super::grounded::{field_scores, load_grounding, FieldScore};
use super::ConfidenceArgs;
use crate::metric::{Corpus, Metric};
use crate::significance::{ConfidenceInterval, DEFAULT_BOOTSTRAP_SAMPLES, DEFAULT_SEED};
use crate::{Bleu, NltkCorpusBleu, RougeF};
use nrvlm_core::records::read_records;
use nrvlm_core::Table;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TableFormat {
    Text,
    Json,
    Markdown,
    Csv,
}

#[derive(Debug, Clone, Args)]
pub struct TableArgs {
    /// Reference instruction JSONL, e.g. DS/references/test.jsonl (repeat to add files).
    #[arg(long = "ref", value_name = "REF", required = true)]
    pub refs: Vec<PathBuf>,
    /// One source's instruction JSONL (repeat: one row group per file).
    #[arg(long = "hyp", value_name = "HYP", required = true)]
    pub hyps: Vec<PathBuf>,
    /// dataset.json that says which tasks are novel (default: the dataset.json one folder above
    /// the first --ref, when there is one).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Novel task names, instead of a dataset.json.
    #[arg(long, value_delimiter = ',')]
    pub novel_tasks: Vec<String>,
    /// text: an aligned table; markdown; json: every cell with its interval.
    #[arg(long, value_enum, default_value_t = TableFormat::Text)]
    pub format: TableFormat,
    /// Bootstrap resamples for the 95% intervals.
    #[arg(long, default_value_t = DEFAULT_BOOTSTRAP_SAMPLES)]
    pub confidence_n: usize,
    /// Seed of the bootstrap resamples (as sacrebleu's --paired-bs-seed).
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    /// Step facts JSONL (`nrvlm-sim facts`; repeat to add files): adds grounded step accuracy
    /// (a step whose instruction names its action, object, part and gripper change).
    #[arg(long = "facts", value_name = "FACTS")]
    pub facts: Vec<PathBuf>,
    /// The grounding lexicon (default: the bundled data/grounding-lexicon.json).
    #[arg(long, value_name = "FILE")]
    pub lexicon: Option<PathBuf>,
    /// Adds embedding similarity (the all-MiniLM-L6-v2 cosine, best over references).
    #[arg(long)]
    pub embedding: bool,
    /// The sentence encoder of --embedding (else NRVLM_MINILM_DIR, the HF cache, the hub).
    #[arg(long, value_name = "DIR")]
    pub text_encoder: Option<PathBuf>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Score {
    pub score: f64,
    pub confidence: ConfidenceInterval,
}

#[derive(Debug, Clone, Serialize)]
pub struct SourceRow {
    pub source: String,
    pub file: String,
    pub group: String,
    pub episodes: usize,
    pub steps: usize,
    pub missing: usize,
    pub bleu: Score,
    pub nltk_bleu: Score,
    pub rouge_l: Score,
    /// Embedding similarity (with --embedding).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub embedding: Option<Score>,
    /// Grounded step accuracy per field, with Wilson intervals (with --facts).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub grounded: Option<Vec<FieldScore>>,
}

#[derive(Debug, Clone, Serialize)]
pub struct SourceTable {
    pub rows: Vec<SourceRow>,
    pub signatures: HashMap<&'static str, String>,
    pub bootstrap: (usize, u64),
}

/// Which tasks are novel: from --novel-tasks, or a dataset.json's `tasks[].split`.
fn novel_tasks(a: &TableArgs) -> Result<Option<BTreeSet<String>>> {
    if !a.novel_tasks.is_empty() {
        return Ok(Some(a.novel_tasks.iter().cloned().collect()));
    }
    let path = match &a.dataset {
        Some(p) => p.clone(),
        None => match a.refs[0].parent().and_then(Path::parent) {
            Some(dir) if dir.join("dataset.json").is_file() => dir.join("dataset.json"),
            _ => return Ok(None),
        },
    };
    // The part of `dataset.json` (nrvlm_sim::dataset::Manifest) read here: the metrics
    // crate sits below the simulator, so it names only these fields.
    #[derive(serde::Deserialize)]
    struct Task {
        name: String,
        split: String,
    }
    #[derive(serde::Deserialize)]
    struct Manifest {
        tasks: Vec<Task>,
    }
    let manifest: Manifest = nrvlm_core::fs::read_json(&path)?;
    Ok(Some(
        manifest
            .tasks
            .into_iter()
            .filter(|t| t.split == "novel")
            .map(|t| t.name)
            .collect(),
    ))
}

fn task_of(episode: &str) -> &str {
    episode.split('/').next().unwrap_or(episode)
}

fn score(metric: &dyn Metric, corpus: &Corpus, conf: &ConfidenceArgs) -> Result<Score> {
    let ev = evaluate(metric, corpus, conf)?;
    Ok(Score {
        score: ev.score,
        confidence: ev.ci.expect("confidence requested"),
    })
}

pub fn build(a: &TableArgs) -> Result<SourceTable> {
    if a.confidence_n == 0 {
        bail!("--confidence-n must be at least 1");
    }
    let mut refs: HashMap<(String, u32), Vec<String>> = HashMap::new();
    for path in &a.refs {
        for (_, r) in read_records(path)? {
            refs.entry((r.episode, r.step)).or_default().push(r.text);
        }
    }
    let novel = novel_tasks(a)?;
    let mut facts = crate::grounded::FactsIndex::new();
    for path in &a.facts {
        facts.extend(crate::grounded::read_facts(path)?);
    }
    let grounding = if a.facts.is_empty() {
        None
    } else {
        Some(load_grounding(a.lexicon.as_deref())?)
    };
    let conf = ConfidenceArgs {
        confidence: true,
        confidence_n: a.confidence_n,
        seed: a.seed,
    };
    let rouge_l = RougeF::new("rougeL", false).expect("rougeL is known");
    let embedding = if a.embedding {
        Some(crate::EmbeddingSimilarity::locate(a.text_encoder.as_deref())?)
    } else {
        None
    };
    let mut rows = Vec::new();
    let mut any_corpus = None;
    for path in &a.hyps {
        let records = read_records(path)?;
        if records.is_empty() {
            bail!("{}: no records", path.display());
        }
        let mut hyp: HashMap<(String, u32), String> = HashMap::new();
        let mut sources = BTreeSet::new();
        for (line, r) in records {
            if !refs.contains_key(&(r.episode.clone(), r.step)) {
                bail!(
                    "{}:{line}: episode '{}' step {} has no reference in {}",
                    path.display(),
                    r.episode,
                    r.step,
                    a.refs
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                );
            }
            sources.insert(r.source.clone());
            if hyp.insert((r.episode, r.step), r.text).is_some() {
                bail!(
                    "{}:{line}: a second record for the same (episode, step)",
                    path.display()
                );
            }
        }
        let covered: BTreeSet<&str> = hyp.keys().map(|k| k.0.as_str()).collect();
        let source = if sources.len() == 1 {
            sources.into_iter().next().expect("one source")
        } else {
            path.file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_default()
        };
        let mut keys: Vec<&(String, u32)> = refs.keys().filter(|k| covered.contains(k.0.as_str())).collect();
        keys.sort();
        // (label, Some(is_novel)) or everything in one group when the split is unknown.
        let groups: &[(&str, Option<bool>)] = if novel.is_some() {
            &[("train tasks", Some(false)), ("novel tasks", Some(true))]
        } else {
            &[("all tasks", None)]
        };
        for &(group, want_novel) in groups {
            let member = |task: &str| match (want_novel, &novel) {
                (Some(want), Some(n)) => n.contains(task) == want,
                _ => true,
            };
            let in_group: Vec<&&(String, u32)> = keys.iter().filter(|k| member(task_of(&k.0))).collect();
            if in_group.is_empty() {
                continue;
            }
            let hypotheses: Vec<String> = in_group
                .iter()
                .map(|k| hyp.get(**k).cloned().unwrap_or_default())
                .collect();
            let missing = in_group.iter().filter(|k| !hyp.contains_key(**k)).count();
            let references: Vec<Vec<String>> = in_group.iter().map(|k| refs[**k].clone()).collect();
            let grounded = match &grounding {
                None => None,
                Some(g) => {
                    let mut counts = crate::grounded::GroundedCounts::default();
                    for (k, text) in in_group.iter().zip(&hypotheses) {
                        let f = facts.get(**k).ok_or_else(|| {
                            anyhow::anyhow!(
                                "no step facts for episode '{}' step {} in {}",
                                k.0,
                                k.1,
                                a.facts
                                    .iter()
                                    .map(|p| p.display().to_string())
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            )
                        })?;
                        counts.add(&g.score_step(text, f));
                    }
                    Some(field_scores(&counts))
                }
            };
            let corpus = Corpus {
                hypotheses,
                references,
            };
            let episodes = in_group
                .iter()
                .map(|k| k.0.as_str())
                .collect::<BTreeSet<_>>()
                .len();
            rows.push(SourceRow {
                source: source.clone(),
                file: path.display().to_string(),
                group: group.to_string(),
                episodes,
                steps: corpus.len(),
                missing,
                bleu: score(&Bleu::default(), &corpus, &conf)?,
                nltk_bleu: score(&NltkCorpusBleu, &corpus, &conf)?,
                rouge_l: score(&rouge_l, &corpus, &conf)?,
                embedding: match &embedding {
                    Some(m) => {
                        m.prepare(&corpus)?;
                        Some(score(m, &corpus, &conf)?)
                    }
                    None => None,
                },
                grounded,
            });
            any_corpus.get_or_insert(corpus);
        }
    }
    let nrefs = any_corpus
        .map(|c| c.ref_count())
        .unwrap_or(crate::RefCount::Fixed(1));
    let with_bs = |m: &dyn Metric| {
        m.signature(nrefs)
            .with_bootstrap(a.confidence_n, Some(a.seed))
            .format(false)
    };
    let mut signatures = HashMap::new();
    signatures.insert("BLEU", with_bs(&Bleu::default()));
    signatures.insert("BLEU (nltk)", with_bs(&NltkCorpusBleu));
    signatures.insert("ROUGE-L F", with_bs(&rouge_l));
    if let Some(g) = &grounding {
        signatures.insert("grounded", g.signature().format(false));
    }
    if let Some(m) = &embedding {
        signatures.insert("EmbSim", with_bs(m));
    }
    // Two files from the same source (say, two modes) are told apart by their file names.
    let shared: BTreeSet<String> = rows
        .iter()
        .filter(|r| rows.iter().any(|o| o.source == r.source && o.file != r.file))
        .map(|r| r.source.clone())
        .collect();
    for r in &mut rows {
        if shared.contains(&r.source) {
            let stem = Path::new(&r.file)
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_default();
            r.source = format!("{} [{stem}]", r.source);
        }
    }
    Ok(SourceTable {
        rows,
        signatures,
        bootstrap: (a.confidence_n, a.seed),
    })
}

fn cell(s: &Score) -> String {
    format!("{:.2} ± {:.2}", s.score, s.confidence.half_width)
}

/// The overall grounded score as `score (low-high)`.
fn grounded_cell(r: &SourceRow) -> String {
    r.grounded.as_ref().and_then(|g| g.first()).map_or_else(
        || "-".to_string(),
        |s| format!("{:.1} ({:.1}-{:.1})", s.score, s.low, s.high),
    )
}

pub fn table(a: &TableArgs) -> Result<String> {
    let t = build(a)?;
    let with_grounded = !a.facts.is_empty();
    let mut header = vec![
        "source",
        "tasks",
        "steps",
        "missing",
        "BLEU",
        "BLEU (nltk)",
        "ROUGE-L F",
    ];
    if a.embedding {
        header.push("EmbSim");
    }
    if with_grounded {
        header.push("grounded");
    }
    let cells = |r: &SourceRow| {
        let mut c = vec![
            r.source.clone(),
            r.group.clone(),
            r.steps.to_string(),
            r.missing.to_string(),
            cell(&r.bleu),
            cell(&r.nltk_bleu),
            cell(&r.rouge_l),
        ];
        if let Some(e) = &r.embedding {
            c.push(cell(e));
        }
        if with_grounded {
            c.push(grounded_cell(r));
        }
        c
    };
    let footer = || {
        let mut names: Vec<_> = t.signatures.iter().collect();
        names.sort();
        let mut s = String::from("\n95% bootstrap intervals over steps (± half width)");
        if with_grounded {
            s.push_str("; grounded: share of steps naming every fact asked of them (action, object, attributes, part, gripper change), Wilson 95% interval");
        }
        s.push_str(". Signatures:\n");
        for (name, sig) in names {
            s.push_str(&format!("  {name}: {sig}\n"));
        }
        s
    };
    Ok(match a.format {
        TableFormat::Json => nrvlm_core::cli::json_pretty(&t),
        TableFormat::Text => {
            let mut table = Table::new(header.clone());
            for r in &t.rows {
                table.row(cells(r));
            }
            table.render() + &footer()
        }
        TableFormat::Markdown => {
            let mut s = format!(
                "| {} |\n|{}|\n",
                header.join(" | "),
                header.iter().map(|_| "---").collect::<Vec<_>>().join("|")
            );
            for r in &t.rows {
                s.push_str(&format!("| {} |\n", cells(r).join(" | ")));
            }
            s + &footer()
        }
        TableFormat::Csv => {
            let mut s = String::from(
                "source,tasks,steps,missing,bleu,bleu_ci,nltk_bleu,nltk_bleu_ci,rouge_l_f,rouge_l_f_ci",
            );
            if a.embedding {
                s.push_str(",embedding,embedding_ci");
            }
            s.push_str(if with_grounded {
                ",grounded,grounded_low,grounded_high\n"
            } else {
                "\n"
            });
            let q = |x: &str| {
                if x.contains([',', '"', '\n']) {
                    format!("\"{}\"", x.replace('"', "\"\""))
                } else {
                    x.to_string()
                }
            };
            for r in &t.rows {
                s.push_str(&format!(
                    "{},{},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}\n",
                    q(&r.source),
                    q(&r.group),
                    r.steps,
                    r.missing,
                    r.bleu.score,
                    r.bleu.confidence.half_width,
                    r.nltk_bleu.score,
                    r.nltk_bleu.confidence.half_width,
                    r.rouge_l.score,
                    r.rouge_l.confidence.half_width
                ));
                if let Some(e) = &r.embedding {
                    s.pop();
                    s.push_str(&format!(",{:.4},{:.4}\n", e.score, e.confidence.half_width));
                }
                if let Some(g) = r.grounded.as_ref().and_then(|g| g.first()) {
                    s.pop();
                    s.push_str(&format!(",{:.4},{:.4},{:.4}\n", g.score, g.low, g.high));
                }
            }
            s
        }
    })
}
