//! `nrvlm-sim import`: real step annotations into the instruction schema
//! (`nrvlm_core::records`, one record per step), checked against the dataset they describe.
//!
//! Inputs:
//! - CSV / TSV (a header row) or JSONL (one object a line), with `episode` (an nrvlm episode
//!   id, `<task>/variation<k>/<split>/episode<nnnn>`), `text`, optional `annotator`, and where
//!   the text belongs: `step` (0-based), or a span `start_frame` + `end_frame` (frames,
//!   end exclusive), or `start_time` + `end_time` (seconds from the episode's start);
//! - a LeRobot v3 dataset folder: its frames' `subtask_index` runs, named by
//!   `meta/subtasks.parquet`, on the episodes its `nrvlm/episode` column names (an
//!   `nrvlm-sim export --format lerobot` whose subtasks were relabelled).
//!
//! A span goes to every step it overlaps most among the episode's spans (a step's frames
//! run from its `start_frame` to the next step's); a step no span overlaps is an error, as
//! is an unknown episode, a step out of range, or a malformed row (each named by file, line
//! and field).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nrvlm_core::records::InstructionRecord;
use serde_json::Value;

use super::parquet::{long, read_rows, string};
use super::{ExportError, Result};
use crate::dataset::reader::RecordedEpisode;

/// Where one annotation belongs.
#[derive(Clone, Debug, PartialEq)]
pub enum Place {
    Step(u32),
    /// Frames `[start, end)`.
    Frames(usize, usize),
    /// Seconds `[start, end)`.
    Seconds(f64, f64),
}

/// One annotation as read.
#[derive(Clone, Debug)]
pub struct Annotation {
    /// `file:line` for errors.
    pub at: String,
    pub episode: String,
    pub place: Place,
    pub text: String,
    pub annotator: Option<String>,
}

fn invalid(at: &str, message: impl std::fmt::Display) -> ExportError {
    ExportError::Invalid(format!("{at}: {message}"))
}

/// Builds an annotation from named fields (`get` returns a field's text).
fn from_fields(at: String, get: &dyn Fn(&str) -> Option<String>) -> Result<Annotation> {
    let need = |k: &str| -> Result<String> {
        get(k)
            .filter(|v| !v.trim().is_empty())
            .ok_or_else(|| invalid(&at, format!("missing field '{k}'")))
    };
    let number = |k: &str| -> Result<Option<f64>> {
        match get(k).filter(|v| !v.trim().is_empty()) {
            None => Ok(None),
            Some(v) => v
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite() && *x >= 0.0)
                .map(Some)
                .ok_or_else(|| invalid(&at, format!("field '{k}': '{v}' is not a non-negative number"))),
        }
    };
    let whole = |k: &str, x: f64| -> Result<usize> {
        if x.fract() != 0.0 {
            return Err(invalid(&at, format!("field '{k}': {x} is not a whole number")));
        }
        Ok(x as usize)
    };
    let place = match (
        number("step")?,
        number("start_frame")?,
        number("end_frame")?,
        number("start_time")?,
        number("end_time")?,
    ) {
        (Some(s), None, None, None, None) => Place::Step(whole("step", s)? as u32),
        (None, Some(a), Some(b), None, None) => {
            let (a, b) = (whole("start_frame", a)?, whole("end_frame", b)?);
            if b <= a {
                return Err(invalid(
                    &at,
                    format!("end_frame {b} is not after start_frame {a}"),
                ));
            }
            Place::Frames(a, b)
        }
        (None, None, None, Some(a), Some(b)) => {
            if b <= a {
                return Err(invalid(&at, format!("end_time {b} is not after start_time {a}")));
            }
            Place::Seconds(a, b)
        }
        _ => {
            return Err(invalid(
                &at,
                "give exactly one of: step; start_frame and end_frame; start_time and end_time",
            ))
        }
    };
    Ok(Annotation {
        episode: need("episode")?,
        text: need("text")?.trim().to_string(),
        annotator: get("annotator").filter(|a| !a.trim().is_empty()),
        place,
        at,
    })
}

