//! `nrvlm-policy table`: the paper's Table I layout, task x method, each cell
//! `success / instruction following`, with the train, novel and overall averages; each
//! column names its evaluation protocol. Then every report paired with the first
//! (usually the references) episode by episode: Wilson 95% intervals on the success
//! rates and an exact two-sided sign test on the episodes only one of the two solves.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::error::{read_json, PolicyError, Result};
use crate::eval::{Average, EpisodeResult, EvalReport, FORMAT};
pub use nrvlm_metrics::rates::{sign_test, wilson};

/// The per-episode JSONL `eval --out X.json` writes beside its report.
pub fn episodes_path(report: &Path) -> PathBuf {
    PathBuf::from(format!("{}.episodes.jsonl", report.with_extension("").display()))
}

/// The per-episode results of a report (None when its JSONL is not there).
pub fn load_episodes(report: &Path) -> Result<Option<Vec<EpisodeResult>>> {
    Ok(load_episode_lines(report)?.map(|rows| rows.into_iter().map(|(r, _)| r).collect()))
}

/// [`load_episodes`] with each result's line as written (`merge` copies the lines, since
/// re-printing parsed floats can change a last digit).
pub fn load_episode_lines(report: &Path) -> Result<Option<Vec<(EpisodeResult, String)>>> {
    let path = episodes_path(report);
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(crate::error::io(&path))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .map(|r| (r, l.to_string()))
                .map_err(|e| PolicyError::File {
                    path: path.clone(),
                    message: format!("line {}: {e}", i + 1),
                })
        })
        .collect::<Result<Vec<_>>>()
        .map(Some)
}

/// The protocol a report was evaluated under.
pub fn protocol(r: &EvalReport) -> &'static str {
    if !r.rollouts {
        "offline"
    } else if r.retry_ignoring_collisions {
        "PerAct"
    } else {
        "RLBench"
    }
}

/// One report paired with the baseline (the first report).
#[derive(Clone, Debug, Serialize)]
pub struct Paired {
    pub label: String,
    pub protocol: String,
    pub instructions: String,
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub wilson_low: f64,
    pub wilson_high: f64,
    pub instruction_following: Option<f64>,
    pub invalid_action_episodes: usize,
    /// Episodes of this report the baseline also ran: the same episode name and scene
    /// seed (reports of datasets built with another seed share names, not scenes).
    pub paired_episodes: usize,
    /// Episodes (of those both reports ran) only the baseline solved, only this one did.
    pub only_baseline: usize,
    pub only_this: usize,
    pub sign_test_p: f64,
}

/// Every report with rollouts and per-episode results, paired with the first.
pub fn paired(reports: &[EvalReport], episodes: &[Option<Vec<EpisodeResult>>]) -> Vec<Paired> {
    let Some(Some(base)) = episodes.first() else {
        return Vec::new();
    };
    let base: HashMap<(&str, u64), bool> = base
        .iter()
        .map(|e| ((e.episode.as_str(), e.seed), e.success))
        .collect();
    let mut out = Vec::new();
    for (r, eps) in reports.iter().zip(episodes) {
        let Some(eps) = eps else { continue };
        if !r.rollouts {
            continue;
        }
        let successes = eps.iter().filter(|e| e.success).count();
        let (mut paired_episodes, mut only_baseline, mut only_this) = (0, 0, 0);
        for e in eps {
            let Some(&base_success) = base.get(&(e.episode.as_str(), e.seed)) else {
                continue;
            };
            paired_episodes += 1;
            match (base_success, e.success) {
                (true, false) => only_baseline += 1,
                (false, true) => only_this += 1,
                _ => {}
            }
        }
        let (lo, hi) = wilson(successes, eps.len());
        out.push(Paired {
            label: r.label.clone(),
            protocol: protocol(r).into(),
            instructions: r.instructions.clone(),
            episodes: eps.len(),
            successes,
            success_rate: successes as f64 / eps.len().max(1) as f64,
            wilson_low: lo,
            wilson_high: hi,
            instruction_following: r.average.instruction_following,
            invalid_action_episodes: r.invalid_action_episodes,
            paired_episodes,
            only_baseline,
            only_this,
            sign_test_p: sign_test(only_baseline, only_this),
        });
    }
    out
}

/// The index of the action an episode failed on ("action N: ..."), if it failed on one.
fn failing_action(failure: &str) -> Option<usize> {
    failure
        .strip_prefix("action ")?
        .split(':')
        .next()?
        .trim()
        .parse()
        .ok()
}

