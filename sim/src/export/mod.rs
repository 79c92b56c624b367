//! `nrvlm-sim export`: a dataset in the formats other tools load, and `import`, real
//! annotations into the instruction schema.
//!
//! - [`lerobot`]: LeRobot v3.0 (`meta/info.json`, `meta/tasks.parquet`,
//!   `meta/subtasks.parquet` with the step instructions, `meta/episodes/`, `data/` parquet
//!   with every camera's RGB as `Image` structs, `meta/stats.json`);
//! - [`rlbench`]: RLBench / PerAct's episode folders (`low_dim_obs.pkl` of `Demo` and
//!   `Observation` objects written by [`pickle`], `variation_descriptions.pkl`, RGB,
//!   RGB-coded depth and masks at every frame);
//! - [`import`]: step instructions from CSV / TSV / JSONL (by step or by frame or time
//!   span) or from a LeRobot dataset's subtasks, checked against the dataset.
//!
//! Both exports need images at every frame (`nrvlm-sim dataset --record all`); the
//! LeRobot one can leave the cameras out. An export is written into a temporary folder
//! beside `--out` and renamed into place when whole, so an interrupted export leaves no
//! half-written dataset.

pub mod import;
pub mod lerobot;
pub mod parquet;
pub mod pickle;
pub mod rlbench;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nrvlm_core::records::read_records;
use thiserror::Error;

use crate::dataset::reader::{list_split, ReadError, RecordedEpisode};
use crate::episode::{read_episode, LowDimRecord};

#[derive(Debug, Error)]
pub enum ExportError {
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error(transparent)]
    Core(#[from] nrvlm_core::CoreError),
    #[error("{path}: {message}")]
    Parquet { path: PathBuf, message: String },
    #[error("{0}")]
    Invalid(String),
}

impl From<crate::episode::EpisodeIoError> for ExportError {
    fn from(e: crate::episode::EpisodeIoError) -> Self {
        ExportError::Read(e.into())
    }
}

pub type Result<T, E = ExportError> = std::result::Result<T, E>;

/// The export formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExportFormat {
    Lerobot,
    Rlbench,
}

/// What to export.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    pub data: PathBuf,
    pub out: PathBuf,
    pub format: ExportFormat,
    /// Splits in this order (LeRobot: its `splits` ranges).
    pub splits: Vec<String>,
    /// Tasks (empty: all).
    pub tasks: Vec<String>,
    /// The step instructions: an instruction file (empty: each episode's references).
    pub instructions: Option<PathBuf>,
    /// The annotator whose reference (or record) each step takes (none: the first record
    /// of the step in file order).
    pub annotator: Option<String>,
    /// LeRobot: write the cameras' images (RLBench always does).
    pub images: bool,
}

/// One episode ready to export: its metadata, low-dim frames and one instruction a step.
pub struct ExportEpisode {
    pub episode: RecordedEpisode,
    pub low_dim: Vec<LowDimRecord>,
    pub step_texts: Vec<String>,
}

impl ExportEpisode {
    /// The step a frame belongs to: the last whose first frame is at or before it.
    pub fn step_of_frame(&self, frame: usize) -> usize {
        let steps = &self.episode.meta.steps;
        steps.iter().rposition(|s| s.start_frame <= frame).unwrap_or(0)
    }
}

/// What an export wrote.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ExportSummary {
    pub format: String,
    pub out: String,
    pub episodes: usize,
    pub frames: usize,
    pub steps: usize,
    pub cameras: Vec<String>,
    pub splits: BTreeMap<String, usize>,
}

/// The instruction of every step of every episode, from `file` or the references.
fn step_texts(
    episodes: &[RecordedEpisode],
    file: Option<&Path>,
    annotator: Option<&str>,
) -> Result<Vec<Vec<String>>> {
    let from_file = match file {
        Some(f) => Some(read_records(f)?),
        None => None,
    };
    let mut by_key: BTreeMap<(String, u32), String> = BTreeMap::new();
    let mut take = |records: Vec<(usize, nrvlm_core::records::InstructionRecord)>| {
        for (_, r) in records {
            if annotator.is_some_and(|a| r.annotator.as_deref() != Some(a)) {
                continue;
            }
            by_key.entry((r.episode.clone(), r.step)).or_insert(r.text);
        }
    };
    match from_file {
        Some(records) => take(records),
        None => {
            for ep in episodes {
                take(read_records(&ep.dir.join(crate::dataset::EPISODE_REFERENCES))?);
            }
        }
    }
    let source = match file {
        Some(f) => f.display().to_string(),
        None => "the episodes' references".to_string(),
    };
    episodes
        .iter()
        .map(|ep| {
            (0..ep.steps() as u32)
                .map(|step| {
                    by_key.remove(&(ep.id.clone(), step)).ok_or_else(|| {
                        ExportError::Invalid(format!(
                            "{source}: no instruction for {} step {step}{}",
                            ep.id,
                            annotator.map_or(String::new(), |a| format!(" by annotator {a}"))
                        ))
                    })
                })
                .collect()
        })
        .collect()
}

