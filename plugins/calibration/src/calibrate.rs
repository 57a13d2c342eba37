//! Calibration of two recorded streams, end to end: clock offset → pairing → batch solve.

use crate::drift::DriftRate;
use crate::pairing::{
    ClockOffset, Pair, Stamped, estimate_clock_offset, median_time_difference, pair_streams,
    twist_at,
};
use crate::solve::{
    CalibrationError, MAX_RESIDUAL_MM, MAX_RESIDUAL_MRAD, Solution, SolveOptions, solve,
    solve_with_clock,
};
use holospray::config::CalibrationConfig;

/// How to calibrate a pair of streams.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrateOptions {
    /// Use the first this-many pairs (all when `None`).
    pub pairs: Option<usize>,
    pub hold_off_m: f64,
    pub max_gap_s: f64,
    pub max_clock_offset_s: f64,
    /// Estimate the clock offset (otherwise the clocks are taken to agree, or to differ by
    /// `prior_offset_s`).
    pub estimate_offset: bool,
    /// Known part of the offset (mocap minus headset clock), seconds; `None`: the streams'
    /// median time difference when their clocks look unrelated (more than a minute apart),
    /// else 0.
    pub prior_offset_s: Option<f64>,
    pub solve: SolveOptions,
    /// How the headset frame's drift during the walk is met.
    pub drift: Drift,
    /// The working volume the predicted error is averaged over.
    pub volume: crate::predict::Volume,
    /// Collection stops once the predicted 95 % bound is under this: mm and mrad (0: no
    /// condition; both 0: collect `pairs`).
    pub stop_at: (f64, f64),
    /// `T_ro` from an earlier calibration of the same marker on the same headset: used as the
    /// prior of the walk's `T_ro` when the walk agrees with it ([`crate::drift::MARKER_GATE`]).
    pub marker: Option<crate::drift::MarkerPrior>,
}

/// How the headset frame's drift during the walk is met.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drift {
    /// One `T_ho` for the whole walk (the seed's batch solve); its prediction counts no drift.
    Ignore,
    /// `T_ho(t)` a random walk of this rate, followed to the walk's end ([`crate::drift::follow`]).
    Follow(DriftRate),
    /// The same at the multiple of this prior rate the walk's pairs make most likely
    /// ([`crate::drift::follow_fitted`]).
    Fitted(DriftRate),
}

impl CalibrateOptions {
    /// The options of a configuration.
    pub fn from_config(c: &CalibrationConfig) -> Self {
        Self {
            pairs: Some(c.pairs),
            hold_off_m: c.hold_off_m,
            max_gap_s: c.max_gap_s,
            max_clock_offset_s: c.max_clock_offset_s,
            estimate_offset: true,
            prior_offset_s: None,
            drift: Drift::Fitted(DriftRate {
                translation_m: c.drift_m_per_sqrt_s,
                rotation_rad: c.drift_rad_per_sqrt_s,
            }),
            volume: crate::predict::Volume::ROOM,
            stop_at: (c.stop_at_mm, c.stop_at_mrad),
            marker: None,
            solve: SolveOptions {
                min_pairs: c.min_pairs,
                min_rotation_rad: c.min_rotation_deg.to_radians(),
                min_second_axis_rad: c.min_second_axis_deg.to_radians(),
                ..SolveOptions::default()
            },
        }
    }

    /// Whether collection stops on the bound ([`CalibrateOptions::stop_at`]).
    #[must_use]
    pub fn stops(&self) -> bool {
        self.stop_at.0 > 0.0 || self.stop_at.1 > 0.0
    }

    /// Whether `r`'s predicted bound is under [`CalibrateOptions::stop_at`] (false without a
    /// stop or a prediction).
    #[must_use]
    pub fn good_enough(&self, r: &Report) -> bool {
        let (mm, mrad) = self.stop_at;
        self.stops()
            && r.prediction.is_some_and(|p| {
                (mm <= 0.0 || p.bound_mm <= mm) && (mrad <= 0.0 || p.bound_mrad <= mrad)
            })
    }
}

/// How often, in the headset's time, a walk that stops on its bound is solved to see whether it
/// is good enough, seconds.
pub const STOP_CHECK_S: f64 = 0.5;

