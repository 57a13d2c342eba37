//! The work of `holospray calibrate` ([`crate::cmd::calibrate`]): register a headset to the
//! mocap from a simulated walk or a recorded CSV ([`to_json`], [`to_text`]); `--sweep`, the
//! seed's fig. 3 (registration error against the number of pairs, [`mod@sweep`]); and the checks of
//! the method: walks of a second, independent generator, tracking through relocalisations,
//! and the coverage of the predicted bound ([`checks`]).

pub mod checks;
pub mod sweep;

pub use checks::*;
pub use sweep::*;

use holospray::config::Config;
use holospray::domain::figure::{LineChart, PALETTE, Point, Series};
use holospray::domain::rng::{Stream, stream};
use holospray_calibration::calibrate::{CalibrateOptions, Report, calibrate, calibrate_until};
use holospray_calibration::drift::MarkerPrior;
use holospray_calibration::se3::{Pose, distance};
use holospray_sim::headset::{Streams, Walk, hologram_error, simulate};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The registration in `--json`.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationJson {
    /// Headset world frame → mocap frame, 4 × 4, row-major.
    pub t_ho: [[f64; 4]; 4],
    /// Optical centre → headset marker frame, 4 × 4, row-major.
    pub t_ro: [[f64; 4]; 4],
    pub t_ho_translation_m: [f64; 3],
    pub t_ho_quaternion_xyzw: [f64; 4],
    pub t_ro_translation_m: [f64; 3],
    pub t_ro_quaternion_xyzw: [f64; 4],
    /// Mocap clock minus headset clock, seconds.
    pub clock_offset_s: f64,
    pub clock_correlation: Option<f64>,
    /// The offset's standard error from the joint solve, seconds.
    pub clock_offset_se_s: Option<f64>,
    /// Set when the walk's motion did not fix the offset: what was used instead.
    pub clock_note: Option<String>,
    /// Whether `T_ho` is the frame at the walk's end (the drift followed), not the batch's one
    /// frame for the whole walk.
    pub drift_followed: bool,
    /// When the drift model took the frame to creep at a constant velocity on top of its random
    /// walk: that velocity, a right-multiplied increment of `T_ho` per second (translation m/s,
    /// rotation rad/s).
    pub drift_creep_m_per_s: Option<[f64; 3]>,
    pub drift_creep_rad_per_s: Option<[f64; 3]>,
    /// Set when the drift model took the headset's own pose to wander and come back
    /// ([`holospray_calibration::drift::Wander`]): its time constant, s, and its covariance as
    /// a multiple of the white noise's.
    pub drift_wander_tau_s: Option<f64>,
    pub drift_wander_scale: Option<f64>,
    /// Set when the headset's frame jumped during the walk: seconds from the walk's start to
    /// the first report after it (only the reports after it were solved).
    pub frame_jump_s: Option<f64>,
    /// Set when the drift was not followed: why.
    pub drift_note: Option<String>,
    /// The covariance of `T_ro`'s error, 6 × 6 (a right-multiplied increment: translation m,
    /// rotation rad), when the drift was followed: with `t_ro`, what `calibrate --marker` takes
    /// from this file.
    pub t_ro_covariance: Option<[[f64; 6]; 6]>,
    /// Whether `--marker`'s `T_ro` was the prior of this walk's, and when it was given and not
    /// used, why.
    pub marker_used: bool,
    pub marker_note: Option<String>,
    /// The hologram error the solve predicts over the working volume (2 m × 1 m × 2 m, the
    /// same as `error_mm`), and its 95 % bound: mm, mrad.
    pub predicted_error_mm: Option<f64>,
    pub predicted_error_mrad: Option<f64>,
    pub bound_error_mm: Option<f64>,
    pub bound_error_mrad: Option<f64>,
    pub pairs: usize,
    pub inliers: usize,
    pub residual_mm: f64,
    pub residual_mrad: f64,
    pub excitation_deg: [f64; 3],
    /// Headset time from the first to the last pair, seconds.
    pub collection_s: f64,
    /// Simulation only: the registered hologram's error, the error of `T_ro`, the true offset.
    pub error_mm: Option<f64>,
    pub error_mrad: Option<f64>,
    pub t_ro_error_mm: Option<f64>,
    pub t_ro_error_mrad: Option<f64>,
    pub true_clock_offset_s: Option<f64>,
    /// `--track S`: the tracking after the batch.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracking: Option<TrackingReport>,
}

