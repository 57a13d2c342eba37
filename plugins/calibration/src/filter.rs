//! Online drift correction (seed eqs. 10–11, DESIGN §4): with `T_ro` fixed, every new pair gives
//! `T_ho = P_r · T_ro · P_h⁻¹` (from eq. 1; the seed's eq. 9 has the product the wrong way
//! round), filtered — translation `t = (1 − f)·t_old + f·t_new`, rotation
//! `q = slerp(q_old, q_new, f)`.
//!
//! `f` is either fixed per sample (the seed's f = 0.01) or derived from a time constant τ and the
//! time since the last sample, `f = 1 − e^{−Δt/τ}`, so the filter's speed does not depend on the
//! headset's rate. After a jump of size J the remaining error is `J·(1 − f)^n` after n samples,
//! `J·e^{−t/τ}` after t seconds.
//!
//! [`Gain::Kalman`] (the plugin's default, `calibration.tracking = "kalman"`) replaces the fixed
//! `f` by the drift's own model: an error-state Kalman filter of `T_ho` as a random walk and of
//! `T_ro` as a constant ([`crate::drift::update_joint`]), going on from the batch's joint
//! covariance of the two, its rate and pair noise. Its gain is what the drift and the noise call
//! for, in all twelve directions apart, and it is `1/n`-like after a re-seed by itself. `T_ro` is
//! refined by every pair of the session, so after a jump of the frame only the frame is new.
//! Where the batch found the frame creeping ([`crate::drift::Followed::creep`]) the frame is
//! carried forward at that velocity between pairs.
//! Over eight simulated runs of ten minutes each (`calibrate --simulate --track 600`, seeds
//! 1–8) the median error while tracking was 0.75–1.10 mm with `T_ro` held at the batch's,
//! 0.73–0.82 mm with it refined, and 0.72–0.77 mm with the true `T_ro` given to the filter.
//!
//! With [`JumpDetection`] (the plugin's default), a relocalisation is not slid over. With the
//! Kalman gain the test is the filter's own: over the last [`JumpDetection::samples`] pairs, the
//! filter from the state before them is set against the same filter with one step `Δ` of the
//! frame as six more unknowns ([`crate::drift::fit_step`], a generalised likelihood ratio;
//! [`crate::jump::StepTest`]). The step is a jump when its χ² (6 degrees of freedom) is beyond
//! what a window with no step passes with probability [`JumpDetection::step_probability`]
//! (10⁻⁹: χ² > 53.3), one step explains the window (the misfit's χ² within its 10⁻⁴ tail) and
//! it moves the world by at least [`JumpDetection::min_step_m`] where the person is. The state then goes back to before the
//! window, the frame is re-seeded wide at the step with `T_ro` as it was, and the window's
//! pairs are folded in again: none of the jump leaks into `T_ro`. A smaller step is followed by
//! the filter itself; if its gate refuses [`crate::drift::JUMP_CONFIRM`] pairs in a row, the
//! frame is lost and re-seeded from the last window whatever its fit, so the filter can never
//! stay refusing every pair. A single glitch fails the misfit, is refused by the gate and
//! changes nothing. On this crate's second generator ([`crate::walks`]), 96 relocalisations of
//! 11–75 mm at the wearer (up to 2° about the vertical, a third of them spread over three
//! frames; every motion at 30 and 60 Hz) were all detected within 0.5 s, none falsely, and
//! back within 2 mm after 0.20 s (median), at most 0.97 s.
//!
//! With the per-sample or time-constant gain, each one-pair estimate's deviation from the
//! filtered one is measured where the person is (the displacement of the marker's position under
//! `T_new · T_filtered⁻¹`, plus its rotation angle times 1 m); the deviations' running mean is
//! the noise scale. [`JumpDetection::samples`] pairs in a row that deviate by more than
//! [`JumpDetection::sigmas`] scales (and at least [`JumpDetection::min_m`]), and agree with each
//! other, are a jump: the filter is re-seeded at their mean and then averages the pairs after it
//! (gain `1/n` until that falls to `f`). A single deviating pair (a glitch) is left out and
//! changes nothing. Its noise scale is about 8 mm, so it misses small steps: over 10 simulated
//! minutes of translation-only jumps (`--track 300`, seeds 3 and 5) it caught none of 36 of
//! 2 cm, 2 of 36 of 3 cm and all 36 of 4 cm, where the Kalman filter's test caught every one.

use crate::drift::{M12, WanderState, frame_widened, update_joint};
pub use crate::jump::{JumpDetection, deviation};
use crate::pairing::Pair;
use crate::se3::{Pose, interpolate, is_finite};

