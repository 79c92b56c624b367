//! A ray-cast renderer over the physics scene: depth (camera z, metres), RGB with
//! Lambert shading, ambient light and shadows, and a per-pixel part label, for any
//! [`Camera`]. Around the physics scene stands an optional room (a tiled floor and
//! plaster walls, analytic planes, label 0), large surfaces may carry a mild procedural
//! texture, and pixels on an edge (a label change or a depth jump to a neighbour) are
//! supersampled 2 x 2 for their colour (depth and labels stay the centre ray's, so masks
//! and point clouds are exact). Rays find their colliders through per-frame bins
//! ([`bins`]) instead of the physics world's BVH, with the same shape tests, so the
//! pixels are the ones rapier's query pipeline gives. Pixels are rendered in parallel
//! with rayon; every pixel is a pure function of the scene, so the images do not depend
//! on the thread count.

use std::time::Instant;

use nrvlm_core::time::ms_since;

use nalgebra::{Point3, Vector3};
use rapier3d::prelude::*;
use rustc_hash::FxHashMap;

mod bins;
mod cache;
mod footprint;
mod passes;
use bins::Bins;
pub use cache::Renderer;
use passes::Layer;

use crate::camera::{Camera, Image};
use crate::convert::{from_vector, to_vector};

/// A procedural surface pattern, a colour multiplier from the hit point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Texture {
    /// Wood grain running along y.
    Wood,
    /// 0.5 m tiles with darker grout.
    Tiles,
    /// Faint blotches.
    Plaster,
}

impl Texture {
    fn factor(self, p: &Vector3<f64>) -> f64 {
        match self {
            Texture::Wood => {
                let grain = (140.0 * p.x + 1.5 * (9.0 * p.y).sin() + 0.6 * (31.0 * p.y).sin()).sin();
                let board = ((p.x / 0.2).floor() * 1.7).sin();
                0.96 + 0.025 * grain + 0.015 * board
            }
            Texture::Tiles => {
                let (fx, fy) = ((p.x / 0.5).rem_euclid(1.0), (p.y / 0.5).rem_euclid(1.0));
                if fx < 0.02 || fy < 0.02 {
                    0.7
                } else if ((p.x / 0.5).floor() + (p.y / 0.5).floor()).rem_euclid(2.0) < 1.0 {
                    1.0
                } else {
                    0.92
                }
            }
            Texture::Plaster => {
                let blotch = (7.0 * p.x + 3.0 * p.z).sin() * (5.0 * p.y - 4.0 * p.z).sin();
                0.97 + 0.03 * blotch
            }
        }
    }
}

/// Colour, part label and texture of each collider; unlisted colliders are grey, label 0.
#[derive(Clone, Debug, Default)]
pub struct Appearance {
    parts: FxHashMap<ColliderHandle, ([u8; 3], u16)>,
    textures: FxHashMap<ColliderHandle, Texture>,
    /// The room around the scene (none: a black void).
    pub room: Option<Room>,
}

impl Appearance {
    pub fn set(&mut self, collider: ColliderHandle, color: [u8; 3], label: u16) {
        self.parts.insert(collider, (color, label));
    }

    /// Gives `collider`'s surface a texture.
    pub fn set_texture(&mut self, collider: ColliderHandle, texture: Texture) {
        self.textures.insert(collider, texture);
    }

    /// The part label of `collider` (0 when it has none).
    pub fn label_of(&self, collider: ColliderHandle) -> u16 {
        self.of(collider).1
    }

    fn of(&self, collider: ColliderHandle) -> ([u8; 3], u16) {
        self.parts.get(&collider).copied().unwrap_or(([150, 150, 150], 0))
    }
}

/// A box-shaped room without a ceiling: a floor plane and four walls (world frame, m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Room {
    pub floor_z: f64,
    /// Walls at x = min, x = max, y = -half_width, y = +half_width.
    pub x: [f64; 2],
    pub half_width: f64,
    pub floor_color: [u8; 3],
    pub wall_color: [u8; 3],
}

