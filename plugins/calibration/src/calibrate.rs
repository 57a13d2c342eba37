//! Calibration of two recorded streams, end to end: clock offset → pairing → batch solve.

use crate::pairing::{
    ClockOffset, Pair, Stamped, estimate_clock_offset, median_time_difference, pair_streams,
    twist_at,
};
use crate::solve::{CalibrationError, Solution, SolveOptions, solve, solve_with_clock};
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
    /// The least drift the prediction counts, per axis per √s: m, rad.
    pub drift_prior: (f64, f64),
}

/// The registration at the walk's end: the batch's `T_ho` is one frame for the whole walk, and
/// the headset's frame drifts during it. With a time constant, `T_ho` is then followed over the
/// pairs in time order, `T_ro` fixed, by the drift filter's exponential average from the batch's
/// answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drift {
    /// The batch's `T_ho`.
    Ignore,
    /// Followed with this time constant, seconds.
    TimeConstant(f64),
    /// Followed with the time constant the pairs' own variogram gives (none when it shows no
    /// drift): see [`drift_time_constant`].
    FromPairs,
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
            drift: Drift::FromPairs,
            volume: crate::predict::Volume::ROOM,
            drift_prior: (c.drift_m_per_sqrt_s, c.drift_rad_per_sqrt_s),
            solve: SolveOptions {
                min_pairs: c.min_pairs,
                min_rotation_rad: c.min_rotation_deg.to_radians(),
                min_second_axis_rad: c.min_second_axis_deg.to_radians(),
                ..SolveOptions::default()
            },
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
    /// The time constant `T_ho` was followed with to the walk's end ([`Drift`]), seconds.
    pub drift_tau_s: Option<f64>,
    /// The predicted hologram error over [`CalibrateOptions::volume`] and its 95 % bound.
    pub prediction: Option<crate::predict::Prediction>,
    /// The pairs solved on.
    pub pairs: Vec<Pair>,
    /// Headset-clock time from the first to the last pair used, seconds.
    pub collection_s: f64,
}

/// The time constant that follows the headset's drift best, from the pairs themselves: the
/// one-pair estimates `T_i = P_r·T_ro·P_h⁻¹` differ from the batch's `T_ho` by noise (the same
/// at every lag) and drift (growing with the lag): their variogram `γ(L) = ½·E|e(t+L) − e(t)|²`
/// is fitted as `r + ½·q·L` (`e` the displacement at the walk's centre and the rotation × 1 m),
/// and the steady-state Kalman gain `K` of a random walk of rate `q` seen with noise `r` every
/// `Δt` gives `τ = Δt / K`. `None` when the variogram shows no drift.
pub fn drift_time_constant(pairs: &[Pair], s: &Solution) -> Option<f64> {
    DriftFit::of(pairs, s)?.time_constant()
}

/// The steady state of a random walk of `q` a step seen with noise `r`: `P⁻ = P + q`,
/// `K = P⁻/(P⁻ + r)`, `P = (1 − K)·P⁻`. Returns `(K, P)`.
fn steady_gain(q: f64, r: f64) -> (f64, f64) {
    let mut p = r;
    for _ in 0..500 {
        let prior = p + q;
        p = prior * r / (prior + r);
    }
    ((p + q) / (p + q + r), p)
}

/// The variogram of the one-pair estimates against the batch's `T_ho`, fitted as `r + ½qL`
/// (per pair step `Δt`: `r` the noise, `q` the random walk's variance a step): for all six
/// components together, and for the translation (at the walk's centre, m², summed over the
/// axes) and the rotation (rad²) apart. `None` for a part that shows no drift.
#[derive(Debug, Clone, Copy)]
struct DriftFit {
    dt: f64,
    span: f64,
    centre: nalgebra::Point3<f64>,
    all: Option<(f64, f64)>,
    translation: Option<(f64, f64)>,
    rotation: Option<(f64, f64)>,
}

