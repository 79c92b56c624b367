//! The dataset reader (beside its writer, [`super::build`]): a split's episodes, the
//! frames a step shows in video mode, and the recorded images. The generators and the
//! policy read datasets through it.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;

use crate::camera::{fuse_point_cloud, Camera, Image, PointCloud, View};
use crate::episode::{image_path, EpisodeMeta};
use crate::scene::TABLETOP_BOUNDS;

/// What can go wrong reading a dataset: every variant names the folder or file.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error(transparent)]
    Core(#[from] nrvlm_core::CoreError),
    #[error("{}: {message}", path.display())]
    Episode { path: PathBuf, message: String },
    #[error("{0}")]
    Invalid(String),
}

type Result<T> = std::result::Result<T, ReadError>;

use nrvlm_core::error::io;

/// One episode on disk.
#[derive(Clone, Debug)]
pub struct RecordedEpisode {
    pub dir: PathBuf,
    /// `<task>/variation<k>/<split>/episode<nnnn>`, the instruction records' key.
    pub id: String,
    pub meta: EpisodeMeta,
}

impl RecordedEpisode {
    /// The episode recorded in `dir`.
    pub fn read(dir: &Path) -> Result<RecordedEpisode> {
        let (meta, _) = crate::episode::read_episode(dir).map_err(|e| ReadError::Episode {
            path: dir.to_path_buf(),
            message: e.to_string(),
        })?;
        Ok(RecordedEpisode {
            dir: dir.to_path_buf(),
            id: crate::episode::episode_path(&meta.task, meta.variation, &meta.split, meta.index),
            meta,
        })
    }

    pub fn steps(&self) -> usize {
        self.meta.steps.len()
    }

    /// Whether the task is one of the eight training tasks.
    pub fn is_train_task(&self) -> bool {
        is_train_task(&self.meta.task)
    }
}

pub fn is_train_task(task: &str) -> bool {
    crate::tasks::by_name(task).is_some_and(|t| t.group() == crate::task::TaskGroup::Train)
}

/// Checks a `--tasks` list against the task registry.
pub fn check_tasks(tasks: &[String]) -> Result<()> {
    for t in tasks {
        if crate::tasks::by_name(t).is_none() {
            let known: Vec<&str> = crate::tasks::ALL.iter().map(|t| t.name()).collect();
            return Err(ReadError::Invalid(format!(
                "unknown task '{t}' (known: {})",
                known.join(", ")
            )));
        }
    }
    Ok(())
}

fn sorted_dirs(dir: &Path, prefix: &str) -> Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io(dir))?
        .filter_map(|e| e.ok())
        .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect();
    out.sort();
    Ok(out)
}

/// The episodes of `split` under a dataset root (`<task>/variation<k>/<split>/episode<nnnn>`),
/// sorted by id; `tasks` restricts them (empty: all).
pub fn list_split(root: &Path, split: &str, tasks: &[String]) -> Result<Vec<RecordedEpisode>> {
    check_tasks(tasks)?;
    if !root.is_dir() {
        return Err(ReadError::Invalid(format!(
            "{}: no such dataset folder",
            root.display()
        )));
    }
    let mut out = Vec::new();
    for task in crate::tasks::ALL {
        let name = task.name();
        if !tasks.is_empty() && !tasks.iter().any(|t| t == name) {
            continue;
        }
        let task_dir = root.join(name);
        if !task_dir.is_dir() {
            continue;
        }
        for var_dir in sorted_dirs(&task_dir, "variation")? {
            let split_dir = var_dir.join(split);
            if !split_dir.is_dir() {
                continue;
            }
            for ep_dir in sorted_dirs(&split_dir, "episode")? {
                let (meta, _) = crate::episode::read_episode(&ep_dir).map_err(|e| ReadError::Episode {
                    path: ep_dir.clone(),
                    message: e.to_string(),
                })?;
                let id = format!(
                    "{name}/{}/{split}/{}",
                    var_dir.file_name().unwrap_or_default().to_string_lossy(),
                    ep_dir.file_name().unwrap_or_default().to_string_lossy()
                );
                out.push(RecordedEpisode {
                    dir: ep_dir,
                    id,
                    meta,
                });
            }
        }
    }
    if out.is_empty() {
        return Err(ReadError::Invalid(format!(
            "{}: no {split} episodes{}",
            root.display(),
            if tasks.is_empty() {
                String::new()
            } else {
                format!(" of {}", tasks.join(","))
            }
        )));
    }
    Ok(out)
}