/// How fast the filter follows.
#[derive(Debug, Clone, Copy, PartialEq)]
#[allow(clippy::large_enum_variant)] // one per filter, copied rarely
pub enum Gain {
    /// The same coefficient for every sample.
    PerSample(f64),
    /// Time constant, seconds.
    TimeConstant(f64),
    /// The drift's model: `T_ho` a random walk of `rate`, each pair's residual seen with the
    /// `noise` covariance (the batch's [`crate::drift::Followed`]).
    Kalman { rate: crate::drift::DriftRate, noise: nalgebra::Matrix6<f64> },
}

impl Gain {
    /// The configured gain: the time constant when one is set, else the per-sample `f`.
    #[must_use]
    pub fn from_config(c: &holospray::config::CalibrationConfig) -> Self {
        if c.filter_time_constant_s > 0.0 {
            Gain::TimeConstant(c.filter_time_constant_s)
        } else {
            Gain::PerSample(c.filter_f)
        }
    }

    /// Samples (per-sample gain) or seconds (time constant) for an error to shrink by `factor`;
    /// `None` for [`Gain::Kalman`], whose gain changes with its covariance.
    pub fn settling(&self, factor: f64) -> Option<f64> {
        match *self {
            Gain::PerSample(f) => Some(factor.ln() / (1.0 - f).ln()),
            Gain::TimeConstant(tau) => Some(-tau * factor.ln()),
            Gain::Kalman { .. } => None,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Default)]
struct Detector {
    config: JumpDetection,
    /// Running mean of the deviations of accepted pairs.
    scale: Option<f64>,
    /// Deviating pairs in a row, their one-pair estimates.
    run: Vec<(Pose, Pair)>,
    /// Pairs since the last re-seed (the averaging gain `1/n`).
    since_seed: Option<u64>,
    /// With [`Gain::Kalman`]: the last [`JumpDetection::samples`] pairs, each with the state
    /// before it was folded in and its innovation's χ² (the step test's window).
    window: std::collections::VecDeque<(Pair, State, f64)>,
    /// With [`Gain::Kalman`]: pairs in a row its gate left out.
    gated: usize,
    /// The step test for `config`.
    step: crate::jump::StepTest,
}

/// A [`Gain::Kalman`] filter's state: the frame, the offset, their covariance, the wander.
#[derive(Debug, Clone, PartialEq)]
struct State {
    t_ho: Pose,
    t_ro: Pose,
    p: M12,
    wander: Option<WanderState>,
}

/// One pair into a [`Gain::Kalman`] filter's state: with the wander
/// ([`WanderState::update`], `p` kept as its `[δ; γ]` block), else [`update_joint`].
fn fold_kalman(
    t_ho: &mut Pose,
    t_ro: &mut Pose,
    p: &mut M12,
    wander: &mut Option<WanderState>,
    pair: &Pair,
    noise: &nalgebra::Matrix6<f64>,
) -> Option<f64> {
    match wander {
        Some(w) => {
            let d2 = w.update(t_ho, t_ro, pair, noise);
            *p = w.joint();
            d2
        }
        None => update_joint(t_ho, t_ro, p, pair, noise),
    }
}

/// The mean of `run`'s one-pair estimates when they agree with each other (each within half of
/// `threshold` of it, where the person is): one step of the frame, not scattered glitches.
fn agreeing_mean(run: &[(Pose, Pair)], threshold: f64, at: &nalgebra::Point3<f64>) -> Option<Pose> {
    let (first, rest) = run.split_first()?;
    let mean = rest
        .iter()
        .enumerate()
        .fold(first.0, |m, (i, p)| interpolate(&m, &p.0, 1.0 / (i as f64 + 2.0)));
    let spread = run.iter().map(|p| deviation(&p.0, &mean, at)).fold(0.0, f64::max);
    (spread <= 0.5 * threshold).then_some(mean)
}

/// The filtered `T_ho`.
#[derive(Debug, Clone, PartialEq)]
pub struct DriftFilter {
    pub t_ro: Pose,
    pub gain: Gain,
    /// The current estimate (`None` before the first pair, or when seeded from a batch solve).
    pub t_ho: Option<Pose>,
    last_t: Option<f64>,
    /// Pairs used.
    pub samples: u64,
    /// Pairs refused (non-finite poses).
    pub refused: u64,
    detector: Option<Detector>,
    /// Jumps detected, and the pair times they were detected at.
    pub jumps: Vec<f64>,
    /// With [`Gain::Kalman`]: the covariance of the errors of `t_ho` and `t_ro`, their
    /// right-multiplied increments `[δ; γ]` ([`crate::drift::M12`]); `γ`'s rows and columns are
    /// zero while `t_ro` is held as it is.
    pub covariance: Option<M12>,
    /// With [`Gain::Kalman`]: the frame's creep the batch found
    /// ([`crate::drift::Followed::creep`], a right-multiplied increment per second), carried
    /// forward between pairs: `T_ho ← T_ho·Exp(v·Δt)` before each update.
    pub creep: Option<nalgebra::Vector6<f64>>,
    /// With [`Gain::Kalman`]: the headset's wander the batch found
    /// ([`crate::drift::Followed::wander_state`]), in the state: `[δ; γ; u]`, so that a wander
    /// of the headset's own pose is not followed as the frame's drift nor taken for a step.
    pub wander: Option<WanderState>,
}

impl DriftFilter {
    /// A filter with a known `T_ro`, starting from `t_ho` (the batch solve's) if given.
    pub fn new(t_ro: Pose, t_ho: Option<Pose>, gain: Gain) -> Self {
        Self {
            t_ro,
            gain,
            t_ho,
            last_t: None,
            creep: None,
            wander: None,
            samples: 0,
            refused: 0,
            detector: None,
            jumps: Vec::new(),
            covariance: matches!(gain, Gain::Kalman { .. }).then(|| frame_widened(&M12::zeros())),
        }
    }

