//! The batch solve for `T_ho` and `T_ro` (seed §III, DESIGN §4 "Calibration").
//!
//! 1. Refuse what cannot determine the answer: too few pairs, non-finite poses, too little
//!    rotation, rotation about one axis only (the offset along that axis is then unobservable).
//! 2. Initial guess (Arun/Kabsch): centroids of the two position series and the SVD of their
//!    cross-covariance give `T_ho` (reflection fixed); `T_ro` is then the mean of
//!    `P_r⁻¹ · T_ho · P_h` over the pairs.
//! 3. Levenberg–Marquardt over both transforms (12 parameters, right-multiplied increments) on
//!    the residuals `E_i = (P_r · T_ro)⁻¹ · T_ho · P_h` (translation in mm, rotation in mrad,
//!    so a millimetre weighs as much as a milliradian), robust: Huber weights with a scale from
//!    the median residual, then a last pass without the pairs beyond 3.5 scales (tracking
//!    glitches).
//!
//! The Jacobian is the first-order one at small residuals: for `T_ho ← T_ho·(Exp φ, ρ)`,
//! `∂t_E/∂ρ = R_hᵀ`, `∂t_E/∂φ = −R_hᵀ[t_h]×`, `∂φ_E/∂φ = R_hᵀ` (with `P_h = (R_h, t_h)`); for
//! `T_ro ← T_ro·(Exp φ, ρ)`, `∂t_E/∂ρ = −I`, `∂φ_E/∂φ = −I`. Steps are accepted on the exact
//! cost, and at an exact solution (noise-free data) the residuals vanish, so the solve recovers
//! both transforms to rounding.

use crate::pairing::Pair;
use crate::se3::{Pose, is_finite, residual, retract, skew};
use nalgebra::{
    Matrix3, Matrix6, SMatrix, SVector, SymmetricEigen, Translation3, UnitQuaternion, Vector3,
    Vector6,
};

/// Thresholds of the solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOptions {
    /// Fewest pairs accepted.
    pub min_pairs: usize,
    /// Smallest spread (standard deviation) of the head's rotation about its main axis, rad.
    pub min_rotation_rad: f64,
    /// Smallest spread about the second axis, rad.
    pub min_second_axis_rad: f64,
    /// Robust weighting and outlier removal.
    pub robust: bool,
    pub max_iterations: usize,
}

impl Default for SolveOptions {
    fn default() -> Self {
        Self {
            min_pairs: 50,
            min_rotation_rad: 10f64.to_radians(),
            min_second_axis_rad: 3f64.to_radians(),
            robust: true,
            max_iterations: 50,
        }
    }
}

/// The answer and how good it is.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    pub t_ho: Pose,
    pub t_ro: Pose,
    /// RMS of the translation residuals of the pairs kept, mm.
    pub residual_mm: f64,
    /// RMS of the rotation residuals of the pairs kept, mrad.
    pub residual_mrad: f64,
    pub pairs: usize,
    /// Pairs kept after outlier removal.
    pub inliers: usize,
    pub iterations: usize,
    /// Spread of the head's rotation about its three principal axes, largest first, degrees.
    pub excitation_deg: [f64; 3],
    /// With the marker's velocities ([`solve_with_clock`]): the correction of the clock offset
    /// the pairs were made with, seconds, and its standard error.
    pub clock_correction_s: Option<f64>,
    pub clock_se_s: Option<f64>,
    /// The covariance of `T_ho`'s error as a right-multiplied increment `[ρ; φ]` (m, rad), from
    /// `σ² (JᵀJ)⁻¹` of the last pass.
    pub t_ho_covariance: Option<Matrix6<f64>>,
}

/// Why a batch cannot determine the answer, with the motion that is missing.
#[derive(Debug, Clone, PartialEq)]
pub enum CalibrationError {
    TooFewPairs {
        got: usize,
        need: usize,
    },
    NonFinite {
        pair: usize,
    },
    TooLittleRotation {
        spread_deg: f64,
    },
    OneAxisOnly {
        turned: &'static str,
        spread_deg: [f64; 2],
    },
    NoConvergence,
    /// The headset's world frame jumped (a relocalisation) this long into the walk, and too
    /// few pairs came after it.
    FrameJumped {
        after_s: f64,
    },
    /// The best fit leaves residuals no headset's noise explains (RMS over the pairs kept,
    /// beyond [`MAX_RESIDUAL_MM`] or [`MAX_RESIDUAL_MRAD`]).
    PoorFit {
        residual_mm: f64,
        residual_mrad: f64,
    },
}

