//! Each source as the instruction file the policy is fed: one record per (episode,
//! step) of the chosen episodes, in episode then step order. Where a source holds
//! several texts for a step (every annotator's reference), the one the policy reads is
//! kept (`nrvlm_policy::data::pick_index`, as `eval` picks), with its annotator, so
//! quality is scored on exactly the texts that were rolled out.
//!
//! Sources made from the dataset (files, references, controls, degradations) are built
//! in memory before anything is written, so their errors are bad input; the generators
//! run afterwards into the work folder (their own per-episode resume).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use nrvlm_core::records::{read_records, InstructionRecord};
use nrvlm_gen::caption::{caption, CaptionOptions};
use nrvlm_gen::query::{Decoding, Mode};
use nrvlm_policy::controls::control_records;
use nrvlm_policy::data::{pick_index, InstructionSource};
use nrvlm_sim::dataset::reader::RecordedEpisode;

use super::spec::{Source, SourceSpec};

/// The per-step question for the generators (video mode), as `prompts/video-step.txt`.
pub const VIDEO_TEMPLATE: &str = include_str!("../../prompts/video-step.txt");

/// What the sources are made from: the chosen episodes and their references.
pub struct Inputs<'a> {
    pub data: &'a Path,
    pub split: &'a str,
    pub episodes: &'a [RecordedEpisode],
    /// Every reference record of the chosen episodes, in file order.
    pub references: Vec<InstructionRecord>,
    pub seed: u64,
}

impl<'a> Inputs<'a> {
    pub fn new(data: &'a Path, split: &'a str, episodes: &'a [RecordedEpisode], seed: u64) -> Result<Self> {
        let mut references = Vec::new();
        for ep in episodes {
            let path = ep.dir.join("references.jsonl");
            references.extend(read_records(&path)?.into_iter().map(|(_, r)| r));
        }
        Ok(Inputs {
            data,
            split,
            episodes,
            references,
            seed,
        })
    }

    /// The references as the policy's reader groups them.
    fn reference_source(&self) -> InstructionSource {
        InstructionSource::from_records(&self.references)
    }
}

/// How a step's several texts are ordered before the pick.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Order {
    /// By annotator, then text: how `eval` reads any instruction file.
    Sorted,
    /// As written: controls and degradations write each step's texts in the order of
    /// the references they come from, so the pick feeds the changed form of the very
    /// reference the references source feeds (a degradation at level 0 is that source).
    AsWritten,
}

/// One record per step of every chosen episode: where `records` hold several for a
/// step, the one at the policy's pick.
pub fn fed_records(
    what: &str,
    records: Vec<InstructionRecord>,
    inputs: &Inputs,
    order: Order,
) -> Result<Vec<InstructionRecord>> {
    let mut by_step: HashMap<(String, u32), Vec<InstructionRecord>> = HashMap::new();
    for r in records {
        by_step.entry((r.episode.clone(), r.step)).or_default().push(r);
    }
    let mut out = Vec::new();
    for ep in inputs.episodes {
        for k in 0..ep.steps() {
            let Some(mut v) = by_step.remove(&(ep.id.clone(), k as u32)) else {
                bail!("{what}: no instruction for {} step {k}", ep.id);
            };
            if order == Order::Sorted {
                v.sort_by(|a, b| {
                    (a.annotator.as_deref().unwrap_or(""), &a.text)
                        .cmp(&(b.annotator.as_deref().unwrap_or(""), &b.text))
                });
            }
            let i = pick_index(inputs.seed, &ep.id, v.len());
            out.push(v.swap_remove(i));
        }
    }
    Ok(out)
}

/// The fed records of a source made from files or the dataset; None for a generator.
pub fn prepare(source: &Source, inputs: &Inputs) -> Result<Option<Vec<InstructionRecord>>> {
    let what = format!("source {} ({})", source.name, source.spec);
    let records = match &source.spec {
        SourceSpec::File(path) => {
            let records = read_records(path)?.into_iter().map(|(_, r)| r).collect();
            fed_records(&path.display().to_string(), records, inputs, Order::Sorted)
                .with_context(|| what.clone())?
        }
        SourceSpec::References(None) => fed_records(&what, inputs.references.clone(), inputs, Order::Sorted)?,
        SourceSpec::References(Some(annotator)) => {
            one_annotator(annotator, inputs).with_context(|| what.clone())?
        }
        SourceSpec::Control(control) => {
            let control = *control;
            let refs = inputs.reference_source();
            let records = control_records(control, inputs.episodes, &refs, inputs.seed)
                .with_context(|| what.clone())?;
            fed_records(&what, records, inputs, Order::AsWritten)?
        }
        SourceSpec::Degrade { kind, level } => {
            let grounding = nrvlm_metrics::Grounding::bundled();
            let refs = inputs.reference_source();
            let records = nrvlm_policy::degrade::degraded_records(
                *kind,
                *level,
                grounding.lexicon(),
                inputs.episodes,
                &refs,
                inputs.seed,
            )
            .with_context(|| what.clone())?;
            fed_records(&what, records, inputs, Order::AsWritten)?
        }
        SourceSpec::Template | SourceSpec::Retrieval | SourceSpec::Captioner(_) | SourceSpec::Vlm { .. } => {
            return Ok(None)
        }
    };
    Ok(Some(records))
}