    /// The filter that tracks after a batch, with jump detection: [`Gain::Kalman`] from the
    /// frame at the walk's end, its covariance, drift rate
    /// ([`crate::drift::Followed::tracking_rate`]: this filter has no creep in its state) and
    /// pair noise when the configuration asks for it and the batch followed the drift, else
    /// [`Gain::from_config`] from the batch's `T_ho`.
    #[must_use]
    pub fn after(
        report: &crate::calibrate::Report,
        c: &holospray::config::CalibrationConfig,
    ) -> Self {
        let s = &report.solution;
        let f = match (&report.followed, c.tracking) {
            (Some(f), holospray::config::TrackingFilter::Kalman) => DriftFilter::new(
                s.t_ro,
                Some(s.t_ho),
                Gain::Kalman { rate: f.tracking_rate, noise: f.noise },
            )
            .with_covariance(f.joint_covariance)
            .with_creep(f.creep)
            .with_wander(f.wander_state),
            _ => DriftFilter::new(s.t_ro, Some(s.t_ho), Gain::from_config(c)),
        };
        let mut f = f.with_jump_detection(JumpDetection::default());
        // The noise scale from the batch's last pairs, as the detector would have measured it.
        let last = &report.pairs[report.pairs.len().saturating_sub(200)..];
        let scale = (!last.is_empty()).then(|| {
            let dev = |p: &Pair| {
                let at = nalgebra::Point3::from(p.p_r.translation.vector);
                deviation(&f.instantaneous(p), &s.t_ho, &at)
            };
            last.iter().map(dev).sum::<f64>() / last.len() as f64
        });
        if let Some(d) = f.detector.as_mut() {
            d.scale = scale;
        }
        f
    }

    /// The filter for a registration restored from a spatial anchor (`t_ho`, `t_ro`) and
    /// checked on the `fresh` pairs after it, with jump detection. With `calibration.tracking =
    /// "kalman"` it is the Kalman filter: the drift rate from the configuration
    /// (`drift_m_per_sqrt_s`, `drift_rad_per_sqrt_s`), the pair noise from the fresh pairs'
    /// residuals ([`crate::drift::residual_noise`]), the frame wide (how well the device put the
    /// anchor back is not known) and `T_ro` held as kept (the anchors file keeps no covariance
    /// of it); the fresh pairs are folded in, so the frame is theirs. So a restored registration
    /// is tracked with the step test, as a walked one is. With fewer than 10 fresh pairs, or
    /// another tracking filter, it is [`Gain::from_config`] from `t_ho` with the deviation test.
    #[must_use]
    pub fn restored(
        t_ho: Pose,
        t_ro: Pose,
        fresh: &[Pair],
        c: &holospray::config::CalibrationConfig,
    ) -> Self {
        let noise = (c.tracking == holospray::config::TrackingFilter::Kalman)
            .then(|| {
                let r: Vec<_> = fresh
                    .iter()
                    .filter(|p| is_finite(&p.p_h) && is_finite(&p.p_r))
                    .map(|p| crate::se3::residual(&t_ho, &t_ro, &p.p_h, &p.p_r))
                    .collect();
                crate::drift::residual_noise(&r)
            })
            .flatten();
        let Some(noise) = noise else {
            return DriftFilter::new(t_ro, Some(t_ho), Gain::from_config(c))
                .with_jump_detection(JumpDetection::default());
        };
        let rate = crate::drift::DriftRate {
            translation_m: c.drift_m_per_sqrt_s,
            rotation_rad: c.drift_rad_per_sqrt_s,
        };
        let mut f = DriftFilter::new(t_ro, Some(t_ho), Gain::Kalman { rate, noise })
            .with_jump_detection(JumpDetection::default());
        for p in fresh {
            f.update(p);
        }
        f
    }

