//! The eval report: per-task results and averages from the episodes' results, the
//! settings that produced them, and the merge of `--shard` runs.

use serde::{Deserialize, Serialize};

use super::{EpisodeResult, EvalOptions, Method, FORMAT};
use crate::error::{PolicyError, Result};

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TaskResult {
    pub task: String,
    pub split: String,
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: Option<f64>,
    pub selection_steps: usize,
    pub selection_correct: usize,
    pub instruction_following: Option<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Average {
    pub tasks: usize,
    pub success_rate: Option<f64>,
    pub instruction_following: Option<f64>,
}

impl Average {
    fn none() -> Average {
        Average {
            tasks: 0,
            success_rate: None,
            instruction_following: None,
        }
    }
}

/// `eval --format json` / `--out`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EvalReport {
    pub format: String,
    pub label: String,
    pub method: Method,
    pub run: Option<String>,
    /// The trained model when it is a baseline (`ibc`, `ibc-f`); absent for the
    /// NaturalVLM policy and the expert.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    pub prompt_module: Option<bool>,
    pub instructions: String,
    pub data: String,
    pub split: String,
    pub episodes_per_task: usize,
    pub max_steps: usize,
    pub seed: u64,
    pub rollouts: bool,
    #[serde(default)]
    pub retry_ignoring_collisions: bool,
    #[serde(default)]
    pub generic_goal: bool,
    /// Episodes by how they ended ([`failure_kind`]).
    #[serde(default)]
    pub outcomes: std::collections::BTreeMap<String, usize>,
    /// Episodes that ended on an invalid action (unreachable, outside the workspace, no
    /// collision-free path).
    #[serde(default)]
    pub invalid_action_episodes: usize,
    /// Steps fed an empty instruction because the file had none (`--allow-missing`).
    #[serde(default)]
    pub missing_instructions: usize,
    pub tasks: Vec<TaskResult>,
    pub average: Average,
    pub train_tasks: Average,
    pub novel_tasks: Average,
    pub seconds: f64,
    /// `I/N` for a shard's partial report (`eval --shard`); absent for a whole run and
    /// for a merged one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<String>,
    /// What wrote this report: tool, version, commit, command line (absent in reports
    /// written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<nrvlm_core::Provenance>,
}

/// How an episode ended, in a few kinds: "success", the invalid actions (RLBench's
/// `InvalidActionError`: "unreachable", "outside workspace", "no collision-free path"),
/// "not solved" (out of actions or the policy stopped) and "physics".
pub fn failure_kind(failure: Option<&str>) -> &'static str {
    match failure {
        None => "success",
        Some(f) if f.starts_with("action ") => {
            if f.contains("not reachable") {
                "unreachable"
            } else if f.contains("outside the workspace") {
                "outside workspace"
            } else if f.contains("collision-free") {
                "no collision-free path"
            } else {
                "invalid action"
            }
        }
        Some(f) if f.starts_with("physics") => "physics",
        Some(f) if f.starts_with("not solved") => "not solved",
        Some(_) => "other",
    }
}

/// Joins the shards of one evaluation (each a report and its per-episode results, in any
/// order) into the report the whole run gives, every count and average recomputed
/// (`seconds` is the shards' sum), and the whole run's episode order as (shard as given,
/// index in its results): a caller copies each shard's episode lines in that order, so
/// the merged file holds their bytes unchanged.
pub fn merge(shards: Vec<(EvalReport, Vec<EpisodeResult>)>) -> Result<(EvalReport, Vec<(usize, usize)>)> {
    let parse = |r: &EvalReport| -> Result<(usize, usize)> {
        let text = r.shard.as_deref().ok_or_else(|| {
            PolicyError::Invalid(format!("report '{}' is not a shard (no 'shard' field)", r.label))
        })?;
        nrvlm_core::cli::parse_shard(text).map_err(|e| PolicyError::Invalid(e.to_string()))
    };
    let mut by_index: Vec<Option<(usize, EvalReport, Vec<EpisodeResult>)>> = Vec::new();
    let mut count = None;
    for (given, (report, results)) in shards.into_iter().enumerate() {
        let (i, n) = parse(&report)?;
        if *count.get_or_insert(n) != n {
            return Err(PolicyError::Invalid(format!(
                "shard {i}/{n} is of another split of the work than the others (/{})",
                count.unwrap_or(0)
            )));
        }
        by_index.resize_with(n, || None);
        if by_index[i].is_some() {
            return Err(PolicyError::Invalid(format!("shard {i}/{n} is given twice")));
        }
        by_index[i] = Some((given, report, results));
    }
    let missing: Vec<String> = by_index
        .iter()
        .enumerate()
        .filter(|(_, s)| s.is_none())
        .map(|(i, _)| format!("{i}/{}", by_index.len()))
        .collect();
    if !missing.is_empty() || by_index.is_empty() {
        return Err(PolicyError::Invalid(format!(
            "shards missing: {}",
            missing.join(", ")
        )));
    }
    let shards: Vec<(usize, EvalReport, Vec<EpisodeResult>)> = by_index.into_iter().flatten().collect();
    let template = &shards[0].1;
    for (_, r, _) in &shards[1..] {
        let same = |a: &EvalReport| {
            (
                a.label.clone(),
                a.method,
                (a.run.clone(), a.model.clone()),
                a.prompt_module,
                a.instructions.clone(),
                a.data.clone(),
                a.split.clone(),
                a.max_steps,
                a.seed,
                a.rollouts,
                a.retry_ignoring_collisions,
                a.generic_goal,
            )
        };
        if same(r) != same(template) {
            return Err(PolicyError::Invalid(format!(
                "shard {} was run with other settings than shard {} (run, data, split, instructions, \
                 seed, protocol and label must agree)",
                r.shard.as_deref().unwrap_or("?"),
                template.shard.as_deref().unwrap_or("?")
            )));
        }
    }
    // The whole run's k-th episode is shard (k mod n)'s (k div n)-th.
    let n = shards.len();
    let total: usize = shards.iter().map(|(_, _, rs)| rs.len()).sum();
    let mut merged = Vec::with_capacity(total);
    let mut order = Vec::with_capacity(total);
    for k in 0..total {
        let (given, _, results) = &shards[k % n];
        let Some(r) = results.get(k / n) else {
            return Err(PolicyError::Invalid(format!(
                "shard {}/{n} holds fewer episodes than the split of the work gives it",
                k % n
            )));
        };
        merged.push(r.clone());
        order.push((*given, k / n));
    }
    let seconds = shards.iter().map(|(_, r, _)| r.seconds).sum();
    let report = EvalReport {
        shard: None,
        seconds,
        provenance: Some(nrvlm_core::Provenance::current(
            env!("CARGO_PKG_NAME"),
            env!("CARGO_PKG_VERSION"),
        )),
        ..with_summary(template.clone(), &merged)
    };
    Ok((report, order))
}