/// How one report's episodes ended, by task: outcome kinds and the median index of the
/// failing action (`--failures`).
pub fn failure_rows(episodes: &[EpisodeResult]) -> (Vec<String>, Vec<Vec<String>>) {
    const KINDS: [&str; 6] = [
        "success",
        "unreachable",
        "no collision-free path",
        "outside workspace",
        "not solved",
        "other",
    ];
    let mut header = vec!["task".to_string(), "episodes".to_string()];
    header.extend(KINDS.iter().map(|k| k.to_string()));
    header.push("failing action (median)".into());
    let mut rows = Vec::new();
    let mut tasks: Vec<&str> = nrvlm_sim::tasks::ALL.iter().map(|t| t.name()).collect();
    tasks.push("all");
    for task in tasks {
        let eps: Vec<&EpisodeResult> = episodes
            .iter()
            .filter(|e| task == "all" || e.task == task)
            .collect();
        if eps.is_empty() {
            continue;
        }
        let mut row = vec![task.to_string(), eps.len().to_string()];
        for k in KINDS {
            let n = eps
                .iter()
                .filter(|e| {
                    let kind = crate::eval::failure_kind(e.failure.as_deref());
                    kind == k || (k == "other" && !KINDS[..5].contains(&kind))
                })
                .count();
            row.push(n.to_string());
        }
        let mut at: Vec<usize> = eps
            .iter()
            .filter_map(|e| e.failure.as_deref().and_then(failing_action))
            .collect();
        at.sort_unstable();
        row.push(at.get(at.len() / 2).map_or("-".into(), |m| m.to_string()));
        rows.push(row);
    }
    (header, rows)
}

fn paired_rows(p: &[Paired]) -> (Vec<String>, Vec<Vec<String>>) {
    let header = [
        "run",
        "protocol",
        "success",
        "95% CI",
        "IF",
        "invalid action",
        "only first",
        "only this",
        "sign test p",
    ]
    .map(String::from)
    .to_vec();
    let rows = p
        .iter()
        .map(|x| {
            let mut row = vec![
                x.label.clone(),
                x.protocol.clone(),
                format!("{}/{} = {:.2}", x.successes, x.episodes, x.success_rate),
                format!("{:.2}-{:.2}", x.wilson_low, x.wilson_high),
                x.instruction_following.map_or("-".into(), |v| format!("{v:.2}")),
                format!(
                    "{:.2}",
                    x.invalid_action_episodes as f64 / x.episodes.max(1) as f64
                ),
            ];
            if x.paired_episodes == 0 {
                // Nothing to pair: no count or p-value would mean anything.
                row.extend(["-".to_string(), "-".into(), "-".into()]);
            } else {
                row.push(x.only_baseline.to_string());
                row.push(x.only_this.to_string());
                row.push(format!("{:.3}", x.sign_test_p));
            }
            row
        })
        .collect();
    (header, rows)
}

/// One line per report not every episode of which the first report also ran, saying how
/// many were paired (the counts and p-values are over those only); each line starts with
/// `bullet` (markdown wants a list item per line).
fn pairing_notes(p: &[Paired], bullet: &str) -> String {
    p.iter()
        .filter(|x| x.paired_episodes < x.episodes)
        .map(|x| {
            format!(
                "{bullet}{}: {} of its {} episodes paired with {} (same episode and scene seed)\n",
                x.label, x.paired_episodes, x.episodes, p[0].label
            )
        })
        .collect()
}

pub fn load_reports(paths: &[PathBuf]) -> Result<Vec<EvalReport>> {
    paths
        .iter()
        .map(|p| {
            let r: EvalReport = read_json(p)?;
            if r.format != FORMAT {
                return Err(PolicyError::File {
                    path: p.clone(),
                    message: format!("format {:?}, expected {FORMAT:?}", r.format),
                });
            }
            Ok(r)
        })
        .collect()
}

fn cell(success: Option<f64>, following: Option<f64>) -> String {
    let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
    format!("{} / {}", f(success), f(following))
}

fn avg_cell(a: &Average) -> String {
    cell(a.success_rate, a.instruction_following)
}

