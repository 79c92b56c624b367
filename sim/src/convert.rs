//! The one place where nalgebra (this crate's math) meets rapier3d 0.36's glam
//! types (`Vector` = `Vec3`, `Rotation` = `Quat`, `Pose`), all f32 inside rapier.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::{Pose, Rotation, Vector};

pub fn to_vector(v: &Vector3<f64>) -> Vector {
    Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

pub fn from_vector(v: Vector) -> Vector3<f64> {
    Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
}

pub fn to_rotation(q: &UnitQuaternion<f64>) -> Rotation {
    Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize()
}

pub fn from_rotation(q: Rotation) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(
        f64::from(q.w),
        f64::from(q.x),
        f64::from(q.y),
        f64::from(q.z),
    ))
}

pub fn to_pose(iso: &Isometry3<f64>) -> Pose {
    Pose::from_parts(to_vector(&iso.translation.vector), to_rotation(&iso.rotation))
}

pub fn from_pose(p: &Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(from_vector(p.translation)),
        from_rotation(p.rotation),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_within_f32_precision() {
        let iso = Isometry3::new(Vector3::new(0.3, -0.2, 0.9), Vector3::new(0.1, 0.7, -0.4));
        let back = from_pose(&to_pose(&iso));
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-6);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-6);
    }
}
