//! Franka Emika Panda kinematics: the published modified-DH parameters, joint and
//! velocity limits, forward kinematics, the geometric Jacobian, and a damped
//! least-squares inverse kinematics that respects the joint limits.
//!
//! Frames: the base frame is the robot base (z up); the tool centre point (TCP)
//! sits between the fingertips, 0.1034 m beyond the flange, with the hand turned
//! -45 degrees about the flange z axis, as in mujoco_menagerie's `panda.xml`.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

use nalgebra::{Isometry3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3, Vector6};
use thiserror::Error;

/// Arm joints.
pub const DOF: usize = 7;

/// Joint positions (rad) or velocities (rad/s).
pub type Joints = SVector<f64, DOF>;

/// Geometric Jacobian of the TCP in the base frame: rows 0-2 linear, 3-5 angular.
pub type Jacobian = SMatrix<f64, 6, DOF>;

/// Modified (Craig) DH parameters: `a_{i-1}`, `d_i`, `alpha_{i-1}` for joints 1..7.
const MDH_A: [f64; DOF] = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088];
const MDH_D: [f64; DOF] = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0];
const MDH_ALPHA: [f64; DOF] = [
    0.0, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2,
];

/// Flange distance beyond joint 7 (m).
pub const FLANGE_OFFSET: f64 = 0.107;
/// TCP distance beyond the flange (m): the point between the fingertips.
pub const TCP_OFFSET: f64 = 0.1034;
/// Rotation of the hand about the flange z axis (rad).
pub const HAND_YAW: f64 = -FRAC_PI_4;
/// Travel of each finger (m): 0 closed, 0.04 fully open.
pub const FINGER_TRAVEL: f64 = 0.04;

/// Joint position limits (rad).
pub const LOWER_LIMITS: [f64; DOF] = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973];
pub const UPPER_LIMITS: [f64; DOF] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Joint velocity limits (rad/s).
pub const VELOCITY_LIMITS: [f64; DOF] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
/// The home pose RLBench and PerAct start from.
pub const HOME: [f64; DOF] = [0.0, 0.0, 0.0, -FRAC_PI_2, 0.0, FRAC_PI_2, -FRAC_PI_4];

/// The home pose as a joint vector.
pub fn home() -> Joints {
    Joints::from(HOME)
}

/// One modified-DH link transform: `RotX(alpha) * TransX(a) * RotZ(theta) * TransZ(d)`.
fn mdh(a: f64, d: f64, alpha: f64, theta: f64) -> Isometry3<f64> {
    let rot_x = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), alpha);
    let rot_z = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta);
    Isometry3::from_parts(Translation3::identity(), rot_x)
        * Isometry3::from_parts(Translation3::new(a, 0.0, 0.0), rot_z)
        * Isometry3::translation(0.0, 0.0, d)
}

/// Frames of links 1..7 in the base frame (each z axis is that joint's axis).
pub fn link_frames(q: &Joints) -> [Isometry3<f64>; DOF] {
    let mut frames = [Isometry3::identity(); DOF];
    let mut t = Isometry3::identity();
    for (i, frame) in frames.iter_mut().enumerate() {
        t *= mdh(MDH_A[i], MDH_D[i], MDH_ALPHA[i], q[i]);
        *frame = t;
    }
    frames
}

/// The flange pose in the base frame.
pub fn flange(q: &Joints) -> Isometry3<f64> {
    link_frames(q)[DOF - 1] * Isometry3::translation(0.0, 0.0, FLANGE_OFFSET)
}

/// The TCP pose in the base frame (z axis points out of the hand, between the fingers).
pub fn tcp(q: &Joints) -> Isometry3<f64> {
    flange(q)
        * Isometry3::from_parts(
            Translation3::new(0.0, 0.0, TCP_OFFSET),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), HAND_YAW),
        )
}

/// The geometric Jacobian of the TCP.
pub fn jacobian(q: &Joints) -> Jacobian {
    let frames = link_frames(q);
    let p = tcp(q).translation.vector;
    let mut j = Jacobian::zeros();
    for (i, f) in frames.iter().enumerate() {
        let z = f.rotation * Vector3::z();
        let lin = z.cross(&(p - f.translation.vector));
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
    }
    j
}

/// Whether every joint is within its limits.
pub fn within_limits(q: &Joints) -> bool {
    (0..DOF).all(|i| q[i] >= LOWER_LIMITS[i] && q[i] <= UPPER_LIMITS[i])
}

/// `q` clamped into the joint limits.
pub fn clamp_to_limits(q: &Joints) -> Joints {
    Joints::from_fn(|i, _| q[i].clamp(LOWER_LIMITS[i], UPPER_LIMITS[i]))
}

