//! Discretised rotation, after PerAct: the gripper's orientation as three Euler angles
//! (extrinsic x-y-z, the convention of scipy's `"xyz"` and of nalgebra's
//! `euler_angles`), each in `bins` bins over [-180, 180) degrees, one cross-entropy per
//! axis. A regressed quaternion with loss `1 - |q.q*|` has a vanishing gradient near the
//! target; a classification over 5-degree bins does not, and decoding the bin centre
//! bounds the error at half a bin per axis.
//!
//! Unlike RLBench's top-down grasps, our demos hold the gripper's x axis vertical in
//! some tasks (drawers: pitch -90 degrees), where roll and yaw are degenerate and
//! independent per-axis bins decode to poses tens of degrees off. So the angles are
//! taken of `R F` for a fixed frame `F` chosen from the training rotations
//! ([`EulerBins::fit`]): the one that keeps `R F`'s x axis farthest from vertical.

use nalgebra::{Quaternion, Unit, UnitQuaternion, Vector3};

/// The bins of one run: their count and the frame the angles are taken in.
#[derive(Clone, Debug)]
pub struct EulerBins {
    pub bins: usize,
    pub frame: UnitQuaternion<f64>,
}

impl EulerBins {
    pub fn new(bins: usize, frame_xyzw: [f32; 4]) -> EulerBins {
        EulerBins {
            bins,
            frame: unit(frame_xyzw),
        }
    }

    pub fn encode(&self, q: &UnitQuaternion<f64>) -> [u32; 3] {
        euler_bins(&(q * self.frame), self.bins)
    }

    pub fn decode(&self, b: [usize; 3]) -> UnitQuaternion<f64> {
        from_bins(b, self.bins) * self.frame.inverse()
    }

    /// The frame whose x axis, turned by every rotation of `rotations`, stays farthest
    /// from vertical (the largest |z| smallest), over a 5-degree grid of directions;
    /// the frame is the shortest turn from x to that direction.
    pub fn fit(rotations: &[UnitQuaternion<f64>]) -> UnitQuaternion<f64> {
        if rotations.is_empty() {
            return UnitQuaternion::identity();
        }
        // Only each rotation's bottom row matters: (R d)_z = row . d.
        let rows: Vec<Vector3<f64>> = rotations
            .iter()
            .map(|q| {
                let m = q.to_rotation_matrix();
                Vector3::new(m[(2, 0)], m[(2, 1)], m[(2, 2)])
            })
            .collect();
        let mut best = (f64::INFINITY, Vector3::x());
        // d and -d are equivalent: half the sphere.
        for theta in (0..=36).map(|i| f64::from(i) * 5f64.to_radians()) {
            for phi in (0..36).map(|i| f64::from(i) * 5f64.to_radians()) {
                let d = Vector3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
                let worst = rows.iter().map(|r| r.dot(&d).abs()).fold(0.0, f64::max);
                if worst < best.0 - 1e-12 {
                    best = (worst, d);
                }
            }
        }
        UnitQuaternion::rotation_between_axis(&Vector3::x_axis(), &Unit::new_normalize(best.1))
            .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI))
    }
}

/// The unit quaternion of `[x, y, z, w]`.
pub fn unit(q: [f32; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(
        f64::from(q[3]),
        f64::from(q[0]),
        f64::from(q[1]),
        f64::from(q[2]),
    ))
}

/// `[x, y, z, w]` with `w >= 0`.
pub fn to_xyzw(q: &UnitQuaternion<f64>) -> [f32; 4] {
    let c = q.coords; // nalgebra stores [i, j, k, w]
    let s = if c[3] < 0.0 { -1.0 } else { 1.0 };
    [
        (s * c[0]) as f32,
        (s * c[1]) as f32,
        (s * c[2]) as f32,
        (s * c[3]) as f32,
    ]
}

/// The bin of each Euler angle (roll about x, pitch about y, yaw about z).
pub fn euler_bins(q: &UnitQuaternion<f64>, bins: usize) -> [u32; 3] {
    let (roll, pitch, yaw) = q.euler_angles();
    let width = std::f64::consts::TAU / bins as f64;
    let bin = |a: f64| {
        let shifted = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU);
        ((shifted / width).floor() as usize).min(bins - 1) as u32
    };
    [bin(roll), bin(pitch), bin(yaw)]
}

/// The rotation at the centres of the three bins.
pub fn from_bins(b: [usize; 3], bins: usize) -> UnitQuaternion<f64> {
    let width = std::f64::consts::TAU / bins as f64;
    let angle = |i: usize| -std::f64::consts::PI + (i as f64 + 0.5) * width;
    UnitQuaternion::from_euler_angles(angle(b[0]), angle(b[1]), angle(b[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_round_trip_within_half_a_bin_per_axis() {
        let mut rng = nrvlm_core::Rng::new(3);
        let mut total = 0.0;
        for _ in 0..500 {
            let q = UnitQuaternion::from_quaternion(Quaternion::new(
                rng.normal(),
                rng.normal(),
                rng.normal(),
                rng.normal(),
            ));
            let back = from_bins(euler_bins(&q, 72).map(|b| b as usize), 72);
            // Three axes each off by at most 2.5 degrees; near pitch +-90 degrees roll
            // and yaw errors add, so the overall angle stays within about one bin.
            let err = q.angle_to(&back).to_degrees();
            assert!(err < 6.0, "{err}");
            total += err;
        }
        assert!(total / 500.0 < 3.0, "mean {}", total / 500.0);
    }

    #[test]
    fn a_fitted_frame_keeps_vertical_x_axes_decodable() {
        // Rotations whose x axis is vertical (pitch -90 degrees): per-axis bins in the
        // world frame decode some of them far off; in the fitted frame within a bin.
        let mut rng = nrvlm_core::Rng::new(5);
        let qs: Vec<UnitQuaternion<f64>> = (0..200)
            .map(|_| {
                let yaw = rng.uniform(-3.1, 3.1);
                UnitQuaternion::from_euler_angles(
                    rng.uniform(-0.05, 0.05),
                    -std::f64::consts::FRAC_PI_2 + 0.01,
                    yaw,
                )
            })
            .collect();
        let world = EulerBins::new(72, [0.0, 0.0, 0.0, 1.0]);
        let fitted = EulerBins {
            bins: 72,
            frame: EulerBins::fit(&qs),
        };
        let worst = |b: &EulerBins| {
            qs.iter()
                .map(|q| {
                    q.angle_to(&b.decode(b.encode(q).map(|x| x as usize)))
                        .to_degrees()
                })
                .fold(0.0, f64::max)
        };
        assert!(worst(&fitted) < 4.5, "{}", worst(&fitted));
        assert!(worst(&world) > worst(&fitted));
        assert_eq!(EulerBins::fit(&[]), UnitQuaternion::identity());
    }

    #[test]
    fn bin_edges_and_sign() {
        assert_eq!(euler_bins(&UnitQuaternion::identity(), 72), [36, 36, 36]);
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::PI - 1e-9);
        assert_eq!(euler_bins(&q, 72)[2], 71);
        let xyzw = to_xyzw(&UnitQuaternion::from_quaternion(Quaternion::new(
            -1.0, 0.0, 0.0, 0.0,
        )));
        assert_eq!(xyzw, [0.0, 0.0, 0.0, 1.0]);
        assert!(unit([0.0, 0.0, 0.0, 2.0]).angle() < 1e-9);
    }
}
