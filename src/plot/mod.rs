//! `nrvlm plot FILE... --out DIR`: figures (PNG + SVG) from the files the tools write,
//! the kind of figure chosen from each file's contents:
//! - a training log (`train-log.jsonl` of `nrvlm-policy train` or `nrvlm-gen train`):
//!   training loss against the step, with the validation loss, one figure per log;
//! - eval reports (`nrvlm-policy eval --out`, format `nrvlm-policy-eval/1`) and policy
//!   tables (`nrvlm-policy table --format json`): success and IF per report, pooled over
//!   episodes, with Wilson 95% intervals, one figure for all of them;
//! - a metrics table (`nrvlm-metrics table --format json`): BLEU and ROUGE-L F per
//!   source and task group with their bootstrap 95% intervals, one figure per table.

mod figures;

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use nrvlm_core::cli::{json_pretty, Format, FormatArgs};
use serde_json::Value;

use crate::figure::write_png_svg;
use figures::{BarSeries, Bars, Curve, Interval, Line};

#[derive(Debug, Clone, Args)]
pub struct PlotArgs {
    /// Training logs (train-log.jsonl), eval reports or policy tables (JSON), metrics tables (JSON).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// Folder the figures are written to (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[command(flatten)]
    pub format: FormatArgs,
}

/// What one input file is, read fully before anything is drawn.
enum Input {
    Log { name: String, lines: Vec<Line> },
    Evals(Vec<EvalBar>),
    Metrics { name: String, bars: Bars },
}

/// One eval report's pooled outcomes.
struct EvalBar {
    label: String,
    successes: usize,
    episodes: usize,
    followed: usize,
    steps: usize,
}

pub fn plot(a: &PlotArgs) -> Result<String> {
    let inputs: Vec<Input> = a.files.iter().map(|f| read(f)).collect::<Result<_>>()?;
    let written = draw_inputs(inputs, &a.out)?;
    let paths: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    Ok(match a.format.format {
        Format::Json => json_pretty(&serde_json::json!({ "written": paths })),
        Format::Text => paths.iter().map(|p| format!("{p}\n")).collect(),
    })
}

/// The figures of documents already in memory (`nrvlm demo`'s reports), each named by
/// `origin` as if read from that file; returns the files written.
pub fn draw_values(values: Vec<(PathBuf, Value)>, out: &Path) -> Result<Vec<PathBuf>> {
    let inputs = values
        .into_iter()
        .map(|(origin, v)| classify(&origin, v))
        .collect::<Result<Vec<_>>>()?;
    draw_inputs(inputs, out)
}

fn draw_inputs(inputs: Vec<Input>, out: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut written = Vec::new();
    let mut evals = Vec::new();
    let mut names = std::collections::BTreeSet::new();
    let mut unique = |name: String| -> String {
        let mut candidate = name.clone();
        let mut k = 2;
        while !names.insert(candidate.clone()) {
            candidate = format!("{name}-{k}");
            k += 1;
        }
        candidate
    };
    for input in inputs {
        match input {
            Input::Log { name, lines } => {
                let curve = Curve {
                    title: format!("Training: {name}"),
                    x_desc: "optimizer step".into(),
                    y_desc: "loss".into(),
                    lines,
                };
                let file = unique(format!("{}-training", slug(&name)));
                written.extend(write_png_svg(out, &file, (960, 600), &curve)?);
            }
            Input::Evals(bars) => evals.extend(bars),
            Input::Metrics { name, bars } => {
                let file = unique(format!("{}-scores", slug(&name)));
                written.extend(write_png_svg(out, &file, bars.size(), &bars)?);
            }
        }
    }
    if !evals.is_empty() {
        let wilson = |k: usize, n: usize| {
            (n > 0).then(|| {
                let (low, high) = nrvlm_metrics::rates::wilson(k, n);
                Interval {
                    value: 100.0 * k as f64 / n as f64,
                    low: 100.0 * low,
                    high: 100.0 * high,
                }
            })
        };
        let bars = Bars {
            title: "Success and instruction following per evaluation".into(),
            x_desc: "% of episodes (success) or of steps (IF), pooled; 95% Wilson intervals".into(),
            categories: evals.iter().map(|e| e.label.clone()).collect(),
            series: vec![
                BarSeries {
                    name: "success".into(),
                    values: evals.iter().map(|e| wilson(e.successes, e.episodes)).collect(),
                },
                BarSeries {
                    name: "instruction following".into(),
                    values: evals.iter().map(|e| wilson(e.followed, e.steps)).collect(),
                },
            ],
            x_max: Some(100.0),
        };
        let file = unique("eval-success".into());
        written.extend(write_png_svg(out, &file, bars.size(), &bars)?);
    }
    Ok(written)
}