/// Video-LLaMA's uniform sampling: `arange(0, n, n / k)` truncated to integers (so a step with
/// fewer than `k` frames repeats some).
pub fn uniform_indices(n: usize, k: usize) -> Vec<usize> {
    if n == 0 || k == 0 {
        return Vec::new();
    }
    let stride = n as f64 / k as f64;
    (0..k)
        .map(|i| ((i as f64 * stride) as usize).min(n - 1))
        .collect()
}

/// The camera name `auto` stands for each task's own view ([`crate::task::Task::view`],
/// the fixed camera that sees the manipulated parts best); any other name is itself.
pub const AUTO_CAMERA: &str = "auto";

/// The camera `camera` means for episode `ep` (resolving [`AUTO_CAMERA`]).
pub fn resolve_camera<'a>(ep: &RecordedEpisode, camera: &'a str) -> &'a str {
    if camera == AUTO_CAMERA {
        crate::tasks::by_name(&ep.meta.task).map_or("front", |t| t.view())
    } else {
        camera
    }
}

/// The recorded frames of `camera`, erroring if the episode has none.
fn camera_frames<'a>(ep: &'a RecordedEpisode, camera: &str) -> Result<&'a [usize]> {
    let asked = camera;
    let camera = resolve_camera(ep, camera);
    let why = if asked == AUTO_CAMERA {
        format!(", the view of {} that --camera {AUTO_CAMERA} reads", ep.meta.task)
    } else {
        String::new()
    };
    match ep.meta.image_frames.get(camera) {
        Some(f) if !f.is_empty() => Ok(f),
        _ => Err(ReadError::Episode {
            path: ep.dir.clone(),
            message: format!(
                "no {camera} frames recorded{why} (cameras with frames: {}); record the episode with images",
                ep.meta
                    .image_frames
                    .iter()
                    .filter(|(_, v)| !v.is_empty())
                    .map(|(k, _)| k.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        }),
    }
}

/// Frame numbers shown for step `step` in video mode: `k` sampled uniformly from the
/// recorded frames of `camera` in `[start_frame, keyframe]`.
pub fn step_frame_numbers(ep: &RecordedEpisode, camera: &str, step: usize, k: usize) -> Result<Vec<usize>> {
    let recorded = camera_frames(ep, camera)?;
    let camera = resolve_camera(ep, camera);
    let s = &ep.meta.steps[step];
    let inside: Vec<usize> = recorded
        .iter()
        .copied()
        .filter(|f| (s.start_frame..=s.keyframe).contains(f))
        .collect();
    if inside.is_empty() {
        return Err(ReadError::Episode {
            path: ep.dir.clone(),
            message: format!(
                "step {step} (frames {}..={}) has no recorded {camera} frame",
                s.start_frame, s.keyframe
            ),
        });
    }
    Ok(uniform_indices(inside.len(), k)
        .into_iter()
        .map(|i| inside[i])
        .collect())
}

/// The first recorded frame of `camera` (image mode).
pub fn first_frame_number(ep: &RecordedEpisode, camera: &str) -> Result<usize> {
    Ok(camera_frames(ep, camera)?[0])
}

/// Reads `<camera>_rgb/NNNN.png`.
pub fn read_rgb(ep: &RecordedEpisode, camera: &str, frame: usize) -> Result<Image<[u8; 3]>> {
    let camera = resolve_camera(ep, camera);
    let path = image_path(&ep.dir, camera, "rgb", frame);
    crate::episode::read_rgb_png(&path).map_err(ReadError::from)
}

impl From<crate::episode::EpisodeIoError> for ReadError {
    fn from(e: crate::episode::EpisodeIoError) -> Self {
        use crate::episode::EpisodeIoError as E;
        match e {
            E::Io { path, source } => nrvlm_core::CoreError::Io { path, source }.into(),
            E::Invalid { path, message } => ReadError::Episode { path, message },
            E::Parse { path, line, message } => ReadError::Episode {
                path,
                message: format!("line {line}: {message}"),
            },
        }
    }
}

/// Reads `<camera>_depth/NNNN.png` in metres.
pub fn read_depth(ep: &RecordedEpisode, camera: &str, frame: usize) -> Result<(u32, u32, Vec<f32>)> {
    let camera = resolve_camera(ep, camera);
    let path = image_path(&ep.dir, camera, "depth", frame);
    let img = crate::episode::read_depth_png(&path).map_err(|e| ReadError::Episode {
        path: path.clone(),
        message: e.to_string(),
    })?;
    Ok((img.width, img.height, img.data))
}

/// What the cameras recorded at one frame, ready to fuse into a point cloud.
pub struct RecordedViews {
    pub cameras: Vec<Camera>,
    pub depth: Vec<Image<f32>>,
    pub rgb: Vec<Image<[u8; 3]>>,
    /// Part labels from the mask PNGs, or all 0 when they were not asked for.
    pub labels: Vec<Image<u16>>,
}

impl RecordedViews {
    pub fn views(&self) -> Vec<View<'_>> {
        (0..self.cameras.len())
            .map(|i| View {
                camera: &self.cameras[i],
                depth: &self.depth[i],
                rgb: &self.rgb[i],
                labels: &self.labels[i],
            })
            .collect()
    }

    /// The views fused into one world-frame cloud inside the tabletop bounds.
    pub fn fuse(&self) -> PointCloud {
        fuse_point_cloud(&self.views(), &TABLETOP_BOUNDS)
    }
}

