//! `nrvlm demo`: the whole pipeline on small embedded defaults.
//!
//! Stages: simulate, generate, policy, ablate, score. One expert episode per simulator task
//! is recorded with images (kept under `--out`, with a GIF); the `template` baseline
//! and the bundled `nrvlm` captioner write step instructions for them, scored against
//! synthetic references (train and novel tasks apart); the bundled NaturalVLM policy
//! is rolled out on the same scenes with each instruction source (when the MiniLM
//! text encoder is available), and `nrvlm ablate` runs on them with a few sources and
//! writes its figures; and a bundled corpus of fine-grained step instructions
//! (two human annotators per step, two illustrative captioner styles) is scored with
//! every metric.

mod ablation;
mod generate;
mod policy;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use nrvlm_core::cli::{Format, FormatArgs};
use nrvlm_core::fs::write_atomic;
use nrvlm_core::records::{parse_records, InstructionRecord};
use nrvlm_core::Table;
use nrvlm_metrics::input::join_records;
use nrvlm_metrics::significance::DEFAULT_SEED;
use nrvlm_sim::record::{record_demo, Destination, RecordMode};
use serde_json::json;

const REFERENCES: &[u8] = include_bytes!("../../data/demo/references.jsonl");
const CAPTIONER_TERSE: &[u8] = include_bytes!("../../data/demo/captioner-terse.jsonl");
const CAPTIONER_VERBOSE: &[u8] = include_bytes!("../../data/demo/captioner-verbose.jsonl");

#[derive(Debug, Clone, Args)]
pub struct DemoArgs {
    /// Also write the results as JSON to DIR/demo-scores.json and the simulated
    /// episodes (RLBench layout, with images and front.gif) under DIR/episodes.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Add 95% bootstrap intervals (1000 resamples).
    #[arg(long)]
    pub confidence: bool,
    /// Seed of the simulated episodes (task i uses seed + i) and of the bootstrap.
    #[arg(long, default_value_t = DEFAULT_SEED)]
    pub seed: u64,
    #[command(flatten)]
    pub format: FormatArgs,
    /// The same as `--format json` (the flag this command had before `--format`).
    #[arg(long, hide = true)]
    pub json: bool,
    /// Skip the policy stage (the rollouts take most of the demo's time).
    #[arg(long)]
    pub no_policy: bool,
}

fn records(bytes: &[u8], name: &str) -> Result<Vec<(usize, InstructionRecord)>> {
    Ok(parse_records(bytes, Path::new(name))?)
}

/// One instruction source scored against annotator a1.
struct SourceScores {
    source: String,
    segments: usize,
    rows: Vec<nrvlm_metrics::cli::MetricRow>,
}

/// One simulated expert episode.
#[derive(serde::Serialize)]
struct SimulatedEpisode {
    task: String,
    variation: usize,
    seed: u64,
    description: String,
    success: bool,
    failure: Option<String>,
    frames: usize,
    keyframes: usize,
    episode_dir: Option<String>,
}

/// The dataset split the demo's episodes are recorded in: they are evaluation episodes
/// (train and novel tasks are told apart by the task registry, not by the folder).
pub(crate) const DEMO_SPLIT: &str = "test";

/// The simulate stage: one expert episode of every task, variation 0, recorded with images
/// under `root/episodes/<task>/variation0/test/episode0000`.
fn simulate(seed: u64, root: &Path) -> Result<Vec<SimulatedEpisode>> {
    let mut episodes = Vec::new();
    for (i, task) in nrvlm_sim::tasks::ALL.iter().enumerate() {
        let seed = seed.wrapping_add(i as u64);
        let description = task.descriptions(0)[0].clone();
        let dest = Destination {
            root: root.join("episodes"),
            split: DEMO_SPLIT.to_string(),
            index: 0,
        };
        let rec = record_demo(task.name(), 0, seed, RecordMode::Keyframes, &dest)?;
        nrvlm_sim::cli::write_front_gif(&rec.dir, &rec.dir.join("front.gif"))?;
        episodes.push(SimulatedEpisode {
            task: task.name().to_string(),
            variation: 0,
            seed,
            description,
            success: rec.meta.success,
            failure: rec.meta.failure.clone(),
            frames: rec.meta.frames,
            keyframes: rec.meta.keyframes.len(),
            episode_dir: Some(rec.dir.display().to_string()),
        });
    }
    Ok(episodes)
}