/// A file name part from a label: letters, digits, `-`, `_` and `.`, others as `-`.
fn slug(name: &str) -> String {
    let s = nrvlm_core::fs::file_name_part(name);
    if s.is_empty() {
        "figure".into()
    } else {
        s
    }
}

fn read(path: &Path) -> Result<Input> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let is_jsonl = path.extension().is_some_and(|e| e == "jsonl");
    if is_jsonl {
        return read_log(path, &text);
    }
    let v: Value = serde_json::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{}: line {}: not JSON ({e})", path.display(), e.line()))?;
    classify(path, v)
}

/// What a JSON document is, by its `format` (or, for a metrics table, its shape).
fn classify(path: &Path, v: Value) -> Result<Input> {
    let format = v.get("format").and_then(Value::as_str).unwrap_or("");
    if format.starts_with("nrvlm-policy-eval/") {
        return Ok(Input::Evals(vec![eval_bar(path, &v)?]));
    }
    if format.starts_with("nrvlm-policy-table/") {
        let reports = v["reports"]
            .as_array()
            .with_context(|| format!("{}: field 'reports' is not a list", path.display()))?;
        return Ok(Input::Evals(
            reports.iter().map(|r| eval_bar(path, r)).collect::<Result<_>>()?,
        ));
    }
    if format.starts_with("nrvlm-ablation/") {
        bail!(
            "{}: an ablation report; `nrvlm ablate` writes its figures beside it",
            path.display()
        );
    }
    if v.get("rows").is_some_and(|r| {
        r.as_array()
            .is_some_and(|r| r.iter().all(|x| x.get("bleu").is_some()))
    }) {
        return metrics_table(path, &v);
    }
    bail!(
        "{}: not a file `nrvlm plot` draws (a train-log.jsonl, an eval report, a policy table or a metrics table JSON)",
        path.display()
    )
}

fn number(v: &Value, key: &str, path: &Path, line: Option<usize>) -> Result<f64> {
    let at = line.map_or(String::new(), |l| format!(": line {l}"));
    v.get(key)
        .and_then(Value::as_f64)
        .filter(|x| x.is_finite())
        .with_context(|| {
            format!(
                "{}{at}: field '{key}' is missing or not a finite number",
                path.display()
            )
        })
}

