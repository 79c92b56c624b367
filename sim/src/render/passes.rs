//! Drawing one frame into a camera's [`Layer`], pass by pass: centre rays, shadow
//! tests, shading and depth, then the supersampled edges.
//!
//! Without a [`Reuse`] every pixel is drawn afresh. With one, the layer holds the
//! camera's last frame and only the tiles a changed collider can reach are revisited:
//! those its box reaches (their rays may meet it; a tie is always re-traced) and those
//! its shadow volume covers (their shadow tests may meet it). Every other tile keeps its
//! samples, depth, labels and colours as they are, except that an edge pixel appears or
//! disappears beside a pixel whose depth or label changed.

use std::time::Instant;

use nalgebra::{Point3, Vector3};
use nrvlm_core::time::ms_since;
use rayon::prelude::*;

use super::bins::Coverage;
use super::footprint::TILE;
use super::{
    diffuse, shade, surface, takes_shadow_test, to_u8, trace, Appearance, Caster, Light, RenderPhases,
    RenderedFrame, Sample, Surface, CHUNK, EDGE_DEPTH_JUMP, SUBSAMPLES,
};
use crate::camera::{Camera, Image};

/// The tiles of an image, numbered row by row as the bins number them.
struct Tiles {
    width: u32,
    height: u32,
    across: u32,
}

impl Tiles {
    fn new(width: u32, height: u32) -> Self {
        Tiles {
            width,
            height,
            across: width.div_ceil(TILE),
        }
    }

    fn count(&self) -> usize {
        (self.across * self.height.div_ceil(TILE)) as usize
    }

    /// The tile of pixel index `i` (row-major).
    fn of(&self, i: usize) -> usize {
        let (u, v) = (i as u32 % self.width, i as u32 / self.width);
        ((v / TILE) * self.across + u / TILE) as usize
    }

    /// The pixel indices (row-major) of tile `t`.
    fn pixels(&self, t: usize) -> impl Iterator<Item = usize> + '_ {
        let (tx, ty) = (t as u32 % self.across, t as u32 / self.across);
        let (u0, v0) = (tx * TILE, ty * TILE);
        let (u1, v1) = ((u0 + TILE).min(self.width), (v0 + TILE).min(self.height));
        (v0..v1).flat_map(move |v| (u0..u1).map(move |u| (v * self.width + u) as usize))
    }
}

