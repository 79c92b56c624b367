//! The ablation report (`ablation.json`, format `nrvlm-ablation/2`, and `ablation.md`):
//! per source, the quality of the instructions the policy was fed (sacrebleu BLEU,
//! ROUGE-L F, chrF and MiniLM embedding similarity with bootstrap 95% intervals, overall
//! and per task group; grounded step accuracy against the step facts), rollout success and instruction following
//! with Wilson intervals, the paired comparison with the baseline (exact sign test on
//! per-episode success, paired bootstrap on each metric), and the relation between
//! quality and success (Spearman, Kendall, the fitted slope) across sources and per
//! episode, with the dose-response series of the degradations.

use std::collections::{BTreeMap, HashMap};

use anyhow::Result;
use nrvlm_core::records::InstructionRecord;
use nrvlm_metrics::cli::grounded::{field_scores, FieldScore};
use nrvlm_metrics::correlation::{kendall, linear_fit, spearman, Correlation, Line};
use nrvlm_metrics::rates::{sign_test, wilson};
use nrvlm_metrics::significance::{bootstrap_ci, paired_test, PairedTestKind};
use nrvlm_metrics::{
    corpus_statistics, sum_statistics, Bleu, Chrf, Corpus, EmbeddingSimilarity, GroundedCounts, Grounding,
    Metric, RougeF,
};
use nrvlm_policy::eval::{report_from_results, Average, EpisodeResult, TaskResult};
use serde::Serialize;

use super::sources::{Inputs, ScoringReferences};
use super::{eval_options_for_report, Plan};

/// `/2` added embedding similarity (`embedding` in quality, episodes and paired metrics).
pub const FORMAT: &str = "nrvlm-ablation/2";

/// The metrics of every table, in order; `grounded` is not a reference metric.
pub const METRICS: [&str; 5] = ["BLEU", "ROUGE-L F", "chrF", "embedding", "grounded"];

#[derive(Clone, Debug, Serialize)]
pub struct AblationReport {
    pub format: &'static str,
    pub version: &'static str,
    /// The git commit of the build, when known (`nrvlm_core::provenance`).
    pub commit: Option<String>,
    /// The ablation as one canonical command (the same whichever shard, resume or config
    /// file ran it, so the report's bytes are too).
    pub command: String,
    pub plan: Plan,
    /// How each metric was computed (sacrebleu-style signatures).
    pub signatures: BTreeMap<String, String>,
    /// How many references each fed text is scored against (per step: all but one).
    pub references_per_step: String,
    pub sources: Vec<SourceReport>,
    pub relation: Relation,
    pub dose_response: Vec<DoseSeries>,
}

/// A corpus score with its bootstrap 95% interval (`mean ± half_width` of the resamples).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Scored {
    pub score: f64,
    pub mean: f64,
    pub half_width: f64,
}

/// A rate with its Wilson 95% interval.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Rate {
    pub hits: usize,
    pub of: usize,
    pub rate: f64,
    pub low: f64,
    pub high: f64,
}