/// A training log: lines with `step` and a training loss (`loss`, or the captioner's
/// `train_loss`); validation losses from `val.loss` (policy) or `val_loss` (captioner).
fn read_log(path: &Path, text: &str) -> Result<Input> {
    let mut train = Vec::new();
    let mut val = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let n = i + 1;
        let v: Value = serde_json::from_str(line)
            .map_err(|e| anyhow::anyhow!("{}: line {n}: not JSON ({e})", path.display()))?;
        let step = number(&v, "step", path, Some(n))?;
        let key = if v.get("train_loss").is_some() {
            "train_loss"
        } else {
            "loss"
        };
        train.push((step, number(&v, key, path, Some(n))?));
        if let Some(l) = v.get("val").and_then(|x| x.get("loss")).and_then(Value::as_f64) {
            val.push((step, l));
        } else if let Some(l) = v.get("val_loss").and_then(Value::as_f64) {
            val.push((step, l));
        }
    }
    if train.is_empty() {
        bail!("{}: no log lines", path.display());
    }
    // A run is named by its folder (train-log.jsonl says nothing about the run).
    let name = path
        .canonicalize()
        .ok()
        .and_then(|p| {
            p.parent()
                .and_then(|d| d.file_name())
                .map(|n| n.to_string_lossy().into_owned())
        })
        .unwrap_or_else(|| "run".into());
    let mut lines = vec![Line {
        name: "training loss".into(),
        points: train,
        dashed: false,
    }];
    if !val.is_empty() {
        lines.push(Line {
            name: "validation loss".into(),
            points: val,
            dashed: true,
        });
    }
    Ok(Input::Log { name, lines })
}

fn eval_bar(path: &Path, v: &Value) -> Result<EvalBar> {
    let tasks = v["tasks"]
        .as_array()
        .with_context(|| format!("{}: field 'tasks' is not a list", path.display()))?;
    let count = |t: &Value, key: &str| -> Result<usize> {
        t.get(key)
            .and_then(Value::as_u64)
            .map(|x| x as usize)
            .with_context(|| {
                format!(
                    "{}: a task's field '{key}' is missing or not a count",
                    path.display()
                )
            })
    };
    let (mut successes, mut episodes, mut followed, mut steps) = (0, 0, 0, 0);
    for t in tasks {
        successes += count(t, "successes")?;
        episodes += count(t, "episodes")?;
        followed += count(t, "selection_correct")?;
        steps += count(t, "selection_steps")?;
    }
    let mut label = v["label"].as_str().unwrap_or("eval").to_string();
    if v["retry_ignoring_collisions"].as_bool() == Some(true) {
        label.push_str(" (PerAct protocol)");
    }
    Ok(EvalBar {
        label,
        successes,
        episodes,
        followed,
        steps,
    })
}

/// `nrvlm-metrics table --format json`: `rows` of {source, group, bleu, rouge_l}, each
/// score with an optional bootstrap `confidence` {mean, half_width}.
fn metrics_table(path: &Path, v: &Value) -> Result<Input> {
    let rows = v["rows"].as_array().expect("checked by the caller");
    let score = |r: &Value, key: &str| -> Result<Option<Interval>> {
        let Some(s) = r.get(key) else { return Ok(None) };
        let value = number(s, "score", path, None)?;
        Ok(Some(match s.get("confidence").filter(|c| !c.is_null()) {
            Some(c) => {
                let (mean, half) = (
                    number(c, "mean", path, None)?,
                    number(c, "half_width", path, None)?,
                );
                Interval {
                    value,
                    low: mean - half,
                    high: mean + half,
                }
            }
            None => Interval {
                value,
                low: value,
                high: value,
            },
        }))
    };
    let mut categories = Vec::new();
    let (mut bleu, mut rouge) = (Vec::new(), Vec::new());
    for r in rows {
        let source = r["source"].as_str().unwrap_or("?");
        categories.push(match r["group"].as_str() {
            Some(g) => format!("{source} ({g})"),
            None => source.to_string(),
        });
        bleu.push(score(r, "bleu")?);
        rouge.push(score(r, "rouge_l")?);
    }
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "metrics".into());
    Ok(Input::Metrics {
        name: name.clone(),
        bars: Bars {
            title: format!("Instruction quality: {name}"),
            x_desc: "score against the references (95% bootstrap intervals)".into(),
            categories,
            series: vec![
                BarSeries {
                    name: "BLEU".into(),
                    values: bleu,
                },
                BarSeries {
                    name: "ROUGE-L F".into(),
                    values: rouge,
                },
            ],
            x_max: None,
        },
    })
}
