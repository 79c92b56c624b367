//! The `nrvlm-policy` command line, in the library so the umbrella `nrvlm` binary mounts
//! the same subcommands (`nrvlm policy ...`). Output is printed only on success; errors
//! are one line on stderr with exit code 2.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::ValueEnum;
use nrvlm_core::cli::progress_bar;

use nrvlm_core::records::write_records;

use crate::controls::{control_records, Control};

use crate::data::PerTask;
use crate::eval::{evaluate_shard, EpisodeResult, EvalOptions, EvalReport, Method};
use crate::training::{ModelFlags, TrainRequest};
use nrvlm_core::cli::json_pretty;

mod args;
pub mod bench;

pub use args::*;

pub fn main_with_args<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    nrvlm_core::cli::main_with(args, run)
}

pub fn run(cli: &PolicyCli) -> Result<String> {
    match &cli.command {
        PolicyCommand::Train(a) => train_cmd(a),
        PolicyCommand::Eval(a) => eval_cmd(a),
        PolicyCommand::Table(a) => table_cmd(a),
        PolicyCommand::Merge(a) => merge_cmd(a),
        PolicyCommand::Perturb(a) => perturb_cmd(a),
        PolicyCommand::TinyEncoder(a) => tiny_cmd(a),
        PolicyCommand::Bench(a) => bench::run(a),
    }
}

/// A trainer's progress on the bar: the steps of training, a message for the stages before.
fn show_training(bar: &indicatif::ProgressBar, stage: &str, done: u64, total: u64) {
    if stage == "training" {
        bar.set_length(total);
        bar.set_position(done);
    } else {
        bar.set_message(format!("{stage} {done}/{total}"));
    }
}

fn train_cmd(a: &TrainArgs) -> Result<String> {
    if a.batch == 0
        || a.steps == 0
        || a.points < 64
        || a.checkpoint_every == 0
        || a.log_every == 0
        || a.shards == 0
        || a.val_every == 0
        || a.instruction_positions == 0
        || !(0.0..=1.0).contains(&a.generic_goal)
    {
        bail!(
            "--batch, --steps, --shards, --val-every, --checkpoint-every, --log-every and \
             --instruction-positions must be positive, --points at least 64 and \
             --generic-goal in [0, 1]"
        );
    }
    let model = crate::models::model_of_method(&a.method)?;
    let request = TrainRequest {
        data: a.data.clone(),
        out: a.out.clone(),
        steps: a.steps,
        batch: a.batch,
        seed: a.seed,
        learning_rate: a.lr,
        warmup: a.warmup,
        text_encoder: nrvlm_nn::text::locate(a.text_encoder.as_deref())?,
        tasks: a.tasks.clone(),
        checkpoint_every: a.checkpoint_every,
        log_every: a.log_every,
        stop_after: a.stop_after,
        val_every: a.val_every,
        val_episodes_per_task: crate::training::VAL_EPISODES_PER_TASK,
        episodes_per_task: None,
        shards: a.shards,
        device: a.place.device()?,
        dtype: a.place.dtype()?,
        flags: ModelFlags {
            image_size: a.image_size,
            voxels: a.voxels,
            points: a.points,
            prompt_module: !a.no_prompt,
            instruction_positions: a.instruction_positions,
            heads_weighted: a.heads == HeadsArg::Weighted,
            heads_read_goal: a.heads_read_goal,
            progress_input: !a.no_progress_input,
            generic_goal: a.generic_goal,
        },
    };
    let bar = progress_bar(a.steps, "steps");
    let report = (model.train)(&request, &a.method, &|stage, done, total| {
        show_training(&bar, stage, done, total)
    })?;
    bar.finish_and_clear();
    Ok(json_pretty(&report))
}