impl Default for Room {
    fn default() -> Self {
        Room {
            floor_z: -0.76,
            x: [-1.2, 2.0],
            half_width: 1.8,
            floor_color: [118, 108, 98],
            wall_color: [196, 192, 182],
        }
    }
}

impl Room {
    /// No ray from `origin` meets the room nearer than this: the distance to its nearest
    /// plane (at most 0 from outside).
    fn nearest_possible(&self, origin: &Vector3<f64>) -> f64 {
        [
            origin.z - self.floor_z,
            origin.x - self.x[0],
            self.x[1] - origin.x,
            origin.y + self.half_width,
            self.half_width - origin.y,
        ]
        .into_iter()
        .fold(f64::INFINITY, f64::min)
    }

    /// The nearest room surface along a ray: distance, normal, colour, texture.
    fn hit(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
    ) -> Option<(f64, Vector3<f64>, [u8; 3], Texture)> {
        let mut best: Option<(f64, Vector3<f64>, [u8; 3], Texture)> = None;
        let mut consider = |t: f64, normal: Vector3<f64>, color: [u8; 3], texture: Texture| {
            if t > 0.0 && best.is_none_or(|b| t < b.0) {
                best = Some((t, normal, color, texture));
            }
        };
        if dir.z < 0.0 {
            consider(
                (self.floor_z - origin.z) / dir.z,
                Vector3::z(),
                self.floor_color,
                Texture::Tiles,
            );
        }
        for (axis, plane, normal) in [
            (0, self.x[0], Vector3::x()),
            (0, self.x[1], -Vector3::x()),
            (1, -self.half_width, Vector3::y()),
            (1, self.half_width, -Vector3::y()),
        ] {
            if dir[axis].abs() > 1e-9 {
                let t = (plane - origin[axis]) / dir[axis];
                let z = origin.z + dir.z * t;
                if z > self.floor_z {
                    consider(t, normal, self.wall_color, Texture::Plaster);
                }
            }
        }
        best
    }
}

/// Lighting of a render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Light {
    /// Direction the light travels (world frame).
    pub direction: Vector3<f64>,
    pub ambient: f64,
    pub shadows: bool,
}

impl Default for Light {
    fn default() -> Self {
        Light {
            direction: Vector3::new(-0.3, 0.2, -1.0).normalize(),
            ambient: 0.35,
            shadows: true,
        }
    }
}

/// One camera's images. Pixels that see nothing have depth 0, black colour and label 0.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderedFrame {
    pub depth: Image<f32>,
    pub rgb: Image<[u8; 3]>,
    pub labels: Image<u16>,
}

/// Farthest distance a camera ray looks (m).
const MAX_DISTANCE: f32 = 10.0;
/// A depth jump to a neighbour beyond this share of the depth marks an edge pixel.
const EDGE_DEPTH_JUMP: f32 = 0.04;
/// Subpixel offsets of the supersampled colour (a 2 x 2 ordered grid).
const SUBSAMPLES: [(f64, f64); 4] = [(0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.75, 0.75)];
/// Pixels per parallel work item in the per-pixel passes.
const CHUNK: usize = 256;

/// Where rays find colliders: the frame's binned colliders ([`Bins`]), or, as the
/// reference the tests compare with, rapier's query pipeline.
trait Caster: Sync {
    /// The nearest collider along a camera ray through pixel `pixel`, as
    /// `QueryPipeline::cast_ray_and_get_normal(ray, max_toi, true)` finds it.
    fn nearest(&self, pixel: (u32, u32), ray: &Ray, dir: &Vector3<f64>, max_toi: f32) -> Nearest;
    /// Whether the ray from `from` toward the light hits anything, as
    /// `QueryPipeline::cast_ray(ray, max_toi, true).is_some()` decides it.
    ///
    /// `leaving` is the collider whose surface the ray starts 1 mm above, heading away
    /// from it (toward the light, which that surface faces).
    fn occluded(&self, from: &Vector3<f64>, ray: &Ray, max_toi: f32, leaving: Option<ColliderHandle>)
        -> bool;
}

