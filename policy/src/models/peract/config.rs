//! PerAct's configuration and its voxel grid: the workspace box cut into `grid`^3 voxels,
//! laid out patch-major (voxel `t * patch^3 + v` is voxel `v` of patch `t`, so a patch's
//! logits are contiguous and the heatmap needs no 3-D permutation), and a point cloud's
//! voxelisation (PerAct's 10 channels per voxel) into the batch the model reads, and the
//! model's state input.

use candle_core::Tensor;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::Result;

pub const FORMAT: &str = "nrvlm-peract/1";

/// Channels per voxel: mean point position (normalised), mean colour, occupancy, the
/// voxel's own index (normalised).
pub const VOXEL_CHANNELS: usize = 10;

/// `config.json` of a PerAct run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerActConfig {
    pub format: String,
    /// Voxels per axis (PerAct: 100).
    pub grid: usize,
    /// Voxels per patch side (PerAct: 5); must divide `grid`.
    pub patch: usize,
    /// Token width (PerAct: 512 latent, 64 input).
    pub dim: usize,
    /// Perceiver latents (PerAct: 2,048).
    pub latents: usize,
    /// Latent self-attention layers (PerAct: 6).
    pub layers: usize,
    pub heads: usize,
    /// Width of the sentence encoder's features (MiniLM: 384).
    pub language: usize,
    /// Language tokens kept per text (`[CLS]` words `[SEP]`, cut or padded; PerAct: 77).
    pub tokens: usize,
    pub hidden: usize,
    /// Bins per Euler axis (72: 5 degrees).
    pub rotation_bins: usize,
    pub fine_grained: bool,
    /// The most step instructions an episode may have (+ F's position keys).
    pub max_instructions: usize,
    /// The voxelised box (metres).
    pub bounds_min: [f32; 3],
    pub bounds_max: [f32; 3],
    /// The frame the Euler bins are measured in, `[x, y, z, w]` (fitted to the data).
    pub rotation_frame: [f32; 4],
    /// Points of the fused cloud voxelised per observation, and the height (m) above
    /// which they are kept (the NaturalVLM policy's `min_height`).
    pub points: usize,
    pub min_height: f32,
}

impl Default for PerActConfig {
    fn default() -> Self {
        PerActConfig {
            format: FORMAT.into(),
            grid: 32,
            patch: 4,
            dim: 128,
            latents: 128,
            layers: 2,
            heads: 4,
            language: 384,
            tokens: 16,
            hidden: 128,
            rotation_bins: 72,
            fine_grained: false,
            max_instructions: 16,
            // Every keyframe of the 15 tasks lies in x 0.35..0.77, y -0.47..0.39,
            // z 0.06..0.62 (full dataset, seed 0): a ~1 m box around the table's front.
            bounds_min: [0.05, -0.6, -0.01],
            bounds_max: [1.05, 0.6, 0.99],
            rotation_frame: [0.0, 0.0, 0.0, 1.0],
            points: 8192,
            min_height: 0.005,
        }
    }
}

