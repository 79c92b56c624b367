//! `nrvlm-gen caption`: episodes in, instruction records out.
//!
//! Image mode asks once per episode (the first front frame, a numbered answer split by
//! [`answer::parse_numbered`]); video mode asks once per step with that step's frames and the
//! instructions generated so far. The output is rewritten atomically after every episode, so a
//! killed run leaves a valid file, and a rerun skips the episodes it already holds.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nrvlm_core::InstructionRecord;
use serde::Serialize;

use crate::answer::parse_numbered;
use crate::backend::Backend;
use crate::captioner::data::load_frames;
use crate::error::{GenError, Result};
use crate::query::{Decoding, Mode, Query};
use crate::template::{PromptValues, Template};
use nrvlm_core::fs::write_atomic;
use nrvlm_core::rng::derive_seed;
use nrvlm_sim::dataset::reader::{self as episodes, RecordedEpisode};

#[derive(Clone, Debug)]
pub struct CaptionOptions {
    pub data: PathBuf,
    pub split: String,
    pub tasks: Vec<String>,
    /// Episode ids to caption (empty: every episode of the split and tasks).
    pub episodes: Vec<String>,
    pub mode: Mode,
    pub template: PathBuf,
    pub out: PathBuf,
    pub frames: usize,
    pub camera: String,
    pub decoding: Decoding,
    pub seed: u64,
    /// Caption only episodes i, i + n, ... of the chosen ones (`--shard i/n`);
    /// [`merge`] joins the shards' outputs into the unsharded run's.
    pub shard: Option<(usize, usize)>,
}

#[derive(Clone, Debug, Serialize)]
pub struct TemplateMeta {
    pub path: String,
    pub text: String,
    pub placeholders: Vec<String>,
}

/// `<out>.meta.json`.
#[derive(Clone, Debug, Serialize)]
pub struct CaptionMeta {
    pub format: &'static str,
    pub backend: String,
    pub source: String,
    pub conversation: Option<&'static str>,
    pub template: TemplateMeta,
    pub mode: Mode,
    pub camera: String,
    pub frames: usize,
    pub decoding: Decoding,
    pub seed: u64,
    pub data: String,
    pub split: String,
    pub tasks: Vec<String>,
    /// `i/n` for a shard's output (its episodes are i, i + n, ... of the chosen ones).
    pub shard: Option<String>,
    /// Episodes chosen before sharding.
    pub episodes_chosen: usize,
    pub episodes: usize,
    pub steps: usize,
    /// Episodes found complete in an earlier output and kept.
    pub resumed_episodes: usize,
    /// Image mode: steps the answer had no item for (written as empty text).
    pub missing_steps: usize,
    /// Image mode: numbered items beyond the episode's steps (dropped).
    pub extra_items: usize,
    pub empty_instructions: usize,
    pub queries: usize,
    pub seconds: f64,
    pub instructions_per_s: f64,
    pub mean_query_ms: f64,
    /// False while the run is under way (the meta file is written before the first
    /// query, so a killed run's output says how it was made).
    pub finished: bool,
    /// What wrote this file: tool, version, commit, command line.
    pub provenance: nrvlm_core::Provenance,
}

/// The meta fields that decide the records' bytes, with the option that sets each: a
/// resumed run must match them all.
const RESUME_FIELDS: [(&str, &str); 13] = [
    ("/backend", "--backend"),
    ("/source", "--model"),
    ("/template/text", "--template"),
    ("/mode", "--mode"),
    ("/camera", "--camera"),
    ("/frames", "--frames"),
    ("/decoding/max_new_tokens", "--max-new-tokens"),
    ("/decoding/temperature", "--temperature"),
    ("/decoding/top_p", "--top-p"),
    ("/seed", "--seed"),
    ("/split", "--split"),
    ("/tasks", "--tasks"),
    ("/shard", "--shard"),
];

