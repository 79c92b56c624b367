//! A ray-cast renderer over the physics scene: depth (camera z, metres), RGB with
//! Lambert shading, ambient light and shadows, and a per-pixel part label, for any
//! [`Camera`]. Rows are rendered in parallel with rayon; every pixel is a pure
//! function of the scene, so the images do not depend on the thread count.

use nalgebra::Vector3;
use rapier3d::prelude::*;
use rayon::prelude::*;
use rustc_hash::FxHashMap;

use crate::camera::{Camera, Image};
use crate::convert::{from_vector, to_vector};

/// Colour and part label of each collider; unlisted colliders are grey, label 0.
#[derive(Clone, Debug, Default)]
pub struct Appearance {
    parts: FxHashMap<ColliderHandle, ([u8; 3], u16)>,
}

impl Appearance {
    pub fn set(&mut self, collider: ColliderHandle, color: [u8; 3], label: u16) {
        self.parts.insert(collider, (color, label));
    }

    /// The part label of `collider` (0 when it has none).
    pub fn label_of(&self, collider: ColliderHandle) -> u16 {
        self.of(collider).1
    }

    fn of(&self, collider: ColliderHandle) -> ([u8; 3], u16) {
        self.parts.get(&collider).copied().unwrap_or(([150, 150, 150], 0))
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

/// One camera's images. Background pixels have depth 0, black colour and label 0.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderedFrame {
    pub depth: Image<f32>,
    pub rgb: Image<[u8; 3]>,
    pub labels: Image<u16>,
}

/// Farthest distance a camera ray looks (m).
const MAX_DISTANCE: f32 = 10.0;

/// Renders `camera`'s view of the world.
pub fn render(
    world: &PhysicsWorld,
    camera: &Camera,
    appearance: &Appearance,
    light: &Light,
) -> RenderedFrame {
    let (w, h) = (camera.intrinsics.width, camera.intrinsics.height);
    let to_light = -light.direction.normalize();
    let rows: Vec<Vec<(f32, [u8; 3], u16)>> = (0..h)
        .into_par_iter()
        .map(|v| {
            // The query pipeline holds a non-Sync filter: one per row (it only borrows).
            let query = world.broad_phase.as_query_pipeline(
                world.narrow_phase.query_dispatcher(),
                &world.bodies,
                &world.colliders,
                QueryFilter::default(),
            );
            (0..w)
                .map(|u| {
                    let (origin, dir) = camera.pixel_ray(u, v);
                    let ray = Ray::new(to_vector(&origin.coords), to_vector(&dir));
                    let Some((collider, hit)) = query.cast_ray_and_get_normal(&ray, MAX_DISTANCE, true)
                    else {
                        return (0.0, [0, 0, 0], 0);
                    };
                    let t = f64::from(hit.time_of_impact);
                    let normal = from_vector(hit.normal).normalize();
                    let (color, label) = appearance.of(collider);
                    let mut diffuse = normal.dot(&to_light).max(0.0);
                    if light.shadows && diffuse > 0.0 {
                        let point = origin.coords + dir * t + normal * 1e-3;
                        let shadow = Ray::new(to_vector(&point), to_vector(&to_light));
                        if query.cast_ray(&shadow, MAX_DISTANCE, true).is_some() {
                            diffuse = 0.0;
                        }
                    }
                    let shade = light.ambient + (1.0 - light.ambient) * diffuse;
                    let rgb = color.map(|c| (f64::from(c) * shade).round().clamp(0.0, 255.0) as u8);
                    (camera.depth_of_hit(u, v, t) as f32, rgb, label)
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