/// Position (m) and orientation (rad, axis-angle) error from `current` to `target`, base frame.
pub fn pose_error(target: &Isometry3<f64>, current: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// Settings of [`inverse_kinematics`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IkParams {
    pub max_iterations: usize,
    /// Damping of the least-squares step (m / rad).
    pub damping: f64,
    /// Largest joint change per iteration (rad).
    pub max_step: f64,
    /// Converged when the position error is below this (m)...
    pub position_tolerance: f64,
    /// ...and the orientation error below this (rad).
    pub orientation_tolerance: f64,
}

impl Default for IkParams {
    fn default() -> Self {
        IkParams {
            max_iterations: 300,
            damping: 0.05,
            max_step: 0.2,
            position_tolerance: 1e-4,
            orientation_tolerance: 1e-3,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Error)]
pub enum IkError {
    #[error(
        "inverse kinematics did not converge in {iterations} iterations \
         (position error {position_error:.4} m, orientation error {orientation_error:.4} rad)"
    )]
    NotConverged {
        iterations: usize,
        position_error: f64,
        orientation_error: f64,
        /// The closest joint configuration found (within limits).
        best: Joints,
    },
    #[error("inverse kinematics target is not finite")]
    NonFiniteTarget,
}

/// Damped least-squares IK for the TCP, starting at `seed`, staying within the joint limits.
///
/// Each iteration solves `dq = J^T (J J^T + lambda^2 I)^-1 e` for the pose error `e`,
/// scales the step to at most `max_step` per joint and clamps into the limits.
/// Deterministic: the same target and seed give the same joints.
pub fn inverse_kinematics(
    target: &Isometry3<f64>,
    seed: &Joints,
    params: &IkParams,
) -> Result<Joints, IkError> {
    if !target.translation.vector.iter().all(|v| v.is_finite())
        || !target.rotation.coords.iter().all(|v| v.is_finite())
    {
        return Err(IkError::NonFiniteTarget);
    }
    let mut q = clamp_to_limits(seed);
    let mut best = (f64::INFINITY, q, 0.0, 0.0);
    let damping2 = params.damping * params.damping;
    for _ in 0..params.max_iterations {
        let e = pose_error(target, &tcp(&q));
        let pos_err = e.fixed_rows::<3>(0).norm();
        let rot_err = e.fixed_rows::<3>(3).norm();
        if pos_err < params.position_tolerance && rot_err < params.orientation_tolerance {
            return Ok(q);
        }
        // Weigh a radian of orientation like 10 cm of position when ranking candidates.
        let cost = pos_err + 0.1 * rot_err;
        if cost < best.0 {
            best = (cost, q, pos_err, rot_err);
        }
        let j = jacobian(&q);
        let jjt = j * j.transpose() + SMatrix::<f64, 6, 6>::identity() * damping2;
        let Some(solved) = jjt.cholesky().map(|c| c.solve(&e)) else {
            break;
        };
        let mut dq = j.transpose() * solved;
        let largest = dq.amax();
        if largest > params.max_step {
            dq *= params.max_step / largest;
        }
        q = clamp_to_limits(&(q + dq));
    }
    Err(IkError::NotConverged {
        iterations: params.max_iterations,
        position_error: best.2,
        orientation_error: best.3,
        best: best.1,
    })
}

/// [`inverse_kinematics`] from `current`, then from a fixed list of postures (home
/// turned towards the target, with the elbow and wrist in a few positions): DLS is a
/// local method, and a second seed rescues most targets the first one misses.
/// Returns the first solution, or the error of the first attempt.
pub fn inverse_kinematics_multi_seed(
    target: &Isometry3<f64>,
    current: &Joints,
    params: &IkParams,
) -> Result<Joints, IkError> {
    inverse_kinematics_where(target, current, params, |_| true)
}