/// Refuses to resume `out` unless its meta file says it was made with the options of
/// `meta` (this run's).
fn check_resumable(out: &Path, meta: &CaptionMeta) -> Result<()> {
    let path = meta_path(out);
    let text = std::fs::read_to_string(&path).map_err(|_| {
        GenError::Invalid(format!(
            "{} holds records but {} is missing, so how they were made is unknown; delete it or write to \
             another --out",
            out.display(),
            path.display()
        ))
    })?;
    let there: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| GenError::Invalid(format!("{}:{}: {e}", path.display(), e.line())))?;
    let here = serde_json::to_value(meta).expect("the meta serialises");
    for (pointer, flag) in RESUME_FIELDS {
        let (a, b) = (there.pointer(pointer), here.pointer(pointer));
        if a != b {
            let show = |v: Option<&serde_json::Value>| v.map_or("nothing".to_string(), |v| v.to_string());
            return Err(GenError::Invalid(format!(
                "{} was made with {flag} {}, this run has {}: resuming would mix the two runs' records \
                 (use the same options, or another --out)",
                out.display(),
                show(a),
                show(b)
            )));
        }
    }
    Ok(())
}

fn write_meta(out: &Path, meta: &CaptionMeta) -> Result<()> {
    write_atomic(
        &meta_path(out),
        serde_json::to_string_pretty(meta).expect("meta").as_bytes(),
    )?;
    Ok(())
}

/// `gen.jsonl` -> `gen.meta.json`.
pub fn meta_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    out.with_file_name(format!("{stem}.meta.json"))
}

/// Records of an earlier run, grouped by episode; a different source is an error.
fn previous(out: &Path, source: &str) -> Result<HashMap<String, Vec<InstructionRecord>>> {
    let mut map: HashMap<String, Vec<InstructionRecord>> = HashMap::new();
    if !out.exists() {
        return Ok(map);
    }
    for (line, r) in nrvlm_core::records::read_records(out)? {
        if r.source != source {
            return Err(GenError::Invalid(format!(
                "{}:{line}: made by '{}', not '{source}'; write to another --out",
                out.display(),
                r.source
            )));
        }
        map.entry(r.episode.clone()).or_default().push(r);
    }
    Ok(map)
}

/// Captions the chosen episodes into `opts.out` (resuming what is there). A run that
/// fails before writing any record leaves no meta file behind either.
pub fn caption(
    opts: &CaptionOptions,
    backend: &mut dyn Backend,
    progress: &dyn Fn(u64, u64),
) -> Result<CaptionMeta> {
    let existed = opts.out.exists();
    let result = caption_into(opts, backend, progress);
    if result.is_err() && !existed && !opts.out.exists() {
        let _ = std::fs::remove_file(meta_path(&opts.out));
    }
    result
}