/// [`calibrate`] on the shortest start of the walk that is good enough
/// ([`CalibrateOptions::good_enough`]), tried every [`STOP_CHECK_S`] of the headset's reports:
/// the walk as a lab with `calibration.stop_at_mm` would have collected it. Without a stop, or
/// when no start is good enough before `pairs` pairs or the end of the walk, the same as
/// [`calibrate`] on all of it.
pub fn calibrate_until(
    headset: &[Stamped],
    mocap: &[Stamped],
    o: &CalibrateOptions,
) -> Result<Report, CalibrationError> {
    let Some(first) = headset.first().map(|h| h.t) else { return calibrate(headset, mocap, o) };
    if !o.stops() {
        return calibrate(headset, mocap, o);
    }
    let mut k = 1;
    loop {
        let cut = headset.partition_point(|h| h.t <= first + k as f64 * STOP_CHECK_S);
        if cut >= headset.len() {
            return calibrate(headset, mocap, o);
        }
        k += 1;
        let Ok(r) = calibrate(&headset[..cut], mocap, o) else { continue };
        if o.good_enough(&r) || o.pairs.is_some_and(|n| r.pairs.len() >= n) {
            return Ok(r);
        }
    }
}

/// What a calibration found.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub solution: Solution,
    /// The clock offset used (mocap minus headset clock), and how it was found.
    pub clock_offset_s: f64,
    /// The first estimate (angular-speed correlation), where the motion gave one.
    pub clock: Option<ClockOffset>,
    /// The standard error of the offset from the joint solve, seconds.
    pub clock_se_s: Option<f64>,
    /// Set when the offset was not estimated: why, and what was used instead.
    pub clock_note: Option<String>,
    /// With [`Drift::Follow`]: the frame at the walk's end, as the solution's `T_ho`.
    pub followed: Option<crate::drift::Followed>,
    /// Set when the headset's frame jumped during the walk: the headset time from the walk's
    /// start to the first report after the jump, seconds (only the reports after it were
    /// solved).
    pub frame_jump_s: Option<f64>,
    /// Set when the drift was to be followed and was not: why.
    pub drift_note: Option<String>,
    /// Whether [`CalibrateOptions::marker`] was the prior of `T_ro`.
    pub marker_used: bool,
    /// Set when a marker prior was given and not used: why.
    pub marker_note: Option<String>,
    /// The predicted hologram error over [`CalibrateOptions::volume`] and its 95 % bound.
    pub prediction: Option<crate::predict::Prediction>,
    /// The pairs solved on.
    pub pairs: Vec<Pair>,
    /// Headset-clock time from the first to the last pair used, seconds.
    pub collection_s: f64,
}

/// The largest standard error of a clock offset that is used, seconds: a walk whose motion
/// fixes the offset no better than this is solved with the clocks as they are known.
pub const MAX_CLOCK_SE_S: f64 = 0.001;
/// The largest share of pairs beyond the drift filter's gate (percent) with which its answer is
/// taken: more, and the pairs do not fit the drift model.
pub const MAX_GATED_PERCENT: usize = 5;
/// The half-baseline of the marker's velocity, seconds.
const TWIST_H_S: f64 = 0.02;

/// Aligns the clocks, pairs the streams, solves, and follows `T_ho` to the walk's end
/// ([`CalibrateOptions::drift`]).
///
/// A jump of the headset's frame during the walk (a relocalisation, [`crate::drift::JUMP_RUN`]
/// pairs in a row beyond the drift filter's gate) splits the walk: it is solved again on the
/// reports after the jump ([`Report::frame_jump_s`] says where it was), or refused with
/// [`CalibrationError::FrameJumped`] when too few pairs came after it. When the reports after
/// it show a jump again, or more than [`MAX_GATED_PERCENT`] of the pairs are beyond the gate,
/// the drift model does not fit the pairs: the batch's one frame is the answer, and
/// [`Report::drift_note`] says so. An answer whose residuals no headset's noise explains is
/// refused ([`CalibrationError::PoorFit`]).
pub fn calibrate(
    headset: &[Stamped],
    mocap: &[Stamped],
    o: &CalibrateOptions,
) -> Result<Report, CalibrationError> {
    let r = split_at_a_jump(headset, mocap, o)?;
    let s = &r.solution;
    if s.residual_mm <= MAX_RESIDUAL_MM && s.residual_mrad <= MAX_RESIDUAL_MRAD {
        Ok(r)
    } else {
        Err(CalibrationError::PoorFit {
            residual_mm: s.residual_mm,
            residual_mrad: s.residual_mrad,
        })
    }
}