/// Rows of (first column, cells).
pub fn rows(reports: &[EvalReport]) -> (Vec<String>, Vec<Vec<String>>) {
    let mut header = vec!["task".to_string()];
    header.extend(reports.iter().map(|r| format!("{} [{}]", r.label, protocol(r))));
    let mut tasks: Vec<(String, String)> = Vec::new();
    for t in nrvlm_sim::tasks::ALL {
        if reports.iter().any(|r| r.tasks.iter().any(|x| x.task == t.name())) {
            let split = if t.group() == nrvlm_sim::task::TaskGroup::Train {
                "train"
            } else {
                "novel"
            };
            tasks.push((t.name().to_string(), split.to_string()));
        }
    }
    let mut out = Vec::new();
    for (task, split) in &tasks {
        let mut row = vec![format!("{task} ({split})")];
        for r in reports {
            row.push(match r.tasks.iter().find(|x| &x.task == task) {
                Some(x) => cell(x.success_rate, x.instruction_following),
                None => "".into(),
            });
        }
        out.push(row);
    }
    for (name, pick) in [
        ("average, train tasks", 0usize),
        ("average, novel tasks", 1),
        ("average, all tasks", 2),
    ] {
        let mut row = vec![name.to_string()];
        for r in reports {
            row.push(avg_cell(match pick {
                0 => &r.train_tasks,
                1 => &r.novel_tasks,
                _ => &r.average,
            }));
        }
        out.push(row);
    }
    (header, out)
}

pub use nrvlm_core::table::markdown_table;

/// The paper's Table I (Xu et al. 2024, average over its 15 tasks, 25 episodes each):
/// method, success, instruction following (where it reports one), in its order.
pub const PAPER_TABLE_I: [(&str, f64, Option<f64>); 6] = [
    ("I-BC (BC-Z)", 0.21, None),
    ("PerAct", 0.38, None),
    ("I-BC + F", 0.26, Some(0.39)),
    ("PerAct + F", 0.42, None),
    ("Ours w/o Pr", 0.34, Some(0.76)),
    ("Ours", 0.46, Some(0.80)),
];

/// The Table I row a report's run belongs to (None: the expert replay).
pub fn paper_method(r: &EvalReport) -> Option<&'static str> {
    Some(match (r.model.as_deref(), r.prompt_module) {
        (Some("ibc"), _) => PAPER_TABLE_I[0].0,
        (Some("peract"), _) => PAPER_TABLE_I[1].0,
        (Some("ibc-f"), _) => PAPER_TABLE_I[2].0,
        (Some("peract-f"), _) => PAPER_TABLE_I[3].0,
        (None | Some("naturalvlm"), Some(false)) => PAPER_TABLE_I[4].0,
        (None | Some("naturalvlm"), Some(true)) => PAPER_TABLE_I[5].0,
        _ => return None,
    })
}

/// `--paper`: the six rows of Table I in the paper's order, each with every report of
/// that method (its label and protocol, its average success / IF over its tasks) beside
/// the paper's figures; a method no report has keeps the paper's alone.
pub fn paper_rows(reports: &[EvalReport]) -> (Vec<String>, Vec<Vec<String>>) {
    let header = [
        "method",
        "ours: run [protocol]",
        "ours: success / IF",
        "paper: success / IF",
    ]
    .map(String::from)
    .to_vec();
    let mut rows = Vec::new();
    for (method, success, following) in PAPER_TABLE_I {
        let paper = cell(Some(success), following);
        let ours: Vec<&EvalReport> = reports
            .iter()
            .filter(|r| r.rollouts && paper_method(r) == Some(method))
            .collect();
        if ours.is_empty() {
            rows.push(vec![method.to_string(), "-".into(), "-".into(), paper.clone()]);
        }
        for r in ours {
            rows.push(vec![
                method.to_string(),
                format!("{} [{}]", r.label, protocol(r)),
                avg_cell(&r.average),
                paper.clone(),
            ]);
        }
    }
    (header, rows)
}

pub fn markdown(reports: &[EvalReport], paired: &[Paired]) -> String {
    let (header, rows) = rows(reports);
    let mut s = markdown_table(&header, &rows);
    if paired.len() > 1 {
        let (h, r) = paired_rows(paired);
        s.push('\n');
        s.push_str(&markdown_table(&h, &r));
        let notes = pairing_notes(paired, "- ");
        if !notes.is_empty() {
            s.push('\n');
            s.push_str(&notes);
        }
    }
    s
}