/// The largest RMS translation residual of a solve that is taken, mm: a headset's noise and
/// drift over a walk give a few.
pub const MAX_RESIDUAL_MM: f64 = 50.0;
/// The same for the rotation, mrad (5.7°): a headset's noise gives a few.
pub const MAX_RESIDUAL_MRAD: f64 = 100.0;

impl std::fmt::Display for CalibrationError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CalibrationError::TooFewPairs { got, need } => write!(
                f,
                "too few pose pairs: {got} of the {need} needed; keep walking while turning your \
                 head (a pair is kept each time the headset has moved 5 mm)"
            ),
            CalibrationError::NonFinite { pair } => write!(
                f,
                "pose pair {pair} has a non-finite value: the headset or the mocap lost tracking; \
                 collect again"
            ),
            CalibrationError::TooLittleRotation { spread_deg } => write!(
                f,
                "too little rotation: the head turned only {spread_deg:.1}° (standard deviation); \
                 turn your head left-right and nod up-down while you walk"
            ),
            CalibrationError::OneAxisOnly { turned, spread_deg } => write!(
                f,
                "rotation about one axis only ({turned}: {:.1}°, next axis {:.1}°): {}",
                spread_deg[0],
                spread_deg[1],
                match *turned {
                    "left-right" => "nod your head up-down as well as turning it left-right",
                    "up-down" => "turn your head left-right as well as nodding it up-down",
                    _ => "turn your head left-right and nod it up-down, not only tilt it",
                }
            ),
            CalibrationError::FrameJumped { after_s } => write!(
                f,
                "the headset's world frame jumped (it relocalised) {after_s:.1} s into the walk, \
                 and too few pairs came after it: keep walking, turning your head"
            ),
            CalibrationError::PoorFit { residual_mm, residual_mrad } => write!(
                f,
                "the pairs do not fit one registration (RMS residual {residual_mm:.1} mm, \
                 {residual_mrad:.0} mrad, where a headset's noise leaves a few): check that the \
                 mocap's rigid body is the headset's marker and that it is fixed to the headset, \
                 then walk again"
            ),
            CalibrationError::NoConvergence => write!(
                f,
                "the solve did not converge: the pairs do not fit one pair of transforms (wrong \
                 rigid body, or a relocalisation during collection?); collect again"
            ),
        }
    }
}

impl std::error::Error for CalibrationError {}

/// The spread of the headset's orientation about its principal axes (in its own frame, Y up, −Z
/// forward): standard deviations of the rotation vectors from the mean orientation, largest
/// first, with their axes.
pub fn rotation_excitation(pairs: &[Pair]) -> ([f64; 3], [Vector3<f64>; 3]) {
    let mean = mean_rotation(pairs.iter().map(|p| p.p_h.rotation));
    let vs: Vec<Vector3<f64>> =
        pairs.iter().map(|p| (mean.inverse() * p.p_h.rotation).scaled_axis()).collect();
    let n = vs.len().max(1) as f64;
    let m = vs.iter().fold(Vector3::zeros(), |a, v| a + v) / n;
    let mut c = Matrix3::zeros();
    for v in &vs {
        let d = v - m;
        c += d * d.transpose();
    }
    c /= n;
    let eig = SymmetricEigen::new(c);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let spread = idx.map(|i| eig.eigenvalues[i].max(0.0).sqrt());
    let axes = idx.map(|i| eig.eigenvectors.column(i).into_owned());
    (spread, axes)
}

/// Mean of unit quaternions (sign-aligned sum, normalised).
fn mean_rotation(rs: impl Iterator<Item = UnitQuaternion<f64>>) -> UnitQuaternion<f64> {
    let mut sum = nalgebra::Vector4::zeros();
    let mut first: Option<nalgebra::Vector4<f64>> = None;
    for r in rs {
        let v = r.coords;
        let f = *first.get_or_insert(v);
        sum += if v.dot(&f) < 0.0 { -v } else { v };
    }
    if sum.norm() < 1e-12 {
        return UnitQuaternion::identity();
    }
    UnitQuaternion::new_normalize(nalgebra::Quaternion::from(sum))
}

/// Solves the batch.
pub fn solve(pairs: &[Pair], opts: &SolveOptions) -> Result<Solution, CalibrationError> {
    solve_inner(pairs, None, opts)
}

/// Solves the batch with the clock offset as a 13th unknown: `twists[i]` is the marker's
/// velocity at pair `i` in its own frame, `[v; ω]` (m/s, rad/s), so that the marker's pose a
/// small `ε` later is `P_r · Exp(ξ ε)`. The pair's loop residual then moves by
/// `∂E/∂ε = −Ad(T_ro⁻¹) ξ = −[R_roᵀ (v − t_ro × ω); R_roᵀ ω]`; the solution carries `ε`
/// ([`Solution::clock_correction_s`]) and its standard error from the covariance
/// `σ² (JᵀJ)⁻¹`, `σ²` the weighted residual variance.
pub fn solve_with_clock(
    pairs: &[Pair],
    twists: &[Vector6<f64>],
    opts: &SolveOptions,
) -> Result<Solution, CalibrationError> {
    solve_inner(pairs, Some(twists), opts)
}