/// The first solution of [`inverse_kinematics_multi_seed`]'s seeds that `accept` takes
/// (a collision-free one, say), or the error of the first attempt.
pub fn inverse_kinematics_where(
    target: &Isometry3<f64>,
    current: &Joints,
    params: &IkParams,
    accept: impl Fn(&Joints) -> bool,
) -> Result<Joints, IkError> {
    let first = inverse_kinematics(target, current, params);
    if let Ok(q) = &first {
        if accept(q) {
            return first;
        }
    }
    let p = target.translation.vector;
    let toward = p.y.atan2(p.x);
    let mut seeds = vec![home()];
    for elbow in [-FRAC_PI_2, -2.3, -1.0] {
        for wrist in [0.0, FRAC_PI_2, -FRAC_PI_2] {
            let mut q = home();
            q[0] = toward;
            q[3] = elbow;
            q[6] += wrist;
            seeds.push(q);
        }
    }
    for seed in seeds {
        if let Ok(q) = inverse_kinematics(target, &seed, params) {
            if accept(&q) {
                return Ok(q);
            }
        }
    }
    first
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same chain from mujoco_menagerie's body offsets (pos, quat as w x y z), an
    /// independent parameterisation to check the DH transforms against.
    fn menagerie_flange(q: &Joints) -> Isometry3<f64> {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let bodies: [([f64; 3], [f64; 4]); DOF] = [
            ([0.0, 0.0, 0.333], [1.0, 0.0, 0.0, 0.0]),
            ([0.0, 0.0, 0.0], [s, -s, 0.0, 0.0]),
            ([0.0, -0.316, 0.0], [s, s, 0.0, 0.0]),
            ([0.0825, 0.0, 0.0], [s, s, 0.0, 0.0]),
            ([-0.0825, 0.384, 0.0], [s, -s, 0.0, 0.0]),
            ([0.0, 0.0, 0.0], [s, s, 0.0, 0.0]),
            ([0.088, 0.0, 0.0], [s, s, 0.0, 0.0]),
        ];
        let mut t = Isometry3::identity();
        for (i, (pos, quat)) in bodies.iter().enumerate() {
            let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                quat[0], quat[1], quat[2], quat[3],
            ));
            t = t
                * Isometry3::from_parts(Translation3::new(pos[0], pos[1], pos[2]), rot)
                * Isometry3::rotation(Vector3::z() * q[i]);
        }
        t * Isometry3::translation(0.0, 0.0, FLANGE_OFFSET)
    }

    fn sample_joints(k: u64) -> Joints {
        // A small deterministic generator: no dependency for test sampling.
        let mut x = k.wrapping_mul(0x9e37_79b9_7f4a_7c15).wrapping_add(1);
        Joints::from_fn(|i, _| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let u = (x >> 11) as f64 / (1u64 << 53) as f64;
            let margin = 0.15;
            LOWER_LIMITS[i] + margin + u * (UPPER_LIMITS[i] - LOWER_LIMITS[i] - 2.0 * margin)
        })
    }

    #[test]
    fn dh_matches_menagerie_body_chain() {
        for k in 0..200 {
            let q = sample_joints(k);
            let a = flange(&q);
            let b = menagerie_flange(&q);
            assert!(
                (a.translation.vector - b.translation.vector).norm() < 1e-12,
                "{q}"
            );
            assert!(a.rotation.angle_to(&b.rotation) < 1e-12, "{q}");
        }
    }

    #[test]
    fn zero_pose_flange_is_at_the_published_height() {
        // At q = 0 the arm stands straight up with the flange pointing down.
        let f = flange(&Joints::zeros());
        assert!((f.translation.vector - Vector3::new(0.088, 0.0, 0.926)).norm() < 1e-12);
        assert!(((f.rotation * Vector3::z()) - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let h = 1e-6;
        for k in 0..20 {
            let q = sample_joints(k);
            let j = jacobian(&q);
            let base = tcp(&q);
            for i in 0..DOF {
                let mut dq = q;
                dq[i] += h;
                let e = pose_error(&tcp(&dq), &base) / h;
                assert!(
                    (e - j.column(i)).norm() < 1e-5,
                    "joint {i}: {e} vs {}",
                    j.column(i)
                );
            }
        }
    }

    #[test]
    fn ik_recovers_reachable_poses() {
        let params = IkParams::default();
        for k in 0..50 {
            let q = sample_joints(k);
            let target = tcp(&q);
            let seed = clamp_to_limits(&(q + Joints::from_element(0.3)));
            let sol = inverse_kinematics(&target, &seed, &params).unwrap_or_else(|e| panic!("{k}: {e}"));
            assert!(within_limits(&sol));
            let e = pose_error(&target, &tcp(&sol));
            assert!(e.fixed_rows::<3>(0).norm() < 1e-4 && e.fixed_rows::<3>(3).norm() < 1e-3);
        }
    }

    #[test]
    fn ik_from_home_reaches_a_pose_above_the_table() {
        let down = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let target = Isometry3::from_parts(Translation3::new(0.45, 0.1, 0.25), down);
        let sol = inverse_kinematics(&target, &home(), &IkParams::default()).unwrap();
        assert!(pose_error(&target, &tcp(&sol)).norm() < 2e-3);
    }

    #[test]
    fn ik_reports_unreachable_targets() {
        let target = Isometry3::translation(2.0, 0.0, 0.5);
        match inverse_kinematics(&target, &home(), &IkParams::default()) {
            Err(IkError::NotConverged {
                position_error, best, ..
            }) => {
                assert!(position_error > 0.5);
                assert!(within_limits(&best));
            }
            other => panic!("expected a failure, got {other:?}"),
        }
        let nan = Isometry3::translation(f64::NAN, 0.0, 0.0);
        assert_eq!(
            inverse_kinematics(&nan, &home(), &IkParams::default()),
            Err(IkError::NonFiniteTarget)
        );
    }

    #[test]
    fn home_is_within_limits_and_deterministic() {
        assert!(within_limits(&home()));
        let target = tcp(&sample_joints(3));
        let a = inverse_kinematics(&target, &home(), &IkParams::default());
        let b = inverse_kinematics(&target, &home(), &IkParams::default());
        assert_eq!(a, b);
    }
}