impl DriftFit {
    fn of(pairs: &[Pair], s: &Solution) -> Option<Self> {
        let n = pairs.len();
        if n < 50 {
            return None;
        }
        let c = pairs.iter().fold(nalgebra::Vector3::zeros(), |a, p| a + p.p_r.translation.vector)
            / n as f64;
        let at = nalgebra::Point3::from(c);
        let inv = s.t_ho.inverse();
        let e: Vec<(f64, nalgebra::Vector6<f64>)> = pairs
            .iter()
            .map(|p| {
                let d = p.p_r * s.t_ro * p.p_h.inverse() * inv;
                let t = d * at - at;
                let r = d.rotation.scaled_axis();
                (p.t, nalgebra::Vector6::new(t.x, t.y, t.z, r.x, r.y, r.z))
            })
            .collect();
        let span = e[n - 1].0 - e[0].0;
        let dt = span / (n - 1) as f64;
        // Lags of 1 pair up to 2 s (or half the walk).
        let max_lag = ((2.0f64.min(span / 2.0)) / dt).floor() as usize;
        if max_lag < 4 {
            return None;
        }
        let fit = |part: &dyn Fn(&nalgebra::Vector6<f64>) -> f64| {
            let (mut sl, mut sg, mut sll, mut slg, mut m) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for k in (1..=max_lag).step_by((max_lag / 20).max(1)) {
                let mut g = 0.0;
                for i in 0..n - k {
                    g += 0.5 * part(&(e[i + k].1 - e[i].1));
                }
                g /= (n - k) as f64;
                let l = e[k].0 - e[0].0;
                sl += l;
                sg += g;
                sll += l * l;
                slg += l * g;
                m += 1.0;
            }
            let b = (m * slg - sl * sg) / (m * sll - sl * sl);
            let a = (sg - b * sl) / m;
            (b > 0.0 && a > 0.0).then_some((a, 2.0 * b * dt))
        };
        Some(Self {
            dt,
            span,
            centre: at,
            all: fit(&|v| v.norm_squared()),
            translation: fit(&|v| v[0] * v[0] + v[1] * v[1] + v[2] * v[2]),
            rotation: fit(&|v| v[3] * v[3] + v[4] * v[4] + v[5] * v[5]),
        })
    }

    /// `τ = Δt / K` of the whole fit (see [`drift_time_constant`]).
    fn time_constant(&self) -> Option<f64> {
        let (r, q) = self.all?;
        Some(self.dt / steady_gain(q, r).0)
    }

    /// The spread per axis of the drift the registration carries: followed (the steady-state
    /// posterior of each part) or not (the walk's drift about its mean frame, `q·T/3` per step
    /// rate; nothing for a part that shows no drift).
    ///
    /// `prior` is the least drift counted (per axis per √s): the walk's own variogram rarely
    /// shows drift above its noise.
    fn spread(&self, followed: bool, prior: (f64, f64)) -> crate::predict::DriftSpread {
        let per_axis = |part: Option<(f64, f64)>, prior: f64| {
            // Per axis, a step.
            let q_prior = prior * prior * self.dt;
            match part {
                Some((r, q)) if followed => steady_gain((q / 3.0).max(q_prior), r / 3.0).1.sqrt(),
                _ => {
                    let q = part.map_or(0.0, |(_, q)| q / 3.0).max(q_prior);
                    (q / self.dt * self.span / 3.0).sqrt()
                }
            }
        };
        crate::predict::DriftSpread {
            centre: self.centre,
            translation_m: per_axis(self.translation, prior.0),
            rotation_rad: per_axis(self.rotation, prior.1),
        }
    }
}

/// The largest standard error of a clock offset that is used, seconds: a walk whose motion
/// fixes the offset no better than this is solved with the clocks as they are known.
pub const MAX_CLOCK_SE_S: f64 = 0.001;
/// The half-baseline of the marker's velocity, seconds.
const TWIST_H_S: f64 = 0.02;

/// Aligns the clocks, pairs the streams, solves, and follows `T_ho` to the walk's end
/// ([`CalibrateOptions::drift`]).
///
/// The offset is one more unknown of the solve ([`solve_with_clock`]): the streams are paired at
/// the current offset, the joint solve gives `T_ho`, `T_ro` and a correction of the offset, and
/// the streams are paired again at the corrected offset, until it moves by less than 0.05 ms.
/// It starts from the angular-speed correlation (or the prior, when the head's speed profile
/// gives none). An offset whose standard error is over [`MAX_CLOCK_SE_S`], or that wanders out
/// of `prior ± max_clock_offset_s`, is not used: the walk is solved with the prior, and
/// [`Report::clock_note`] says so.
pub fn calibrate(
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
        let fit = DriftFit::of(&pairs, &solution);
        let tau = match o.drift {
            Drift::Ignore => None,
            Drift::TimeConstant(t) => Some(t),
            Drift::FromPairs => fit.and_then(|f| f.time_constant()),
        };
        let prediction = solution.t_ho_covariance.map(|cov| {
            let followed = tau.is_some();
            let drift = fit.map(|f| f.spread(followed, o.drift_prior));
            crate::predict::predict(&o.volume, &solution.t_ho, &cov, drift, 400)
        });
        if let Some(tau) = tau {
            let mut f = crate::filter::DriftFilter::new(
                solution.t_ro,
                Some(solution.t_ho),
                crate::filter::Gain::TimeConstant(tau),
            );
            for p in &pairs {
                f.update(p);
            }
            if let Some(t) = f.t_ho {
                solution.t_ho = t;
            }
        }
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
            drift_tau_s: tau,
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
