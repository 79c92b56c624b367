//! `nrvlm-policy table`: the paper's Table I layout, task x method, each cell
//! `success / instruction following`, with the train, novel and overall averages.

use std::path::PathBuf;

use crate::error::{read_json, PolicyError, Result};
use crate::eval::{Average, EvalReport, FORMAT};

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
    header.extend(reports.iter().map(|r| r.label.clone()));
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

pub fn markdown(reports: &[EvalReport]) -> String {
    let (header, rows) = rows(reports);
    let mut s = format!(
        "| {} |\n|{}|\n",
        header.join(" | "),
        vec!["---"; header.len()].join("|")
    );
    for r in rows {
        s.push_str(&format!("| {} |\n", r.join(" | ")));
    }
    s
}

pub fn text(reports: &[EvalReport]) -> String {
    let (header, rows) = rows(reports);
    let mut s = nrvlm_core::Table::new(header)
        .right_aligned()
        .with_rows(rows)
        .render();
    s.push_str("cells: success rate / instruction-following accuracy\n");
    s
}