/// The recorded views of `ep` at `frame`: every camera, the wrist camera placed at
/// `gripper` (the frame's gripper pose), or the fixed cameras only when `gripper` is
/// None; part labels read from the masks when `labels`.
pub fn recorded_views(
    ep: &RecordedEpisode,
    frame: usize,
    gripper: Option<&Isometry3<f64>>,
    labels: bool,
) -> Result<RecordedViews> {
    let mut out = RecordedViews {
        cameras: Vec::new(),
        depth: Vec::new(),
        rgb: Vec::new(),
        labels: Vec::new(),
    };
    for c in &ep.meta.cameras {
        let pose: Isometry3<f64> = (&c.pose).into();
        let pose = match (c.mount.as_deref(), gripper) {
            (Some("gripper"), Some(g)) => g * pose,
            (Some(_), _) => continue,
            (None, _) => pose,
        };
        let (w, h, depth) = read_depth(ep, &c.name, frame)?;
        let rgb = read_rgb(ep, &c.name, frame)?;
        if (rgb.width, rgb.height) != (w, h) {
            return Err(ReadError::Episode {
                path: ep.dir.join(format!("{}_rgb", c.name)),
                message: format!("frame {frame}: rgb and depth sizes differ"),
            });
        }
        let label = if labels {
            let path = image_path(&ep.dir, &c.name, "mask", frame);
            crate::episode::read_mask_png(&path)?
        } else {
            Image::filled(w, h, 0u16)
        };
        out.depth.push(Image {
            width: w,
            height: h,
            data: depth,
        });
        out.rgb.push(rgb);
        out.labels.push(label);
        out.cameras.push(Camera {
            name: c.name.clone(),
            intrinsics: c.intrinsics,
            pose,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::uniform_indices;

    #[test]
    fn uniform_indices_match_video_llama() {
        // numpy: np.arange(0, 20, 20 / 8).astype(int)
        assert_eq!(uniform_indices(20, 8), [0, 2, 5, 7, 10, 12, 15, 17]);
        assert_eq!(uniform_indices(3, 8), [0, 0, 0, 1, 1, 1, 2, 2]);
        assert_eq!(uniform_indices(8, 8), [0, 1, 2, 3, 4, 5, 6, 7]);
        assert!(uniform_indices(0, 8).is_empty());
    }
}
