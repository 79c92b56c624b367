//! Pinhole cameras and the fused point cloud.
//!
//! Conventions (OpenCV's, as RLBench and PerAct use them): camera frame x right,
//! y down, z forward; pixel (u, v) has its centre at (u + 0.5, v + 0.5); depth is
//! the z coordinate in the camera frame, in metres.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Square pixels with a vertical field of view `fov_y` (rad), principal point at the centre.
    pub fn from_fov(width: u32, height: u32, fov_y: f64) -> Self {
        let fy = f64::from(height) / 2.0 / (fov_y / 2.0).tan();
        Intrinsics {
            width,
            height,
            fx: fy,
            fy,
            cx: f64::from(width) / 2.0,
            cy: f64::from(height) / 2.0,
        }
    }

    /// The 3x3 matrix `K`.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }
}

/// A named camera: intrinsics and its pose (camera-to-world).
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub name: String,
    pub intrinsics: Intrinsics,
    pub pose: Isometry3<f64>,
}

impl Camera {
    /// A camera at `eye` looking at `target`, with `up` roughly up in the image.
    pub fn look_at(
        name: &str,
        intrinsics: Intrinsics,
        eye: Point3<f64>,
        target: Point3<f64>,
        up: Vector3<f64>,
    ) -> Self {
        let z = (target - eye).normalize();
        let x = z.cross(&up).normalize(); // image right
        let y = z.cross(&x); // image down
        let rotation = Rotation3::from_basis_unchecked(&[x, y, z]);
        Camera {
            name: name.to_string(),
            intrinsics,
            pose: Isometry3::from_parts(
                Translation3::from(eye.coords),
                UnitQuaternion::from_rotation_matrix(&rotation),
            ),
        }
    }

    /// World-to-camera transform (the extrinsics).
    pub fn extrinsics(&self) -> Isometry3<f64> {
        self.pose.inverse()
    }

    /// The ray through the centre of pixel (u, v): origin and unit direction, world frame.
    pub fn pixel_ray(&self, u: u32, v: u32) -> (Point3<f64>, Vector3<f64>) {
        self.image_ray(f64::from(u) + 0.5, f64::from(v) + 0.5)
    }

    /// The ray through continuous image coordinates (x, y) (pixel centres at +0.5).
    pub fn image_ray(&self, x: f64, y: f64) -> (Point3<f64>, Vector3<f64>) {
        let k = &self.intrinsics;
        let d_cam = Vector3::new((x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0);
        (
            Point3::from(self.pose.translation.vector),
            (self.pose.rotation * d_cam).normalize(),
        )
    }

    /// Depth (camera z) of a world point hit by the ray of pixel (u, v) at distance `t` along it.
    pub fn depth_of_hit(&self, u: u32, v: u32, t: f64) -> f64 {
        let (o, d) = self.pixel_ray(u, v);
        (self.extrinsics() * (o + d * t)).z
    }

    /// Image coordinates (continuous, pixel centres at +0.5) and depth of a world point,
    /// or `None` behind the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<(f64, f64, f64)> {
        let c = self.extrinsics() * p;
        if c.z <= 0.0 {
            return None;
        }
        let k = &self.intrinsics;
        Some((k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy, c.z))
    }

    /// The world point seen at the centre of pixel (u, v) at `depth`.
    pub fn unproject(&self, u: u32, v: u32, depth: f64) -> Point3<f64> {
        let k = &self.intrinsics;
        let c = Point3::new(
            (f64::from(u) + 0.5 - k.cx) / k.fx * depth,
            (f64::from(v) + 0.5 - k.cy) / k.fy * depth,
            depth,
        );
        self.pose * c
    }
}

/// An image stored row by row.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<T> {
    pub width: u32,
    pub height: u32,
    pub data: Vec<T>,
}

impl<T: Clone> Image<T> {
    pub fn filled(width: u32, height: u32, value: T) -> Self {
        Image {
            width,
            height,
            data: vec![value; width as usize * height as usize],
        }
    }

    pub fn get(&self, u: u32, v: u32) -> &T {
        &self.data[v as usize * self.width as usize + u as usize]
    }

    pub fn set(&mut self, u: u32, v: u32, value: T) {
        let i = v as usize * self.width as usize + u as usize;
        self.data[i] = value;
    }
}

/// The axis-aligned box points are kept in (metres, world frame).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneBounds {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl SceneBounds {
    /// PerAct's bounds: x -0.3..0.7, y -0.5..0.5, z 0.6..1.6.
    pub const PERACT: SceneBounds = SceneBounds {
        min: [-0.3, -0.5, 0.6],
        max: [0.7, 0.5, 1.6],
    };

    pub fn contains(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

/// One camera's frame: depth (metres, 0 or non-finite = no hit), colour and part label.
#[derive(Clone, Debug, PartialEq)]
pub struct View<'a> {
    pub camera: &'a Camera,
    pub depth: &'a Image<f32>,
    pub rgb: &'a Image<[u8; 3]>,
    pub labels: &'a Image<u16>,
}