/// What a camera ray meets first.
struct Nearest {
    hit: Option<(ColliderHandle, RayIntersection)>,
    /// Two colliders were met at exactly that distance, and the query pipeline's walk
    /// of its tree chose between them (see [`Bins::nearest`]).
    tied: bool,
}

/// What a camera ray meets first: a collider or the room.
#[derive(Clone, Copy)]
struct Surface {
    point: Vector3<f64>,
    normal: Vector3<f64>,
    color: [u8; 3],
    label: u16,
    texture: Option<Texture>,
    /// The collider met (none: the room, which takes no shadows: it is far from what
    /// casts them).
    collider: Option<ColliderHandle>,
    /// Chosen by the query pipeline between colliders met at the same distance: a choice
    /// that depends on its whole tree, so a later frame does not reuse it.
    tied: bool,
}

fn surface(
    caster: &impl Caster,
    appearance: &Appearance,
    pixel: (u32, u32),
    origin: &Point3<f64>,
    dir: &Vector3<f64>,
) -> Option<Surface> {
    let ray = Ray::new(to_vector(&origin.coords), to_vector(dir));
    let Nearest { hit, tied } = caster.nearest(pixel, &ray, dir, MAX_DISTANCE);
    // The room matters only where it may be nearer than the hit.
    let room = appearance
        .room
        .filter(|r| {
            hit.is_none_or(|(_, h)| f64::from(h.time_of_impact) >= r.nearest_possible(&origin.coords))
        })
        .and_then(|r| r.hit(&origin.coords, dir));
    let (t, normal, color, label, texture, collider) = match (hit, room) {
        (Some((collider, hit)), room) if room.is_none_or(|r| f64::from(hit.time_of_impact) < r.0) => {
            let (color, label) = appearance.of(collider);
            (
                f64::from(hit.time_of_impact),
                from_vector(hit.normal).normalize(),
                color,
                label,
                appearance.textures.get(&collider).copied(),
                Some(collider),
            )
        }
        (_, Some((t, normal, color, texture))) => (t, normal, color, 0, Some(texture), None),
        _ => return None,
    };
    Some(Surface {
        point: origin.coords + dir * t,
        normal,
        color,
        label,
        texture,
        collider,
        // Only a collider's hit can be a tie (the room wins outright).
        tied: tied && collider.is_some(),
    })
}

/// The direct light a surface gets: the cosine to the light, 0 in shadow.
fn diffuse(caster: &impl Caster, light: &Light, s: &Surface) -> f64 {
    let to_light = -light.direction.normalize();
    let diffuse = s.normal.dot(&to_light).max(0.0);
    if light.shadows && s.collider.is_some() && diffuse > 0.0 {
        let from = s.point + s.normal * 1e-3;
        let shadow = Ray::new(to_vector(&from), to_vector(&to_light));
        if caster.occluded(&from, &shadow, MAX_DISTANCE, s.collider) {
            return 0.0;
        }
    }
    diffuse
}

/// Linear colour of a surface with `diffuse` light.
fn shade(light: &Light, s: &Surface, diffuse: f64) -> [f64; 3] {
    let shade =
        (light.ambient + (1.0 - light.ambient) * diffuse) * s.texture.map_or(1.0, |x| x.factor(&s.point));
    s.color.map(|c| f64::from(c) * shade)
}

fn to_u8(rgb: [f64; 3]) -> [u8; 3] {
    rgb.map(channel_to_u8)
}

#[inline]
fn channel_to_u8(c: f64) -> u8 {
    crate::convert::round_clamped(c, 255) as u8
}

/// Whether a surface's direct light comes from a shadow test: a collider's surface that
/// faces the light (anything else gets the cosine alone).
fn takes_shadow_test(light: &Light, s: &Surface) -> bool {
    light.shadows && s.collider.is_some() && s.normal.dot(&-light.direction.normalize()) > 0.0
}