    /// The same, with the covariance of the starting `t_ho` and `t_ro` (a [`Gain::Kalman`]
    /// filter's, as [`DriftFilter::covariance`]).
    #[must_use]
    pub fn with_covariance(mut self, covariance: M12) -> Self {
        if self.covariance.is_some() {
            self.covariance = Some(covariance);
        }
        self
    }

    /// The same, carrying the frame forward at `creep` between pairs (a [`Gain::Kalman`]
    /// filter's; see [`DriftFilter::creep`]).
    #[must_use]
    pub fn with_creep(mut self, creep: Option<nalgebra::Vector6<f64>>) -> Self {
        if self.covariance.is_some() {
            self.creep = creep;
        }
        self
    }

    /// The same with the headset's wander in the state (a [`Gain::Kalman`] filter's; see
    /// [`DriftFilter::wander`]), from its state at the batch's end, whose covariance then is the
    /// filter's.
    #[must_use]
    pub fn with_wander(mut self, wander: Option<WanderState>) -> Self {
        if let (Some(p), Some(w)) = (self.covariance.as_mut(), wander) {
            *p = w.joint();
            self.wander = Some(w);
        }
        self
    }

    /// The same with `t_ro` held as it is (a [`Gain::Kalman`] filter's `γ` rows and columns
    /// zeroed): the filter of the frame alone, as for a `T_ro` known exactly.
    #[must_use]
    pub fn with_t_ro_held(mut self) -> Self {
        if let Some(p) = self.covariance.as_mut() {
            p.fixed_view_mut::<6, 12>(6, 0).fill(0.0);
            p.fixed_view_mut::<12, 6>(0, 6).fill(0.0);
        }
        if let Some(w) = self.wander.as_mut() {
            w.p.fixed_view_mut::<6, 18>(6, 0).fill(0.0);
            w.p.fixed_view_mut::<18, 6>(0, 6).fill(0.0);
        }
        self
    }

    /// With [`Gain::Kalman`]: the covariance of `t_ho`'s error alone, the frame's block of
    /// [`DriftFilter::covariance`] (what [`crate::predict::predict`] takes).
    #[must_use]
    pub fn frame_covariance(&self) -> Option<nalgebra::Matrix6<f64>> {
        self.covariance.map(|p| p.fixed_view::<6, 6>(0, 0).into_owned())
    }

    /// The same, re-seeded at detected jumps.
    pub fn with_jump_detection(mut self, config: JumpDetection) -> Self {
        let step = crate::jump::StepTest::new(config);
        self.detector = Some(Detector { config, step, ..Default::default() });
        self
    }

    /// Carried across `gap_s` seconds with no pairs (into another trial, whose clock starts
    /// again): the time base is forgotten, the next pair starts it anew, and with the Kalman
    /// gain the frame's uncertainty grows by the drift over the gap.
    pub fn resume_after(&mut self, gap_s: f64) {
        self.last_t = None;
        // The step test starts again on the pairs after the gap.
        if let Some(d) = self.detector.as_mut() {
            d.window.clear();
        }
        if let (Gain::Kalman { rate, .. }, Some(p)) = (self.gain, self.covariance.as_mut()) {
            let q = crate::drift::process_noise(rate);
            if let Some(w) = self.wander.as_mut() {
                w.advance(&q, gap_s);
                *p = w.joint();
                return;
            }
            for k in 0..6 {
                p[(k, k)] += q[k] * gap_s.max(0.0);
            }
        }
    }

    /// The one-pair estimate, `P_r · T_ro · P_h⁻¹`.
    pub fn instantaneous(&self, pair: &Pair) -> Pose {
        pair.p_r * self.t_ro * pair.p_h.inverse()
    }