fn caption_into(
    opts: &CaptionOptions,
    backend: &mut dyn Backend,
    progress: &dyn Fn(u64, u64),
) -> Result<CaptionMeta> {
    let started = Instant::now();
    let template = Template::load(&opts.template)?;
    if opts.mode == Mode::Video && !template.is_per_step() {
        return Err(GenError::Template {
            path: opts.template.clone(),
            message: "video mode asks about one step, but the template has no {step_index}; use a per-step \
                      template (e.g. prompts/video-step.txt)"
                .into(),
        });
    }
    if opts.frames == 0 || opts.frames > crate::query::MAX_FRAMES {
        return Err(GenError::Invalid(format!(
            "--frames must be in 1..={}",
            crate::query::MAX_FRAMES
        )));
    }
    if let (Mode::Video, Some(n)) = (opts.mode, backend.trained_frames()) {
        if n != opts.frames {
            return Err(GenError::Invalid(format!(
                "the {} model was trained on {n} frames per step; caption with --frames {n} (or leave \
                 --frames out), not {}",
                backend.name(),
                opts.frames
            )));
        }
    }
    let mut eps = episodes::list_split(&opts.data, &opts.split, &opts.tasks)?;
    if !opts.episodes.is_empty() {
        let wanted: std::collections::HashSet<&str> = opts.episodes.iter().map(String::as_str).collect();
        eps.retain(|e| wanted.contains(e.id.as_str()));
        if eps.len() < wanted.len() {
            return Err(GenError::Invalid(format!(
                "{}: {} of the {} episodes asked for are not in the {} split",
                opts.data.display(),
                wanted.len() - eps.len(),
                wanted.len(),
                opts.split
            )));
        }
    }
    let chosen = eps.len();
    if let Some((i, n)) = opts.shard {
        eps = eps.into_iter().skip(i).step_by(n).collect();
    }
    let source = backend.source();
    let total_steps: usize = eps.iter().map(RecordedEpisode::steps).sum();
    let mut meta = CaptionMeta {
        provenance: nrvlm_core::Provenance::current(env!("CARGO_PKG_NAME"), env!("CARGO_PKG_VERSION")),
        format: "nrvlm-gen-meta/1",
        backend: backend.name().to_string(),
        source: source.clone(),
        conversation: backend.family().map(|f| f.name()),
        template: TemplateMeta {
            path: template.path.display().to_string(),
            text: template.text.clone(),
            placeholders: template.placeholders.clone(),
        },
        mode: opts.mode,
        camera: opts.camera.clone(),
        frames: if opts.mode == Mode::Video { opts.frames } else { 1 },
        decoding: opts.decoding.clone(),
        seed: opts.seed,
        data: opts.data.display().to_string(),
        split: opts.split.clone(),
        tasks: opts.tasks.clone(),
        shard: opts.shard.map(|(i, n)| format!("{i}/{n}")),
        episodes_chosen: chosen,
        episodes: eps.len(),
        steps: total_steps,
        resumed_episodes: 0,
        missing_steps: 0,
        extra_items: 0,
        empty_instructions: 0,
        queries: 0,
        seconds: 0.0,
        instructions_per_s: 0.0,
        mean_query_ms: 0.0,
        finished: false,
    };
    let mut earlier = previous(&opts.out, &source)?;
    if !earlier.is_empty() {
        check_resumable(&opts.out, &meta)?;
    }
    write_meta(&opts.out, &meta)?;
    let mut records: Vec<InstructionRecord> = Vec::new();
    let (mut resumed, mut missing, mut extra, mut queries) = (0, 0, 0, 0);
    let mut query_seconds = 0.0;
    let mut generated = 0usize;
    progress(0, eps.len() as u64);
    for (i, ep) in eps.iter().enumerate() {
        if let Some(done) = earlier.remove(&ep.id) {
            if done.len() == ep.steps() {
                records.extend(done);
                resumed += 1;
                progress(i as u64 + 1, eps.len() as u64);
                continue;
            }
        }
        let mut values = PromptValues {
            high_level_sentence: ep.meta.description.clone(),
            steps_length: ep.steps(),
            step_index: None,
            previous_instructions: None,
            task: ep.meta.task.clone(),
            frames: 1,
        };
        // One query: load its frames, time the backend's answer.
        let mut ask = |step: Option<usize>, question: &str, seed: u64| -> Result<String> {
            let frames = load_frames(
                ep,
                &opts.camera,
                opts.mode,
                step.unwrap_or(0),
                opts.frames,
                backend.wants_depth(),
            )?;
            let times: Vec<f64> = frames
                .numbers
                .iter()
                .map(|&f| f as f64 * ep.meta.control_dt)
                .collect();
            let t = Instant::now();
            let answer = backend.generate(
                &Query {
                    episode: ep,
                    mode: opts.mode,
                    step,
                    question,
                    frames: &frames.rgb,
                    camera: &opts.camera,
                    times: &times,
                    depth: frames.depth.as_deref(),
                    seed,
                },
                &opts.decoding,
            )?;
            query_seconds += t.elapsed().as_secs_f64();
            queries += 1;
            Ok(answer)
        };
        let texts: Vec<String> = match opts.mode {
            Mode::Image => {
                let answer = ask(None, &template.fill(&values)?, derive_seed(opts.seed, &ep.id))?;
                let parsed = parse_numbered(&answer, ep.steps());
                missing += parsed.missing;
                extra += parsed.extra;
                parsed.steps
            }
            Mode::Video => {
                let mut so_far: Vec<String> = Vec::new();
                for step in 0..ep.steps() {
                    values.step_index = Some(step);
                    values.previous_instructions = Some(so_far.clone());
                    values.frames = opts.frames;
                    let seed = derive_seed(opts.seed, &format!("{}/{step}", ep.id));
                    let answer = ask(Some(step), &template.fill(&values)?, seed)?;
                    so_far.push(answer.split_whitespace().collect::<Vec<_>>().join(" "));
                }
                so_far
            }
        };
        generated += texts.len();
        for (step, text) in texts.into_iter().enumerate() {
            records.push(InstructionRecord {
                episode: ep.id.clone(),
                step: step as u32,
                text,
                source: source.clone(),
                annotator: None,
            });
        }
        nrvlm_core::records::write_records(&opts.out, &records)?;
        tracing::debug!(episode = %ep.id, steps = ep.steps(), "captioned");
        progress(i as u64 + 1, eps.len() as u64);
    }
    nrvlm_core::records::write_records(&opts.out, &records)?;
    meta.resumed_episodes = resumed;
    meta.missing_steps = missing;
    meta.extra_items = extra;
    meta.empty_instructions = records.iter().filter(|r| r.text.trim().is_empty()).count();
    meta.queries = queries;
    meta.seconds = started.elapsed().as_secs_f64();
    meta.instructions_per_s = if query_seconds > 0.0 {
        generated as f64 / query_seconds
    } else {
        0.0
    };
    meta.mean_query_ms = if queries > 0 {
        query_seconds * 1e3 / queries as f64
    } else {
        0.0
    };
    meta.finished = true;
    write_meta(&opts.out, &meta)?;
    Ok(meta)
}