/// `report` with every figure taken from `results` (tasks, averages, outcomes, counts).
fn with_summary(report: EvalReport, results: &[EpisodeResult]) -> EvalReport {
    let rollouts = report.rollouts;
    let mut tasks = Vec::new();
    for task in nrvlm_sim::tasks::ALL {
        let rs: Vec<&EpisodeResult> = results.iter().filter(|r| r.task == task.name()).collect();
        if rs.is_empty() {
            continue;
        }
        let successes = rs.iter().filter(|r| r.success).count();
        let steps: usize = rs.iter().map(|r| r.selection_steps).sum();
        let correct: usize = rs.iter().map(|r| r.selection_correct).sum();
        tasks.push(TaskResult {
            task: task.name().to_string(),
            split: if task.group() == nrvlm_sim::task::TaskGroup::Train {
                "train"
            } else {
                "novel"
            }
            .into(),
            episodes: rs.len(),
            successes,
            success_rate: rollouts.then(|| successes as f64 / rs.len() as f64),
            selection_steps: steps,
            selection_correct: correct,
            instruction_following: (steps > 0).then(|| correct as f64 / steps as f64),
        });
    }
    let avg = |filter: &dyn Fn(&TaskResult) -> bool| {
        let ts: Vec<&TaskResult> = tasks.iter().filter(|t| filter(t)).collect();
        let mean = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
        Average {
            tasks: ts.len(),
            success_rate: mean(ts.iter().filter_map(|t| t.success_rate).collect()),
            instruction_following: mean(ts.iter().filter_map(|t| t.instruction_following).collect()),
        }
    };
    let mut outcomes = std::collections::BTreeMap::new();
    if rollouts {
        for r in results {
            *outcomes
                .entry(failure_kind(r.failure.as_deref()).to_string())
                .or_insert(0) += 1;
        }
    }
    EvalReport {
        outcomes,
        invalid_action_episodes: results
            .iter()
            .filter(|r| r.failure.as_deref().is_some_and(|f| f.starts_with("action ")))
            .count(),
        missing_instructions: results.iter().map(|r| r.missing_instructions).sum(),
        average: avg(&|_| true),
        train_tasks: avg(&|t| t.split == "train"),
        novel_tasks: avg(&|t| t.split == "novel"),
        // What ran, not what was asked: a task may hold fewer episodes.
        episodes_per_task: tasks.iter().map(|t| t.episodes).max().unwrap_or(0),
        tasks,
        ..report
    }
}

/// The report of finished episodes (`prompt_module` None for the expert; `source_name`
/// the instruction file's `source` values).
pub fn report_from_results(
    opts: &EvalOptions,
    prompt_module: Option<bool>,
    source_name: &str,
    results: &[EpisodeResult],
    seconds: f64,
) -> EvalReport {
    let label = opts
        .label
        .clone()
        .unwrap_or_else(|| match (&opts.method, &opts.run) {
            (Method::Expert, _) => "expert".to_string(),
            (_, Some(r)) => r
                .file_name()
                .map_or("policy".into(), |n| n.to_string_lossy().into_owned()),
            _ => "policy".into(),
        });
    let settings = EvalReport {
        provenance: Some(nrvlm_core::Provenance::current(
            env!("CARGO_PKG_NAME"),
            env!("CARGO_PKG_VERSION"),
        )),
        format: FORMAT.into(),
        label,
        method: opts.method,
        run: opts.run.as_deref().map(nrvlm_core::fs::portable_path),
        model: None,
        prompt_module,
        instructions: match &opts.instructions {
            Some(f) => format!("{} ({source_name})", nrvlm_core::fs::portable_path(f)),
            None => "reference (one annotator per episode)".into(),
        },
        data: nrvlm_core::fs::portable_path(&opts.data),
        split: opts.split.clone(),
        episodes_per_task: 0,
        max_steps: opts.max_steps,
        seed: opts.seed,
        rollouts: !opts.no_rollouts,
        retry_ignoring_collisions: opts.retry_ignoring_collisions,
        generic_goal: opts.generic_goal,
        outcomes: Default::default(),
        invalid_action_episodes: 0,
        missing_instructions: 0,
        tasks: Vec::new(),
        average: Average::none(),
        train_tasks: Average::none(),
        novel_tasks: Average::none(),
        seconds,
        shard: None,
    };
    with_summary(settings, results)
}