    /// One pair into a [`Gain::Kalman`] filter of drift `rate` and pair noise `noise` with jump
    /// detection. The pair joins the step test's window; when one step of the frame from the
    /// state before the window explains the window ([`crate::jump::StepTest::run`]), the frame
    /// jumped at the window's first pair: the state goes back to before it, the frame is
    /// re-seeded wide at the step (`T_ro` as it was) and the window's pairs are folded in again,
    /// so none of the jump leaks into `T_ro`. Otherwise the pair is folded in; when the gate has
    /// refused [`crate::drift::JUMP_CONFIRM`] pairs in a row the frame is lost and re-seeded
    /// from the window's pairs whatever their fit.
    fn kalman_detecting(
        &mut self,
        pair: &Pair,
        rate: crate::drift::DriftRate,
        noise: &nalgebra::Matrix6<f64>,
    ) -> Option<Pose> {
        let (Some(d), Some(p), Some(t)) =
            (self.detector.as_mut(), self.covariance.as_mut(), self.t_ho.as_mut())
        else {
            return self.t_ho;
        };
        let state = State { t_ho: *t, t_ro: self.t_ro, p: *p, wander: self.wander };
        let d2 = fold_kalman(t, &mut self.t_ro, p, &mut self.wander, pair, noise);
        // A pair beyond the gate: its χ² is over the gate's.
        d.window.push_back((*pair, state, d2.unwrap_or(f64::INFINITY)));
        if d.window.len() > d.step.samples() {
            d.window.pop_front();
        }
        d.gated = if d2.is_some() { 0 } else { d.gated + 1 };
        let lost = d.gated >= crate::drift::JUMP_CONFIRM;
        if d.window.len() < d.step.samples()
            || !(lost || d.step.could_hold(d.window.iter().map(|w| w.2).sum()))
        {
            return self.t_ho;
        }
        let q = crate::drift::process_noise(rate);
        let before = d.window[0].1.clone();
        let pairs: Vec<Pair> = d.window.iter().map(|w| w.0).collect();
        let run = match &before.wander {
            Some(w) => d.step.run_wandering(&pairs, &before.t_ho, &before.t_ro, w, noise, &q),
            None => d.step.run(&pairs, &before.t_ho, &before.t_ro, &before.p, noise, &q),
        };
        let Some((stepped, jumped)) = run else {
            return self.t_ho;
        };
        if !(jumped || lost) {
            return self.t_ho;
        }
        d.window.clear();
        d.gated = 0;
        self.jumps.push(pair.t);
        self.t_ro = before.t_ro;
        let mut p = frame_widened(&before.p);
        self.wander = before.wander.map(|w| WanderState { p: frame_widened(&w.p), ..w });
        let mut f = stepped;
        for q in &pairs {
            fold_kalman(&mut f, &mut self.t_ro, &mut p, &mut self.wander, q, noise);
        }
        self.t_ho = Some(f);
        self.covariance = Some(p);
        self.t_ho
    }