/// Reads CSV (or TSV, by the `.tsv` extension) with a header row.
pub fn read_table(path: &Path) -> Result<Vec<Annotation>> {
    let tsv = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("tsv"));
    let mut reader = csv::ReaderBuilder::new()
        .delimiter(if tsv { b'\t' } else { b',' })
        .from_path(path)
        .map_err(|e| invalid(&path.display().to_string(), e))?;
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| invalid(&format!("{}:1", path.display()), e))?
        .iter()
        .map(|h| h.trim().to_string())
        .collect();
    let mut out = Vec::new();
    for row in reader.records() {
        let row = row.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            invalid(&format!("{}:{line}", path.display()), e)
        })?;
        let line = row.position().map_or(0, |p| p.line());
        let get = |k: &str| {
            header
                .iter()
                .position(|h| h == k)
                .and_then(|i| row.get(i))
                .map(str::to_string)
        };
        out.push(from_fields(format!("{}:{line}", path.display()), &get)?);
    }
    Ok(out)
}

/// Reads JSONL objects.
pub fn read_jsonl(path: &Path) -> Result<Vec<Annotation>> {
    let text = std::fs::read_to_string(path).map_err(nrvlm_core::error::io(path))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let at = format!("{}:{}", path.display(), i + 1);
        let v: Value = serde_json::from_str(line).map_err(|e| invalid(&at, e))?;
        let obj = v.as_object().ok_or_else(|| invalid(&at, "not a JSON object"))?;
        let get = |k: &str| match obj.get(k) {
            Some(Value::String(s)) => Some(s.clone()),
            Some(Value::Number(n)) => Some(n.to_string()),
            _ => None,
        };
        out.push(from_fields(at, &get)?);
    }
    Ok(out)
}

/// Reads a LeRobot dataset's subtask runs as frame spans.
pub fn read_lerobot(root: &Path) -> Result<Vec<Annotation>> {
    let at = |p: &Path| p.display().to_string();
    let subtasks_path = root.join("meta/subtasks.parquet");
    let subtasks: BTreeMap<i64, String> = read_rows(&subtasks_path)?
        .iter()
        .filter_map(|r| Some((long(r, "subtask_index")?, string(r, "__index_level_0__")?)))
        .collect();
    let mut ids: BTreeMap<i64, String> = BTreeMap::new();
    let episodes_dir = root.join("meta/episodes");
    for path in parquet_files(&episodes_dir)? {
        for r in read_rows(&path)? {
            let (Some(i), Some(id)) = (long(&r, "episode_index"), string(&r, "nrvlm/episode")) else {
                return Err(invalid(
                    &at(&path),
                    "an episode without episode_index or nrvlm/episode (only nrvlm's own LeRobot exports name their episodes)",
                ));
            };
            ids.insert(i, id);
        }
    }
    let mut out = Vec::new();
    for path in parquet_files(&root.join("data"))? {
        // Runs of equal subtask_index within each episode, in frame order.
        let mut frames: BTreeMap<i64, Vec<(i64, i64)>> = BTreeMap::new();
        for r in read_rows(&path)? {
            let get =
                |k: &str| long(&r, k).ok_or_else(|| invalid(&at(&path), format!("a frame without {k}")));
            frames
                .entry(get("episode_index")?)
                .or_default()
                .push((get("frame_index")?, get("subtask_index")?));
        }
        for (ep, mut fr) in frames {
            fr.sort();
            let id = ids
                .get(&ep)
                .ok_or_else(|| invalid(&at(&path), format!("episode_index {ep} is not in meta/episodes")))?;
            let mut start = 0;
            for k in 1..=fr.len() {
                if k == fr.len() || fr[k].1 != fr[start].1 {
                    let text = subtasks
                        .get(&fr[start].1)
                        .ok_or_else(|| invalid(&at(&subtasks_path), format!("no subtask {}", fr[start].1)))?;
                    out.push(Annotation {
                        at: format!("{} episode {ep}", at(&path)),
                        episode: id.clone(),
                        place: Place::Frames(fr[start].0 as usize, fr[k - 1].0 as usize + 1),
                        text: text.clone(),
                        annotator: None,
                    });
                    start = k;
                }
            }
        }
    }
    Ok(out)
}