fn eval_cmd(a: &EvalArgs) -> Result<String> {
    let opts = EvalOptions {
        method: match a.method {
            MethodArg::Policy => Method::Policy,
            MethodArg::Expert => Method::Expert,
        },
        run: a.run.clone(),
        data: a.data.clone(),
        split: a.split.clone(),
        tasks: a.tasks.clone(),
        // Asked for explicitly, a task with fewer is an error; by default all up to 25.
        episodes_per_task: a.episodes_per_task.map_or(PerTask::at_most(25), PerTask::exactly),
        max_steps: a.max_steps,
        instructions: a.instructions.clone(),
        allow_missing: a.allow_missing,
        seed: a.seed,
        text_encoder: a.text_encoder.clone(),
        no_rollouts: a.no_rollouts,
        label: a.label.clone(),
        retry_ignoring_collisions: a.retry_ignoring_collisions,
        generic_goal: a.generic_goal,
        videos: match (a.videos, &a.out) {
            (None, _) => None,
            (Some(0), _) => bail!("--videos must be at least 1"),
            (Some(_), None) => bail!("--videos needs --out (the videos go to <out stem>.videos/)"),
            (Some(n), Some(out)) => Some(crate::video::Videos {
                per_task: n,
                dir: PathBuf::from(format!("{}.videos", out.with_extension("").display())),
            }),
        },
        device: a.place.device()?,
        dtype: a.place.dtype()?,
    };
    if opts.method == Method::Policy && opts.run.is_none() {
        bail!("--run is required unless --method expert");
    }
    let shard = a.shard.as_deref().map(nrvlm_core::cli::parse_shard).transpose()?;
    let bar = progress_bar(0, "episodes");
    let (report, episodes) = evaluate_shard(&opts, shard, &|done, total| {
        bar.set_length(total);
        bar.set_position(done);
    })?;
    bar.finish_and_clear();
    if let Some(out) = &a.out {
        write_report(out, &report, &episodes)?;
    }
    print_report(&report, a.format)
}

/// The report and, beside it, one line per episode (each written atomically).
fn write_report(out: &std::path::Path, report: &EvalReport, episodes: &[EpisodeResult]) -> Result<()> {
    let lines: String = episodes
        .iter()
        .map(|e| format!("{}\n", serde_json::to_string(e).expect("serialises")))
        .collect();
    nrvlm_core::fs::write_atomic(&crate::table::episodes_path(out), lines.as_bytes())?;
    nrvlm_core::fs::write_atomic(out, json_pretty(report).as_bytes())?;
    Ok(())
}

fn merge_cmd(a: &MergeArgs) -> Result<String> {
    let mut shards = Vec::new();
    let mut lines = Vec::new();
    for path in &a.reports {
        let report: EvalReport = nrvlm_core::fs::read_json(path)?;
        let Some(rows) = crate::table::load_episode_lines(path)? else {
            bail!(
                "{}: no per-episode results beside it ({})",
                path.display(),
                crate::table::episodes_path(path).display()
            );
        };
        let (episodes, written): (Vec<_>, Vec<_>) = rows.into_iter().unzip();
        lines.push(written);
        shards.push((report, episodes));
    }
    let (report, order) = crate::eval::merge(shards)?;
    let merged: String = order.iter().map(|&(s, i)| format!("{}\n", lines[s][i])).collect();
    nrvlm_core::fs::write_atomic(&crate::table::episodes_path(&a.out), merged.as_bytes())?;
    nrvlm_core::fs::write_atomic(&a.out, json_pretty(&report).as_bytes())?;
    print_report(&report, a.format)
}

fn print_report(report: &EvalReport, format: Format) -> Result<String> {
    Ok(match format {
        Format::Json => json_pretty(report),
        Format::Markdown => crate::table::markdown(std::slice::from_ref(report), &[]),
        Format::Text => crate::table::text(std::slice::from_ref(report), &[]),
    })
}