    /// Folds one pair in; returns the filtered `T_ho`.
    pub fn update(&mut self, pair: &Pair) -> Option<Pose> {
        if !is_finite(&pair.p_h) || !is_finite(&pair.p_r) {
            self.refused += 1;
            return self.t_ho;
        }
        let new = self.instantaneous(pair);
        let dt = self.last_t.map_or(0.0, |t| (pair.t - t).max(0.0));
        let mut f = match self.gain {
            Gain::PerSample(f) => f,
            Gain::TimeConstant(tau) => 1.0 - (-dt / tau.max(1e-9)).exp(),
            Gain::Kalman { .. } => 0.0,
        };
        self.last_t = Some(pair.t);
        if let (Gain::Kalman { rate, .. }, Some(p)) = (self.gain, self.covariance.as_mut()) {
            let q = crate::drift::process_noise(rate);
            if let Some(w) = self.wander.as_mut() {
                w.advance(&q, dt);
                *p = w.joint();
            } else {
                for k in 0..6 {
                    p[(k, k)] += q[k] * dt;
                }
            }
            if let (Some(v), Some(t)) = (self.creep, self.t_ho.as_mut()) {
                *t = crate::se3::retract(t, &(v * dt));
            }
        }
        self.samples += 1;
        if let (Gain::Kalman { rate, noise }, true, true) =
            (self.gain, self.detector.is_some(), self.t_ho.is_some())
        {
            return self.kalman_detecting(pair, rate, &noise);
        }
        if let (Some(d), Some(old)) = (self.detector.as_mut(), self.t_ho) {
            let at = nalgebra::Point3::from(pair.p_r.translation.vector);
            let dev = deviation(&new, &old, &at);
            let c = d.config;
            let threshold = d.scale.map_or(f64::INFINITY, |s| (c.sigmas * s).max(c.min_m));
            if dev > threshold {
                d.run.push((new, *pair));
                let n = d.run.len();
                if n < c.samples {
                    return self.t_ho;
                }
                // Do they agree with each other (one step, not scattered glitches)?
                let Some(mean) = agreeing_mean(&d.run, threshold, &at) else {
                    d.run.remove(0);
                    return self.t_ho;
                };
                // Re-seeded at their mean, then averaged from here on.
                d.run.clear();
                d.since_seed = Some(n as u64);
                self.jumps.push(pair.t);
                self.t_ho = Some(mean);
                return self.t_ho;
            }
            d.run.clear();
            // The noise scale: a running mean over about 200 pairs.
            d.scale = Some(d.scale.map_or(dev, |s| s + (dev - s) / 200.0));
            if let Some(n) = d.since_seed.as_mut() {
                *n += 1;
                let g = 1.0 / *n as f64;
                if g > f {
                    f = g;
                } else {
                    d.since_seed = None;
                }
            }
        }
        if let (Gain::Kalman { noise, .. }, Some(p), Some(t)) =
            (self.gain, self.covariance.as_mut(), self.t_ho.as_mut())
        {
            fold_kalman(t, &mut self.t_ro, p, &mut self.wander, pair, &noise);
            return self.t_ho;
        }
        let next = match self.t_ho {
            None => new,
            Some(old) => interpolate(&old, &new, f.clamp(0.0, 1.0)),
        };
        self.t_ho = Some(next);
        self.t_ho
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::se3::distance;
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn a_5_cm_jump_is_recovered_in_the_predicted_time() {
        let (t_ro, t_ho) = frames();
        let jumped = Pose::from_parts(Translation3::new(0.55, 0.0, 0.2), t_ho.rotation);
        for gain in [Gain::PerSample(0.01), Gain::TimeConstant(1.0)] {
            let mut f = DriftFilter::new(t_ro, Some(t_ho), gain);
            // The headset frame jumps 5 cm: from now on the pairs say `jumped`.
            let rate = 60.0;
            let mut n_within = None;
            for i in 0..2000 {
                let o = Pose::from_parts(
                    Translation3::new((i as f64 * 0.01).sin(), 1.6, 0.0),
                    UnitQuaternion::from_euler_angles(0.0, i as f64 * 0.01, 0.0),
                );
                let pair =
                    Pair { t: i as f64 / rate, p_h: jumped.inverse() * o, p_r: o * t_ro.inverse() };
                let est = f.update(&pair).unwrap();
                if n_within.is_none() && distance(&est, &jumped).0 < 0.002 {
                    n_within = Some(i);
                }
            }
            let n = n_within.expect("converges") as f64;
            let settling = gain.settling(0.002 / 0.05).unwrap();
            let predicted = match gain {
                // Seconds → samples at 60 Hz (the first sample has Δt = 0).
                Gain::TimeConstant(_) => settling * rate + 1.0,
                _ => settling,
            };
            assert!(
                (n - predicted).abs() <= 2.0,
                "{gain:?}: within 2 mm after {n} samples, predicted {predicted:.1}"
            );
        }
    }

    /// The tests' `T_ro` and starting `T_ho`.
    fn frames() -> (Pose, Pose) {
        let t_ro =
            Pose::from_parts(Translation3::new(0.0, -0.08, 0.03), UnitQuaternion::identity());
        let t_ho = Pose::from_parts(
            Translation3::new(0.5, 0.0, 0.2),
            UnitQuaternion::from_euler_angles(0.0, 0.4, 0.0),
        );
        (t_ro, t_ho)
    }

    /// A walk's pairs in a frame `t_ho`, with 2 mm / 3 mrad of headset noise.
    fn noisy_pair(i: usize, t_ho: &Pose, t_ro: &Pose, rng: &mut u64) -> Pair {
        let mut g = || {
            // A small xorshift and Box–Muller: the test needs no crate.
            let mut u = || {
                *rng ^= *rng << 13;
                *rng ^= *rng >> 7;
                *rng ^= *rng << 17;
                (*rng >> 11) as f64 / (1u64 << 53) as f64
            };
            let (a, b) = (u().max(1e-12), u());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        };
        let s = i as f64 / 60.0;
        let o = Pose::from_parts(
            Translation3::new((0.5 * s).cos(), 1.6, (0.5 * s).sin()),
            UnitQuaternion::from_euler_angles(0.3 * (1.1 * s).sin(), 0.5 * s, 0.0),
        );
        let noise = Pose::from_parts(
            Translation3::new(0.002 * g(), 0.002 * g(), 0.002 * g()),
            UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(g(), g(), g()) * 0.003),
        );
        Pair { t: s, p_h: t_ho.inverse() * o * noise, p_r: o * t_ro.inverse() }
    }