fn matrix(p: &Pose) -> [[f64; 4]; 4] {
    let m = p.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

pub(crate) fn parts(p: &Pose) -> ([f64; 3], [f64; 4]) {
    let t = p.translation.vector;
    // q and −q are the same rotation: show the one with w ≥ 0.
    let q = p.rotation.coords * if p.rotation.coords.w < 0.0 { -1.0 } else { 1.0 };
    ([t.x, t.y, t.z], [q.x, q.y, q.z, q.w])
}

/// The JSON of a report (with the simulation's truth when there is one).
pub fn to_json(r: &Report, sim: Option<&Streams>) -> CalibrationJson {
    let s = &r.solution;
    let (tht, thq) = parts(&s.t_ho);
    let (trt, trq) = parts(&s.t_ro);
    let truth = sim.map(|st| {
        let end = r.pairs.last().map_or(0.0, |p| p.t) - st.headset[0].t;
        let (mm, mrad) = hologram_error(&s.t_ho, &st.truth.t_ho_at(end));
        let (dt, dr) = distance(&s.t_ro, &st.truth.t_ro);
        (mm, mrad, dt * 1e3, dr * 1e3, st.clock_offset_s)
    });
    CalibrationJson {
        t_ho: matrix(&s.t_ho),
        t_ro: matrix(&s.t_ro),
        t_ho_translation_m: tht,
        t_ho_quaternion_xyzw: thq,
        t_ro_translation_m: trt,
        t_ro_quaternion_xyzw: trq,
        clock_offset_s: r.clock_offset_s,
        clock_correlation: r.clock.map(|c| c.correlation),
        clock_offset_se_s: r.clock_se_s,
        clock_note: r.clock_note.clone(),
        drift_followed: r.followed.is_some(),
        drift_creep_m_per_s: r.followed.as_ref().and_then(|f| f.creep).map(|c| [c[0], c[1], c[2]]),
        drift_creep_rad_per_s: r
            .followed
            .as_ref()
            .and_then(|f| f.creep)
            .map(|c| [c[3], c[4], c[5]]),
        drift_wander_tau_s: r.followed.as_ref().and_then(|f| f.wander).map(|w| w.tau_s),
        drift_wander_scale: r.followed.as_ref().and_then(|f| f.wander).map(|w| w.scale),
        frame_jump_s: r.frame_jump_s,
        drift_note: r.drift_note.clone(),
        t_ro_covariance: r
            .followed
            .as_ref()
            .map(|f| std::array::from_fn(|i| std::array::from_fn(|j| f.t_ro_covariance[(i, j)]))),
        marker_used: r.marker_used,
        marker_note: r.marker_note.clone(),
        predicted_error_mm: r.prediction.map(|p| p.error_mm),
        predicted_error_mrad: r.prediction.map(|p| p.error_mrad),
        bound_error_mm: r.prediction.map(|p| p.bound_mm),
        bound_error_mrad: r.prediction.map(|p| p.bound_mrad),
        pairs: s.pairs,
        inliers: s.inliers,
        residual_mm: s.residual_mm,
        residual_mrad: s.residual_mrad,
        excitation_deg: s.excitation_deg,
        collection_s: r.collection_s,
        error_mm: truth.map(|t| t.0),
        error_mrad: truth.map(|t| t.1),
        t_ro_error_mm: truth.map(|t| t.2),
        t_ro_error_mrad: truth.map(|t| t.3),
        true_clock_offset_s: truth.map(|t| t.4),
        tracking: None,
    }
}

/// The human-readable report.
pub fn to_text(source: &str, j: &CalibrationJson) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "holospray calibrate: {source}: {} pairs over {:.1} s of the headset's clock",
        j.pairs, j.collection_s
    );
    let se = j.clock_offset_se_s.map_or(String::new(), |e| format!(" ± {:.2} ms", 1000.0 * e));
    let _ =
        writeln!(s, "  clock offset (mocap − headset): {:+.1} ms{se}", 1000.0 * j.clock_offset_s);
    if let Some(note) = &j.clock_note {
        let _ = writeln!(s, "  {note}");
    }
    if let Some(t) = j.frame_jump_s {
        let _ = writeln!(
            s,
            "  the headset's frame jumped (relocalised) during the walk: solved on the {t:.1} s \
             after it"
        );
    }
    if let Some(note) = &j.drift_note {
        let _ = writeln!(s, "  {note}");
    }
    if j.drift_followed {
        let _ = writeln!(s, "  T_ho is the headset's frame at the walk's end (its drift followed)");
    }
    if let (Some(v), Some(w)) = (j.drift_creep_m_per_s, j.drift_creep_rad_per_s) {
        let norm = |a: [f64; 3]| a.iter().map(|x| x * x).sum::<f64>().sqrt();
        let _ = writeln!(
            s,
            "  the frame crept at {:.2} mm/s and {:.2} mrad/s during the walk (followed)",
            norm(v) * 1e3,
            norm(w) * 1e3
        );
    }
    if let (Some(tau), Some(scale)) = (j.drift_wander_tau_s, j.drift_wander_scale) {
        let _ = writeln!(
            s,
            "  the headset's pose wandered and came back (time constant {tau:.2} s, {:.0} % of \
             its noise's variance): not followed as drift",
            scale * 100.0
        );
    }
    if j.marker_used {
        let _ = writeln!(
            s,
            "  T_ro from --marker was the prior of this walk's (the walk agrees with it)"
        );
    }
    if let Some(note) = &j.marker_note {
        let _ = writeln!(s, "  --marker {note}");
    }
    for (name, m, t, q) in [
        ("T_ho (headset world → mocap)", &j.t_ho, &j.t_ho_translation_m, &j.t_ho_quaternion_xyzw),
        (
            "T_ro (optical centre → headset marker)",
            &j.t_ro,
            &j.t_ro_translation_m,
            &j.t_ro_quaternion_xyzw,
        ),
    ] {
        let _ = writeln!(s, "  {name}:");
        for row in m {
            let _ = writeln!(
                s,
                "    [{:>10.6} {:>10.6} {:>10.6} {:>10.6}]",
                row[0], row[1], row[2], row[3]
            );
        }
        let _ = writeln!(
            s,
            "    translation ({:.4}, {:.4}, {:.4}) m, quaternion x y z w ({:.6}, {:.6}, {:.6}, {:.6})",
            t[0], t[1], t[2], q[0], q[1], q[2], q[3]
        );
    }
    let outliers = if j.inliers < j.pairs {
        format!("; {} outliers left out", j.pairs - j.inliers)
    } else {
        String::new()
    };
    let _ = writeln!(
        s,
        "  residuals: {:.2} mm, {:.2} mrad RMS over {} of {} pairs{outliers}",
        j.residual_mm, j.residual_mrad, j.inliers, j.pairs
    );
    let e = j.excitation_deg;
    let _ = writeln!(
        s,
        "  head rotation: {:.1}°, {:.1}°, {:.1}° (spread about its principal axes)",
        e[0], e[1], e[2]
    );
    if let (Some(mm), Some(mrad), Some(bmm), Some(bmrad)) =
        (j.predicted_error_mm, j.predicted_error_mrad, j.bound_error_mm, j.bound_error_mrad)
    {
        let _ = writeln!(
            s,
            "  predicted hologram error {mm:.2} mm, {mrad:.2} mrad (95 % under {bmm:.2} mm, \
             {bmrad:.2} mrad)"
        );
    }
    if let (Some(mm), Some(mrad)) = (j.error_mm, j.error_mrad) {
        let _ = writeln!(
            s,
            "  against the truth: hologram {mm:.2} mm, {mrad:.2} mrad; T_ro {:.2} mm, {:.2} mrad; true clock offset {:+.1} ms",
            j.t_ro_error_mm.unwrap_or(0.0),
            j.t_ro_error_mrad.unwrap_or(0.0),
            1000.0 * j.true_clock_offset_s.unwrap_or(0.0)
        );
    }
    if let Some(t) = &j.tracking {
        let rec: Vec<String> = t
            .recovery_s
            .iter()
            .map(|r| r.map_or("never".to_string(), |r| format!("{r:.2} s")))
            .collect();
        let _ = writeln!(
            s,
            "  tracking {:.0} s: {} jumps, {} detected, {} false detections; back within 2 mm after \
             [{}]; hologram error median {:.2} mm, 95th percentile {:.2} mm (median {:.2} mm \
             with the true T_ro and clock offset)",
            t.seconds,
            t.jumps,
            t.detected,
            t.false_detections,
            rec.join(", "),
            t.error_mm_p50,
            t.error_mm_p95,
            t.known_t_ro_error_mm_p50
        );
        let half = |v: &[Option<f64>]| {
            let x: Vec<f64> = v.iter().flatten().copied().collect();
            (holospray::domain::stats::median(&x), x.iter().filter(|&&e| e > 2.0).count())
        };
        if !t.error_mm_at_0_5_s.is_empty() {
            let ((m, k), (om, ok)) =
                (half(&t.error_mm_at_0_5_s), half(&t.oracle_error_mm_at_0_5_s));
            let _ = writeln!(
                s,
                "  0.5 s after a jump: hologram error median {m:.2} mm ({k} over 2 mm); with the \
                 true T_ro and clock offset, the mean of the reports after the jump {om:.2} mm \
                 ({ok} over 2 mm)"
            );
        }
    }
    s
}