/// Wall time of each pass of a render (ms), summed over the renders it was given to.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RenderPhases {
    /// Projecting every collider's box onto the image and across the light.
    pub binning_ms: f64,
    /// One camera ray per pixel.
    pub primary_ms: f64,
    /// One shadow ray per lit pixel.
    pub shadows_ms: f64,
    /// Lambert shading, ambient light and textures; depth.
    pub shading_ms: f64,
    /// Finding edge pixels and their four subpixel rays (each with its shadow ray).
    pub supersampling_ms: f64,
    /// Comparing the colliders with those of the camera's last frame ([`Renderer`]).
    pub changes_ms: f64,
    /// Pixels rendered, and how many of them came from the camera's last frame.
    pub pixels: u64,
    pub reused_pixels: u64,
}

impl RenderPhases {
    pub fn total_ms(&self) -> f64 {
        self.binning_ms
            + self.primary_ms
            + self.shadows_ms
            + self.shading_ms
            + self.supersampling_ms
            + self.changes_ms
    }

    /// Adds `other`'s times to these.
    pub fn add(&mut self, other: &RenderPhases) {
        self.binning_ms += other.binning_ms;
        self.primary_ms += other.primary_ms;
        self.shadows_ms += other.shadows_ms;
        self.shading_ms += other.shading_ms;
        self.supersampling_ms += other.supersampling_ms;
        self.changes_ms += other.changes_ms;
        self.pixels += other.pixels;
        self.reused_pixels += other.reused_pixels;
    }
}

/// Renders `camera`'s view of the world.
pub fn render(
    world: &PhysicsWorld,
    camera: &Camera,
    appearance: &Appearance,
    light: &Light,
) -> RenderedFrame {
    render_timed(world, camera, appearance, light, &mut RenderPhases::default())
}

/// [`render`], adding each pass's wall time to `phases`.
pub fn render_timed(
    world: &PhysicsWorld,
    camera: &Camera,
    appearance: &Appearance,
    light: &Light,
    phases: &mut RenderPhases,
) -> RenderedFrame {
    let clock = Instant::now();
    let bins = Bins::of_world(world, camera, &light.direction);
    phases.binning_ms += ms_since(clock);
    render_afresh(&bins, camera, appearance, light, phases)
}

/// Every pixel of `camera`'s frame, traced through `caster`.
fn render_afresh(
    caster: &impl Caster,
    camera: &Camera,
    appearance: &Appearance,
    light: &Light,
    phases: &mut RenderPhases,
) -> RenderedFrame {
    let mut layer = Layer::empty(camera.intrinsics.width, camera.intrinsics.height);
    passes::draw(caster, camera, appearance, light, &mut layer, None, phases)
}

/// What one ray gives: the surface it meets, the direct light there, its linear colour.
#[derive(Clone, Copy, Default)]
struct Sample {
    surface: Option<Surface>,
    diffuse: f64,
    rgb: [f64; 3],
}

fn trace(
    caster: &impl Caster,
    appearance: &Appearance,
    light: &Light,
    pixel: (u32, u32),
    origin: &Point3<f64>,
    dir: &Vector3<f64>,
) -> Sample {
    let surface = surface(caster, appearance, pixel, origin, dir);
    let diffuse = surface.as_ref().map_or(0.0, |s| diffuse(caster, light, s));
    Sample {
        surface,
        diffuse,
        rgb: surface.as_ref().map_or([0.0; 3], |s| shade(light, s, diffuse)),
    }
}

/// The query pipeline as a caster: what the renderer traced through before it had bins
/// (the tests' reference, and the bench's baseline).
struct Pipeline<'a>(&'a PhysicsWorld);