    #[test]
    fn a_jump_is_detected_re_seeded_and_noise_and_a_glitch_are_not() {
        let (t_ro, t_ho) = frames();
        let jumped = Pose::from_parts(
            Translation3::new(0.55, 0.0, 0.2),
            UnitQuaternion::from_euler_angles(0.0, 0.417, 0.0),
        );
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let mut f = DriftFilter::new(t_ro, Some(t_ho), Gain::PerSample(0.01))
            .with_jump_detection(JumpDetection::default());
        // Ten minutes of noise: nothing detected.
        for i in 0..36_000 {
            f.update(&noisy_pair(i, &t_ho, &t_ro, &mut rng));
        }
        assert!(f.jumps.is_empty(), "false detections at {:?}", f.jumps);
        assert!(distance(&f.t_ho.unwrap(), &t_ho).0 < 0.002);
        // One glitch pair (10 cm off): left out.
        let before = f.t_ho.unwrap();
        let mut glitch = noisy_pair(36_000, &t_ho, &t_ro, &mut rng);
        glitch.p_r.translation.vector.x += 0.1;
        f.update(&glitch);
        assert_eq!(f.t_ho.unwrap(), before);
        // The jump: detected after the 5 pairs that show it; then the pairs after it are
        // averaged (T_ho's origin, 1–2 m from the walk, within 5 mm after 0.5 s and 2 mm after
        // 1.5 s; the plain filter would still be 4 cm off then).
        for i in 36_001..36_100 {
            f.update(&noisy_pair(i, &jumped, &t_ro, &mut rng));
            let (m, _) = distance(&f.t_ho.unwrap(), &jumped);
            if i == 36_001 + 30 {
                assert_eq!(f.jumps.len(), 1);
                assert!(m < 0.005, "{:.2} mm off 0.5 s after the jump", m * 1e3);
            }
            if i == 36_001 + 90 {
                assert!(m < 0.002, "{:.2} mm off 1.5 s after the jump", m * 1e3);
            }
        }
        assert_eq!(f.jumps.len(), 1);
        assert!((f.jumps[0] - 36_005.0 / 60.0).abs() < 1e-9, "{:?}", f.jumps);
    }

    /// The Kalman filter's step test: ten minutes of noise and a glitch pass it, and a 2 cm
    /// step (under what the deviation test sees) is caught after the 5 pairs that show it, the
    /// frame re-seeded from them with nothing of it in `T_ro`.
    #[test]
    fn the_kalman_step_test_catches_a_2_cm_step_and_keeps_it_out_of_t_ro() {
        let (t_ro, t_ho) = frames();
        let noise = nalgebra::Matrix6::from_diagonal(&nalgebra::Vector6::new(
            4e-6, 4e-6, 4e-6, 9e-6, 9e-6, 9e-6,
        ));
        let rate = crate::drift::DriftRate { translation_m: 5e-4, rotation_rad: 2e-4 };
        let mut p = M12::zeros();
        p.fixed_view_mut::<6, 6>(0, 0).fill_diagonal(1e-8);
        p.fixed_view_mut::<6, 6>(6, 6).fill_diagonal(1e-8);
        let mut f = DriftFilter::new(t_ro, Some(t_ho), Gain::Kalman { rate, noise })
            .with_covariance(p)
            .with_jump_detection(JumpDetection::default());
        let mut rng = 0x1234_5678_9abc_def1u64;
        for i in 0..36_000 {
            f.update(&noisy_pair(i, &t_ho, &t_ro, &mut rng));
        }
        assert!(f.jumps.is_empty(), "false detections at {:?}", f.jumps);
        let mut glitch = noisy_pair(36_000, &t_ho, &t_ro, &mut rng);
        glitch.p_r.translation.vector.x += 0.1;
        let before = (f.t_ho.unwrap(), f.t_ro);
        f.update(&glitch);
        assert_eq!((f.t_ho.unwrap(), f.t_ro), before, "the glitch moved the filter");
        let mut jumped = t_ho;
        jumped.translation.vector += nalgebra::Vector3::new(0.012, -0.008, 0.014);
        for i in 36_001..36_061 {
            f.update(&noisy_pair(i, &jumped, &t_ro, &mut rng));
        }
        assert_eq!(f.jumps.len(), 1, "{:?}", f.jumps);
        assert!((f.jumps[0] - 36_005.0 / 60.0).abs() < 1e-9, "{:?}", f.jumps);
        let (frame, _) = distance(&f.t_ho.unwrap(), &jumped);
        let (offset, _) = distance(&f.t_ro, &before.1);
        assert!(frame < 0.002, "{:.2} mm off a second after the step", frame * 1e3);
        assert!(offset < 0.0005, "T_ro moved {:.2} mm", offset * 1e3);
    }