/// The marker offset of an earlier `calibrate --json` (its `t_ro` and `t_ro_covariance`), as the
/// prior of a later walk's `T_ro` (`calibrate --marker FILE`).
pub fn read_marker(path: &Path) -> Result<MarkerPrior, String> {
    use nalgebra::{Matrix3, Matrix6, Rotation3, Translation3, UnitQuaternion};
    let what = |e: &str| {
        format!(
            "{}: {e}; the file should be what `holospray calibrate … --json` printed for a walk \
             that followed the drift (it holds t_ro and t_ro_covariance)",
            path.display()
        )
    };
    /// What `--marker` reads of a `--json`.
    #[derive(Deserialize)]
    struct MarkerFile {
        t_ro: [[f64; 4]; 4],
        t_ro_covariance: Option<[[f64; 6]; 6]>,
    }
    let text = std::fs::read_to_string(path).map_err(|e| what(&format!("cannot read it ({e})")))?;
    let MarkerFile { t_ro: m, t_ro_covariance } =
        serde_json::from_str(&text).map_err(|e| what(&format!("not a calibration ({e})")))?;
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    if (r.transpose() * r - Matrix3::identity()).abs().max() > 1e-6 || r.determinant() < 0.0 {
        return Err(what("t_ro's rotation is not a rotation"));
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t_ro = Pose::from_parts(Translation3::new(m[0][3], m[1][3], m[2][3]), rotation);
    let c = t_ro_covariance.ok_or_else(|| what("no t_ro_covariance"))?;
    let covariance = Matrix6::from_fn(|i, j| c[i][j]);
    if (covariance - covariance.transpose()).abs().max() > 1e-12 || covariance.cholesky().is_none()
    {
        return Err(what("t_ro_covariance is not a covariance (symmetric, positive definite)"));
    }
    Ok(MarkerPrior { t_ro, covariance })
}

/// A simulated calibration walk long enough for `pairs` pairs (at the headset's rate, every
/// report makes a pair at a walking pace), without relocalisations: the sweep measures the
/// solve, the filter handles jumps.
pub fn simulated_walk(config: &Config, seed: u64, pairs: usize) -> Streams {
    let mut c = config.clone();
    c.headset.jumps_per_minute = 0.0;
    let duration = pairs as f64 / c.headset.rate_hz * 1.3 + 3.0;
    simulate(&c, &mut stream(seed, Stream::Headset), Walk::Calibration, duration, None)
}

/// Calibrates a simulated walk.
pub fn calibrate_simulated(
    config: &Config,
    seed: u64,
    pairs: usize,
    marker: Option<MarkerPrior>,
) -> Result<(Report, Streams), String> {
    let streams = simulated_walk(config, seed, pairs);
    let mut o = CalibrateOptions::from_config(&config.calibration);
    o.pairs = Some(pairs);
    o.marker = marker;
    let r = calibrate_until(&streams.headset, &streams.mocap, &o).map_err(|e| e.to_string())?;
    Ok((r, streams))
}

/// Calibrates a recorded CSV (with `marker` as the prior of its `T_ro`, when given).
pub fn calibrate_csv(
    config: &Config,
    path: &Path,
    pairs: Option<usize>,
    marker: Option<MarkerPrior>,
) -> Result<Report, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    let (headset, mocap) = holospray_calibration::poses_csv::read(&text)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let mut o = CalibrateOptions::from_config(&config.calibration);
    o.pairs = pairs;
    o.marker = marker;
    calibrate_until(&headset, &mocap, &o).map_err(|e| format!("{}: {e}", path.display()))
}