impl Rate {
    fn new(hits: usize, of: usize) -> Rate {
        let (low, high) = wilson(hits, of);
        Rate {
            hits,
            of,
            rate: if of == 0 { 0.0 } else { hits as f64 / of as f64 },
            low,
            high,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct GroupQuality {
    /// `all tasks`, `train tasks` or `novel tasks`.
    pub group: String,
    pub steps: usize,
    pub bleu: Scored,
    pub rouge_l: Scored,
    pub chrf: Scored,
    /// Sentence-embedding cosine (all-MiniLM-L6-v2), x 100.
    pub embedding: Scored,
    /// Grounded step accuracy (0-100) with its Wilson interval.
    pub grounded: FieldScore,
}

#[derive(Clone, Debug, Serialize)]
pub struct PairedMetric {
    pub metric: &'static str,
    pub baseline_score: f64,
    pub score: f64,
    pub p_value: f64,
}

/// This source against the baseline on the same episodes.
#[derive(Clone, Debug, Serialize)]
pub struct Paired {
    pub baseline: String,
    /// Episodes only the baseline solves, only this source solves.
    pub only_baseline: usize,
    pub only_this: usize,
    /// Exact two-sided sign test (McNemar's exact form) on per-episode success.
    pub sign_test_p: f64,
    /// Paired bootstrap on each reference metric (grounded: exact sign test on per-step
    /// groundedness).
    pub metrics: Vec<PairedMetric>,
}

/// One episode of one source.
#[derive(Clone, Debug, Serialize)]
pub struct EpisodeRow {
    pub episode: String,
    pub task: String,
    pub success: bool,
    pub failure: Option<String>,
    pub selection_steps: usize,
    pub selection_correct: usize,
    /// Corpus scores over the episode's steps; grounded: the share of its steps grounded.
    pub bleu: f64,
    pub rouge_l: f64,
    pub chrf: f64,
    pub embedding: f64,
    pub grounded: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct SourceReport {
    pub name: String,
    pub spec: String,
    /// The `source` field of the fed records.
    pub source: String,
    pub instructions: String,
    pub quality: Vec<GroupQuality>,
    pub grounded_fields: Vec<FieldScore>,
    pub success: Rate,
    pub instruction_following: Rate,
    /// Averages over tasks, as Table I prints them.
    pub average: Average,
    pub train_tasks: Average,
    pub novel_tasks: Average,
    pub invalid_action_episodes: usize,
    pub outcomes: BTreeMap<String, usize>,
    pub tasks: Vec<TaskResult>,
    /// None for the baseline itself.
    pub paired: Option<Paired>,
    pub episodes: Vec<EpisodeRow>,
}

/// Does an outcome follow a metric?
#[derive(Clone, Debug, Serialize)]
pub struct RelationRow {
    pub metric: &'static str,
    /// `success` or `instruction following` (rates in percent).
    pub outcome: &'static str,
    pub spearman: Correlation,
    pub kendall: Correlation,
    /// Outcome points per metric point.
    pub line: Line,
}

#[derive(Clone, Debug, Serialize)]
pub struct Relation {
    /// One point per source.
    pub across_sources: Vec<RelationRow>,
    /// One point per (source, episode): success 0/100, IF the episode's share.
    pub per_episode: Vec<RelationRow>,
    /// The metric whose Spearman rho with success across sources is highest (ties
    /// broken per episode); None below three sources or when success is constant.
    pub best_predictor: Option<BestPredictor>,
}

#[derive(Clone, Debug, Serialize)]
pub struct BestPredictor {
    pub metric: &'static str,
    /// Other metrics with the same rho across sources (same ranks of the sources).
    pub tied_with: Vec<&'static str>,
    pub spearman: Correlation,
    /// rho > 0 with p < 0.05.
    pub significant: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct DosePoint {
    pub level: f64,
    pub source: String,
    pub success: Rate,
    pub instruction_following: Rate,
    pub bleu: f64,
}

/// A degradation's sources by level; the baseline references are level 0 when the
/// series has no source of its own there (a degradation at 0 changes nothing).
#[derive(Clone, Debug, Serialize)]
pub struct DoseSeries {
    pub kind: String,
    pub points: Vec<DosePoint>,
}

/// Per-segment statistics of one metric for one source (in fed order).
struct SourceStats {
    bleu: Vec<Vec<f64>>,
    rouge: Vec<Vec<f64>>,
    chrf: Vec<Vec<f64>>,
    embedding: Vec<Vec<f64>>,
    grounded: Vec<nrvlm_metrics::StepGrounding>,
}

fn scored(metric: &dyn Metric, stats: &[Vec<f64>], n: usize, seed: u64) -> Scored {
    let ci = bootstrap_ci(metric, stats, n, seed);
    Scored {
        score: metric.score_from_statistics(&sum_statistics(stats)),
        mean: ci.mean,
        half_width: ci.half_width,
    }
}

fn pick<T: Clone>(v: &[T], idx: &[usize]) -> Vec<T> {
    idx.iter().map(|&i| v[i].clone()).collect()
}

pub fn build(
    plan: &Plan,
    inputs: &Inputs,
    fed: &[Vec<InstructionRecord>],
    results: &[Vec<EpisodeResult>],
    embedding: &EmbeddingSimilarity,
) -> Result<AblationReport> {
    let refs = ScoringReferences::new(inputs);
    let grounding = Grounding::bundled();
    let mut facts = HashMap::new();
    for ep in inputs.episodes {
        let (meta, low_dim) = nrvlm_sim::episode::read_episode(&ep.dir)?;
        for f in nrvlm_sim::references::grounded_facts(&meta, &low_dim) {
            facts.insert((f.episode.clone(), f.step), f);
        }
    }
    let (bleu, rouge, chrf) = (
        Bleu::default(),
        RougeF::new("rougeL", false).expect("rougeL is known"),
        Chrf::default(),
    );
    let metrics: [&dyn Metric; 4] = [&bleu, &rouge, &chrf, embedding];
    let novel = |task: &str| !nrvlm_sim::dataset::reader::is_train_task(task);
    let task_of = |episode: &str| episode.split('/').next().unwrap_or("").to_string();
    let mut all_stats = Vec::new();
    let mut nrefs = None;
    for records in fed {
        let corpus = Corpus {
            hypotheses: records.iter().map(|r| r.text.clone()).collect(),
            references: records.iter().map(|r| refs.for_record(r)).collect(),
        };
        nrefs.get_or_insert(corpus.ref_count());
        embedding.prepare(&corpus)?;
        let grounded = records
            .iter()
            .map(|r| {
                let f = facts
                    .get(&(r.episode.clone(), r.step))
                    .ok_or_else(|| anyhow::anyhow!("no step facts for {} step {}", r.episode, r.step))?;
                Ok(grounding.score_step(&r.text, f))
            })
            .collect::<Result<Vec<_>>>()?;
        all_stats.push(SourceStats {
            bleu: corpus_statistics(metrics[0], &corpus),
            rouge: corpus_statistics(metrics[1], &corpus),
            chrf: corpus_statistics(metrics[2], &corpus),
            embedding: corpus_statistics(metrics[3], &corpus),
            grounded,
        });
    }
    let baseline = plan
        .sources
        .iter()
        .position(|s| s.name == plan.baseline)
        .expect("the baseline is a source");
    let n = plan.confidence_n;
    let seed = plan.seed;
    let opts = eval_options_for_report(plan);
    let mut sources = Vec::new();
    for (si, ((src, records), rs)) in plan.sources.iter().zip(fed).zip(results).enumerate() {
        let st = &all_stats[si];
        let steps_of: Vec<String> = records.iter().map(|r| task_of(&r.episode)).collect();
        // (label, which tasks: None all, Some(novel?)).
        let groups: [(&str, Option<bool>); 3] = [
            ("all tasks", None),
            ("train tasks", Some(false)),
            ("novel tasks", Some(true)),
        ];
        let mut quality = Vec::new();
        for (group, want_novel) in groups {
            let idx: Vec<usize> = (0..records.len())
                .filter(|&i| want_novel.is_none_or(|w| novel(&steps_of[i]) == w))
                .collect();
            if idx.is_empty() {
                continue;
            }
            let mut counts = GroundedCounts::default();
            for &i in &idx {
                counts.add(&st.grounded[i]);
            }
            quality.push(GroupQuality {
                group: group.to_string(),
                steps: idx.len(),
                bleu: scored(metrics[0], &pick(&st.bleu, &idx), n, seed),
                rouge_l: scored(metrics[1], &pick(&st.rouge, &idx), n, seed),
                chrf: scored(metrics[2], &pick(&st.chrf, &idx), n, seed),
                embedding: scored(metrics[3], &pick(&st.embedding, &idx), n, seed),
                grounded: field_scores(&counts).swap_remove(0),
            });
        }
        let mut counts = GroundedCounts::default();
        for g in &st.grounded {
            counts.add(g);
        }
        let eval = report_from_results(&opts, Some(plan.prompt_module), &src.name, rs, 0.0);
        let successes = rs.iter().filter(|r| r.success).count();
        let sel_steps: usize = rs.iter().map(|r| r.selection_steps).sum();
        let sel_correct: usize = rs.iter().map(|r| r.selection_correct).sum();
        let paired = (si != baseline).then(|| {
            let b = &results[baseline];
            let only_baseline = b.iter().zip(rs).filter(|(x, y)| x.success && !y.success).count();
            let only_this = b.iter().zip(rs).filter(|(x, y)| !x.success && y.success).count();
            let bs = &all_stats[baseline];
            let mut pm: Vec<PairedMetric> = [
                (&bs.bleu, &st.bleu),
                (&bs.rouge, &st.rouge),
                (&bs.chrf, &st.chrf),
                (&bs.embedding, &st.embedding),
            ]
            .iter()
            .zip(metrics)
            .zip(METRICS)
            .map(|(((b, s), m), name)| {
                let r = paired_test(m, b, s, PairedTestKind::Bs, n, seed);
                PairedMetric {
                    metric: name,
                    baseline_score: r.baseline_score,
                    score: r.system_score,
                    p_value: r.p_value,
                }
            })
            .collect();
            let gb: Vec<bool> = bs.grounded.iter().map(|g| g.grounded()).collect();
            let gs: Vec<bool> = st.grounded.iter().map(|g| g.grounded()).collect();
            let share = |v: &[bool]| 100.0 * v.iter().filter(|&&x| x).count() as f64 / v.len().max(1) as f64;
            pm.push(PairedMetric {
                metric: "grounded",
                baseline_score: share(&gb),
                score: share(&gs),
                p_value: sign_test(
                    gb.iter().zip(&gs).filter(|(x, y)| **x && !**y).count(),
                    gb.iter().zip(&gs).filter(|(x, y)| !**x && **y).count(),
                ),
            });
            Paired {
                baseline: plan.baseline.clone(),
                only_baseline,
                only_this,
                sign_test_p: sign_test(only_baseline, only_this),
                metrics: pm,
            }
        });
        // Per episode: the segments of each episode, in fed order.
        let mut episodes = Vec::new();
        for r in rs {
            let idx: Vec<usize> = (0..records.len())
                .filter(|&i| records[i].episode == r.episode)
                .collect();
            let score =
                |m: &dyn Metric, s: &[Vec<f64>]| m.score_from_statistics(&sum_statistics(&pick(s, &idx)));
            let grounded = 100.0 * idx.iter().filter(|&&i| st.grounded[i].grounded()).count() as f64
                / idx.len().max(1) as f64;
            episodes.push(EpisodeRow {
                episode: r.episode.clone(),
                task: r.task.clone(),
                success: r.success,
                failure: r.failure.clone(),
                selection_steps: r.selection_steps,
                selection_correct: r.selection_correct,
                bleu: score(metrics[0], &st.bleu),
                rouge_l: score(metrics[1], &st.rouge),
                chrf: score(metrics[2], &st.chrf),
                embedding: score(metrics[3], &st.embedding),
                grounded,
            });
        }
        let mut record_sources: Vec<&str> = records.iter().map(|r| r.source.as_str()).collect();
        record_sources.sort();
        record_sources.dedup();
        sources.push(SourceReport {
            name: src.name.clone(),
            spec: src.spec.clone(),
            source: record_sources.join("+"),
            instructions: format!("work/instructions/{}.jsonl", src.name),
            quality,
            grounded_fields: field_scores(&counts),
            success: Rate::new(successes, rs.len()),
            instruction_following: Rate::new(sel_correct, sel_steps),
            average: eval.average,
            train_tasks: eval.train_tasks,
            novel_tasks: eval.novel_tasks,
            invalid_action_episodes: eval.invalid_action_episodes,
            outcomes: eval.outcomes,
            tasks: eval.tasks,
            paired,
            episodes,
        });
    }
    let relation = relation(&sources);
    let dose_response = dose_response(plan, &sources);
    let nrefs = nrefs.unwrap_or(nrvlm_metrics::RefCount::Fixed(1));
    let mut signatures = BTreeMap::new();
    for (m, name) in metrics.iter().zip(METRICS) {
        signatures.insert(
            name.to_string(),
            m.signature(nrefs).with_bootstrap(n, Some(seed)).format(false),
        );
    }
    signatures.insert("grounded".into(), grounding.signature().format(false));
    Ok(AblationReport {
        format: FORMAT,
        version: env!("CARGO_PKG_VERSION"),
        commit: nrvlm_core::provenance::build_commit(),
        command: plan.command(),
        plan: plan.clone(),
        signatures,
        references_per_step: match nrefs {
            nrvlm_metrics::RefCount::Fixed(k) => k.to_string(),
            _ => "varies".into(),
        },
        sources,
        relation,
        dose_response,
    })
}

/// The metric value of a source (all tasks).
pub fn metric_of(s: &SourceReport, metric: &str) -> f64 {
    let q = &s.quality[0];
    match metric {
        "BLEU" => q.bleu.score,
        "ROUGE-L F" => q.rouge_l.score,
        "chrF" => q.chrf.score,
        "embedding" => q.embedding.score,
        _ => q.grounded.score,
    }
}

fn episode_metric(e: &EpisodeRow, metric: &str) -> f64 {
    match metric {
        "BLEU" => e.bleu,
        "ROUGE-L F" => e.rouge_l,
        "chrF" => e.chrf,
        "embedding" => e.embedding,
        _ => e.grounded,
    }
}

fn row(metric: &'static str, outcome: &'static str, x: &[f64], y: &[f64]) -> RelationRow {
    RelationRow {
        metric,
        outcome,
        spearman: spearman(x, y),
        kendall: kendall(x, y),
        line: linear_fit(x, y),
    }
}

fn relation(sources: &[SourceReport]) -> Relation {
    let mut across = Vec::new();
    let mut per_episode = Vec::new();
    for metric in METRICS {
        let x: Vec<f64> = sources.iter().map(|s| metric_of(s, metric)).collect();
        let success: Vec<f64> = sources.iter().map(|s| 100.0 * s.success.rate).collect();
        let follow: Vec<f64> = sources
            .iter()
            .map(|s| 100.0 * s.instruction_following.rate)
            .collect();
        across.push(row(metric, "success", &x, &success));
        across.push(row(metric, "instruction following", &x, &follow));
        let eps: Vec<&EpisodeRow> = sources.iter().flat_map(|s| &s.episodes).collect();
        let x: Vec<f64> = eps.iter().map(|e| episode_metric(e, metric)).collect();
        let success: Vec<f64> = eps.iter().map(|e| if e.success { 100.0 } else { 0.0 }).collect();
        let follow: Vec<f64> = eps
            .iter()
            .map(|e| 100.0 * e.selection_correct as f64 / e.selection_steps.max(1) as f64)
            .collect();
        per_episode.push(row(metric, "success", &x, &success));
        per_episode.push(row(metric, "instruction following", &x, &follow));
    }
    let success_rho = |rows: &[RelationRow], m: &str| {
        rows.iter()
            .find(|r| r.metric == m && r.outcome == "success")
            .map(|r| r.spearman)
            .expect("a row per metric")
    };
    let candidates: Vec<(&'static str, Correlation, f64)> = METRICS
        .iter()
        .map(|&m| {
            let e = success_rho(&per_episode, m).coefficient;
            (
                m,
                success_rho(&across, m),
                if e.is_finite() { e } else { f64::NEG_INFINITY },
            )
        })
        .filter(|(_, a, _)| a.coefficient.is_finite())
        .collect();
    let best_predictor = if sources.len() < 3 {
        None
    } else {
        candidates
            .iter()
            .max_by(|x, y| {
                x.1.coefficient
                    .total_cmp(&y.1.coefficient)
                    .then(x.2.total_cmp(&y.2))
            })
            .map(|&(metric, spearman, _)| BestPredictor {
                metric,
                tied_with: candidates
                    .iter()
                    .filter(|c| c.0 != metric && c.1.coefficient == spearman.coefficient)
                    .map(|c| c.0)
                    .collect(),
                spearman,
                significant: spearman.coefficient > 0.0 && spearman.p_value < 0.05,
            })
    };
    Relation {
        across_sources: across,
        per_episode,
        best_predictor,
    }
}

fn dose_response(plan: &Plan, sources: &[SourceReport]) -> Vec<DoseSeries> {
    let mut series: BTreeMap<String, Vec<DosePoint>> = BTreeMap::new();
    let point = |level: f64, s: &SourceReport| DosePoint {
        level,
        source: s.name.clone(),
        success: s.success,
        instruction_following: s.instruction_following,
        bleu: s.quality[0].bleu.score,
    };
    for s in sources {
        let mut parts = s.spec.split(':');
        if parts.next() == Some("degrade") {
            let kind = parts.next().unwrap_or("").to_string();
            let level: f64 = parts.next().and_then(|l| l.parse().ok()).unwrap_or(f64::NAN);
            series.entry(kind).or_default().push(point(level, s));
        }
    }
    let references = sources
        .iter()
        .find(|s| s.spec == "references" && s.name == plan.baseline);
    series
        .into_iter()
        .map(|(kind, mut points)| {
            if let Some(r) = references {
                if !points.iter().any(|p| p.level == 0.0) {
                    points.push(point(0.0, r));
                }
            }
            points.sort_by(|a, b| a.level.total_cmp(&b.level));
            DoseSeries { kind, points }
        })
        .collect()
}