fn table_cmd(a: &TableArgs) -> Result<String> {
    let reports = crate::table::load_reports(&a.reports)?;
    let episodes = a
        .reports
        .iter()
        .map(|p| crate::table::load_episodes(p))
        .collect::<crate::Result<Vec<_>>>()?;
    let paired = crate::table::paired(&reports, &episodes);
    let mut out = match a.format {
        Format::Json => {
            let mut v = serde_json::json!({
                "format": "nrvlm-policy-table/1",
                "reports": reports,
                "paired_with_first": paired,
            });
            if a.paper {
                let (header, rows) = crate::table::paper_rows(&reports);
                v["table_i"] = serde_json::json!({"header": header, "rows": rows});
            }
            if let Some(data) = &a.steps {
                let mut by_report = serde_json::Map::new();
                for (r, eps) in reports.iter().zip(&episodes) {
                    if let Some(eps) = eps {
                        let rows = crate::step_errors::step_errors(eps, data, &a.tasks)?;
                        by_report.insert(r.label.clone(), serde_json::to_value(rows)?);
                    }
                }
                v["steps"] = serde_json::Value::Object(by_report);
            }
            json_pretty(&v)
        }
        Format::Markdown => crate::table::markdown(&reports, &paired),
        Format::Text => crate::table::text(&reports, &paired),
    };
    if a.paper && a.format != Format::Json {
        let (h, rows) = crate::table::paper_rows(&reports);
        out.push_str(
            "\nTable I, average over each report's tasks beside the paper's (15 tasks, 25 episodes each):\n",
        );
        out.push_str(&match a.format {
            Format::Markdown => crate::table::markdown_table(&h, &rows),
            _ => nrvlm_core::Table::new(h).with_rows(rows).render(),
        });
    }
    if a.failures && a.format != Format::Json {
        for (r, eps) in reports.iter().zip(&episodes) {
            let Some(eps) = eps else { continue };
            let (h, rows) = crate::table::failure_rows(eps);
            out.push_str(&format!("\noutcomes of {}:\n", r.label));
            out.push_str(&match a.format {
                Format::Markdown => crate::table::markdown_table(&h, &rows),
                _ => nrvlm_core::Table::new(h).right_aligned().with_rows(rows).render(),
            });
        }
    }
    if let (Some(data), true) = (&a.steps, a.format != Format::Json) {
        for (r, eps) in reports.iter().zip(&episodes) {
            let Some(eps) = eps else { continue };
            let rows = crate::step_errors::step_errors(eps, data, &a.tasks)?;
            let (h, rows) = crate::step_errors::step_error_rows(&rows);
            out.push_str(&format!("\nsteps of {} against the demos:\n", r.label));
            out.push_str(&match a.format {
                Format::Markdown => crate::table::markdown_table(&h, &rows),
                _ => nrvlm_core::Table::new(h).with_rows(rows).render(),
            });
        }
    }
    Ok(out)
}

fn perturb_cmd(a: &PerturbArgs) -> Result<String> {
    use crate::degrade::{check_level, degraded_records, Degradation};
    let name = a
        .mode
        .to_possible_value()
        .map(|v| v.get_name().to_string())
        .unwrap_or_default();
    // Each mode is a degradation or a control of the same name.
    let degradation = Degradation::parse(&name).ok();
    // The flags are checked before the dataset is read.
    let degradation = match (degradation, a.level) {
        (Some(d), Some(level)) => Some((d, check_level(level)?)),
        (Some(_), None) => bail!("--mode {name} needs --level (in [0, 1])"),
        (None, Some(_)) => bail!("--level applies to the degradation modes only, not to --mode {name}"),
        (None, None) => None,
    };
    let eps = crate::data::episodes(&a.data, &a.split, &[])?;
    let refs = crate::data::InstructionSource::references(&eps)?;
    let records = match degradation {
        Some((d, level)) => {
            let grounding = nrvlm_metrics::Grounding::bundled();
            degraded_records(d, level, grounding.lexicon(), &eps, &refs, a.seed)?
        }
        None => control_records(Control::parse(&name)?, &eps, &refs, a.seed)?,
    };
    write_records(&a.out, &records)?;
    Ok(format!(
        "{} instructions for {} episodes written to {}\n",
        records.len(),
        eps.len(),
        a.out.display()
    ))
}

fn tiny_cmd(a: &TinyArgs) -> Result<String> {
    let eps = crate::data::episodes(&a.data, "train", &[])?;
    let refs = crate::data::InstructionSource::references(&eps)?;
    let mut words: Vec<String> = Vec::new();
    for v in refs.texts.values() {
        for t in v {
            words.extend(crate::models::naturalvlm::prompt::words(t));
        }
    }
    for ep in &eps {
        words.extend(crate::models::naturalvlm::prompt::words(&ep.meta.description));
    }
    words.sort();
    words.dedup();
    let w: Vec<&str> = words.iter().map(String::as_str).collect();
    nrvlm_nn::text::tiny::write_tiny_bert(&a.out, &w, a.seed)?;
    Ok(format!(
        "tiny BERT ({} words) written to {}\n",
        w.len(),
        a.out.display()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::degrade::Degradation;

    #[test]
    fn every_perturb_mode_names_one_control_or_one_degradation() {
        for mode in PerturbMode::value_variants() {
            let name = mode.to_possible_value().unwrap().get_name().to_string();
            let control = Control::parse(&name).is_ok();
            let degradation = Degradation::parse(&name).is_ok();
            assert!(control != degradation, "--mode {name}");
        }
        assert_eq!(
            PerturbMode::value_variants().len(),
            Control::ALL.len() + Degradation::ALL.len()
        );
    }
}