impl PerActConfig {
    /// Why the configuration cannot build a model, if it cannot.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.patch == 0 || self.grid == 0 || !self.grid.is_multiple_of(self.patch) {
            return Err(format!("patch {} must divide grid {}", self.patch, self.grid));
        }
        if self.heads == 0 || !self.dim.is_multiple_of(self.heads) {
            return Err(format!("heads {} must divide dim {}", self.heads, self.dim));
        }
        if self.latents == 0 || self.tokens == 0 {
            return Err("latents and tokens must be at least 1".into());
        }
        if self.rotation_bins < 2 || self.max_instructions == 0 {
            return Err("rotation_bins must be at least 2 and max_instructions at least 1".into());
        }
        if (0..3).any(|i| self.bounds_max[i] <= self.bounds_min[i]) {
            return Err("bounds_max must exceed bounds_min on every axis".into());
        }
        if self.points == 0 {
            return Err("points must be at least 1".into());
        }
        Ok(())
    }

    /// `p` moved into the bounds (an augmented target may leave them), a hair inside.
    pub fn clamp(&self, p: [f32; 3]) -> [f32; 3] {
        std::array::from_fn(|i| {
            let eps = 1e-4 * (self.bounds_max[i] - self.bounds_min[i]);
            p[i].clamp(self.bounds_min[i] + eps, self.bounds_max[i] - eps)
        })
    }

    /// Patches per axis.
    pub fn patches_per_axis(&self) -> usize {
        self.grid / self.patch
    }

    /// Patch tokens.
    pub fn patch_tokens(&self) -> usize {
        self.patches_per_axis().pow(3)
    }

    /// Voxels in a patch.
    pub fn patch_voxels(&self) -> usize {
        self.patch.pow(3)
    }

    /// Every voxel.
    pub fn voxels(&self) -> usize {
        self.grid.pow(3)
    }

    fn voxel_size(&self, axis: usize) -> f32 {
        (self.bounds_max[axis] - self.bounds_min[axis]) / self.grid as f32
    }

    /// The voxel (patch-major index) holding `p`, and where in it `p` lies (voxel units,
    /// -0.5..0.5 from its centre); None outside the bounds.
    pub fn voxel_of(&self, p: [f32; 3]) -> Option<(usize, [f32; 3])> {
        let mut cell = [0usize; 3];
        let mut offset = [0f32; 3];
        for i in 0..3 {
            let u = (p[i] - self.bounds_min[i]) / self.voxel_size(i);
            if !(0.0..self.grid as f32).contains(&u) {
                return None;
            }
            cell[i] = (u.floor() as usize).min(self.grid - 1);
            offset[i] = u - cell[i] as f32 - 0.5;
        }
        Some((self.flat_index(cell), offset))
    }

    /// The patch-major index of voxel `cell` (per-axis voxel coordinates).
    fn flat_index(&self, cell: [usize; 3]) -> usize {
        let (p, g) = (self.patch, self.patches_per_axis());
        let token = ((cell[0] / p) * g + cell[1] / p) * g + cell[2] / p;
        let within = ((cell[0] % p) * p + cell[1] % p) * p + cell[2] % p;
        token * self.patch_voxels() + within
    }

    /// Per-axis voxel coordinates of a patch-major index.
    fn cell_of(&self, flat: usize) -> [usize; 3] {
        let (p, g) = (self.patch, self.patches_per_axis());
        let (token, within) = (flat / self.patch_voxels(), flat % self.patch_voxels());
        let t = [token / (g * g), token / g % g, token % g];
        let w = [within / (p * p), within / p % p, within % p];
        std::array::from_fn(|i| t[i] * p + w[i])
    }

    /// The point at `offset` (voxel units from the centre) in voxel `flat`, metres.
    pub fn position_in(&self, flat: usize, offset: [f32; 3]) -> [f32; 3] {
        let cell = self.cell_of(flat);
        std::array::from_fn(|i| self.bounds_min[i] + (cell[i] as f32 + 0.5 + offset[i]) * self.voxel_size(i))
    }

    /// A position in metres, normalised to `[-1, 1]` within the bounds.
    pub fn normalise(&self, p: [f32; 3]) -> [f32; 3] {
        std::array::from_fn(|i| {
            2.0 * (p[i] - self.bounds_min[i]) / (self.bounds_max[i] - self.bounds_min[i]) - 1.0
        })
    }

    /// The voxel grid of a cloud (rows `[x, y, z, r, g, b]`, colour in -0.5..0.5), as
    /// `patch_tokens` rows of `patch_voxels * VOXEL_CHANNELS` values (patch-major,
    /// channel-last); points outside the bounds are dropped.
    pub fn voxelize(&self, cloud: &[[f32; 6]]) -> Vec<f32> {
        let n = self.voxels();
        let mut sums = vec![[0f32; 6]; n];
        let mut counts = vec![0u32; n];
        for p in cloud {
            if let Some((v, _)) = self.voxel_of([p[0], p[1], p[2]]) {
                for (s, x) in sums[v].iter_mut().zip(p) {
                    *s += x;
                }
                counts[v] += 1;
            }
        }
        let mut out = Vec::with_capacity(n * VOXEL_CHANNELS);
        let last = (self.grid - 1).max(1) as f32;
        for v in 0..n {
            let cell = self.cell_of(v);
            if counts[v] > 0 {
                let k = 1.0 / counts[v] as f32;
                let mean = self.normalise([sums[v][0] * k, sums[v][1] * k, sums[v][2] * k]);
                out.extend_from_slice(&mean);
                out.extend(sums[v][3..].iter().map(|c| c * k));
                out.push(1.0);
            } else {
                out.extend_from_slice(&[0.0; 7]);
            }
            out.extend(cell.iter().map(|&c| 2.0 * c as f32 / last - 1.0));
        }
        out
    }
}

