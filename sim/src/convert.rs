//! The one place where nalgebra (this crate's math) meets rapier3d 0.36's glam
//! types (`Vector` = `Vec3`, `Rotation` = `Quat`, `Pose`), all f32 inside rapier; and
//! where f64 values become the integers of pixels ([`round_clamped`]).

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

/// `x.round().clamp(0.0, max as f64) as u32` (round half away from zero), without the
/// library call `round` is on this target (a tenth of a recording's instructions went
/// there, for colours and depths).
#[inline]
pub fn round_clamped(x: f64, max: u32) -> u32 {
    if x.is_nan() || x <= 0.0 {
        // Zero, negative (rounds to at most -0) or NaN: all give 0.
        return 0;
    }
    if x >= f64::from(max) {
        return max;
    }
    let whole = x as u32;
    // Exact: `x` and `whole` are within 1 of each other.
    let fraction = x - f64::from(whole);
    whole + u32::from(fraction >= 0.5)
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