/// [`calibrate`] before its check of the residuals.
fn split_at_a_jump(
    headset: &[Stamped],
    mocap: &[Stamped],
    o: &CalibrateOptions,
) -> Result<Report, CalibrationError> {
    let start = headset.first().map_or(0.0, |h| h.t);
    let r = calibrate_once(headset, mocap, o)?;
    let Some(jump) = r.followed.as_ref().and_then(|f| f.jump_at) else { return Ok(r) };
    let from = headset.partition_point(|h| h.t < jump);
    let after = pair_streams(&headset[from..], mocap, r.clock_offset_s, o.hold_off_m, o.max_gap_s);
    if from == 0 || after.len() < o.solve.min_pairs.max(3) {
        return Err(CalibrationError::FrameJumped { after_s: jump - start });
    }
    let mut r = calibrate_once(&headset[from..], mocap, o)?;
    if r.followed.as_ref().is_some_and(|f| f.jump_at.is_some()) {
        // A second jump: more likely pairs the drift model does not fit than two
        // relocalisations in seconds. The batch's one frame for the whole walk.
        let batch = CalibrateOptions { drift: Drift::Ignore, ..*o };
        let mut r = calibrate_once(headset, mocap, &batch)?;
        r.drift_note = Some(NOT_FOLLOWED.to_string());
        return Ok(r);
    }
    r.frame_jump_s = Some(headset[from].t - start);
    Ok(r)
}

/// [`Report::drift_note`] when the drift model does not fit the pairs.
const NOT_FOLLOWED: &str = "the pairs do not fit the drift model (a wrong clock offset, a \
    marker that moved on the headset?): T_ho is the batch's one frame for the whole walk";