/// The model's state input: gripper open, then its position normalised to the bounds.
pub fn state_input(cfg: &PerActConfig, state: [f32; 4]) -> [f32; 4] {
    let p = cfg.normalise([state[1], state[2], state[3]]);
    [state[0], p[0], p[1], p[2]]
}

/// `(B, patch_tokens, patch_voxels * VOXEL_CHANNELS)` voxel grids of `clouds`.
pub fn voxel_batch(
    cfg: &PerActConfig,
    clouds: &[&[[f32; 6]]],
    device: &candle_core::Device,
) -> Result<Tensor> {
    let flat: Vec<f32> = clouds.par_iter().flat_map_iter(|c| cfg.voxelize(c)).collect();
    Ok(Tensor::from_vec(
        flat,
        (
            clouds.len(),
            cfg.patch_tokens(),
            cfg.patch_voxels() * VOXEL_CHANNELS,
        ),
        device,
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit box of 8^3 voxels in 2^3 patches.
    fn tiny() -> PerActConfig {
        PerActConfig {
            grid: 8,
            patch: 2,
            bounds_min: [0.0, 0.0, 0.0],
            bounds_max: [1.0, 1.0, 1.0],
            ..PerActConfig::default()
        }
    }

    #[test]
    fn voxel_indices_round_trip_and_the_grid_puts_points_in_their_voxel() {
        let cfg = tiny();
        let mut seen = std::collections::HashSet::new();
        for x in 0..8 {
            for y in 0..8 {
                for z in 0..8 {
                    let v = cfg.flat_index([x, y, z]);
                    assert_eq!(cfg.cell_of(v), [x, y, z]);
                    assert!(seen.insert(v));
                }
            }
        }
        assert_eq!(seen.len(), cfg.voxels());
        let p = [0.30, 0.71, 0.05];
        let (v, off) = cfg.voxel_of(p).unwrap();
        let back = cfg.position_in(v, off);
        assert!((0..3).all(|i| (back[i] - p[i]).abs() < 1e-5), "{back:?}");
        assert!(off.iter().all(|o| (-0.5..=0.5).contains(o)));
        assert!(cfg.voxel_of([1.2, 0.5, 0.5]).is_none());
        // One red point: its voxel alone is occupied, with its colour and mean position.
        let grid = cfg.voxelize(&[[p[0], p[1], p[2], 0.5, -0.5, 0.0], [2.0, 0.0, 0.0, 0.1, 0.1, 0.1]]);
        assert_eq!(grid.len(), cfg.voxels() * VOXEL_CHANNELS);
        let occupied: Vec<usize> = (0..cfg.voxels())
            .filter(|&u| grid[u * VOXEL_CHANNELS + 6] == 1.0)
            .collect();
        assert_eq!(occupied, vec![v]);
        let row = &grid[v * VOXEL_CHANNELS..(v + 1) * VOXEL_CHANNELS];
        assert_eq!(&row[3..6], &[0.5, -0.5, 0.0]);
        let n = cfg.normalise(p);
        assert!((0..3).all(|i| (row[i] - n[i]).abs() < 1e-6));
    }
}
