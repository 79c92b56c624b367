//! PointNet++ (single-scale grouping), CPU-sized: set abstraction levels with farthest
//! point sampling and ball query, feature propagation back to every input point, and a
//! global feature. Sampling, grouping and the 3-nearest interpolation weights are
//! computed once per cloud in plain Rust ([`Config::geometry`]); the gathers are
//! `index_select`s on flattened `(B*N, C)` tensors, so gradients flow through them.
//! Every point's input features are its coordinates normalised to the workspace and its
//! colour (PointNet++ SSG with xyz features): identical handles at different heights
//! differ.
//!
//! Radii are in metres (the scene is ~1.5 m across), not the unit sphere of the upstream
//! configs. Ball query pads with masked slots rather than duplicates: a max over padded
//! duplicates would send the gradient to every tie.

use candle_core::{DType, Device, Tensor};
use candle_nn::{Module, VarBuilder};
use nrvlm_nn::layers::{linear, Linear};
use nrvlm_nn::ops::{broadcast_add, broadcast_sub, masked_max_over_slots, relu, weighted_gather};
use serde::{Deserialize, Serialize};

use crate::error::Result;

/// One set-abstraction level.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SetAbstractionConfig {
    pub centroids: usize,
    pub radius: f32,
    pub neighbours: usize,
    pub mlp: Vec<usize>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Config {
    /// Input points per cloud.
    pub points: usize,
    /// Per-point input features (the normalised coordinates and the colour: 6).
    pub in_features: usize,
    pub levels: Vec<SetAbstractionConfig>,
    /// MLP over the last level's centroids, max-pooled to the global feature.
    pub global_mlp: Vec<usize>,
    /// Feature-propagation MLPs, coarsest level first; the last gives the per-point feature.
    pub fp_mlps: Vec<Vec<usize>>,
}

impl Default for Config {
    fn default() -> Self {
        let sa = |centroids, radius, neighbours, mlp: &[usize]| SetAbstractionConfig {
            centroids,
            radius,
            neighbours,
            mlp: mlp.to_vec(),
        };
        Config {
            points: 1024,
            in_features: 6,
            levels: vec![
                sa(256, 0.06, 8, &[32, 32, 64]),
                sa(64, 0.15, 16, &[64, 64, 128]),
                sa(16, 0.35, 16, &[128, 128, 256]),
            ],
            global_mlp: vec![256, 256],
            fp_mlps: vec![vec![256, 128], vec![128, 64], vec![64, 64]],
        }
    }
}

impl Config {
    pub fn point_feature_size(&self) -> usize {
        *self
            .fp_mlps
            .last()
            .and_then(|m| m.last())
            .expect("fp mlps are not empty")
    }
    pub fn global_feature_size(&self) -> usize {
        *self.global_mlp.last().expect("global mlp is not empty")
    }
}

/// Farthest point sampling over `xyz` (n points): indices of `m` points, starting from
/// point 0, each next the one farthest from those chosen.
pub fn farthest_point_sampling(xyz: &[[f32; 3]], m: usize) -> Vec<usize> {
    let n = xyz.len();
    let mut chosen = Vec::with_capacity(m);
    if n == 0 {
        return chosen;
    }
    let mut dist = vec![f32::INFINITY; n];
    let mut current = 0usize;
    for _ in 0..m {
        chosen.push(current);
        let c = xyz[current];
        let mut best = (0usize, -1.0f32);
        for (i, p) in xyz.iter().enumerate() {
            let d = sq(p, &c);
            if d < dist[i] {
                dist[i] = d;
            }
            if dist[i] > best.1 {
                best = (i, dist[i]);
            }
        }
        current = best.0;
    }
    chosen
}