/// Draws `camera`'s frame into `layer` (a fresh [`Layer::empty`] without `reuse`; the
/// camera's last frame with it) and returns the frame.
pub(super) fn draw(
    caster: &impl Caster,
    camera: &Camera,
    appearance: &Appearance,
    light: &Light,
    layer: &mut Layer,
    reuse: Option<&Reuse<'_>>,
    phases: &mut RenderPhases,
) -> RenderedFrame {
    let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
    let n = w as usize * h as usize;
    let pixel = |i: usize| ((i % w as usize) as u32, (i / w as usize) as u32);
    let tiles = Tiles::new(w, h);

    // The tiles to revisit: every one afresh; else where a changed collider's rays or
    // shadow may reach, and the rays of a tie (chosen by the query pipeline's whole
    // tree, so never kept).
    let (ray_tiles, shadow_tiles) = match reuse {
        None => (vec![true; tiles.count()], vec![true; tiles.count()]),
        Some(r) => {
            let mut rays = r.changed.reached_tiles();
            for (i, _) in layer.tied.iter().enumerate().filter(|(_, &t)| t) {
                rays[tiles.of(i)] = true;
            }
            (rays, r.shadow_tiles.to_vec())
        }
    };
    let revisited = |i: usize| {
        let t = tiles.of(i);
        ray_tiles[t] || shadow_tiles[t]
    };

    // Centre rays.
    let clock = Instant::now();
    let mut candidates = Vec::with_capacity(n);
    candidates.extend(
        (0..tiles.count())
            .filter(|&t| ray_tiles[t])
            .flat_map(|t| tiles.pixels(t)),
    );
    // Mapped one to one (a collect of known length), then filtered.
    let retrace: Vec<Option<Option<Surface>>> = candidates
        .par_iter()
        .with_min_len(CHUNK)
        .map(|&i| {
            let (u, v) = pixel(i);
            let (origin, dir) = camera.pixel_ray(u, v);
            if reuse.is_some_and(|r| r.keeps(&layer.centre[i], (u, v), || dir)) {
                return None;
            }
            Some(surface(caster, appearance, (u, v), &origin, &dir))
        })
        .collect();
    let traced: Vec<(usize, Option<Surface>)> = candidates
        .iter()
        .zip(retrace)
        .filter_map(|(&i, s)| Some((i, s?)))
        .collect();
    let mut retraced = vec![false; n];
    for &(i, s) in &traced {
        retraced[i] = true;
        layer.centre[i].surface = s;
    }
    phases.primary_ms += ms_since(clock);
    phases.pixels += n as u64;
    phases.reused_pixels += (n - traced.len()) as u64;

    // Shadow tests: every re-traced surface, and kept ones a changed collider may shade.
    let clock = Instant::now();
    let shadow_jobs: Vec<usize> = traced
        .iter()
        .map(|&(i, _)| i)
        .chain(
            (0..tiles.count())
                .filter(|&t| reuse.is_some() && shadow_tiles[t])
                .flat_map(|t| tiles.pixels(t))
                .filter(|&i| {
                    !retraced[i]
                        && layer.centre[i]
                            .surface
                            .as_ref()
                            .is_some_and(|s| takes_shadow_test(light, s))
                }),
        )
        .collect();
    let lit: Vec<(usize, f64)> = shadow_jobs
        .par_iter()
        .with_min_len(CHUNK)
        .map(|&i| {
            let c = &layer.centre[i];
            let d = match reuse {
                Some(r) if !retraced[i] => r.diffuse(caster, light, c),
                _ => c.surface.as_ref().map_or(0.0, |s| diffuse(caster, light, s)),
            };
            (i, d)
        })
        .collect();
    phases.shadows_ms += ms_since(clock);

    // Shading and depth where the surface or its light changed.
    let clock = Instant::now();
    let extrinsics = camera.extrinsics();
    let mut recoloured = vec![false; n];
    let mut reshaped = vec![false; n];
    for (i, d) in lit {
        if !retraced[i] && d == layer.centre[i].diffuse {
            continue;
        }
        let c = &mut layer.centre[i];
        c.diffuse = d;
        c.rgb = c.surface.as_ref().map_or([0.0; 3], |s| shade(light, s, d));
        recoloured[i] = true;
    }
    for &(i, s) in &traced {
        let (depth, label) = s.as_ref().map_or((0.0, 0), |s| {
            // Camera::depth_of_hit's arithmetic, with the extrinsics computed once.
            ((extrinsics * Point3::from(s.point)).z as f32, s.label)
        });
        if depth != layer.depth[i] || label != layer.labels[i] {
            layer.depth[i] = depth;
            layer.labels[i] = label;
            reshaped[i] = true;
        }
    }
    phases.shading_ms += ms_since(clock);

    // Anti-aliasing: edge pixels get the mean colour of four subpixel rays. A pixel is
    // an edge by its depth and label and its four neighbours'.
    let clock = Instant::now();
    let (depth, labels) = (&layer.depth, &layer.labels);
    let is_edge = |i: usize| {
        let (u, v) = pixel(i);
        let (d, l) = (depth[i], labels[i]);
        [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)].iter().any(|&(du, dv)| {
            let (nu, nv) = (i64::from(u) + du, i64::from(v) + dv);
            if nu < 0 || nv < 0 || nu >= i64::from(w) || nv >= i64::from(h) {
                return false;
            }
            let j = nv as usize * w as usize + nu as usize;
            let (nd, nl) = (depth[j], labels[j]);
            nl != l || (nd - d).abs() > EDGE_DEPTH_JUMP * d.max(nd)
        })
    };
    // Whose edge status may have changed: every pixel afresh; else those whose depth or
    // label changed, and their neighbours.
    let mut recheck = vec![reuse.is_none(); n];
    if reuse.is_some() {
        for i in (0..n).filter(|&i| reshaped[i]) {
            let (u, v) = pixel(i);
            recheck[i] = true;
            if u > 0 {
                recheck[i - 1] = true;
            }
            if u + 1 < w {
                recheck[i + 1] = true;
            }
            if v > 0 {
                recheck[i - w as usize] = true;
            }
            if v + 1 < h {
                recheck[i + w as usize] = true;
            }
        }
    }
    let mut smooth = Vec::new();
    let mut dropped = Vec::new();
    for i in 0..n {
        let was = layer.subsample_index[i] != u32::MAX;
        let now = if recheck[i] { is_edge(i) } else { was };
        if now {
            if !was || revisited(i) {
                smooth.push(i);
            }
        } else {
            if was {
                dropped.push(i);
            }
            if was || recoloured[i] {
                layer.rgb[i] = to_u8(layer.centre[i].rgb);
            }
        }
    }
    let smoothed: Vec<([u8; 3], [Sample; 4])> = smooth
        .par_iter()
        .with_min_len(CHUNK / 8)
        .map(|&i| {
            let (u, v) = pixel(i);
            let cached = reuse.and_then(|r| Some((r, layer.subsamples_of(i)?)));
            let mut sum = [0.0; 3];
            let mut samples = [Sample::default(); 4];
            for (k, (dx, dy)) in SUBSAMPLES.into_iter().enumerate() {
                let ray = || camera.image_ray(f64::from(u) + dx, f64::from(v) + dy);
                let s = match cached {
                    Some((r, subs)) if r.keeps(&subs[k], (u, v), || ray().1) => {
                        r.relight(caster, light, &subs[k])
                    }
                    _ => {
                        let (origin, dir) = ray();
                        trace(caster, appearance, light, (u, v), &origin, &dir)
                    }
                };
                samples[k] = s;
                for (acc, c) in sum.iter_mut().zip(s.rgb) {
                    *acc += c / SUBSAMPLES.len() as f64;
                }
            }
            (to_u8(sum), samples)
        })
        .collect();
    for i in dropped {
        layer.drop_subsamples(i);
    }
    for (&i, (c, samples)) in smooth.iter().zip(smoothed) {
        layer.rgb[i] = c;
        layer.set_subsamples(i, samples);
    }
    // Ties: the centre's, or a subsample's.
    let tied = |s: &Sample| s.surface.is_some_and(|s| s.tied);
    for (i, &rechecked) in recheck.iter().enumerate() {
        if rechecked || revisited(i) {
            layer.tied[i] =
                tied(&layer.centre[i]) || layer.subsamples_of(i).is_some_and(|subs| subs.iter().any(tied));
        }
    }
    layer.compact();
    phases.supersampling_ms += ms_since(clock);
    layer.frame(w, h)
}

