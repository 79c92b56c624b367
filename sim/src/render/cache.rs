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

use super::bins::{pipeline_colliders, Bins, Bounds, Coverage};
use nalgebra::Vector3;

use super::{
    diffuse, render_with, shade, Appearance, Caster, Light, RenderPhases, RenderedFrame, Room, Sample,
    Texture,
};
use crate::camera::Camera;

/// A frame kept for reuse, per pixel: the centre ray's sample and depth, and the four
/// subsamples of the pixels that were edges.
pub(super) struct Layer {
    pub(super) centre: Vec<Sample>,
    pub(super) depth: Vec<f32>,
    /// Per pixel, its place in `subsamples` (`u32::MAX`: not an edge).
    pub(super) subsample_index: Vec<u32>,
    pub(super) subsamples: Vec<[Sample; 4]>,
}

impl Layer {
    pub(super) fn subsamples_of(&self, pixel: usize) -> Option<&[Sample; 4]> {
        self.subsamples.get(*self.subsample_index.get(pixel)? as usize)
    }
}

/// A frame drawn over the [`Layer`] of an earlier frame of the same camera: rays that
/// cannot meet a changed collider (where it was, nor where it is) take the layer's
/// sample, its shadow test redone where a changed collider may shade it.
pub(super) struct Reuse<'r> {
    pub(super) layer: &'r Layer,
    /// The colliders that changed since the layer, where they were and where they are.
    pub(super) changed: &'r Coverage,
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
            Some(s) if self.changed.may_shade(&(s.point + s.normal * 1e-3)) => diffuse(caster, light, s),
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
        let changed = resting.map(|i| {
            Coverage::new(
                changed_bounds(&self.cameras[i].colliders, &states),
                camera,
                &light.direction,
            )
        });
        phases.changes_ms += ms_since(clock);

        let clock = Instant::now();
        let bounds = states.iter().map(|s| s.bounds).collect();
        let colliders = colliders.into_iter().map(|(h, c, _)| (h, c)).collect();
        let bins = Bins::new(world, colliders, bounds, camera, &light.direction);
        phases.binning_ms += ms_since(clock);
        let reuse = resting.zip(changed.as_ref()).map(|(i, changed)| Reuse {
            layer: &self.cameras[i].layer,
            changed,
            eye: camera.pose.translation.vector,
        });
        let (frame, layer) = render_with(&bins, camera, appearance, light, reuse.as_ref(), true, phases);
        let state = CameraState {
            camera: camera.clone(),
            light: *light,
            room: appearance.room,
            colliders: states,
            layer: layer.expect("a captured frame has its layer"),
        };
        match at {
            Some(i) => self.cameras[i] = state,
            None => self.cameras.push(state),
        }
        frame
    }
}