/// Points with their colours and part labels, in the order the views and pixels come.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    pub points: Vec<[f32; 3]>,
    pub colors: Vec<[u8; 3]>,
    pub labels: Vec<u16>,
}

impl PointCloud {
    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// Back-projects every valid depth pixel of every view into the world frame and keeps
/// the points inside `bounds`.
pub fn fuse_point_cloud(views: &[View<'_>], bounds: &SceneBounds) -> PointCloud {
    let mut cloud = PointCloud::default();
    for view in views {
        let (w, h) = (view.depth.width, view.depth.height);
        for v in 0..h {
            for u in 0..w {
                let d = f64::from(*view.depth.get(u, v));
                if !(d.is_finite() && d > 0.0) {
                    continue;
                }
                let p = view.camera.unproject(u, v, d);
                if bounds.contains(&p) {
                    cloud.points.push([p.x as f32, p.y as f32, p.z as f32]);
                    cloud.colors.push(*view.rgb.get(u, v));
                    cloud.labels.push(*view.labels.get(u, v));
                }
            }
        }
    }
    cloud
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        Camera::look_at(
            "front",
            Intrinsics::from_fov(128, 128, 40f64.to_radians()),
            Point3::new(1.3, 0.0, 1.6),
            Point3::new(0.2, 0.0, 0.8),
            Vector3::z(),
        )
    }

    #[test]
    fn look_at_puts_the_target_in_the_centre_with_up_up() {
        let c = camera();
        let (u, v, d) = c.project(&Point3::new(0.2, 0.0, 0.8)).unwrap();
        assert!((u - 64.0).abs() < 1e-9 && (v - 64.0).abs() < 1e-9);
        let distance: f64 = (Point3::new(1.3, 0.0, 1.6) - Point3::new(0.2, 0.0, 0.8)).norm();
        assert!((d - distance).abs() < 1e-9);
        // A point above the target appears higher in the image (smaller v).
        let (_, v_up, _) = c.project(&Point3::new(0.2, 0.0, 0.9)).unwrap();
        assert!(v_up < v);
        assert!(c.project(&Point3::new(3.0, 0.0, 2.0)).is_none());
    }

    #[test]
    fn unproject_inverts_project_and_rays_agree() {
        let c = camera();
        for (u, v, d) in [(0, 0, 0.5), (127, 3, 1.2), (64, 100, 2.0)] {
            let p = c.unproject(u, v, d);
            let (pu, pv, pd) = c.project(&p).unwrap();
            assert!((pu - (f64::from(u) + 0.5)).abs() < 1e-9 && (pv - (f64::from(v) + 0.5)).abs() < 1e-9);
            assert!((pd - d).abs() < 1e-12);
            let (o, dir) = c.pixel_ray(u, v);
            let t = (p - o).norm();
            assert!(((o + dir * t) - p).norm() < 1e-9);
            assert!((c.depth_of_hit(u, v, t) - d).abs() < 1e-9);
        }
    }

    #[test]
    fn fused_cloud_of_a_table_plane_lies_on_it_and_is_cropped() {
        // A camera looking straight down from 1.8 m at a table top at z = 0.75.
        let cam = Camera::look_at(
            "top",
            Intrinsics::from_fov(32, 32, 60f64.to_radians()),
            Point3::new(0.2, 0.0, 1.8),
            Point3::new(0.2, 0.0, 0.75),
            Vector3::x(),
        );
        let mut depth = Image::filled(32, 32, 1.05f32);
        depth.set(0, 0, 0.0); // no hit
        depth.set(1, 0, f32::INFINITY);
        let rgb = Image::filled(32, 32, [200u8, 150, 100]);
        let labels = Image::filled(32, 32, 7u16);
        let view = View {
            camera: &cam,
            depth: &depth,
            rgb: &rgb,
            labels: &labels,
        };
        let all = SceneBounds {
            min: [-5.0; 3],
            max: [5.0; 3],
        };
        let cloud = fuse_point_cloud(std::slice::from_ref(&view), &all);
        assert_eq!(cloud.len(), 32 * 32 - 2);
        assert!(cloud.points.iter().all(|p| (p[2] - 0.75).abs() < 1e-6));
        assert!(cloud.labels.iter().all(|&l| l == 7));
        // Keep only x >= 0.2: about half the points.
        let half = SceneBounds {
            min: [0.2, -5.0, -5.0],
            max: [5.0, 5.0, 5.0],
        };
        let cropped = fuse_point_cloud(&[view], &half);
        assert!(cropped.points.iter().all(|p| p[0] >= 0.2));
        assert!(cropped.len() > 400 && cropped.len() < 600, "{}", cropped.len());
    }
}