/// One annotator's texts of every step: a synthetic annotator writes every step (as the
/// dataset would have); another must have written every chosen step in the references.
fn one_annotator(annotator: &str, inputs: &Inputs) -> Result<Vec<InstructionRecord>> {
    let known = nrvlm_sim::references::annotators::ANNOTATORS
        .iter()
        .any(|a| a.id == annotator);
    if known {
        let mut out = Vec::new();
        for ep in inputs.episodes {
            let (meta, low_dim) = nrvlm_sim::episode::read_episode(&ep.dir)
                .with_context(|| format!("reading {}", ep.dir.display()))?;
            out.extend(
                nrvlm_sim::references::annotator_references(&meta, &low_dim, annotator)
                    .expect("a known annotator"),
            );
        }
        return Ok(out);
    }
    let mine: Vec<InstructionRecord> = inputs
        .references
        .iter()
        .filter(|r| r.annotator.as_deref() == Some(annotator))
        .cloned()
        .collect();
    if mine.is_empty() {
        let mut ids: Vec<&str> = inputs
            .references
            .iter()
            .filter_map(|r| r.annotator.as_deref())
            .collect();
        ids.sort();
        ids.dedup();
        bail!(
            "no annotator '{annotator}' in the references (they have: {})",
            ids.join(", ")
        );
    }
    fed_records(&format!("annotator {annotator}"), mine, inputs, Order::Sorted)
}

/// Checks a generator's inputs without running it (the backend name, a model folder).
pub fn check_generator(source: &Source) -> Result<()> {
    match &source.spec {
        SourceSpec::Captioner(dir) => {
            let cfg = dir.join("config.json");
            let _: nrvlm_gen::captioner::Config = nrvlm_core::fs::read_json(&cfg).with_context(|| {
                format!(
                    "source {}: {} is not a captioner folder",
                    source.name,
                    dir.display()
                )
            })?;
        }
        SourceSpec::Vlm { model, .. } if !model.starts_with("hub:") && !Path::new(model).is_dir() => {
            bail!("source {}: model folder {model} does not exist", source.name)
        }
        _ => {}
    }
    Ok(())
}

/// Runs a generator over the chosen episodes into `raw` (resumed per episode by
/// `caption`) and returns the fed records.
pub fn generate(
    source: &Source,
    inputs: &Inputs,
    raw: &Path,
    template: &Path,
) -> Result<Vec<InstructionRecord>> {
    let (backend, model, camera): (&str, Option<String>, String) = match &source.spec {
        SourceSpec::Template => ("template", None, "auto".into()),
        SourceSpec::Retrieval => ("retrieval", None, "auto".into()),
        SourceSpec::Captioner(dir) => {
            let cfg: nrvlm_gen::captioner::Config = nrvlm_core::fs::read_json(&dir.join("config.json"))?;
            ("nrvlm", Some(dir.display().to_string()), cfg.camera)
        }
        SourceSpec::Vlm { backend, model } => (backend.as_str(), Some(model.clone()), "auto".into()),
        _ => unreachable!("only generators are generated"),
    };
    let mut b = nrvlm_gen::backend::open(
        backend,
        model.as_deref(),
        inputs.data,
        &nrvlm_nn::Placement::default(),
    )?;
    caption(
        &CaptionOptions {
            data: inputs.data.to_path_buf(),
            split: inputs.split.to_string(),
            tasks: Vec::new(),
            episodes: inputs.episodes.iter().map(|e| e.id.clone()).collect(),
            mode: Mode::Video,
            template: template.to_path_buf(),
            out: raw.to_path_buf(),
            frames: 8,
            camera,
            decoding: Decoding {
                max_new_tokens: 64,
                temperature: 0.0,
                top_p: None,
            },
            seed: inputs.seed,
            shard: None,
        },
        b.as_mut(),
        &|_, _| {},
    )
    .with_context(|| format!("source {} ({})", source.name, source.spec))?;
    let records = read_records(raw)?.into_iter().map(|(_, r)| r).collect();
    fed_records(&format!("source {}", source.name), records, inputs, Order::Sorted)
}

/// Each step's references (sorted by annotator, then text) with the one left out when
/// a source's text is scored: the annotator the fed text came from where it is among
/// them (a reference is not scored against itself), else the one the references
/// source feeds; so every source is scored against the same number of references.
pub struct ScoringReferences {
    steps: BTreeMap<(String, u32), Vec<InstructionRecord>>,
    seed: u64,
}

impl ScoringReferences {
    pub fn new(inputs: &Inputs) -> Self {
        let mut steps: BTreeMap<(String, u32), Vec<InstructionRecord>> = BTreeMap::new();
        for r in &inputs.references {
            steps
                .entry((r.episode.clone(), r.step))
                .or_default()
                .push(r.clone());
        }
        for v in steps.values_mut() {
            v.sort_by(|a, b| {
                (a.annotator.as_deref().unwrap_or(""), &a.text)
                    .cmp(&(b.annotator.as_deref().unwrap_or(""), &b.text))
            });
        }
        ScoringReferences {
            steps,
            seed: inputs.seed,
        }
    }

    /// The references `fed` (a record of step (episode, step)) is scored against.
    pub fn for_record(&self, fed: &InstructionRecord) -> Vec<String> {
        let Some(all) = self.steps.get(&(fed.episode.clone(), fed.step)) else {
            return Vec::new();
        };
        if all.len() < 2 {
            return all.iter().map(|r| r.text.clone()).collect();
        }
        let own = fed
            .annotator
            .as_deref()
            .and_then(|a| all.iter().position(|r| r.annotator.as_deref() == Some(a)));
        let left_out = own.unwrap_or_else(|| pick_index(self.seed, &fed.episode, all.len()));
        all.iter()
            .enumerate()
            .filter(|(i, _)| *i != left_out)
            .map(|(_, r)| r.text.clone())
            .collect()
    }
}

/// `work/instructions/<name>.jsonl`.
pub fn instructions_path(work: &Path, name: &str) -> PathBuf {
    work.join("instructions").join(format!("{name}.jsonl"))
}
