//! What each camera sees of the part a step acts on: for every step of every recorded
//! episode, the pixels of the step's (object, part) in each camera's mask, averaged over
//! the step's first frame and its keyframe (frames all four cameras record). A generator captioning from a camera
//! that never sees the manipulated part has nothing to describe; these figures say which
//! view shows it (`nrvlm-sim stats`), and back each task's [`crate::task::Task::view`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use crate::episode::{image_path, read_episode, read_mask_png, EpisodeIoError};

/// Pixels of the target part that count as "visible" (of 128 x 128).
pub const VISIBLE_PIXELS: u32 = 20;

/// One camera's view of one task's target parts.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct CameraVisibility {
    /// Steps with a mask of this camera at their first frame or keyframe.
    pub steps: usize,
    /// Mean target-part pixels per step.
    pub mean_pixels: f64,
    /// Share of steps with at least [`VISIBLE_PIXELS`] target-part pixels.
    pub visible_share: f64,
}

/// Episode folders under a dataset root (`<task>/variation<k>/<split>/episode<nnnn>`).
pub fn episode_dirs(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let list = |d: &Path| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(d)
            .map(|r| {
                r.filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| p.is_dir())
                    .collect()
            })
            .unwrap_or_default();
        v.sort();
        v
    };
    for task in list(root) {
        for variation in list(&task) {
            for split in list(&variation) {
                out.extend(
                    list(&split)
                        .into_iter()
                        .filter(|e| e.join("episode.json").is_file()),
                );
            }
        }
    }
    out
}

/// Per-step target pixels of one episode: (task, camera) -> pixels of each step.
fn episode_pixels(dir: &Path) -> Result<Vec<(String, String, u32)>, EpisodeIoError> {
    let (meta, _) = read_episode(dir)?;
    let mut out = Vec::new();
    for step in &meta.steps {
        let Some(label) = meta
            .parts
            .iter()
            .position(|p| p.object == step.object && p.part == step.part)
            .map(|i| i as u16 + 1)
        else {
            continue;
        };
        for camera in &meta.cameras {
            let Some(frames) = meta.image_frames.get(&camera.name) else {
                continue;
            };
            // The step's first frame (the previous keyframe, or frame 0) and its keyframe,
            // where every camera records: before the hand covers the part, and after.
            let mut pixels = Vec::new();
            for frame in [step.start_frame, step.keyframe] {
                if frames.binary_search(&frame).is_err() {
                    continue;
                }
                let mask = read_mask_png(&image_path(dir, &camera.name, "mask", frame))?;
                pixels.push(mask.data.iter().filter(|&&l| l == label).count() as u32);
            }
            if !pixels.is_empty() {
                let mean = pixels.iter().sum::<u32>() / pixels.len() as u32;
                out.push((meta.task.clone(), camera.name.clone(), mean));
            }
        }
    }
    Ok(out)
}

/// Task -> camera -> visibility, over every episode under `root` that has masks.
pub fn visibility(
    root: &Path,
) -> Result<BTreeMap<String, BTreeMap<String, CameraVisibility>>, EpisodeIoError> {
    let per_episode: Vec<Vec<(String, String, u32)>> = episode_dirs(root)
        .par_iter()
        .map(|d| episode_pixels(d))
        .collect::<Result<_, _>>()?;
    let mut sums: BTreeMap<(String, String), (usize, f64, usize)> = BTreeMap::new();
    for (task, camera, pixels) in per_episode.into_iter().flatten() {
        let e = sums.entry((task, camera)).or_default();
        e.0 += 1;
        e.1 += f64::from(pixels);
        e.2 += usize::from(pixels >= VISIBLE_PIXELS);
    }
    let mut out: BTreeMap<String, BTreeMap<String, CameraVisibility>> = BTreeMap::new();
    for ((task, camera), (n, total, visible)) in sums {
        out.entry(task).or_default().insert(
            camera,
            CameraVisibility {
                steps: n,
                mean_pixels: total / n as f64,
                visible_share: visible as f64 / n as f64,
            },
        );
    }
    Ok(out)
}