/// One calibration of the whole stretch (see [`calibrate`]).
///
/// The offset is one more unknown of the solve ([`solve_with_clock`]): the streams are paired at
/// the current offset, the joint solve gives `T_ho`, `T_ro` and a correction of the offset, and
/// the streams are paired again at the corrected offset, until it moves by less than 0.05 ms.
/// It starts from the angular-speed correlation (or the prior, when the head's speed profile
/// gives none). An offset whose standard error is over [`MAX_CLOCK_SE_S`], or that wanders out
/// of `prior ± max_clock_offset_s`, is not used: the walk is solved with the prior, and
/// [`Report::clock_note`] says so.
fn calibrate_once(
    headset: &[Stamped],
    mocap: &[Stamped],
    o: &CalibrateOptions,
) -> Result<Report, CalibrationError> {
    let prior = o.prior_offset_s.unwrap_or_else(|| {
        median_time_difference(headset, mocap).filter(|d| d.abs() > 60.0).unwrap_or(0.0)
    });
    let range =
        if (prior != 0.0) && o.prior_offset_s.is_none() { 5.0 } else { o.max_clock_offset_s };
    let clock =
        if o.estimate_offset { estimate_clock_offset(headset, mocap, prior, range) } else { None };
    let pair = |offset: f64| {
        let mut p = pair_streams(headset, mocap, offset, o.hold_off_m, o.max_gap_s);
        if let Some(n) = o.pairs {
            p.truncate(n);
        }
        p
    };
    let report = |offset: f64, pairs: Vec<Pair>, mut solution: Solution, se, note| {
        let run = |marker| match o.drift {
            Drift::Ignore => None,
            Drift::Follow(rate) => {
                crate::drift::follow(&pairs, &solution.t_ho, &solution.t_ro, rate, marker)
            }
            Drift::Fitted(prior) => {
                crate::drift::follow_fitted(&pairs, &solution.t_ho, &solution.t_ro, prior, marker)
            }
        };
        let mut followed = run(None);
        // The marker's prior, if the walk's own T_ro agrees with it.
        let (mut marker_used, mut marker_note) = (false, None);
        match (&o.marker, &followed) {
            (None, _) => {}
            (Some(_), None) => {
                marker_note = Some("not used: the drift was not followed".to_string());
            }
            (Some(m), Some(free)) => {
                let d2 = m.distance2(&free.t_ro, &free.t_ro_covariance);
                if d2 <= crate::drift::MARKER_GATE {
                    if let Some(f) = run(Some(m)) {
                        followed = Some(f);
                        marker_used = true;
                    }
                } else {
                    let (mm, mrad) = crate::se3::distance(&m.t_ro, &free.t_ro);
                    marker_note = Some(format!(
                        "not used: this walk puts the marker {:.1} mm and {:.1} mrad from it \
                         (squared Mahalanobis distance {d2:.0}, over {}): if the marker was \
                         moved on the headset, calibrate it again with a long walk",
                        mm * 1e3,
                        mrad * 1e3,
                        crate::drift::MARKER_GATE
                    ));
                }
            }
        }
        // A drift model the pairs do not fit (many beyond its gate, without a jump: a wrong
        // clock, a bent marker) is not followed; the batch's answer stands.
        let fits = |f: &crate::drift::Followed| {
            f.jump_at.is_some() || f.gated * 100 <= pairs.len() * MAX_GATED_PERCENT
        };
        let drift_note = followed.as_ref().filter(|f| !fits(f)).map(|_| NOT_FOLLOWED.to_string());
        let followed = followed.filter(fits);
        if let Some(f) = &followed {
            solution.t_ho = f.t_ho;
            solution.t_ro = f.t_ro;
            solution.t_ho_covariance = Some(f.covariance);
        }
        let prediction = solution
            .t_ho_covariance
            .map(|cov| crate::predict::predict(&o.volume, &solution.t_ho, &cov, 400));
        let collection_s = match (pairs.first(), pairs.last()) {
            (Some(a), Some(b)) => b.t - a.t,
            _ => 0.0,
        };
        Report {
            solution,
            clock_offset_s: offset,
            clock,
            clock_se_s: se,
            clock_note: note,
            followed,
            frame_jump_s: None,
            drift_note,
            marker_used,
            marker_note,
            prediction,
            pairs,
            collection_s,
        }
    };
    if !o.estimate_offset {
        let pairs = pair(prior);
        let solution = solve(&pairs, &o.solve)?;
        return Ok(report(prior, pairs, solution, None, None));
    }
    let mut offset = clock.map_or(prior, |c| c.offset_s);
    let mut last = None;
    for _ in 0..12 {
        // The pairs whose marker velocity can be had (not at the very ends of the mocap).
        let (pairs, twists): (Vec<Pair>, Vec<_>) =
            pair_streams(headset, mocap, offset, o.hold_off_m, o.max_gap_s)
                .into_iter()
                .filter_map(|p| {
                    twist_at(mocap, p.t + offset, TWIST_H_S, o.max_gap_s).map(|x| (p, x))
                })
                .take(o.pairs.unwrap_or(usize::MAX))
                .unzip();
        let solution = solve_with_clock(&pairs, &twists, &o.solve)?;
        let eps = solution.clock_correction_s.unwrap_or(0.0);
        let done = eps.abs() < 5e-5;
        last = Some((offset + eps, pairs, solution));
        offset += eps.clamp(-0.05, 0.05);
        if done || (offset - prior).abs() > range + 0.05 {
            break;
        }
    }
    let Some((found, pairs, solution)) = last else { return Err(CalibrationError::NoConvergence) };
    let se = solution.clock_se_s.unwrap_or(f64::INFINITY);
    if se <= MAX_CLOCK_SE_S && (found - prior).abs() <= range {
        return Ok(report(found, pairs, solution, Some(se), None));
    }
    let note = format!(
        "the motion does not fix the clock offset (estimate {:+.1} ms, standard error {:.1} ms): \
         solved with the clocks {}",
        found * 1e3,
        se * 1e3,
        if prior == 0.0 { "in sync".to_string() } else { format!("{:+.1} ms apart", prior * 1e3) }
    );
    let pairs = pair(prior);
    let solution = solve(&pairs, &o.solve)?;
    Ok(report(prior, pairs, solution, Some(se), Some(note)))
}
