//! Rollout videos (`eval --videos N`): the front and wrist cameras side by side, rendered
//! every [`nrvlm_sim::record::VIDEO_EVERY`] control ticks of a policy rollout (10 Hz, as
//! the recorded demos' front video), written as a looping GIF per episode.

use std::path::{Path, PathBuf};

use nrvlm_sim::scene::Scene;

use crate::error::{PolicyError, Result};

/// Which episodes get a video and where it goes.
#[derive(Clone, Debug)]
pub struct Videos {
    /// The first N episodes of each task (of the whole run's order).
    pub per_task: usize,
    pub dir: PathBuf,
}

impl Videos {
    /// The GIF of an episode (`close_door/variation3/test/episode0019` becomes
    /// `close_door-variation3-test-episode0019.gif`).
    pub fn path(&self, episode_id: &str) -> PathBuf {
        let name = nrvlm_core::fs::file_name_part(episode_id);
        self.dir.join(format!("{name}.gif"))
    }
}

/// Collects the frames of one rollout.
#[derive(Default)]
pub struct Recorder {
    ticks: usize,
    frames: Vec<nrvlm_sim::cli::RgbFrame>,
}

impl Recorder {
    /// Called after every control tick; renders every `VIDEO_EVERY`-th.
    pub fn tick(&mut self, scene: &Scene) {
        let keep = self.ticks.is_multiple_of(nrvlm_sim::record::VIDEO_EVERY);
        self.ticks += 1;
        if !keep {
            return;
        }
        let cameras = scene.cameras();
        let pick = |name: &str| {
            cameras
                .iter()
                .find(|c| c.name == name)
                .map(|c| scene.render(c).rgb)
        };
        let (Some(front), Some(wrist)) = (pick("front"), pick("wrist")) else {
            return;
        };
        // One row: the front image, then the wrist image (same height).
        let (w, h) = (front.width + wrist.width, front.height.min(wrist.height));
        let mut rgb = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h {
            for img in [&front, &wrist] {
                let row = (y * img.width) as usize;
                for px in &img.data[row..row + img.width as usize] {
                    rgb.extend_from_slice(px);
                }
            }
        }
        self.frames.push(nrvlm_sim::cli::RgbFrame {
            name: format!("tick {}", self.ticks - 1),
            width: w,
            height: h,
            rgb,
        });
    }

    /// Writes the GIF (10 Hz).
    pub fn write(&self, out: &Path) -> Result<()> {
        if let Some(dir) = out.parent() {
            std::fs::create_dir_all(dir).map_err(|e| PolicyError::File {
                path: dir.to_path_buf(),
                message: e.to_string(),
            })?;
        }
        nrvlm_sim::cli::write_rgb_gif(&self.frames, out, 10).map_err(|e| PolicyError::File {
            path: out.to_path_buf(),
            message: e.to_string(),
        })
    }
}