    /// A registration restored from an anchor the device put back 4 mm off: the Kalman filter
    /// made from its 30 check pairs starts from their frame, passes a minute of noise, and
    /// catches a 2 cm step that the exponential filter's deviation test does not see.
    #[test]
    fn a_restored_registration_is_tracked_with_the_step_test() {
        let (t_ro, t_ho) = frames();
        let mut anchor = t_ho;
        anchor.translation.vector += nalgebra::Vector3::new(0.004, 0.0, 0.0);
        let mut rng = 0x5eed_0fa4_c40e_0001u64;
        let fresh: Vec<Pair> = (0..30).map(|i| noisy_pair(i, &t_ho, &t_ro, &mut rng)).collect();
        let walked: Vec<Pair> = (30..3630).map(|i| noisy_pair(i, &t_ho, &t_ro, &mut rng)).collect();
        let mut jumped = t_ho;
        jumped.translation.vector += nalgebra::Vector3::new(0.012, -0.008, 0.014);
        let after: Vec<Pair> =
            (3630..3690).map(|i| noisy_pair(i, &jumped, &t_ro, &mut rng)).collect();
        let mut c = holospray::config::CalibrationConfig::default();
        let mut kalman = DriftFilter::restored(anchor, t_ro, &fresh, &c);
        assert!(matches!(kalman.gain, Gain::Kalman { .. }), "{:?}", kalman.gain);
        let (start, _) = distance(&kalman.t_ho.unwrap(), &t_ho);
        assert!(start < 0.002, "started {:.2} mm off the frame", start * 1e3);
        c.tracking = holospray::config::TrackingFilter::Exponential;
        let mut exponential = DriftFilter::restored(anchor, t_ro, &fresh, &c);
        assert!(matches!(exponential.gain, Gain::PerSample(_)), "{:?}", exponential.gain);
        for p in &walked {
            kalman.update(p);
            exponential.update(p);
        }
        assert!(kalman.jumps.is_empty(), "false detections at {:?}", kalman.jumps);
        assert!(exponential.jumps.is_empty(), "false detections at {:?}", exponential.jumps);
        for p in &after {
            kalman.update(p);
            exponential.update(p);
        }
        assert_eq!(kalman.jumps.len(), 1, "{:?}", kalman.jumps);
        assert!((kalman.jumps[0] - after[4].t).abs() < 1e-9, "{:?}", kalman.jumps);
        let (k, _) = distance(&kalman.t_ho.unwrap(), &jumped);
        assert!(k < 0.002, "{:.2} mm off a second after the step", k * 1e3);
        assert!(
            exponential.jumps.is_empty(),
            "the deviation test caught it: {:?}",
            exponential.jumps
        );
        let (e, _) = distance(&exponential.t_ho.unwrap(), &jumped);
        println!(
            "restored from an anchor 4.00 mm off: started {:.2} mm off; a second after a 20 mm \
             step the Kalman filter {:.2} mm off, the exponential one {:.2} mm",
            start * 1e3,
            k * 1e3,
            e * 1e3
        );
        assert!(e > 0.01, "the exponential filter {:.2} mm off a second after the step", e * 1e3);
    }

    #[test]
    fn the_kalman_filter_refines_a_wrong_t_ro_and_holds_one_it_is_told_is_exact() {
        let (t_ro, t_ho) = frames();
        // The batch's T_ro 3 mm and 3 mrad off, and the covariance saying about that much.
        let off = crate::se3::retract(
            &t_ro,
            &nalgebra::Vector6::new(0.003, -0.002, 0.001, 0.002, -0.003, 0.001),
        );
        let noise = nalgebra::Matrix6::from_diagonal(&nalgebra::Vector6::new(
            4e-6, 4e-6, 4e-6, 9e-6, 9e-6, 9e-6,
        ));
        let rate = crate::drift::DriftRate { translation_m: 0.0, rotation_rad: 0.0 };
        let mut p = M12::zeros();
        p.fixed_view_mut::<6, 6>(0, 0).fill_diagonal(1e-5);
        p.fixed_view_mut::<6, 6>(6, 6).fill_diagonal(1e-5);
        let run = |p: M12| {
            let mut rng = 0x2545_f491_4f6c_dd1du64;
            let mut f =
                DriftFilter::new(off, Some(t_ho), Gain::Kalman { rate, noise }).with_covariance(p);
            for i in 0..3600 {
                f.update(&noisy_pair(i, &t_ho, &t_ro, &mut rng));
            }
            f
        };
        let refined = run(p);
        let (before, after) = (distance(&off, &t_ro), distance(&refined.t_ro, &t_ro));
        assert!(
            after.0 < before.0 / 3.0 && after.1 < before.1 / 3.0,
            "T_ro {:.2} mm {:.2} mrad off after a minute, from {:.2} mm {:.2} mrad",
            after.0 * 1e3,
            after.1 * 1e3,
            before.0 * 1e3,
            before.1 * 1e3
        );
        // Held, it stays as given.
        let mut f = DriftFilter::new(off, Some(t_ho), Gain::Kalman { rate, noise })
            .with_covariance(p)
            .with_t_ro_held();
        let mut rng = 1u64;
        for i in 0..600 {
            f.update(&noisy_pair(i, &t_ho, &t_ro, &mut rng));
        }
        assert_eq!(f.t_ro, off);
    }

    #[test]
    fn non_finite_pairs_are_refused_and_change_nothing() {
        let mut f =
            DriftFilter::new(Pose::identity(), Some(Pose::identity()), Gain::PerSample(0.5));
        let mut p = Pair { t: 0.0, p_h: Pose::identity(), p_r: Pose::identity() };
        p.p_r.translation.vector.y = f64::INFINITY;
        assert_eq!(f.update(&p), Some(Pose::identity()));
        assert_eq!(f.refused, 1);
    }
}