fn sq(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

/// Ball query: for each centroid the first `k` points (by index) within `radius`.
/// Returns indices and a validity flag per slot; the centroid itself is always inside,
/// so every row has at least one valid slot; empty slots repeat it but are masked.
pub fn ball_query(xyz: &[[f32; 3]], centroids: &[[f32; 3]], radius: f32, k: usize) -> (Vec<u32>, Vec<bool>) {
    let r2 = radius * radius;
    let mut idx = Vec::with_capacity(centroids.len() * k);
    let mut valid = Vec::with_capacity(centroids.len() * k);
    for c in centroids {
        let start = idx.len();
        for (i, p) in xyz.iter().enumerate() {
            if sq(p, c) <= r2 {
                idx.push(i as u32);
                valid.push(true);
                if idx.len() - start == k {
                    break;
                }
            }
        }
        let found = idx.len() - start;
        // The centroid is one of the points, so at least one is found; guard anyway.
        let first = if found > 0 { idx[start] } else { 0 };
        if found == 0 {
            idx.push(0);
            valid.push(true);
        }
        while idx.len() - start < k {
            idx.push(first);
            valid.push(false);
        }
    }
    (idx, valid)
}

/// The 3 nearest of `known` for each of `query`, with inverse-distance weights
/// `1 / (d + 1e-8)` normalised to sum to 1 (fewer than 3 known: repeated, same weights).
pub fn three_nn(query: &[[f32; 3]], known: &[[f32; 3]]) -> (Vec<u32>, Vec<f32>) {
    let mut idx = Vec::with_capacity(query.len() * 3);
    let mut w = Vec::with_capacity(query.len() * 3);
    for q in query {
        let mut best = [(f32::INFINITY, 0usize); 3];
        for (i, p) in known.iter().enumerate() {
            let d = sq(p, q);
            if d < best[2].0 {
                best[2] = (d, i);
                if best[2].0 < best[1].0 {
                    best.swap(1, 2);
                    if best[1].0 < best[0].0 {
                        best.swap(0, 1);
                    }
                }
            }
        }
        let fallback = best_fallback(&best);
        for b in best.iter_mut() {
            if !b.0.is_finite() {
                *b = fallback;
            }
        }
        let inv: [f32; 3] = best.map(|(d, _)| 1.0 / (d.sqrt() + 1e-8));
        let total: f32 = inv.iter().sum();
        for (b, v) in best.iter().zip(&inv) {
            idx.push(b.1 as u32);
            w.push(v / total);
        }
    }
    (idx, w)
}

fn best_fallback(best: &[(f32, usize); 3]) -> (f32, usize) {
    best.iter().copied().find(|b| b.0.is_finite()).unwrap_or((0.0, 0))
}

/// A stack of Linear + ReLU layers (ReLU after every layer).
pub struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    pub fn new(input: usize, sizes: &[usize], vb: VarBuilder) -> Result<Mlp> {
        let mut layers = Vec::new();
        let mut prev = input;
        for (i, &s) in sizes.iter().enumerate() {
            layers.push(linear(prev, s, vb.pp(format!("{i}")))?);
            prev = s;
        }
        Ok(Mlp { layers })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_from(1, &self.layers[0].forward(x)?)
    }

    /// The rest of the stack from layer `i`, given layer `i - 1`'s output before its ReLU.
    fn forward_from(&self, i: usize, pre: &Tensor) -> Result<Tensor> {
        let mut x = relu(pre)?;
        for l in &self.layers[i..] {
            x = relu(&l.forward(&x)?)?;
        }
        Ok(x)
    }
}

/// `x` (B, N, I) times `w`ᵀ for `w` (O, I): (B, N, O), as one 2-D matmul.
fn rows_matmul(x: &Tensor, w: &Tensor) -> Result<Tensor> {
    let (b, n, i) = x.dims3()?;
    Ok(x.reshape((b * n, i))?.matmul(&w.t()?)?.reshape((b, n, ()))?)
}

/// Gathers rows: `table` (B, N, C), `idx` per batch element into 0..N, flattened
/// (B * M); returns (B, M, C).
pub fn gather_rows(table: &Tensor, idx: &[u32], per_batch: usize) -> Result<Tensor> {
    let (b, n, c) = table.dims3()?;
    let flat: Vec<u32> = idx
        .iter()
        .enumerate()
        .map(|(j, &i)| i + (j / per_batch * n) as u32)
        .collect();
    let flat_t = Tensor::from_vec(flat, idx.len(), table.device())?;
    Ok(table
        .reshape((b * n, c))?
        .index_select(&flat_t, 0)?
        .reshape((b, per_batch, c))?)
}

/// One batch of clouds as tensors: coordinates in metres and the per-point input
/// features (the coordinates normalised to the workspace, then colour).
pub struct Cloud {
    /// (B, N, 3)
    pub xyz_t: Tensor,
    /// (B, N, F)
    pub features: Tensor,
}