/// Checks that every camera has an image at every frame of every episode.
fn check_every_frame_imaged(episodes: &[ExportEpisode]) -> Result<Vec<String>> {
    let first = &episodes[0].episode.meta;
    let cameras: Vec<String> = first.cameras.iter().map(|c| c.name.clone()).collect();
    for ep in episodes {
        let m = &ep.episode.meta;
        for cam in &cameras {
            let have = m.image_frames.get(cam).map_or(0, Vec::len);
            if have != m.frames {
                return Err(ExportError::Invalid(format!(
                    "{}: camera {cam} has images at {have} of {} frames; this export needs every frame \
                     (build the dataset with `nrvlm-sim dataset --record all`{})",
                    ep.episode.id, m.frames, ", or pass --no-images for LeRobot",
                )));
            }
        }
    }
    Ok(cameras)
}

/// Loads what the options ask for and checks it before anything is written.
pub fn load(opts: &ExportOptions) -> Result<Vec<ExportEpisode>> {
    if opts.splits.is_empty() {
        return Err(ExportError::Invalid("no split to export".into()));
    }
    let mut recorded = Vec::new();
    for split in &opts.splits {
        recorded.extend(list_split(&opts.data, split, &opts.tasks)?);
    }
    let texts = step_texts(&recorded, opts.instructions.as_deref(), opts.annotator.as_deref())?;
    let mut out = Vec::with_capacity(recorded.len());
    for (episode, step_texts) in recorded.into_iter().zip(texts) {
        let (_, low_dim) = read_episode(&episode.dir)?;
        if low_dim.len() != episode.meta.frames {
            return Err(ExportError::Invalid(format!(
                "{}: low_dim.jsonl has {} frames, episode.json says {}",
                episode.id,
                low_dim.len(),
                episode.meta.frames
            )));
        }
        out.push(ExportEpisode {
            episode,
            low_dim,
            step_texts,
        });
    }
    Ok(out)
}

/// A temporary folder beside `out`, renamed to it by [`Staging::finish`]; dropped unfinished,
/// it is removed.
struct Staging {
    tmp: PathBuf,
    out: PathBuf,
    done: bool,
}

impl Staging {
    fn new(out: &Path) -> Result<Staging> {
        if out.exists() {
            return Err(ExportError::Invalid(format!(
                "{}: already exists; pass another --out or remove it",
                out.display()
            )));
        }
        let parent = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&parent).map_err(nrvlm_core::error::io(&parent))?;
        let name = out.file_name().unwrap_or_default().to_string_lossy();
        let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(nrvlm_core::error::io(&tmp))?;
        }
        std::fs::create_dir_all(&tmp).map_err(nrvlm_core::error::io(&tmp))?;
        Ok(Staging {
            tmp,
            out: out.to_path_buf(),
            done: false,
        })
    }

    fn finish(mut self) -> Result<()> {
        std::fs::rename(&self.tmp, &self.out).map_err(nrvlm_core::error::io(&self.out))?;
        self.done = true;
        Ok(())
    }
}

impl Drop for Staging {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_dir_all(&self.tmp);
        }
    }
}

/// Creates `path`'s parent folders.
pub(crate) fn create_parent(path: &Path) -> Result<()> {
    if let Some(p) = path.parent() {
        std::fs::create_dir_all(p).map_err(nrvlm_core::error::io(p))?;
    }
    Ok(())
}

/// Writes `path` atomically, creating its folders.
pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    create_parent(path)?;
    Ok(nrvlm_core::fs::write_atomic(path, bytes)?)
}

/// Reads a file's bytes.
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    Ok(std::fs::read(path).map_err(nrvlm_core::error::io(path))?)
}

/// Exports the dataset; `progress(done, total)` is called once the episodes are loaded
/// (`done` 0) and after each episode written.
pub fn export(opts: &ExportOptions, progress: &(dyn Fn(u64, u64) + Sync)) -> Result<ExportSummary> {
    let episodes = load(opts)?;
    let total = episodes.len() as u64;
    progress(0, total);
    let done = std::sync::atomic::AtomicU64::new(0);
    let tick = || progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1, total);
    let tick = &tick;
    let cameras = if opts.images || opts.format == ExportFormat::Rlbench {
        check_every_frame_imaged(&episodes)?
    } else {
        Vec::new()
    };
    let staging = Staging::new(&opts.out)?;
    tracing::info!(episodes = episodes.len(), cameras = ?cameras, out = %opts.out.display(), "exporting");
    match opts.format {
        ExportFormat::Lerobot => lerobot::write(&episodes, &cameras, &staging.tmp, tick)?,
        ExportFormat::Rlbench => rlbench::write(&episodes, &cameras, &staging.tmp, tick)?,
    }
    staging.finish()?;
    let mut splits = BTreeMap::new();
    for ep in &episodes {
        *splits.entry(ep.episode.meta.split.clone()).or_insert(0) += 1;
    }
    Ok(ExportSummary {
        format: match opts.format {
            ExportFormat::Lerobot => "lerobot-v3.0",
            ExportFormat::Rlbench => "rlbench",
        }
        .to_string(),
        out: opts.out.display().to_string(),
        episodes: episodes.len(),
        frames: episodes.iter().map(|e| e.low_dim.len()).sum(),
        steps: episodes.iter().map(|e| e.step_texts.len()).sum(),
        cameras,
        splits,
    })
}
