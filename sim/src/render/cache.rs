//! Rendering the frames of one episode: a camera that stays put redraws only where
//! something changed since its last frame ([`Renderer`]; the kept frame is a [`Layer`],
//! a frame drawn over it a [`Reuse`]).
//!
//! The fixed cameras see mostly the room, the table and objects at rest, which do not
//! change from tick to tick. A [`Renderer`] keeps each resting camera's last frame as a
//! [`Layer`] (per pixel: what the ray met, the light there, the colour; the subsamples
//! of edge pixels) with the state of every collider then. The next frame traces only
//! the pixels whose tile a changed collider's box reaches (where it was, or where it is
//! now) and redoes the shadow test only where such a box may stand between a surface
//! and the light; every other pixel takes the layer's sample. That is exact, not an
//! approximation: such a ray meets the same colliders in the same places, and the
//! nearest hit and the shadow test depend only on which colliders can be met
//! ([`super::bins::Bins::nearest`]). A collider changes when its pose, colour, label or
//! texture does, or when it appears or disappears; a change of light, room or camera
//! pose starts the camera afresh.

use std::time::Instant;

use nrvlm_core::time::ms_since;
use rapier3d::parry::bounding_volume::Aabb;
use rapier3d::prelude::*;

use super::bins::{pipeline_colliders, shadow_tiles, Bins, Bounds, Coverage};
use nalgebra::Vector3;

use super::passes::draw;
use super::{
    diffuse, shade, Appearance, Caster, Light, RenderPhases, RenderedFrame, Room, Sample, Texture,
    MAX_DISTANCE,
};
use crate::camera::{Camera, Image};

/// How far a shadow ray looks (m), with a margin for its f32 arithmetic.
const SHADOW_REACH: f64 = MAX_DISTANCE as f64 + 0.5;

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

/// What a collider's pixels depend on.
#[derive(Clone, Debug, PartialEq)]
struct ColliderState {
    handle: ColliderHandle,
    pose: [f32; 7],
    look: ([u8; 3], u16),
    texture: Option<Texture>,
    bounds: Bounds,
}

fn collider_states(
    colliders: &[(ColliderHandle, &Collider, Aabb)],
    appearance: &Appearance,
) -> Vec<ColliderState> {
    colliders
        .iter()
        .map(|(handle, collider, aabb)| {
            let handle = *handle;
            let p = collider.position();
            let (t, r) = (p.translation, p.rotation);
            ColliderState {
                handle,
                pose: [t.x, t.y, t.z, r.x, r.y, r.z, r.w],
                look: appearance.of(handle),
                texture: appearance.textures.get(&handle).copied(),
                bounds: Bounds::of(collider, aabb),
            }
        })
        .collect()
}

/// The bounds of the colliders that differ between two states (both sorted by handle):
/// changed ones where they were and where they are, added and removed ones.
fn changed_bounds(before: &[ColliderState], now: &[ColliderState]) -> Vec<Bounds> {
    let mut boxes = Vec::new();
    let (mut i, mut j) = (0, 0);
    while i < before.len() || j < now.len() {
        let key = |s: &ColliderState| s.handle.into_raw_parts();
        match (before.get(i), now.get(j)) {
            (Some(a), Some(b)) if key(a) == key(b) => {
                if a != b {
                    boxes.push(a.bounds);
                    boxes.push(b.bounds);
                }
                i += 1;
                j += 1;
            }
            (Some(a), Some(b)) if key(a) < key(b) => {
                boxes.push(a.bounds);
                i += 1;
            }
            (Some(a), None) => {
                boxes.push(a.bounds);
                i += 1;
            }
            (_, Some(b)) => {
                boxes.push(b.bounds);
                j += 1;
            }
            (None, None) => unreachable!("the loop runs while either list has items"),
        }
    }
    boxes
}

/// One camera's last frame and the state it was rendered in.
struct CameraState {
    camera: Camera,
    light: Light,
    room: Option<Room>,
    colliders: Vec<ColliderState>,
    layer: Layer,
}

/// Renders the frames of one scene, each resting camera redrawing only what changed
/// since its last frame. Gives exactly the pixels of [`super::render`]; keep one per
/// episode (it holds the last frame of each camera name).
#[derive(Default)]
pub struct Renderer {
    cameras: Vec<CameraState>,
}

impl Renderer {
    pub fn new() -> Self {
        Renderer::default()
    }

    /// Renders `camera`'s view, adding each pass's wall time to `phases`.
    pub fn render(
        &mut self,
        world: &PhysicsWorld,
        camera: &Camera,
        appearance: &Appearance,
        light: &Light,
        phases: &mut RenderPhases,
    ) -> RenderedFrame {
        let clock = Instant::now();
        let colliders = pipeline_colliders(world);
        let states = collider_states(&colliders, appearance);
        let at = self.cameras.iter().position(|c| c.camera.name == camera.name);
        let resting = at.filter(|&i| {
            let c = &self.cameras[i];
            c.camera == *camera && c.light == *light && c.room == appearance.room
        });
        let changed_bounds = resting.map(|i| changed_bounds(&self.cameras[i].colliders, &states));
        let shadows = changed_bounds.as_ref().map(|changed| {
            let scene: Vec<Bounds> = states.iter().map(|s| s.bounds).collect();
            shadow_tiles(changed, &scene, camera, &light.direction, SHADOW_REACH)
        });
        let changed = changed_bounds.map(|changed| Coverage::new(changed, camera, &light.direction));
        phases.changes_ms += ms_since(clock);

        let clock = Instant::now();
        let bounds = states.iter().map(|s| s.bounds).collect();
        let colliders = colliders.into_iter().map(|(h, c, _)| (h, c)).collect();
        let bins = Bins::new(world, colliders, bounds, camera, &light.direction);
        phases.binning_ms += ms_since(clock);
        let reuse = changed
            .as_ref()
            .zip(shadows.as_deref())
            .map(|(changed, shadow_tiles)| Reuse {
                changed,
                shadow_tiles,
                eye: camera.pose.translation.vector,
            });
        let mut layer = match (resting, reuse.is_some()) {
            (Some(i), true) => std::mem::replace(&mut self.cameras[i].layer, Layer::empty(0, 0)),
            _ => Layer::empty(camera.intrinsics.width, camera.intrinsics.height),
        };
        let frame = draw(
            &bins,
            camera,
            appearance,
            light,
            &mut layer,
            reuse.as_ref(),
            phases,
        );
        let state = CameraState {
            camera: camera.clone(),
            light: *light,
            room: appearance.room,
            colliders: states,
            layer,
        };
        match at {
            Some(i) => self.cameras[i] = state,
            None => self.cameras.push(state),
        }
        frame
    }
}