fn solve_inner(
    pairs: &[Pair],
    twists: Option<&[Vector6<f64>]>,
    opts: &SolveOptions,
) -> Result<Solution, CalibrationError> {
    if pairs.len() < opts.min_pairs.max(3) {
        return Err(CalibrationError::TooFewPairs {
            got: pairs.len(),
            need: opts.min_pairs.max(3),
        });
    }
    if let Some(i) = pairs.iter().position(|p| !is_finite(&p.p_h) || !is_finite(&p.p_r)) {
        return Err(CalibrationError::NonFinite { pair: i });
    }
    let (spread, axes) = rotation_excitation(pairs);
    let excitation_deg = spread.map(f64::to_degrees);
    if spread[0] < opts.min_rotation_rad {
        return Err(CalibrationError::TooLittleRotation { spread_deg: excitation_deg[0] });
    }
    if spread[1] < opts.min_second_axis_rad {
        let a = axes[0];
        let turned = if a.y.abs() >= a.x.abs() && a.y.abs() >= a.z.abs() {
            "left-right"
        } else if a.x.abs() >= a.z.abs() {
            "up-down"
        } else {
            "side to side"
        };
        return Err(CalibrationError::OneAxisOnly {
            turned,
            spread_deg: [excitation_deg[0], excitation_deg[1]],
        });
    }
    let twists = twists.filter(|t| t.len() == pairs.len());
    let (mut t_ho, mut t_ro) = initial_guess(pairs);
    let mut eps = 0.0;
    let mut weights = vec![1.0f64; pairs.len()];
    let mut iterations = 0;
    let mut res = Vec::with_capacity(pairs.len());
    residuals_into(pairs, twists, &t_ho, &t_ro, eps, &mut res);
    let rounds = if opts.robust { 4 } else { 1 };
    for round in 0..rounds {
        let (x, y, e, it) = levenberg_marquardt(
            pairs,
            twists,
            &weights,
            t_ho,
            t_ro,
            eps,
            opts.max_iterations,
            &mut res,
        )?;
        (t_ho, t_ro, eps) = (x, y, e);
        iterations += it;
        if !opts.robust {
            break;
        }
        // Robust scale from the median residual norm (mm/mrad units).
        let norms: Vec<f64> = res.iter().map(|r| r.norm()).collect();
        let mut sorted = norms.clone();
        sorted.sort_by(f64::total_cmp);
        let scale = (sorted[sorted.len() / 2] / 0.6745).max(1e-9);
        if round + 1 < rounds - 1 {
            // Huber weights.
            let k = 2.0 * scale;
            for (w, r) in weights.iter_mut().zip(&norms) {
                *w = if *r <= k { 1.0 } else { k / r };
            }
        } else {
            // Last round: least squares on the pairs within 3.5 scales.
            for (w, r) in weights.iter_mut().zip(&norms) {
                *w = if *r <= 3.5 * scale { 1.0 } else { 0.0 };
            }
        }
    }
    let kept: Vec<Vector6<f64>> =
        res.iter().zip(&weights).filter(|(_, w)| **w > 0.0).map(|(r, _)| *r).collect();
    let n = kept.len().max(1) as f64;
    let rms = |r: std::ops::Range<usize>| {
        (kept.iter().map(|v| r.clone().map(|i| v[i] * v[i]).sum::<f64>()).sum::<f64>() / n).sqrt()
    };
    let covariance = {
        let (jtj, _) = normal_equations(pairs, twists, &weights, &t_ro, &res);
        let unknowns = if twists.is_some() { 13 } else { 12 };
        let dof = (6 * kept.len()).saturating_sub(unknowns).max(1) as f64;
        let sigma2 = kept.iter().map(|v| v.norm_squared()).sum::<f64>() / dof;
        jtj.try_inverse().map(|inv| inv * sigma2)
    };
    let clock_se_s = twists.and_then(|_| covariance.as_ref().map(|c| c[(12, 12)].max(0.0).sqrt()));
    let t_ho_covariance = covariance.map(|c| c.fixed_view::<6, 6>(0, 0).into_owned());
    let (residual_mm, residual_mrad) = (rms(0..3), rms(3..6));
    Ok(Solution {
        t_ho,
        t_ro,
        residual_mm,
        residual_mrad,
        pairs: pairs.len(),
        inliers: kept.len(),
        iterations,
        excitation_deg,
        clock_correction_s: twists.map(|_| eps),
        clock_se_s,
        t_ho_covariance,
    })
}