impl Caster for Pipeline<'_> {
    fn nearest(&self, _: (u32, u32), ray: &Ray, _: &Vector3<f64>, max_toi: f32) -> Nearest {
        Nearest {
            hit: bins::query_pipeline(self.0).cast_ray_and_get_normal(ray, max_toi, true),
            tied: false,
        }
    }

    fn occluded(&self, _: &Vector3<f64>, ray: &Ray, max_toi: f32, _: Option<ColliderHandle>) -> bool {
        bins::query_pipeline(self.0)
            .cast_ray(ray, max_toi, true)
            .is_some()
    }
}

/// [`render_timed`] with every ray cast through rapier's query pipeline, as the renderer
/// did before its bins: the same pixels, slower; `nrvlm-sim bench`'s baseline.
pub fn render_through_pipeline(
    world: &PhysicsWorld,
    camera: &Camera,
    appearance: &Appearance,
    light: &Light,
    phases: &mut RenderPhases,
) -> RenderedFrame {
    render_afresh(&Pipeline(world), camera, appearance, light, phases)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use nalgebra::Point3;

    /// A floor and a 20 cm cube at the origin, seen from 1 m above along -z.
    fn scene() -> (PhysicsWorld, ColliderHandle, ColliderHandle, Camera) {
        let mut w = PhysicsWorld::new();
        let floor = w.insert_body(RigidBodyBuilder::fixed());
        let floor_c = w.colliders.insert_with_parent(
            ColliderBuilder::cuboid(2.0, 2.0, 0.01).translation(Vector::new(0.0, 0.0, -0.01)),
            floor,
            &mut w.bodies,
        );
        let cube = w.insert_body(RigidBodyBuilder::fixed().translation(Vector::new(0.0, 0.0, 0.1)));
        let cube_c =
            w.colliders
                .insert_with_parent(ColliderBuilder::cuboid(0.1, 0.1, 0.1), cube, &mut w.bodies);
        w.step();
        let cam = Camera::look_at(
            "top",
            Intrinsics::from_fov(64, 64, 60f64.to_radians()),
            Point3::new(0.0, 0.0, 1.0),
            Point3::origin(),
            Vector3::x(),
        );
        (w, floor_c, cube_c, cam)
    }

    #[test]
    fn depth_labels_and_background() {
        let (w, floor, cube, cam) = scene();
        let mut look = Appearance::default();
        look.set(floor, [200, 200, 200], 1);
        look.set(cube, [200, 40, 40], 2);
        let f = render(&w, &cam, &look, &Light::default());
        // The centre pixel sees the cube's top face at z = 0.2: depth 0.8.
        assert!(
            (f64::from(*f.depth.get(32, 32)) - 0.8).abs() < 2e-3,
            "{}",
            f.depth.get(32, 32)
        );
        assert_eq!(*f.labels.get(32, 32), 2);
        assert_eq!(*f.labels.get(2, 2), 1);
        assert!((f64::from(*f.depth.get(2, 2)) - 1.0).abs() < 2e-3);
        // Looking up at the sky there is nothing.
        let up = Camera::look_at(
            "up",
            cam.intrinsics,
            Point3::new(0.0, 0.0, 1.0),
            Point3::new(0.0, 0.0, 2.0),
            Vector3::x(),
        );
        let sky = render(&w, &up, &look, &Light::default());
        assert!(sky.depth.data.iter().all(|&d| d == 0.0) && sky.labels.data.iter().all(|&l| l == 0));
    }

    #[test]
    fn lit_faces_are_brighter_and_shadows_darken_the_floor() {
        let (w, floor, cube, cam) = scene();
        let mut look = Appearance::default();
        look.set(floor, [200, 200, 200], 1);
        look.set(cube, [200, 200, 200], 2);
        // Light straight down: the cube's top is fully lit; the floor under its shadow is not.
        let light = Light {
            direction: -Vector3::z(),
            ambient: 0.3,
            shadows: true,
        };
        let f = render(&w, &cam, &look, &light);
        assert_eq!(f.rgb.get(32, 32)[0], 200);
        // A light from the side: the floor right next to the cube, away from the light, is shaded.
        let side = Light {
            direction: Vector3::new(1.0, 0.0, -0.5).normalize(),
            ..light
        };
        let g = render(&w, &cam, &look, &side);
        // With up = world x, image rows run toward world -x: the shadow (cast toward +x)
        // lies in the upper half of column 32, the lit floor in the lower half.
        let lit_floor = g.rgb.get(32, 60)[0];
        let shaded = (0..32)
            .filter(|&v| *g.labels.get(32, v) == 1)
            .map(|v| g.rgb.get(32, v)[0])
            .min()
            .unwrap();
        assert!(shaded < lit_floor, "shadow {shaded} vs lit {lit_floor}");
        assert_eq!(shaded, (200.0f64 * 0.3).round() as u8);
    }

    #[test]
    fn fused_depth_lands_on_the_surfaces_it_came_from() {
        use crate::camera::{fuse_point_cloud, SceneBounds, View};
        let (w, floor, cube, top) = scene();
        let mut look = Appearance::default();
        look.set(floor, [200, 200, 200], 1);
        look.set(cube, [200, 40, 40], 2);
        let oblique = Camera::look_at(
            "oblique",
            top.intrinsics,
            Point3::new(0.8, -0.6, 0.7),
            Point3::new(0.0, 0.0, 0.1),
            Vector3::z(),
        );
        let frames: Vec<RenderedFrame> = [&top, &oblique]
            .iter()
            .map(|c| render(&w, c, &look, &Light::default()))
            .collect();
        let views: Vec<View> = [&top, &oblique]
            .iter()
            .zip(&frames)
            .map(|(c, f)| View {
                camera: c,
                depth: &f.depth,
                rgb: &f.rgb,
                labels: &f.labels,
            })
            .collect();
        let bounds = SceneBounds {
            min: [-1.0, -1.0, -0.05],
            max: [1.0, 1.0, 1.0],
        };
        let cloud = fuse_point_cloud(&views, &bounds);
        assert!(cloud.len() > 2000);
        for (p, &label) in cloud.points.iter().zip(&cloud.labels) {
            match label {
                // Floor points at z = 0; cube points on its surface (|x|, |y| <= 0.1, z <= 0.2).
                1 => assert!(p[2].abs() < 3e-3, "floor point {p:?}"),
                2 => assert!(
                    p[0].abs() < 0.103 && p[1].abs() < 0.103 && p[2] > -3e-3 && p[2] < 0.203,
                    "cube point {p:?}"
                ),
                other => panic!("unexpected label {other}"),
            }
        }
    }

    #[test]
    fn channel_to_u8_rounds_as_round_then_clamp() {
        let reference = |c: f64| c.round().clamp(0.0, 255.0) as u8;
        let depth_mm = |c: f64| (c * 257.0).round().clamp(0.0, 65535.0) as u32;
        let mut values = vec![
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -0.0,
            0.0,
            0.5,
            -0.5,
            254.5,
            255.0,
        ];
        values.extend([
            0.49999999999999994,
            254.49999999999997,
            1e-300,
            255.00000000000003,
            1e9,
        ]);
        for k in 0..=2600 {
            let c = f64::from(k) / 10.0 - 1.0;
            values.extend([c, c.next_up(), c.next_down(), c + 0.05]);
        }
        let mut state = 1u64;
        for _ in 0..100_000 {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            values.push((state >> 11) as f64 / (1u64 << 53) as f64 * 300.0 - 20.0);
        }
        for c in values {
            assert_eq!(channel_to_u8(c), reference(c), "{c:?}");
            assert_eq!(
                crate::convert::round_clamped(c * 257.0, 65535),
                depth_mm(c),
                "{c:?} x 257"
            );
        }
    }

    #[test]
    fn rendering_is_deterministic() {
        let (w, _, _, cam) = scene();
        let look = Appearance::default();
        assert_eq!(
            render(&w, &cam, &look, &Light::default()),
            render(&w, &cam, &look, &Light::default())
        );
    }
}
