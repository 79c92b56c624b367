//! A ray-cast renderer over the physics scene: depth (camera z, metres), RGB with
//! Lambert shading, ambient light and shadows, and a per-pixel part label, for any
//! [`Camera`]. Around the physics scene stands an optional room (a tiled floor and
//! plaster walls, analytic planes, label 0), large surfaces may carry a mild procedural
//! texture, and pixels on an edge (a label change or a depth jump to a neighbour) are
//! supersampled 2 x 2 for their colour (depth and labels stay the centre ray's, so masks
//! and point clouds are exact). Rows are rendered in parallel with rayon; every pixel is
//! a pure function of the scene, so the images do not depend on the thread count.

use nalgebra::{Point3, Vector3};
use rapier3d::prelude::*;
use rayon::prelude::*;
use rustc_hash::FxHashMap;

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

/// What one ray sees: distance along it (0: nothing), linear colour, label.
struct Sample {
    t: f64,
    rgb: [f64; 3],
    label: u16,
}

fn trace(
    query: &QueryPipeline<'_>,
    appearance: &Appearance,
    light: &Light,
    origin: &Point3<f64>,
    dir: &Vector3<f64>,
) -> Sample {
    let to_light = -light.direction.normalize();
    let ray = Ray::new(to_vector(&origin.coords), to_vector(dir));
    let hit = query.cast_ray_and_get_normal(&ray, MAX_DISTANCE, true);
    let room = appearance.room.and_then(|r| r.hit(&origin.coords, dir));
    let (t, normal, color, label, texture, cast_shadow) = match (hit, room) {
        (Some((collider, hit)), room) if room.is_none_or(|r| f64::from(hit.time_of_impact) < r.0) => {
            let (color, label) = appearance.of(collider);
            (
                f64::from(hit.time_of_impact),
                from_vector(hit.normal).normalize(),
                color,
                label,
                appearance.textures.get(&collider).copied(),
                true,
            )
        }
        // The room takes no shadows: it is far from what casts them.
        (_, Some((t, normal, color, texture))) => (t, normal, color, 0, Some(texture), false),
        _ => {
            return Sample {
                t: 0.0,
                rgb: [0.0; 3],
                label: 0,
            }
        }
    };
    let point = origin.coords + dir * t;
    let mut diffuse = normal.dot(&to_light).max(0.0);
    if light.shadows && cast_shadow && diffuse > 0.0 {
        let from = point + normal * 1e-3;
        let shadow = Ray::new(to_vector(&from), to_vector(&to_light));
        if query.cast_ray(&shadow, MAX_DISTANCE, true).is_some() {
            diffuse = 0.0;
        }
    }
    let shade = (light.ambient + (1.0 - light.ambient) * diffuse) * texture.map_or(1.0, |x| x.factor(&point));
    Sample {
        t,
        rgb: color.map(|c| f64::from(c) * shade),
        label,
    }
}

fn to_u8(rgb: [f64; 3]) -> [u8; 3] {
    rgb.map(|c| c.round().clamp(0.0, 255.0) as u8)
}

/// Renders `camera`'s view of the world.
pub fn render(
    world: &PhysicsWorld,
    camera: &Camera,
    appearance: &Appearance,
    light: &Light,
) -> RenderedFrame {
    let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
    // The query pipeline holds a non-Sync filter: one per row (it only borrows).
    let query = || {
        world.broad_phase.as_query_pipeline(
            world.narrow_phase.query_dispatcher(),
            &world.bodies,
            &world.colliders,
            QueryFilter::default(),
        )
    };
    let rows: Vec<Vec<(f32, [u8; 3], u16)>> = (0..h)
        .into_par_iter()
        .map(|v| {
            let query = query();
            (0..w)
                .map(|u| {
                    let (origin, dir) = camera.pixel_ray(u, v);
                    let s = trace(&query, appearance, light, &origin, &dir);
                    let depth = if s.t > 0.0 {
                        camera.depth_of_hit(u, v, s.t) as f32
                    } else {
                        0.0
                    };
                    (depth, to_u8(s.rgb), s.label)
                })
                .collect()
        })
        .collect();
    let mut frame = RenderedFrame {
        depth: Image::filled(w, h, 0.0),
        rgb: Image::filled(w, h, [0, 0, 0]),
        labels: Image::filled(w, h, 0),
    };
    for (v, row) in rows.into_iter().enumerate() {
        for (u, (d, c, l)) in row.into_iter().enumerate() {
            frame.depth.set(u as u32, v as u32, d);
            frame.rgb.set(u as u32, v as u32, c);
            frame.labels.set(u as u32, v as u32, l);
        }
    }
    // Anti-aliasing: edge pixels get the mean colour of four subpixel rays.
    let edge = |u: u32, v: u32| {
        let (d, l) = (*frame.depth.get(u, v), *frame.labels.get(u, v));
        [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)].iter().any(|&(du, dv)| {
            let (nu, nv) = (i64::from(u) + du, i64::from(v) + dv);
            if nu < 0 || nv < 0 || nu >= i64::from(w) || nv >= i64::from(h) {
                return false;
            }
            let (nd, nl) = (
                *frame.depth.get(nu as u32, nv as u32),
                *frame.labels.get(nu as u32, nv as u32),
            );
            nl != l || (nd - d).abs() > EDGE_DEPTH_JUMP * d.max(nd)
        })
    };
    let smoothed: Vec<Vec<(u32, [u8; 3])>> = (0..h)
        .into_par_iter()
        .map(|v| {
            let query = query();
            (0..w)
                .filter(|&u| edge(u, v))
                .map(|u| {
                    let mut sum = [0.0; 3];
                    for (dx, dy) in SUBSAMPLES {
                        let (origin, dir) = camera.image_ray(f64::from(u) + dx, f64::from(v) + dy);
                        let s = trace(&query, appearance, light, &origin, &dir);
                        for (acc, c) in sum.iter_mut().zip(s.rgb) {
                            *acc += c / SUBSAMPLES.len() as f64;
                        }
                    }
                    (u, to_u8(sum))
                })
                .collect()
        })
        .collect();
    for (v, row) in smoothed.into_iter().enumerate() {
        for (u, c) in row {
            frame.rgb.set(u, v as u32, c);
        }
    }
    frame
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
    fn rendering_is_deterministic() {
        let (w, _, _, cam) = scene();
        let look = Appearance::default();
        assert_eq!(
            render(&w, &cam, &look, &Light::default()),
            render(&w, &cam, &look, &Light::default())
        );
    }
}