/// A camera's frame, kept to draw the next one over, per pixel (row-major): the centre
/// ray's sample, depth, label and final colour, the four subsamples of edge pixels, and
/// whether one of its samples was a tie.
pub(super) struct Layer {
    pub(super) centre: Vec<Sample>,
    pub(super) depth: Vec<f32>,
    pub(super) labels: Vec<u16>,
    pub(super) rgb: Vec<[u8; 3]>,
    /// Per pixel, its place in `subsamples` (`u32::MAX`: not an edge).
    pub(super) subsample_index: Vec<u32>,
    subsamples: Vec<[Sample; 4]>,
    /// How many entries of `subsamples` a pixel points to (the rest are stale).
    live_subsamples: usize,
    pub(super) tied: Vec<bool>,
}

impl Layer {
    /// A frame with nothing drawn: no surfaces, depth 0, label 0, black, no edges.
    pub(super) fn empty(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        Layer {
            centre: vec![Sample::default(); n],
            depth: vec![0.0; n],
            labels: vec![0; n],
            rgb: vec![[0; 3]; n],
            subsample_index: vec![u32::MAX; n],
            subsamples: Vec::new(),
            live_subsamples: 0,
            tied: vec![false; n],
        }
    }

    pub(super) fn subsamples_of(&self, pixel: usize) -> Option<&[Sample; 4]> {
        self.subsamples.get(*self.subsample_index.get(pixel)? as usize)
    }