impl Cloud {
    /// From per-point rows `[x, y, z, r, g, b]`, every cloud with the same number of
    /// points; `normalise` maps a coordinate to the `[-1, 1]` workspace box.
    pub fn new(
        points: &[&[[f32; 6]]],
        normalise: &dyn Fn([f32; 3]) -> [f32; 3],
        device: &Device,
    ) -> Result<Cloud> {
        let b = points.len();
        let n = points.first().map_or(0, |c| c.len());
        let mut xyz_flat = Vec::with_capacity(b * n * 3);
        let mut feat_flat = Vec::with_capacity(b * n * 6);
        for cloud in points {
            assert_eq!(cloud.len(), n, "clouds of one batch have the same size");
            for p in cloud.iter() {
                xyz_flat.extend_from_slice(&p[..3]);
                feat_flat.extend_from_slice(&normalise([p[0], p[1], p[2]]));
                feat_flat.extend_from_slice(&p[3..]);
            }
        }
        Ok(Cloud {
            xyz_t: Tensor::from_vec(xyz_flat, (b, n, 3), device)?,
            features: Tensor::from_vec(feat_flat, (b, n, 6), device)?,
        })
    }
}

/// The sampling and grouping of one cloud: they depend only on its coordinates (and are
/// unchanged by a rigid motion of the scene), so they are computed once per drawn
/// cloud, on the host, outside the autograd graph.
#[derive(Clone, Debug)]
pub struct Geometry {
    levels: Vec<LevelGeometry>,
    /// Per feature-propagation step: 3-NN indices and weights of the finer level's
    /// points among the coarser level's.
    interpolation: Vec<(Vec<u32>, Vec<f32>)>,
}

#[derive(Clone, Debug)]
struct LevelGeometry {
    /// Centroids, as indices into the previous level.
    centres: Vec<u32>,
    /// `centroids * neighbours` indices into the previous level, and their validity.
    groups: Vec<u32>,
    valid: Vec<bool>,
}

impl Config {
    /// Farthest-point sampling, ball query and 3-NN for one cloud.
    pub fn geometry(&self, xyz: &[[f32; 3]]) -> Geometry {
        let mut coords: Vec<Vec<[f32; 3]>> = vec![xyz.to_vec()];
        let mut levels = Vec::with_capacity(self.levels.len());
        for l in &self.levels {
            let prev = coords.last().expect("non-empty");
            let chosen = farthest_point_sampling(prev, l.centroids);
            let centres: Vec<[f32; 3]> = chosen.iter().map(|&i| prev[i]).collect();
            let (groups, valid) = ball_query(prev, &centres, l.radius, l.neighbours);
            levels.push(LevelGeometry {
                centres: chosen.iter().map(|&i| i as u32).collect(),
                groups,
                valid,
            });
            coords.push(centres);
        }
        let top = self.levels.len();
        let interpolation = (0..self.fp_mlps.len())
            .map(|j| three_nn(&coords[top - 1 - j], &coords[top - j]))
            .collect();
        Geometry {
            levels,
            interpolation,
        }
    }
}

struct SetAbstraction {
    cfg: SetAbstractionConfig,
    mlp: Mlp,
}

struct Level {
    xyz_t: Tensor,
    features: Tensor,
}