/// Residual in mm (translation) and mrad (rotation).
fn scaled(r: &Vector6<f64>) -> Vector6<f64> {
    r * 1000.0
}

/// The closed-form start of the solve: `T_ho`'s rotation by Arun/Kabsch on what both streams
/// see of the walk, its translation from the centroids, then the mean `T_ro`.
///
/// Eq. 1 (`T_ho·P_hᵢ = P_rᵢ·T_ro`) makes the relative motions `Aᵢⱼ = P_rᵢ·P_rⱼ⁻¹` (mocap frame)
/// and `Bᵢⱼ = P_hᵢ·P_hⱼ⁻¹` (headset frame) conjugate, `Aᵢⱼ = T_ho·Bᵢⱼ·T_ho⁻¹`, so their rotation
/// vectors are turned by `R_ho` alone: `log R_Aᵢⱼ = R_ho · log R_Bᵢⱼ`. With the centred positions
/// (turned by `R_ho` too, up to the marker's offset of a few centimetres), `R_ho` minimises
///
/// `Σ |R·(hᵢ − C_h) − (rᵢ − C_r)|² + Σ |R·log R_Bᵢⱼ − log R_Aᵢⱼ|²` (metres and radians; about
/// 50 relative motions, between pairs a tenth of the walk apart),
///
/// `R = V·diag(1, 1, d)·Uᵀ` from `H = U·S·Vᵀ` of the summed outer products. The rotations are what
/// fix `R_ho` when the walk's positions are nearly on a line (a person pacing back and forth),
/// about which the positions alone leave it free.
pub fn initial_guess(pairs: &[Pair]) -> (Pose, Pose) {
    let n = pairs.len() as f64;
    let ch = pairs.iter().fold(Vector3::zeros(), |a, p| a + p.p_h.translation.vector) / n;
    let cr = pairs.iter().fold(Vector3::zeros(), |a, p| a + p.p_r.translation.vector) / n;
    let mut h = Matrix3::zeros();
    for p in pairs {
        h += (p.p_h.translation.vector - ch) * (p.p_r.translation.vector - cr).transpose();
    }
    // About 50 relative motions between pairs a tenth of the walk apart: they fix what the
    // positions leave free, and where the positions fix it all they hardly move it.
    let step = (pairs.len() / 10).max(1);
    let stride = (pairs.len() / 50).max(1);
    for (i, j) in pairs.iter().zip(pairs.iter().skip(step)).step_by(stride) {
        let b = (i.p_h.rotation * j.p_h.rotation.inverse()).scaled_axis();
        let a = (i.p_r.rotation * j.p_r.rotation.inverse()).scaled_axis();
        h += b * a.transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let v = vt.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    let rot = UnitQuaternion::from_matrix(&r);
    let t = cr - rot * ch;
    let t_ho = Pose::from_parts(Translation3::from(t), rot);
    // T_ro = P_r⁻¹ · T_ho · P_h for each pair; average.
    let ys: Vec<Pose> = pairs.iter().map(|p| p.p_r.inverse() * t_ho * p.p_h).collect();
    let ty = ys.iter().fold(Vector3::zeros(), |a, y| a + y.translation.vector) / n;
    let ry = mean_rotation(ys.iter().map(|y| y.rotation));
    (t_ho, Pose::from_parts(Translation3::from(ty), ry))
}

type M13 = SMatrix<f64, 13, 13>;
type V13 = SVector<f64, 13>;

/// The marker's pose of pair `i` moved `eps` seconds along its velocity.
fn moved_marker(p: &Pair, twist: Option<&Vector6<f64>>, eps: f64) -> Pose {
    match twist {
        Some(xi) if eps != 0.0 => {
            let v = Vector3::new(xi[0], xi[1], xi[2]) * eps;
            let w = Vector3::new(xi[3], xi[4], xi[5]) * eps;
            p.p_r * Pose::from_parts(Translation3::from(v), UnitQuaternion::from_scaled_axis(w))
        }
        _ => p.p_r,
    }
}

fn pair_residual(
    pairs: &[Pair],
    twists: Option<&[Vector6<f64>]>,
    i: usize,
    x: &Pose,
    y: &Pose,
    eps: f64,
) -> Vector6<f64> {
    let p = &pairs[i];
    residual(x, y, &p.p_h, &moved_marker(p, twists.map(|t| &t[i]), eps))
}

/// The scaled residuals (mm, mrad) of every pair at `(x, y, eps)`, into `out`.
fn residuals_into(
    pairs: &[Pair],
    twists: Option<&[Vector6<f64>]>,
    x: &Pose,
    y: &Pose,
    eps: f64,
    out: &mut Vec<Vector6<f64>>,
) {
    out.clear();
    out.extend((0..pairs.len()).map(|i| scaled(&pair_residual(pairs, twists, i, x, y, eps))));
}

/// The weighted cost `Σ wᵢ |rᵢ|²` of scaled residuals.
fn cost(w: &[f64], r: &[Vector6<f64>]) -> f64 {
    w.iter().zip(r).map(|(w, r)| w * r.norm_squared()).sum()
}

/// `JᵀWJ` and `JᵀWr` over the 13 unknowns (`T_ho`, `T_ro`, the clock correction; without
/// velocities the last is held by a unit diagonal and a zero gradient), from the scaled
/// residuals `r` at `(x, y)`.
///
/// A pair's Jacobian is `J = [A | −I | c]` (×1000), with `A = [[R_hᵀ, −R_hᵀ[t_h]×], [0, R_hᵀ]]`
/// and `c` the clock column, so its blocks are summed in closed form instead of multiplying
/// the 6×13 matrices: `AᵀA = [[I, −T], [T, I − T²]]` with `T = [t_h]×` (the rotation drops
/// out), `Aᵀ = [[R_h, 0], [T·R_h, R_h]]`, and the `T_ro` block is `Σ wᵢ I`.
fn normal_equations(
    pairs: &[Pair],
    twists: Option<&[Vector6<f64>]>,
    w: &[f64],
    y: &Pose,
    r: &[Vector6<f64>],
) -> (M13, V13) {
    let ry = y.rotation.to_rotation_matrix().matrix().transpose();
    let ty = y.translation.vector;
    // Sums over the pairs: Σw, Σw·t, Σw·(I − T²), Σw·Aᵀ, Σw·Aᵀc, Σw·c, Σw·c·c, Σw·Aᵀr, Σw·r,
    // Σw·c·r.
    let (mut sw, mut swt) = (0.0, Vector3::zeros());
    let mut s_itt = Matrix3::zeros();
    let mut s_at = Matrix6::zeros();
    let (mut s_atc, mut s_c, mut s_cc) = (Vector6::zeros(), Vector6::zeros(), 0.0);
    let (mut s_atr, mut s_r, mut s_cr) = (Vector6::zeros(), Vector6::zeros(), 0.0);
    for (i, (p, &wi)) in pairs.iter().zip(w).enumerate() {
        if wi == 0.0 {
            continue;
        }
        let rh = *p.p_h.rotation.to_rotation_matrix().matrix();
        let th = p.p_h.translation.vector;
        let tt = skew(&th);
        let trh = tt * rh;
        let mut at = Matrix6::zeros();
        at.fixed_view_mut::<3, 3>(0, 0).copy_from(&rh);
        at.fixed_view_mut::<3, 3>(3, 0).copy_from(&trh);
        at.fixed_view_mut::<3, 3>(3, 3).copy_from(&rh);
        sw += wi;
        swt += th * wi;
        // I − T² = (1 + |t|²) I − t tᵀ.
        s_itt += (Matrix3::identity() * (1.0 + th.norm_squared()) - th * th.transpose()) * wi;
        s_at += at * wi;
        let ri = &r[i];
        s_atr += at * ri * wi;
        s_r += ri * wi;
        if let Some(t) = twists {
            let xi = &t[i];
            let (v, om) = (Vector3::new(xi[0], xi[1], xi[2]), Vector3::new(xi[3], xi[4], xi[5]));
            let ct = -ry * (v - ty.cross(&om));
            let cr = -ry * om;
            let c = Vector6::new(ct.x, ct.y, ct.z, cr.x, cr.y, cr.z);
            s_atc += at * c * wi;
            s_c += c * wi;
            s_cc += c.norm_squared() * wi;
            s_cr += c.dot(ri) * wi;
        }
    }
    let mut jtj = M13::zeros();
    let mut ata = Matrix6::zeros();
    let ts = skew(&swt);
    ata.fixed_view_mut::<3, 3>(0, 0).copy_from(&(Matrix3::identity() * sw));
    ata.fixed_view_mut::<3, 3>(0, 3).copy_from(&-ts);
    ata.fixed_view_mut::<3, 3>(3, 0).copy_from(&ts);
    ata.fixed_view_mut::<3, 3>(3, 3).copy_from(&s_itt);
    jtj.fixed_view_mut::<6, 6>(0, 0).copy_from(&ata);
    jtj.fixed_view_mut::<6, 6>(0, 6).copy_from(&-s_at);
    jtj.fixed_view_mut::<6, 6>(6, 0).copy_from(&-s_at.transpose());
    jtj.fixed_view_mut::<6, 6>(6, 6).copy_from(&(Matrix6::identity() * sw));
    jtj.fixed_view_mut::<6, 1>(0, 12).copy_from(&s_atc);
    jtj.fixed_view_mut::<1, 6>(12, 0).copy_from(&s_atc.transpose());
    jtj.fixed_view_mut::<6, 1>(6, 12).copy_from(&-s_c);
    jtj.fixed_view_mut::<1, 6>(12, 6).copy_from(&-s_c.transpose());
    jtj[(12, 12)] = s_cc;
    let mut jtr = V13::zeros();
    jtr.fixed_rows_mut::<6>(0).copy_from(&s_atr);
    jtr.fixed_rows_mut::<6>(6).copy_from(&-s_r);
    jtr[12] = s_cr;
    // The Jacobian's ×1000 (residuals are already scaled).
    jtj *= 1e6;
    jtr *= 1e3;
    if twists.is_none() {
        jtj[(12, 12)] = 1.0;
        jtr[12] = 0.0;
    }
    (jtj, jtr)
}

/// The relative decrease of the cost, as the Gauss–Newton model predicts it, below which the
/// solve has converged. At the minimum the first-order Jacobian's steps (about 0.1 µm) change
/// the cost by about 10⁻¹⁰ of itself either way, so a step predicted to gain less is not taken
/// (and not tried at twelve growing dampings).
const CONVERGED: f64 = 1e-10;

/// Weighted Levenberg–Marquardt from `(x, y, eps)`, whose scaled residuals are `res` on entry
/// and the answer's on return; returns the unknowns and the iterations used.
#[allow(clippy::too_many_arguments)]
fn levenberg_marquardt(
    pairs: &[Pair],
    twists: Option<&[Vector6<f64>]>,
    w: &[f64],
    mut x: Pose,
    mut y: Pose,
    mut eps: f64,
    max_iterations: usize,
    res: &mut Vec<Vector6<f64>>,
) -> Result<(Pose, Pose, f64, usize), CalibrationError> {
    let mut lambda = 1e-3;
    let mut current = cost(w, res);
    let mut trial = Vec::with_capacity(pairs.len());
    let mut it = 0;
    while it < max_iterations {
        it += 1;
        let (jtj, jtr) = normal_equations(pairs, twists, w, &y, res);
        let mut accepted = false;
        for _ in 0..12 {
            let mut a = jtj;
            for i in 0..13 {
                a[(i, i)] += lambda * jtj[(i, i)].max(1e-9);
            }
            let Some(chol) = a.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let delta = chol.solve(&(-jtr));
            // The Gauss–Newton model's decrease, `−2δᵀJᵀWr − δᵀJᵀWJδ`: where even that is
            // beyond the cost's resolution, no step lowers it measurably.
            let predicted = -2.0 * delta.dot(&jtr) - (delta.transpose() * jtj * delta)[0];
            if predicted <= CONVERGED * current {
                return Ok((x, y, eps, it));
            }
            let nx = retract(&x, &delta.fixed_rows::<6>(0).into_owned());
            let ny = retract(&y, &delta.fixed_rows::<6>(6).into_owned());
            let ne = if twists.is_some() { eps + delta[12] } else { eps };
            residuals_into(pairs, twists, &nx, &ny, ne, &mut trial);
            let c = cost(w, &trial);
            if c.is_finite() && c <= current {
                let gain = current - c;
                (x, y, eps, current) = (nx, ny, ne, c);
                std::mem::swap(res, &mut trial);
                lambda = (lambda * 0.3).max(1e-12);
                accepted = true;
                if delta.norm() < 1e-12 || gain <= 1e-15 * current.max(1e-30) {
                    return Ok((x, y, eps, it));
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            // No step lowers the cost: a minimum (to the Jacobian's accuracy).
            return Ok((x, y, eps, it));
        }
    }
    if current.is_finite() { Ok((x, y, eps, it)) } else { Err(CalibrationError::NoConvergence) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pairing::Pair;
    use nalgebra::Translation3;

    fn truth() -> (Pose, Pose) {
        (
            Pose::from_parts(
                Translation3::new(1.2, -0.3, 0.8),
                UnitQuaternion::from_euler_angles(0.05, 1.1, -0.02),
            ),
            Pose::from_parts(
                Translation3::new(0.01, -0.085, 0.035),
                UnitQuaternion::from_euler_angles(0.08, -0.05, 0.03),
            ),
        )
    }

    /// Pairs from a walk with head turns about `axes` (yaw, pitch, roll amplitudes, rad).
    fn walk(n: usize, amp: [f64; 3], walk_turns: bool) -> Vec<Pair> {
        let (t_ho, t_ro) = truth();
        (0..n)
            .map(|i| {
                let s = i as f64 / 60.0;
                let heading = if walk_turns { 0.8 * s } else { 0.0 };
                let yaw = heading + amp[0] * (2.5 * s).sin();
                let pitch = amp[1] * (3.4 * s + 1.0).sin();
                let roll = amp[2] * (1.9 * s).sin();
                let o = Pose::from_parts(
                    Translation3::new(1.2 * (0.8 * s).cos(), 1.65, 0.8 * (0.8 * s).sin()),
                    // Head frame: Y up (yaw), X across (pitch, nodding), Z back (roll).
                    UnitQuaternion::from_euler_angles(pitch, yaw, roll),
                );
                // Headset reports the optical centre in its world frame; mocap the marker.
                let p_h = t_ho.inverse() * o;
                let p_r = o * t_ro.inverse();
                Pair { t: s, p_h, p_r }
            })
            .collect()
    }

    /// The clock column of the Jacobian against central differences of the residual.
    #[test]
    fn the_clock_derivative_matches_finite_differences() {
        let (x, y) = truth();
        let p = walk(10, [0.6, 0.35, 0.08], true)[7];
        let xi = Vector6::new(0.2, -0.1, 0.3, 0.8, -0.5, 0.3);
        let r = |e: f64| pair_residual(&[p], Some(&[xi]), 0, &x, &y, e);
        let h = 1e-6;
        let numeric = (r(h) - r(-h)) / (2.0 * h);
        let r0 = scaled(&pair_residual(&[p], Some(&[xi]), 0, &x, &y, 0.0));
        let (jtj, _) = normal_equations(&[p], Some(&[xi]), &[1.0], &y, &[r0]);
        // jtj[(12, 12)] = |J_δ|² (×1000²): compare the norm and, through jtj's cross terms with
        // T_ro's block (−I), the vector itself.
        let analytic = -Vector6::from_iterator((6..12).map(|i| jtj[(i, 12)])) / 1e6;
        assert!(
            (jtj[(12, 12)] / 1e6 - numeric.norm_squared()).abs() < 1e-6 * numeric.norm_squared(),
            "{} {}",
            jtj[(12, 12)] / 1e6,
            numeric.norm_squared()
        );
        assert!((analytic - numeric).norm() < 1e-6 * numeric.norm(), "{analytic:?} {numeric:?}");
    }

    /// The normal equations summed in closed form equal `Σ wᵢ JᵢᵀJᵢ` and `Σ wᵢ Jᵢᵀrᵢ` of the
    /// 6×13 Jacobians written out, on a noisy walk with velocities and uneven weights.
    #[test]
    fn the_closed_form_normal_equations_equal_the_written_out_jacobians() {
        let (x, y) = truth();
        // Away from the answer, so the residuals are not small.
        let y = retract(&y, &Vector6::new(0.01, -0.02, 0.005, 0.03, -0.01, 0.02));
        let pairs = walk(40, [0.6, 0.35, 0.08], true);
        let twists: Vec<Vector6<f64>> = (0..pairs.len())
            .map(|i| {
                let s = i as f64;
                Vector6::new(s.sin(), 0.3 * s.cos(), -0.2, 0.7 * (0.5 * s).sin(), 0.1, -s.cos())
            })
            .collect();
        let w: Vec<f64> = (0..pairs.len()).map(|i| [1.0, 0.4, 0.0, 0.9][i % 4]).collect();
        for tw in [Some(twists.as_slice()), None] {
            let mut r = Vec::new();
            residuals_into(&pairs, tw, &x, &y, 0.002, &mut r);
            let (jtj, jtr) = normal_equations(&pairs, tw, &w, &y, &r);
            let ry = y.rotation.to_rotation_matrix().matrix().transpose();
            let mut dense = M13::zeros();
            let mut dense_r = V13::zeros();
            for (i, p) in pairs.iter().enumerate() {
                let rt = p.p_h.rotation.to_rotation_matrix().matrix().transpose();
                let mut j = SMatrix::<f64, 6, 13>::zeros();
                j.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
                j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-rt * skew(&p.p_h.translation.vector)));
                j.fixed_view_mut::<3, 3>(3, 3).copy_from(&rt);
                j.fixed_view_mut::<6, 6>(0, 6).copy_from(&-Matrix6::<f64>::identity());
                if let Some(t) = tw {
                    let xi = &t[i];
                    let (v, om) =
                        (Vector3::new(xi[0], xi[1], xi[2]), Vector3::new(xi[3], xi[4], xi[5]));
                    let ct = -ry * (v - y.translation.vector.cross(&om));
                    j.fixed_view_mut::<3, 1>(0, 12).copy_from(&ct);
                    j.fixed_view_mut::<3, 1>(3, 12).copy_from(&(-ry * om));
                }
                let j = j * 1000.0;
                dense += j.transpose() * j * w[i];
                dense_r += j.transpose() * r[i] * w[i];
            }
            if tw.is_none() {
                dense[(12, 12)] = 1.0;
            }
            assert!((jtj - dense).norm() < 1e-12 * dense.norm(), "{jtj} {dense}");
            assert!((jtr - dense_r).norm() < 1e-12 * dense_r.norm(), "{jtr} {dense_r}");
        }
    }

    /// A person pacing back and forth on a line, turning the head: the positions alone leave
    /// `R_ho` free about the line, and the walk's rotations fix it.
    #[test]
    fn the_initial_guess_holds_on_a_walk_along_a_line() {
        let (t_ho, t_ro) = truth();
        let pairs: Vec<Pair> = (0..300)
            .map(|i| {
                let s = i as f64 / 30.0;
                let o = Pose::from_parts(
                    Translation3::new((0.2 * s).sin(), 1.65, -0.2),
                    UnitQuaternion::from_euler_angles(
                        0.25 * (2.0 * s).sin(),
                        0.4 * (0.7 * s).sin(),
                        0.05 * (1.3 * s).sin(),
                    ),
                );
                Pair { t: s, p_h: t_ho.inverse() * o, p_r: o * t_ro.inverse() }
            })
            .collect();
        let (guess, _) = initial_guess(&pairs);
        let (_, angle) = crate::se3::distance(&guess, &t_ho);
        assert!(angle < 0.05, "R_ho {angle:.3} rad off");
    }

    #[test]
    fn noise_free_pairs_are_recovered_to_1e9() {
        let pairs = walk(500, [0.6, 0.35, 0.08], true);
        let sol = solve(&pairs, &SolveOptions::default()).unwrap();
        let (x, y) = truth();
        let (dxt, dxr) = crate::se3::distance(&sol.t_ho, &x);
        let (dyt, dyr) = crate::se3::distance(&sol.t_ro, &y);
        assert!(
            dxt < 1e-9 && dxr < 1e-9 && dyt < 1e-9 && dyr < 1e-9,
            "{dxt} {dxr} {dyt} {dyr} {sol:?}"
        );
        assert!(sol.residual_mm < 1e-6);
    }

    #[test]
    fn the_seeds_eq_9_direction_is_wrong_and_eq_1_is_right() {
        // With the transforms known, the one-sample update from eq. 1, T_ho = P_r·T_ro·P_h⁻¹,
        // gives T_ho back; the seed's eq. 9, T_ho = P_h⁻¹·P_r·T_ro, does not.
        let (x, y) = truth();
        let p = walk(10, [0.6, 0.35, 0.08], true)[7];
        let right = p.p_r * y * p.p_h.inverse();
        let wrong = p.p_h.inverse() * p.p_r * y;
        assert!(crate::se3::distance(&right, &x).0 < 1e-12);
        assert!(crate::se3::distance(&wrong, &x).0 > 0.1);
    }

    #[test]
    fn degenerate_walks_are_refused_with_the_missing_motion() {
        // Pure translation: no head rotation, no turning.
        let e = solve(&walk(500, [0.0, 0.0, 0.0], false), &SolveOptions::default()).unwrap_err();
        assert!(matches!(e, CalibrationError::TooLittleRotation { .. }), "{e}");
        assert!(e.to_string().contains("turn your head"));
        // Yaw only (walking round and turning left-right).
        let e = solve(&walk(500, [0.6, 0.0, 0.0], true), &SolveOptions::default()).unwrap_err();
        assert!(matches!(e, CalibrationError::OneAxisOnly { turned: "left-right", .. }), "{e}");
        assert!(e.to_string().contains("nod your head up-down"), "{e}");
        // Pitch only.
        let e = solve(&walk(500, [0.0, 0.5, 0.0], false), &SolveOptions::default()).unwrap_err();
        assert!(matches!(e, CalibrationError::OneAxisOnly { turned: "up-down", .. }), "{e}");
        let e = solve(&walk(20, [0.6, 0.35, 0.08], true), &SolveOptions::default()).unwrap_err();
        assert_eq!(e, CalibrationError::TooFewPairs { got: 20, need: 50 });
        let mut bad = walk(500, [0.6, 0.35, 0.08], true);
        bad[17].p_r.translation.vector.x = f64::NAN;
        assert_eq!(
            solve(&bad, &SolveOptions::default()).unwrap_err(),
            CalibrationError::NonFinite { pair: 17 }
        );
    }
}