/// Joins `shards` (the outputs of `caption --shard i/n` for every i of one n, made with
/// the same options) into `out`: the records in the order the unsharded run writes them
/// (episode j came from shard j mod n), and a meta file that sums the shards' counts.
pub fn merge(shards: &[PathBuf], out: &Path) -> Result<serde_json::Value> {
    use serde_json::Value;
    if shards.is_empty() {
        return Err(GenError::Invalid("merge needs the shards' outputs".into()));
    }
    let mut metas: Vec<(usize, usize, &PathBuf, Value)> = Vec::new();
    for path in shards {
        let mp = meta_path(path);
        let text =
            std::fs::read_to_string(&mp).map_err(|e| GenError::Invalid(format!("{}: {e}", mp.display())))?;
        let v: Value = serde_json::from_str(&text)
            .map_err(|e| GenError::Invalid(format!("{}:{}: {e}", mp.display(), e.line())))?;
        if v["finished"] != Value::Bool(true) {
            return Err(GenError::Invalid(format!(
                "{}: the shard has not finished (rerun it to complete it)",
                mp.display()
            )));
        }
        let shard = v["shard"]
            .as_str()
            .and_then(|s| nrvlm_core::cli::parse_shard(s).ok())
            .ok_or_else(|| {
                GenError::Invalid(format!(
                    "{}: not a shard's output (made without --shard)",
                    mp.display()
                ))
            })?;
        metas.push((shard.0, shard.1, path, v));
    }
    metas.sort_by_key(|m| m.0);
    let n = metas[0].1;
    let first = &metas[0].3;
    for (i, (k, nk, path, v)) in metas.iter().enumerate() {
        if *nk != n || *k != i {
            return Err(GenError::Invalid(format!(
                "{}: shard {k}/{nk}, but merge needs shards 0/{n} .. {}/{n} once each",
                path.display(),
                n - 1
            )));
        }
        for (pointer, flag) in RESUME_FIELDS
            .iter()
            .filter(|(p, _)| *p != "/shard")
            .chain(&[("/data", "--data"), ("/episodes_chosen", "the episodes")])
        {
            if v.pointer(pointer) != first.pointer(pointer) {
                return Err(GenError::Invalid(format!(
                    "{}: made with another {flag} than {} ({} vs {})",
                    path.display(),
                    metas[0].2.display(),
                    v.pointer(pointer).unwrap_or(&Value::Null),
                    first.pointer(pointer).unwrap_or(&Value::Null)
                )));
            }
        }
    }
    if metas.len() != n {
        return Err(GenError::Invalid(format!(
            "{} shards given, the run has {n}",
            metas.len()
        )));
    }
    // Each shard's records, grouped by episode in file order.
    let mut per_shard: Vec<Vec<Vec<InstructionRecord>>> = Vec::new();
    for (_, _, path, v) in &metas {
        let mut groups: Vec<Vec<InstructionRecord>> = Vec::new();
        for (_, r) in nrvlm_core::records::read_records(path)? {
            match groups.last_mut() {
                Some(g) if g[0].episode == r.episode => g.push(r),
                _ => groups.push(vec![r]),
            }
        }
        if groups.len() as u64 != v["episodes"].as_u64().unwrap_or(0) {
            return Err(GenError::Invalid(format!(
                "{}: {} episodes of records, its meta file says {}",
                path.display(),
                groups.len(),
                v["episodes"]
            )));
        }
        per_shard.push(groups);
    }
    let chosen = first["episodes_chosen"].as_u64().unwrap_or(0) as usize;
    let mut records = Vec::new();
    let mut iters: Vec<_> = per_shard.into_iter().map(Vec::into_iter).collect();
    for j in 0..chosen {
        let group = iters[j % n].next().ok_or_else(|| {
            GenError::Invalid(format!(
                "{}: fewer episodes than a shard {}/{n} of {chosen} has",
                metas[j % n].2.display(),
                j % n
            ))
        })?;
        records.extend(group);
    }
    let mut meta = first.clone();
    let sum = |k: &str| metas.iter().map(|m| m.3[k].as_f64().unwrap_or(0.0)).sum::<f64>();
    let query_s: f64 = metas
        .iter()
        .map(|m| m.3["mean_query_ms"].as_f64().unwrap_or(0.0) * m.3["queries"].as_f64().unwrap_or(0.0) / 1e3)
        .sum();
    let generated: f64 = metas
        .iter()
        .map(|m| {
            m.3["instructions_per_s"].as_f64().unwrap_or(0.0)
                * m.3["mean_query_ms"].as_f64().unwrap_or(0.0)
                * m.3["queries"].as_f64().unwrap_or(0.0)
                / 1e3
        })
        .sum();
    for k in [
        "episodes",
        "steps",
        "resumed_episodes",
        "missing_steps",
        "extra_items",
        "empty_instructions",
        "queries",
    ] {
        meta[k] = Value::from(sum(k) as u64);
    }
    meta["seconds"] = Value::from(sum("seconds"));
    meta["instructions_per_s"] = Value::from(if query_s > 0.0 { generated / query_s } else { 0.0 });
    meta["mean_query_ms"] = Value::from(if sum("queries") > 0.0 {
        query_s * 1e3 / sum("queries")
    } else {
        0.0
    });
    meta["shard"] = Value::Null;
    meta["merged_from"] = Value::from(
        metas
            .iter()
            .map(|m| m.2.display().to_string())
            .collect::<Vec<_>>(),
    );
    meta["provenance"] = serde_json::to_value(nrvlm_core::Provenance::current(
        env!("CARGO_PKG_NAME"),
        env!("CARGO_PKG_VERSION"),
    ))
    .expect("provenance serialises");
    nrvlm_core::records::write_records(out, &records)?;
    write_atomic(
        &meta_path(out),
        serde_json::to_string_pretty(&meta).expect("meta").as_bytes(),
    )?;
    Ok(meta)
}
