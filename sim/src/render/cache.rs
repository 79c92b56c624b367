//! Rendering the frames of one episode: a camera that stays put redraws only where
//! something changed since its last frame ([`Renderer`]; the kept frame is a [`Layer`],
//! a frame drawn over it a [`Reuse`]).
//!
//! The fixed cameras see mostly the room, the table and objects at rest, which do not
//! change from tick to tick. A [`Renderer`] keeps each resting camera's last frame as a
//! [`Layer`] (per pixel: what the ray met, the light there, the colour; the subsamples
//! of edge pixels) with the state of every collider then, and the next frame is drawn
//! over it in place ([`super::passes::draw`]). That frame re-tests only the rays of the
//! tiles a changed collider's box reaches (where it was, or where it is now) and redoes
//! the shadow test only in the tiles its shadow volume covers, where such a box may
//! stand between a surface and the light; every other pixel keeps the layer's sample.
//! That is exact, not an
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
use super::footprint::shadow_tiles;
use super::passes::{draw, Layer, Reuse};
use super::{Appearance, Light, RenderPhases, RenderedFrame, Room, Texture, MAX_DISTANCE};
use crate::camera::Camera;

/// How far a shadow ray looks (m), with a margin for its f32 arithmetic.
const SHADOW_REACH: f64 = MAX_DISTANCE as f64 + 0.5;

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
            let changed: Vec<_> = changed.iter().map(Bounds::extent).collect();
            let scene: Vec<_> = states.iter().map(|s| s.bounds.extent()).collect();
            shadow_tiles(&changed, &scene, camera, &light.direction, SHADOW_REACH)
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
        // A resting camera (and only one) has a reuse: its last frame is drawn over.
        let mut layer = match resting {
            Some(i) => std::mem::replace(&mut self.cameras[i].layer, Layer::empty(0, 0)),
            None => Layer::empty(camera.intrinsics.width, camera.intrinsics.height),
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