impl SetAbstraction {
    fn forward(&self, prev: &Level, geos: &[&LevelGeometry], compute: DType) -> Result<Level> {
        let b = geos.len();
        let (s, k) = (self.cfg.centroids, self.cfg.neighbours);
        let mut centre_idx = Vec::with_capacity(b * s);
        let mut group_idx = Vec::with_capacity(b * s * k);
        let mut pad = Vec::with_capacity(b * s * k);
        for g in geos {
            centre_idx.extend_from_slice(&g.centres);
            group_idx.extend_from_slice(&g.groups);
            pad.extend(g.valid.iter().map(|&v| if v { 0f32 } else { -1e4 }));
        }
        let centre_t = gather_rows(&prev.xyz_t, &centre_idx, s)?; // (B, S, 3)

        // The first layer on [offset / radius, features] of each neighbour, computed per
        // point and gathered (the same numbers, without materialising the grouped input):
        // W [(p - c) / r, f] + b = (W_xyz p / r + W_f f) - W_xyz c / r + b.
        // This first layer subtracts coordinates, so it runs in f32 (the coordinates
        // always are); the rest of the stack computes in `compute`.
        let first = &self.mlp.layers[0];
        let w = first.weight();
        let features = prev.features.to_dtype(w.dtype())?;
        let hidden = w.dim(0)?;
        let inv_r = 1.0 / f64::from(self.cfg.radius);
        let (w_xyz, w_f) = (w.narrow(1, 0, 3)?, w.narrow(1, 3, w.dim(1)? - 3)?);
        let per_point = (rows_matmul(&(&prev.xyz_t * inv_r)?, &w_xyz)? + rows_matmul(&features, &w_f)?)?;
        let grouped = gather_rows(&per_point, &group_idx, s * k)?.reshape((b, s, k, hidden))?;
        let centre_term = rows_matmul(&(&centre_t * inv_r)?, &w_xyz)?;
        let mut pre = broadcast_sub(&grouped, &centre_term.unsqueeze(2)?)?;
        if let Some(bias) = first.bias() {
            pre = broadcast_add(&pre, bias)?;
        }
        let h = self.mlp.forward_from(1, &pre.to_dtype(compute)?)?;
        let pooled = masked_max_over_slots(&h, std::sync::Arc::new(pad))?;
        Ok(Level {
            xyz_t: centre_t,
            features: pooled,
        })
    }
}

struct FeaturePropagation {
    mlp: Mlp,
}

impl FeaturePropagation {
    /// Interpolates `coarse` features onto `fine` points and mixes with `fine`'s own.
    fn forward(
        &self,
        fine: &Level,
        coarse: &Level,
        interpolation: &[&(Vec<u32>, Vec<f32>)],
    ) -> Result<Tensor> {
        let (b, n, _) = fine.xyz_t.dims3()?;
        let mut idx = Vec::with_capacity(b * n * 3);
        let mut w = Vec::with_capacity(b * n * 3);
        for (i, ww) in interpolation {
            idx.extend_from_slice(i);
            w.extend_from_slice(ww);
        }
        let dtype = coarse.features.dtype();
        let interpolated = weighted_gather(&coarse.features, &idx, &w, 3)?;
        let input = Tensor::cat(&[&interpolated, &fine.features.to_dtype(dtype)?], 2)?;
        self.mlp.forward(&input)
    }
}

/// Per-point features `(B, N, point_feature_size)` and a global feature `(B, global)`.
pub struct PointNet2 {
    pub config: Config,
    levels: Vec<SetAbstraction>,
    global: Mlp,
    fps: Vec<FeaturePropagation>,
}

pub struct PointFeatures {
    pub per_point: Tensor,
    pub global: Tensor,
}

impl PointNet2 {
    pub fn new(config: &Config, vb: VarBuilder) -> Result<PointNet2> {
        let mut levels = Vec::new();
        let mut widths = vec![config.in_features];
        let mut prev = config.in_features;
        for (i, l) in config.levels.iter().enumerate() {
            levels.push(SetAbstraction {
                cfg: l.clone(),
                mlp: Mlp::new(prev + 3, &l.mlp, vb.pp(format!("sa{i}")))?,
            });
            prev = *l.mlp.last().expect("non-empty mlp");
            widths.push(prev);
        }
        let global = Mlp::new(prev + 3, &config.global_mlp, vb.pp("global"))?;
        // fp j joins level (L - j) into level (L - j - 1).
        let mut fps = Vec::new();
        let mut coarse = prev;
        for (j, mlp) in config.fp_mlps.iter().enumerate() {
            let fine_idx = config.levels.len() - 1 - j;
            let fine_width = widths[fine_idx];
            fps.push(FeaturePropagation {
                mlp: Mlp::new(coarse + fine_width, mlp, vb.pp(format!("fp{j}")))?,
            });
            coarse = *mlp.last().expect("non-empty mlp");
        }
        Ok(PointNet2 {
            config: config.clone(),
            levels,
            global,
            fps,
        })
    }