    pub(super) fn set_subsamples(&mut self, pixel: usize, samples: [Sample; 4]) {
        match self.subsample_index[pixel] {
            u32::MAX => {
                self.subsample_index[pixel] = self.subsamples.len() as u32;
                self.subsamples.push(samples);
                self.live_subsamples += 1;
            }
            k => self.subsamples[k as usize] = samples,
        }
    }

    /// `pixel` is no longer an edge.
    pub(super) fn drop_subsamples(&mut self, pixel: usize) {
        if self.subsample_index[pixel] != u32::MAX {
            self.subsample_index[pixel] = u32::MAX;
            self.live_subsamples -= 1;
        }
    }

    /// Drops the stale subsamples once they outnumber the live ones.
    pub(super) fn compact(&mut self) {
        if self.subsamples.len() <= 2 * self.live_subsamples + 1024 {
            return;
        }
        let mut kept = Vec::with_capacity(self.live_subsamples);
        for index in self.subsample_index.iter_mut().filter(|k| **k != u32::MAX) {
            kept.push(self.subsamples[*index as usize]);
            *index = kept.len() as u32 - 1;
        }
        self.subsamples = kept;
    }

    /// The frame's images.
    pub(super) fn frame(&self, width: u32, height: u32) -> RenderedFrame {
        RenderedFrame {
            depth: Image {
                width,
                height,
                data: self.depth.clone(),
            },
            rgb: Image {
                width,
                height,
                data: self.rgb.clone(),
            },
            labels: Image {
                width,
                height,
                data: self.labels.clone(),
            },
        }
    }
}

/// What a frame drawn over a camera's [`Layer`] must redo: the colliders that changed
/// since the layer, where they were and where they are, and the tiles their shadows may
/// reach. Rays that cannot meet a changed collider keep the layer's sample; its shadow
/// test is redone where a changed collider may shade it.
pub(super) struct Reuse<'r> {
    pub(super) changed: &'r Coverage,
    /// Per tile, whether a surface there may be in a changed collider's shadow.
    pub(super) shadow_tiles: &'r [bool],
    pub(super) eye: Vector3<f64>,
}

impl Reuse<'_> {
    /// Whether the ray through `pixel` along `dir()` meets what it met in the layer: no
    /// changed collider can be on it, and the layer's hit was no tie.
    pub(super) fn keeps(
        &self,
        sample: &Sample,
        pixel: (u32, u32),
        dir: impl FnOnce() -> Vector3<f64>,
    ) -> bool {
        !sample.surface.is_some_and(|s| s.tied)
            && (self.changed.tile_is_empty(pixel) || !self.changed.ray_may_meet(pixel, &self.eye, &dir()))
    }

    /// The direct light on a layer's sample now: the layer's, unless a changed
    /// collider may stand between it and the light.
    pub(super) fn diffuse(&self, caster: &impl Caster, light: &Light, sample: &Sample) -> f64 {
        match &sample.surface {
            Some(s)
                if super::takes_shadow_test(light, s)
                    && self.changed.may_shade(&(s.point + s.normal * 1e-3)) =>
            {
                diffuse(caster, light, s)
            }
            _ => sample.diffuse,
        }
    }

    /// A layer's sample as it is now.
    pub(super) fn relight(&self, caster: &impl Caster, light: &Light, sample: &Sample) -> Sample {
        let diffuse = self.diffuse(caster, light, sample);
        match &sample.surface {
            Some(s) if diffuse != sample.diffuse => Sample {
                surface: sample.surface,
                diffuse,
                rgb: shade(light, s, diffuse),
            },
            _ => *sample,
        }
    }
}
