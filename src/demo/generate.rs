//! The demo's generate stage: step instructions for the simulated episodes from the `template`
//! baseline and the bundled `nrvlm` captioner (trained on the full dataset's train split; see the
//! README), scored against three synthetic references per step, train and novel tasks apart.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use nrvlm_core::records::write_records;
use nrvlm_gen::backend;
use nrvlm_gen::caption::{caption, CaptionOptions};
use nrvlm_gen::query::{Decoding, Mode};
use nrvlm_metrics::cli::source_table::{build, SourceTable, TableArgs, TableFormat};

/// The bundled captioner (video mode), written out and loaded like any model folder.
const MODEL_FILES: &[(&str, &[u8])] = &[
    (
        "config.json",
        include_bytes!("../../data/models/nrvlm-video/config.json"),
    ),
    (
        "tokenizer.json",
        include_bytes!("../../data/models/nrvlm-video/tokenizer.json"),
    ),
    (
        "model.safetensors",
        include_bytes!("../../data/models/nrvlm-video/model.safetensors"),
    ),
];

const TEMPLATE: &str =
    "The {frames} frames show step {step_index} of {steps_length} of a robot arm doing the task \
                        \"{high_level_sentence}\". Write one short imperative instruction for this step.";

/// Captions every simulated episode under `episodes` (split folder [`super::DEMO_SPLIT`]) into
/// `out`, and scores the sources. Returns the table and the files written.
pub fn generate_and_score(
    episodes: &Path,
    out: &Path,
    seed: u64,
    confidence_n: usize,
) -> Result<SourceTable> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let model_dir = out.join("nrvlm-video-model");
    std::fs::create_dir_all(&model_dir)?;
    for (name, bytes) in MODEL_FILES {
        std::fs::write(model_dir.join(name), bytes)
            .with_context(|| format!("writing {}", model_dir.join(name).display()))?;
    }
    let template = out.join("question.txt");
    std::fs::write(&template, TEMPLATE)?;

    // Three synthetic references per step, from the same annotators as the dataset's.
    // Each episode keeps its own as a dataset episode does (`references.jsonl`).
    let mut refs = Vec::new();
    for ep in nrvlm_sim::dataset::reader::list_split(episodes, super::DEMO_SPLIT, &[])? {
        let (meta, low_dim) = nrvlm_sim::episode::read_episode(&ep.dir)?;
        let own = nrvlm_sim::references::references(&meta, &low_dim, 3);
        write_records(&ep.dir.join("references.jsonl"), &own)?;
        refs.extend(own);
    }
    let refs_path = out.join("references.jsonl");
    write_records(&refs_path, &refs)?;

    let mut hyps: Vec<PathBuf> = Vec::new();
    let model = model_dir.display().to_string();
    // The camera the bundled captioner was trained on (its config.json).
    let config_path = model_dir.join("config.json");
    let config: nrvlm_gen::captioner::Config = serde_json::from_str(
        &std::fs::read_to_string(&config_path).with_context(|| format!("{}", config_path.display()))?,
    )
    .with_context(|| format!("{}: not a captioner config", config_path.display()))?;
    for (name, spec) in [("template", None), ("nrvlm", Some(model.as_str()))] {
        let mut b = backend::open(name, spec, episodes, &nrvlm_nn::Placement::default())?;
        let mut all = Vec::new();
        let split = super::DEMO_SPLIT;
        let part = out.join(format!("{name}-{split}.jsonl"));
        let _ = std::fs::remove_file(&part);
        caption(
            &CaptionOptions {
                data: episodes.to_path_buf(),
                split: split.to_string(),
                tasks: Vec::new(),
                episodes: Vec::new(),
                mode: Mode::Video,
                template: template.clone(),
                out: part.clone(),
                frames: 8,
                camera: config.camera.clone(),
                decoding: Decoding {
                    max_new_tokens: 40,
                    temperature: 0.0,
                    top_p: None,
                },
                seed,
                shard: None,
            },
            b.as_mut(),
            &|_, _| {},
        )?;
        all.extend(
            nrvlm_core::records::read_records(&part)?
                .into_iter()
                .map(|(_, r)| r),
        );
        let path = out.join(format!("{name}.jsonl"));
        write_records(&path, &all)?;
        hyps.push(path);
    }
    let novel: Vec<String> = nrvlm_sim::tasks::ALL
        .iter()
        .filter(|t| t.group() == nrvlm_sim::task::TaskGroup::Novel)
        .map(|t| t.name().to_string())
        .collect();
    // Embedding similarity when the MiniLM is at hand (as the policy stage needs it).
    let encoder = nrvlm_nn::text::locate(None).ok();
    let mut table = build(&TableArgs {
        refs: vec![refs_path],
        hyps,
        dataset: None,
        novel_tasks: novel,
        format: TableFormat::Json,
        confidence_n,
        seed,
        facts: Vec::new(),
        lexicon: None,
        embedding: encoder.is_some(),
        text_encoder: encoder,
    })?;
    // Name files and the bundled model the same way whatever folder the run used.
    for row in &mut table.rows {
        row.source = row.source.replace(&model, "data/models/nrvlm-video");
        if let Some(name) = Path::new(&row.file).file_name() {
            row.file = format!("generated/{}", name.to_string_lossy());
        }
    }
    Ok(table)
}
