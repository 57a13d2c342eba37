//! Calibration of two recorded streams, end to end: clock offset → pairing → batch solve.

use crate::pairing::{
    ClockOffset, Pair, Stamped, estimate_clock_offset, median_time_difference, pair_streams,
};
use crate::se3::residual;
use crate::solve::{CalibrationError, Solution, SolveOptions, solve};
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
    pub clock: Option<ClockOffset>,
    /// The pairs solved on.
    pub pairs: Vec<Pair>,
    /// Headset-clock time from the first to the last pair used, seconds.
    pub collection_s: f64,
}

/// Golden-section search for the minimum of `f` on `[a, b]` to within `tol`.
fn golden_minimum(f: impl Fn(f64) -> f64, mut a: f64, mut b: f64, tol: f64) -> f64 {
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    let (mut fc, mut fd) = (f(c), f(d));
    while b - a > tol {
        if fc < fd {
            (b, d, fd) = (d, c, fc);
            c = b - g * (b - a);
            fc = f(c);
        } else {
            (a, c, fc) = (c, d, fd);
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    0.5 * (a + b)
}

/// Aligns the clocks (angular-speed correlation, then refined as one more unknown of the
/// solve), pairs the streams and solves.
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
    let mut clock_offset_s = clock.map_or(prior, |c| c.offset_s);
    let pair = |offset: f64| {
        let mut p = pair_streams(headset, mocap, offset, o.hold_off_m, o.max_gap_s);
        if let Some(n) = o.pairs {
            p.truncate(n);
        }
        p
    };
    let mut pairs = pair(clock_offset_s);
    let mut solution = solve(&pairs, &o.solve)?;
    if clock.is_some() {
        // The offset as one more unknown: with the transforms of the solve held, the offset that
        // makes the pairs fit them best (a head turning at ω rad/s misaligned by Δt seconds
        // leaves ω·Δt of rotation in every residual), then the solve again there. Twice.
        for _ in 0..2 {
            let (x, y) = (solution.t_ho, solution.t_ro);
            let misfit = |offset: f64| -> f64 {
                let p = pair(offset);
                let n = p.len().max(1) as f64;
                let mut e: Vec<f64> =
                    p.iter().map(|q| residual(&x, &y, &q.p_h, &q.p_r).norm()).collect();
                // Median: robust to glitches.
                e.sort_by(f64::total_cmp);
                if e.is_empty() { f64::INFINITY } else { e[(n as usize) / 2] }
            };
            let refined =
                golden_minimum(misfit, clock_offset_s - 0.015, clock_offset_s + 0.015, 2e-4);
            let candidate = pair(refined);
            if let Ok(s) = solve(&candidate, &o.solve) {
                let better = s.residual_mm.powi(2) + s.residual_mrad.powi(2)
                    < solution.residual_mm.powi(2) + solution.residual_mrad.powi(2);
                if better {
                    (clock_offset_s, pairs, solution) = (refined, candidate, s);
                }
            }
        }
    }
    let collection_s = match (pairs.first(), pairs.last()) {
        (Some(a), Some(b)) => b.t - a.t,
        _ => 0.0,
    };
    Ok(Report { solution, clock_offset_s, clock, pairs, collection_s })
}