pub fn text(reports: &[EvalReport], paired: &[Paired]) -> String {
    let (header, rows) = rows(reports);
    let mut s = nrvlm_core::Table::new(header)
        .right_aligned()
        .with_rows(rows)
        .render();
    s.push_str(
        "cells: success rate / instruction-following accuracy; [RLBench]: an invalid action ends the \
         episode, [PerAct]: retried ignoring collisions\n",
    );
    if paired.len() > 1 {
        let (h, r) = paired_rows(paired);
        s.push('\n');
        s.push_str(&nrvlm_core::Table::new(h).right_aligned().with_rows(r).render());
        s.push_str(&format!(
            "paired with the first report ({}) episode by episode: Wilson 95% intervals, exact \
             two-sided sign test on the episodes only one solves\n",
            paired[0].label
        ));
        s.push_str(&pairing_notes(paired, ""));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_method_has_its_paper_row() {
        // A committed report of the step-text run (references, RLBench protocol).
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../data/results/policy/steptext/ours.json"
        );
        let mut r: EvalReport = read_json(Path::new(path)).unwrap();
        r.label = "x".into();
        r.average.success_rate = Some(0.5);
        r.average.instruction_following = Some(0.75);
        assert_eq!(paper_method(&r), Some("Ours"));
        r.prompt_module = Some(false);
        assert_eq!(paper_method(&r), Some("Ours w/o Pr"));
        for (model, method) in [
            ("ibc", "I-BC (BC-Z)"),
            ("ibc-f", "I-BC + F"),
            ("peract", "PerAct"),
            ("peract-f", "PerAct + F"),
        ] {
            r.model = Some(model.into());
            assert_eq!(paper_method(&r), Some(method));
        }
        let (header, rows) = paper_rows(std::slice::from_ref(&r));
        assert_eq!(header.len(), 4);
        assert_eq!(rows.len(), 6, "every method once (one report)");
        let mine = rows.iter().find(|row| row[1] != "-").unwrap();
        assert_eq!(
            mine,
            &vec![
                "PerAct + F".to_string(),
                "x [RLBench]".into(),
                "0.50 / 0.75".into(),
                "0.42 / -".into()
            ]
        );
        assert_eq!(
            rows[5],
            vec!["Ours".to_string(), "-".into(), "-".into(), "0.46 / 0.80".into()]
        );
    }

    fn episode(name: &str, seed: u64, success: bool) -> EpisodeResult {
        EpisodeResult {
            episode: name.into(),
            task: "close_drawer".into(),
            variation: 0,
            seed,
            success,
            failure: None,
            actions: Vec::new(),
            selection_steps: 0,
            selection_correct: 0,
            missing_instructions: 0,
        }
    }

    #[test]
    fn episodes_pair_only_on_the_same_name_and_scene_seed() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../data/results/policy/steptext/ours.json"
        );
        let report: EvalReport = read_json(Path::new(path)).unwrap();
        let labels = ["base", "same", "mixed", "elsewhere"];
        let reports: Vec<EvalReport> = labels
            .iter()
            .map(|l| EvalReport {
                label: l.to_string(),
                ..report.clone()
            })
            .collect();
        let base = vec![
            episode("a", 1, true),
            episode("b", 2, false),
            episode("c", 3, false),
        ];
        // a's and b's scenes again, each decided the other way; a's scene among two of a
        // dataset built with another seed (the same names over other scenes); and only
        // other scenes.
        let same = vec![episode("a", 1, false), episode("b", 2, true)];
        let mixed = vec![
            episode("a", 1, false),
            episode("b", 8, true),
            episode("c", 9, true),
        ];
        let elsewhere = vec![episode("a", 7, false), episode("b", 8, true)];
        let p = paired(&reports, &[Some(base), Some(same), Some(mixed), Some(elsewhere)]);
        assert_eq!(
            p.iter()
                .map(|x| (x.paired_episodes, x.only_baseline, x.only_this))
                .collect::<Vec<_>>(),
            vec![(3, 0, 0), (2, 1, 1), (1, 1, 0), (0, 0, 0)]
        );
        let md = markdown(&reports, &p);
        let row = |label: &str| {
            md.lines()
                .find(|l| l.starts_with(&format!("| {label} | RLBench |")))
                .unwrap()
                .to_string()
        };
        assert!(row("mixed").ends_with("| 1 | 0 | 1.000 |"), "{md}");
        assert!(row("elsewhere").ends_with("| - | - | - |"), "{md}");
        assert!(
            md.contains("\n- mixed: 1 of its 3 episodes paired with base"),
            "{md}"
        );
        assert!(
            md.contains("\n- elsewhere: 0 of its 2 episodes paired with base"),
            "{md}"
        );
        assert!(!md.contains("same: ") && !md.contains("base: "), "{md}");
    }

    #[test]
    fn the_failing_action_is_read_from_the_failure() {
        assert_eq!(
            failing_action("action 3: no collision-free path to the target: x"),
            Some(3)
        );
        assert_eq!(failing_action("not solved: 0.4"), None);
    }
}