    /// `geometry`: one per cloud of the batch ([`Config::geometry`] of its coordinates);
    /// `compute`: the dtype the features are computed in (coordinates stay f32).
    pub fn forward(&self, cloud: &Cloud, geometry: &[Geometry], compute: DType) -> Result<PointFeatures> {
        let mut stack = vec![Level {
            xyz_t: cloud.xyz_t.clone(),
            features: cloud.features.clone(),
        }];
        for (i, sa) in self.levels.iter().enumerate() {
            let geos: Vec<&LevelGeometry> = geometry.iter().map(|g| &g.levels[i]).collect();
            let next = sa.forward(stack.last().expect("non-empty"), &geos, compute)?;
            stack.push(next);
        }
        let top = stack.last().expect("non-empty");
        let g_in = Tensor::cat(&[&top.xyz_t.to_dtype(compute)?, &top.features], 2)?;
        let global = self.global.forward(&g_in)?.max(1)?;
        let mut coarse = Level {
            xyz_t: top.xyz_t.clone(),
            features: top.features.clone(),
        };
        for (j, fp) in self.fps.iter().enumerate() {
            let fine = &stack[self.levels.len() - 1 - j];
            let interp: Vec<&(Vec<u32>, Vec<f32>)> = geometry.iter().map(|g| &g.interpolation[j]).collect();
            let features = fp.forward(fine, &coarse, &interp)?;
            coarse = Level {
                xyz_t: fine.xyz_t.clone(),
                features,
            };
        }
        Ok(PointFeatures {
            per_point: coarse.features,
            global,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::DType;
    use candle_nn::VarMap;

    fn grid(n: usize) -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| {
                [
                    (i % 10) as f32 * 0.03,
                    (i / 10 % 10) as f32 * 0.03,
                    (i / 100) as f32 * 0.03,
                ]
            })
            .collect()
    }

    #[test]
    fn fps_starts_at_zero_spreads_out_and_never_repeats() {
        let pts = vec![[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.0, 0.0]];
        assert_eq!(farthest_point_sampling(&pts, 3), vec![0, 2, 3]);
        let idx = farthest_point_sampling(&grid(300), 50);
        let mut sorted = idx.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), 50);
    }

    #[test]
    fn ball_query_takes_the_first_points_in_range_and_masks_padding() {
        let pts = vec![
            [0.0, 0.0, 0.0],
            [0.5, 0.0, 0.0],
            [0.05, 0.0, 0.0],
            [0.0, 0.06, 0.0],
        ];
        let (idx, valid) = ball_query(&pts, &[[0.0, 0.0, 0.0]], 0.1, 4);
        assert_eq!(idx, vec![0, 2, 3, 0]);
        assert_eq!(valid, vec![true, true, true, false]);
    }

    #[test]
    fn three_nn_weights_sum_to_one_and_favour_the_nearest() {
        let known = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [5.0, 5.0, 5.0]];
        let (idx, w) = three_nn(&[[0.1, 0.0, 0.0]], &known);
        assert_eq!(idx, vec![0, 1, 2]);
        assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(w[0] > w[1] && w[1] > w[2]);
    }

    #[test]
    fn shapes_and_gradients_reach_the_first_level() {
        let mut cfg = Config {
            points: 256,
            ..Config::default()
        };
        cfg.levels[0].centroids = 64;
        cfg.levels[1].centroids = 32;
        cfg.levels[2].centroids = 8;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let net = PointNet2::new(&cfg, vb).unwrap();
        let clouds: Vec<Vec<[f32; 6]>> = (0..2)
            .map(|b| {
                grid(256)
                    .iter()
                    .map(|p| [p[0] + b as f32, p[1], p[2], 0.1, 0.2, 0.3])
                    .collect()
            })
            .collect();
        let refs: Vec<&[[f32; 6]]> = clouds.iter().map(Vec::as_slice).collect();
        let cloud = Cloud::new(&refs, &|p| p, &Device::Cpu).unwrap();
        let geometry: Vec<Geometry> = clouds
            .iter()
            .map(|c| cfg.geometry(&c.iter().map(|p| [p[0], p[1], p[2]]).collect::<Vec<_>>()))
            .collect();
        let out = net.forward(&cloud, &geometry, DType::F32).unwrap();
        assert_eq!(out.per_point.dims(), &[2, 256, 64]);
        assert_eq!(out.global.dims(), &[2, 256]);
        let loss = (out.per_point.sum_all().unwrap() + out.global.sum_all().unwrap()).unwrap();
        let grads = loss.backward().unwrap();
        let data = varmap.data().lock().unwrap();
        let w = data.get("sa0.0.weight").unwrap();
        let g = grads.get(w.as_tensor()).expect("gradient reaches sa0");
        assert!(g.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() > 0.0);
    }
}
