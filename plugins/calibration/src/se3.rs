//! Rigid transforms in f64 (nalgebra) and the calibration residual.
//!
//! A pose `a_T_b` maps coordinates in frame b into frame a. The loop (seed eq. 1):
//! `T_ho · P_h = P_r · T_ro`, with `T_ho` the headset world frame in the mocap frame, `T_ro` the
//! optical centre in the marker frame, `P_h` the optical centre in the headset world frame (the
//! headset's own report) and `P_r` the marker in the mocap frame.

use nalgebra::{Isometry3, Matrix3, UnitQuaternion, Vector3, Vector6};

/// A rigid transform, f64.
pub type Pose = Isometry3<f64>;

/// Skew-symmetric matrix of `v`: `skew(v)·w = v × w`.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The loop's discrepancy for one pair: `E = (P_r · T_ro)⁻¹ · T_ho · P_h` (the identity when the
/// transforms are right), as `[translation of E (m); rotation vector of E (rad)]` — the error of
/// the optical centre's pose predicted the two ways, in the optical centre's frame.
///
/// # Example
/// ```
/// use holospray_calibration::se3::{Pose, residual};
/// use nalgebra::{Translation3, UnitQuaternion, Vector3};
/// let t_ho = Pose::from_parts(Translation3::new(1.0, 0.0, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.3, 0.0));
/// let t_ro = Pose::from_parts(Translation3::new(0.0, -0.08, 0.03), UnitQuaternion::identity());
/// let p_h = Pose::from_parts(Translation3::new(0.2, 1.6, -0.5), UnitQuaternion::from_euler_angles(0.1, 0.2, 0.0));
/// // The marker pose that closes the loop: P_r = T_ho · P_h · T_ro⁻¹.
/// let p_r = t_ho * p_h * t_ro.inverse();
/// assert!(residual(&t_ho, &t_ro, &p_h, &p_r).norm() < 1e-12);
/// ```
pub fn residual(t_ho: &Pose, t_ro: &Pose, p_h: &Pose, p_r: &Pose) -> Vector6<f64> {
    local(&(p_r * t_ro), &(t_ho * p_h))
}

/// `T · (Exp(φ), ρ)`: right-multiplies by the increment `δ = [ρ; φ]`.
pub fn retract(t: &Pose, delta: &Vector6<f64>) -> Pose {
    let rho = Vector3::new(delta[0], delta[1], delta[2]);
    let phi = Vector3::new(delta[3], delta[4], delta[5]);
    t * Isometry3::from_parts(rho.into(), UnitQuaternion::from_scaled_axis(phi))
}

/// The increment `δ` with `retract(from, δ) = to`: `δ = [t; log R]` of `from⁻¹ · to`.
///
/// ```
/// use holospray_calibration::se3::{Pose, local, retract};
/// use nalgebra::{Translation3, UnitQuaternion};
/// let a = Pose::from_parts(Translation3::new(0.1, -0.08, 0.03), UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3));
/// let b = Pose::from_parts(Translation3::new(0.105, -0.08, 0.03), UnitQuaternion::from_euler_angles(0.1, 0.2, 0.33));
/// let back = retract(&a, &local(&a, &b));
/// assert!((back.translation.vector - b.translation.vector).norm() < 1e-12);
/// assert!(back.rotation.angle_to(&b.rotation) < 1e-12);
/// ```
#[must_use]
pub fn local(from: &Pose, to: &Pose) -> Vector6<f64> {
    let d = from.inverse() * to;
    let (t, r) = (d.translation.vector, d.rotation.scaled_axis());
    Vector6::new(t.x, t.y, t.z, r.x, r.y, r.z)
}

/// Normalised lerp/slerp between two poses (`s` in [0, 1]).
pub fn interpolate(a: &Pose, b: &Pose, s: f64) -> Pose {
    let t = a.translation.vector.lerp(&b.translation.vector, s);
    let r = a.rotation.slerp(&b.rotation, s);
    Isometry3::from_parts(t.into(), r)
}

/// Translation (m) and rotation (rad) distance between two poses.
pub fn distance(a: &Pose, b: &Pose) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle())
}

/// Whether every number of a pose is finite.
pub fn is_finite(p: &Pose) -> bool {
    p.translation.vector.iter().all(|c| c.is_finite())
        && p.rotation.coords.iter().all(|c| c.is_finite())
}