fn parquet_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let chunks = std::fs::read_dir(dir).map_err(nrvlm_core::error::io(dir))?;
    for chunk in chunks
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.is_dir())
    {
        for f in std::fs::read_dir(&chunk)
            .map_err(nrvlm_core::error::io(&chunk))?
            .filter_map(|e| e.ok())
        {
            let p = f.path();
            if p.extension().is_some_and(|e| e == "parquet") {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Reads annotations from a file or LeRobot folder, by its kind.
pub fn read_annotations(path: &Path) -> Result<Vec<Annotation>> {
    if path.is_dir() {
        return read_lerobot(path);
    }
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("csv") | Some("tsv") => read_table(path),
        Some("jsonl") | Some("json") => read_jsonl(path),
        _ => Err(invalid(
            &path.display().to_string(),
            "unknown kind: give a .csv, .tsv or .jsonl file or a LeRobot dataset folder",
        )),
    }
}

/// Step `k`'s frames `[start, end)`.
fn step_frames(ep: &RecordedEpisode, k: usize) -> (usize, usize) {
    let steps = &ep.meta.steps;
    let end = steps.get(k + 1).map_or(ep.meta.frames, |s| s.start_frame);
    (steps[k].start_frame, end)
}

/// The records of `annotations` on `episodes` (looked up by id), one per (episode, step,
/// annotator), in episode, annotator, step order.
pub fn to_records(
    annotations: &[Annotation],
    episodes: &BTreeMap<String, RecordedEpisode>,
    source: &str,
    default_annotator: &str,
) -> Result<Vec<InstructionRecord>> {
    // (episode, annotator) -> its annotations.
    let mut groups: BTreeMap<(String, String), Vec<&Annotation>> = BTreeMap::new();
    for a in annotations {
        if !episodes.contains_key(&a.episode) {
            let example = episodes
                .keys()
                .next()
                .map_or(String::new(), |k| format!(" (ids look like {k})"));
            return Err(invalid(
                &a.at,
                format!("unknown episode '{}'{example}", a.episode),
            ));
        }
        let who = a
            .annotator
            .clone()
            .unwrap_or_else(|| default_annotator.to_string());
        groups.entry((a.episode.clone(), who)).or_default().push(a);
    }
    let mut out = Vec::new();
    for ((id, who), anns) in groups {
        let ep = &episodes[&id];
        let steps = ep.steps();
        let dt = ep.meta.control_dt;
        let mut texts: Vec<Option<(f64, &str)>> = vec![None; steps];
        for a in anns {
            let span = match a.place {
                Place::Step(s) => {
                    let s = s as usize;
                    if s >= steps {
                        return Err(invalid(
                            &a.at,
                            format!("step {s} out of range: {id} has {steps} steps"),
                        ));
                    }
                    if texts[s].is_some() {
                        return Err(invalid(
                            &a.at,
                            format!("a second annotation of {id} step {s} by {who}"),
                        ));
                    }
                    texts[s] = Some((f64::INFINITY, &a.text));
                    continue;
                }
                Place::Frames(a0, b0) => (a0 as f64, b0 as f64),
                Place::Seconds(a0, b0) => (a0 / dt, b0 / dt),
            };
            if span.0 >= ep.meta.frames as f64 {
                return Err(invalid(
                    &a.at,
                    format!("starts after the episode's {} frames", ep.meta.frames),
                ));
            }
            for (k, slot) in texts.iter_mut().enumerate() {
                let (s0, s1) = step_frames(ep, k);
                let overlap = span.1.min(s1 as f64) - span.0.max(s0 as f64);
                if overlap > 0.0 && slot.is_none_or(|(best, _)| overlap > best) {
                    *slot = Some((overlap, &a.text));
                }
            }
        }
        for (k, t) in texts.into_iter().enumerate() {
            let (_, text) = t.ok_or_else(|| {
                ExportError::Invalid(format!(
                    "{id}: no annotation by {who} covers step {k} (frames {:?})",
                    step_frames(ep, k)
                ))
            })?;
            out.push(InstructionRecord {
                episode: id.clone(),
                step: k as u32,
                text: text.to_string(),
                source: source.to_string(),
                annotator: Some(who.clone()),
            });
        }
    }
    Ok(out)
}

/// Every episode of the dataset by id.
pub fn dataset_episodes(data: &Path) -> Result<BTreeMap<String, RecordedEpisode>> {
    let mut out = BTreeMap::new();
    for split in crate::dataset::SPLITS {
        match crate::dataset::reader::list_split(data, split, &[]) {
            Ok(eps) => out.extend(eps.into_iter().map(|e| (e.id.clone(), e))),
            Err(crate::dataset::reader::ReadError::Invalid(_)) if data.is_dir() => {}
            Err(e) => return Err(e.into()),
        }
    }
    if out.is_empty() {
        return Err(ExportError::Invalid(format!("{}: no episodes", data.display())));
    }
    Ok(out)
}