pub fn demo(a: &DemoArgs) -> Result<String> {
    // Without --out the episodes and generated files live in a temporary folder.
    let scratch;
    let root: &Path = match &a.out {
        Some(dir) => {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            dir
        }
        None => {
            scratch = tempfile::tempdir().context("creating a temporary folder")?;
            scratch.path()
        }
    };
    let mut simulated = simulate(a.seed, root)?;
    let generated = generate::generate_and_score(
        &root.join("episodes"),
        &root.join("generated"),
        a.seed,
        if a.confidence { 1000 } else { 200 },
    )?;
    let policy_stage = if a.no_policy {
        policy::PolicyStage::Skipped("--no-policy".into())
    } else {
        policy::run_policy(&root.join("episodes"), &root.join("generated"), a.seed)?
    };
    let ablation = match &policy_stage {
        policy::PolicyStage::Ran(_) => Some(ablation::run(
            &root.join("episodes"),
            &root.join("generated").join("nrvlm-policy"),
            &root.join("ablation"),
            a.seed,
        )?),
        policy::PolicyStage::Skipped(_) => None,
    };
    if a.out.is_none() {
        // The temporary folder is gone when the command returns: name no paths in it.
        simulated.iter_mut().for_each(|e| e.episode_dir = None);
    }
    let refs = records(REFERENCES, "data/demo/references.jsonl")?;
    let (a1, a2): (Vec<_>, Vec<_>) = refs
        .into_iter()
        .partition(|(_, r)| r.annotator.as_deref() == Some("a1"));
    let reference_set = vec![(PathBuf::from("data/demo/references.jsonl (a1)"), a1)];
    let sources = [
        ("human annotator a2", a2),
        (
            "captioner-terse",
            records(CAPTIONER_TERSE, "data/demo/captioner-terse.jsonl")?,
        ),
        (
            "captioner-verbose",
            records(CAPTIONER_VERBOSE, "data/demo/captioner-verbose.jsonl")?,
        ),
    ];
    let conf = nrvlm_metrics::cli::ConfidenceArgs {
        confidence: a.confidence,
        confidence_n: 1000,
        seed: a.seed,
    };
    let mut scored = Vec::new();
    let mut episodes = std::collections::BTreeSet::new();
    for (name, hyps) in sources {
        let loaded = join_records(Path::new(name), hyps, reference_set.clone())?;
        episodes.extend(loaded.keys.iter().flatten().map(|k| k.0.clone()));
        let rows = nrvlm_metrics::cli::score_all(&loaded.corpus, false, &conf)?;
        scored.push(SourceScores {
            source: name.to_string(),
            segments: loaded.corpus.len(),
            rows,
        });
    }

    let (stages, policy_json) = match &policy_stage {
        policy::PolicyStage::Ran(reports) => (
            json!(["simulate", "generate", "policy", "ablate", "score"]),
            json!({ "reports": reports }),
        ),
        policy::PolicyStage::Skipped(why) => (
            json!(["simulate", "generate", "score"]),
            json!({ "skipped": why }),
        ),
    };
    let value = json!({
        "stages": stages,
        "episodes": simulated,
        "generated": generated,
        "policy": policy_json,
        "ablation": match &ablation {
            Some(r) => json!({
                "dir": "ablation",
                "sources": r.sources.iter().map(|s| json!({
                    "name": s.name, "spec": s.spec, "bleu": s.quality[0].bleu.score,
                    "success_rate": s.success.rate, "instruction_following": s.instruction_following.rate,
                })).collect::<Vec<_>>(),
                "best_predictor": r.relation.best_predictor.as_ref().map(|b| b.metric),
            }),
            None => json!({ "skipped": "the policy stage did not run" }),
        },
        "reference": "annotator a1",
        "sources": scored.iter().map(|s| json!({
            "source": s.source, "segments": s.segments, "metrics": s.rows,
        })).collect::<Vec<_>>(),
    });
    // With --out, the figures `nrvlm plot` draws from the same reports: the sources'
    // BLEU / ROUGE-L with intervals and, when the policy ran, success and IF per source.
    let mut figures = Vec::new();
    if let Some(dir) = &a.out {
        write_atomic(
            &dir.join("demo-scores.json"),
            nrvlm_core::cli::json_pretty(&value).as_bytes(),
        )?;
        let mut docs = vec![(PathBuf::from("generated.json"), serde_json::to_value(&generated)?)];
        if let policy::PolicyStage::Ran(reports) = &policy_stage {
            for r in reports {
                docs.push((PathBuf::from("policy.json"), serde_json::to_value(r)?));
            }
        }
        figures = crate::plot::draw_values(docs, &dir.join("figures"))?;
    }
    if a.json || a.format.format == Format::Json {
        return Ok(nrvlm_core::cli::json_pretty(&value));
    }

    let mut sim_table = Table::new(["task", "goal", "seed", "success", "frames", "keyframes"]);
    for e in &simulated {
        sim_table.row([
            e.task.clone(),
            e.description.clone(),
            e.seed.to_string(),
            if e.success {
                "yes".to_string()
            } else {
                "no".to_string()
            },
            e.frames.to_string(),
            e.keyframes.to_string(),
        ]);
    }
    let mut header = vec!["metric".to_string()];
    header.extend(scored.iter().map(|s| s.source.clone()));
    let mut table = Table::new(header);
    for (i, row) in scored[0].rows.iter().enumerate() {
        let mut cells = vec![row.metric.clone()];
        for s in &scored {
            let r = &s.rows[i];
            cells.push(match r.confidence {
                Some(c) => format!("{:.2} ± {:.2}", r.score, c.half_width),
                None => format!("{:.2}", r.score),
            });
        }
        table.row(cells);
    }
    let mut out = String::from(
        "nrvlm demo (stages: simulate, generate, policy, ablate, score)\n\n\
         simulate: one expert episode per task (rapier3d, Franka Panda, success read from the physics)\n\n",
    );
    out.push_str(&sim_table.render());
    let with_embedding = generated.rows.iter().any(|r| r.embedding.is_some());
    let mut header = vec!["source", "tasks", "steps", "BLEU", "BLEU (nltk)", "ROUGE-L F"];
    if with_embedding {
        header.push("EmbSim");
    }
    let mut gen_table = Table::new(header);
    for r in &generated.rows {
        let cell = |s: &nrvlm_metrics::cli::source_table::Score| {
            format!("{:.2} ± {:.2}", s.score, s.confidence.half_width)
        };
        let mut cells = vec![
            r.source.split('#').next().unwrap_or(&r.source).to_string(),
            r.group.clone(),
            r.steps.to_string(),
            cell(&r.bleu),
            cell(&r.nltk_bleu),
            cell(&r.rouge_l),
        ];
        cells.extend(r.embedding.as_ref().map(cell));
        gen_table.row(cells);
    }
    out.push_str(
        "\ngenerate: video-mode instructions for those episodes from the template baseline and the bundled nrvlm \
         captioner,\nscored against 3 synthetic references per step (95% bootstrap intervals; EmbSim: all-MiniLM-L6-v2\ncosine, best over references, when the model is at hand)\n\n",
    );
    out.push_str(&gen_table.render());
    match &policy_stage {
        policy::PolicyStage::Ran(reports) => {
            out.push_str(
                "\npolicy: the bundled NaturalVLM policy rolled out on those scenes (at most 25 actions), one run per\n\
                 instruction source; success rate / instruction-following accuracy (Instruction Selection on the\n\
                 recorded steps)\n\n",
            );
            let mut t = Table::new(["instructions", "train tasks", "novel tasks", "all tasks"]);
            let cell = |a: &nrvlm_policy::eval::Average| {
                format!(
                    "{:.2} / {:.2}",
                    a.success_rate.unwrap_or(f64::NAN),
                    a.instruction_following.unwrap_or(f64::NAN)
                )
            };
            for r in reports {
                t.row([
                    r.label.clone(),
                    cell(&r.train_tasks),
                    cell(&r.novel_tasks),
                    cell(&r.average),
                ]);
            }
            out.push_str(&t.render());
        }
        policy::PolicyStage::Skipped(why) => {
            out.push_str(&format!("\npolicy: skipped ({why})\n"));
        }
    }
    if let Some(r) = &ablation {
        out.push_str(&format!(
            "\nablate: `nrvlm ablate` on those scenes with the bundled policy, {} sources; BLEU of the fed texts\n\
             against the step's other references, success and IF pooled over the {} episodes\n\n",
            r.sources.len(),
            r.plan.episodes.len()
        ));
        let mut t = Table::new(["source", "spec", "BLEU", "success", "IF"]);
        for s in &r.sources {
            t.row([
                s.name.clone(),
                s.spec.clone(),
                format!("{:.2}", s.quality[0].bleu.score),
                format!("{:.2}", s.success.rate),
                format!("{:.2}", s.instruction_following.rate),
            ]);
        }
        out.push_str(&t.render());
        match &a.out {
            Some(dir) => {
                let figures: Vec<String> = ablation::figure_paths(&dir.join("ablation"))
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect();
                out.push_str(&format!("figures: {}\n", figures.join(", ")));
            }
            None => out.push_str("figures: pass --out DIR to keep them (DIR/ablation/*.png, *.svg)\n"),
        }
    }
    out.push_str(&format!(
        "\nscore: {} step instructions from {} episodes of the bundled corpus, against annotator a1\n\n",
        scored[0].segments,
        episodes.len()
    ));
    out.push_str(&table.render());
    out.push_str("\nsignatures:\n");
    let width = scored[0]
        .rows
        .iter()
        .map(|r| r.metric.chars().count())
        .max()
        .unwrap_or(0);
    for row in &scored[0].rows {
        out.push_str(&format!("  {:<width$}  {}\n", row.metric, row.signature));
    }
    if let Some(dir) = &a.out {
        out.push_str(&format!(
            "\nwrote {}, {} episodes under {}, the generated instructions under {} and the figures {}\n",
            dir.join("demo-scores.json").display(),
            simulated.len(),
            dir.join("episodes").display(),
            dir.join("generated").display(),
            figures
                .iter()
                .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    Ok(out)
}
