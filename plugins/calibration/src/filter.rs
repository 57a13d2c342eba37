//! Online drift correction (seed eqs. 10–11, DESIGN §4): with `T_ro` fixed, every new pair gives
//! `T_ho = P_r · T_ro · P_h⁻¹` (from eq. 1; the seed's eq. 9 has the product the wrong way
//! round), filtered — translation `t = (1 − f)·t_old + f·t_new`, rotation
//! `q = slerp(q_old, q_new, f)`.
//!
//! `f` is either fixed per sample (the seed's f = 0.01) or derived from a time constant τ and the
//! time since the last sample, `f = 1 − e^{−Δt/τ}`, so the filter's speed does not depend on the
//! headset's rate. After a jump of size J the remaining error is `J·(1 − f)^n` after n samples,
//! `J·e^{−t/τ}` after t seconds.

use crate::pairing::Pair;
use crate::se3::{Pose, interpolate, is_finite};

/// How fast the filter follows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Gain {
    /// The same coefficient for every sample.
    PerSample(f64),
    /// Time constant, seconds.
    TimeConstant(f64),
}

impl Gain {
    /// Samples (per-sample gain) or seconds (time constant) for an error to shrink by `factor`.
    pub fn settling(&self, factor: f64) -> f64 {
        match *self {
            Gain::PerSample(f) => factor.ln() / (1.0 - f).ln(),
            Gain::TimeConstant(tau) => -tau * factor.ln(),
        }
    }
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
}

impl DriftFilter {
    /// A filter with a known `T_ro`, starting from `t_ho` (the batch solve's) if given.
    pub fn new(t_ro: Pose, t_ho: Option<Pose>, gain: Gain) -> Self {
        Self { t_ro, gain, t_ho, last_t: None, samples: 0, refused: 0 }
    }

    /// The one-pair estimate, `P_r · T_ro · P_h⁻¹`.
    pub fn instantaneous(&self, pair: &Pair) -> Pose {
        pair.p_r * self.t_ro * pair.p_h.inverse()
    }

    /// Folds one pair in; returns the filtered `T_ho`.
    pub fn update(&mut self, pair: &Pair) -> Option<Pose> {
        if !is_finite(&pair.p_h) || !is_finite(&pair.p_r) {
            self.refused += 1;
            return self.t_ho;
        }
        let new = self.instantaneous(pair);
        let f = match self.gain {
            Gain::PerSample(f) => f,
            Gain::TimeConstant(tau) => {
                let dt = self.last_t.map_or(0.0, |t| (pair.t - t).max(0.0));
                1.0 - (-dt / tau.max(1e-9)).exp()
            }
        };
        self.last_t = Some(pair.t);
        self.samples += 1;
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
        let t_ro =
            Pose::from_parts(Translation3::new(0.0, -0.08, 0.03), UnitQuaternion::identity());
        let t_ho = Pose::from_parts(
            Translation3::new(0.5, 0.0, 0.2),
            UnitQuaternion::from_euler_angles(0.0, 0.4, 0.0),
        );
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
            let predicted = match gain {
                Gain::PerSample(_) => gain.settling(0.002 / 0.05),
                // Seconds → samples at 60 Hz (the first sample has Δt = 0).
                Gain::TimeConstant(_) => gain.settling(0.002 / 0.05) * rate + 1.0,
            };
            assert!(
                (n - predicted).abs() <= 2.0,
                "{gain:?}: within 2 mm after {n} samples, predicted {predicted:.1}"
            );
        }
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
