//! Per-texel reward and the task score (seed §IV, DESIGN §4 "Reward and colour").
//!
//! With `T` the target dose and `d` a texel's dose:
//!
//! - target texel: `r(d) = 1 − ((d − T)/T)²` — 0 when dry, 1 at the target, 0 at twice the
//!   target, negative beyond;
//! - non-target texel: `r(d) = −(d/T)²`;
//! - task score `S = Σ r / N_target` (1 is perfect).
//!
//! # Example
//! ```
//! use holospray::domain::reward::reward;
//! assert_eq!(reward(20.0, true, 20.0), 1.0);
//! assert_eq!(reward(40.0, true, 20.0), 0.0);
//! assert_eq!(reward(20.0, false, 20.0), -1.0);
//! ```

/// Reward of one texel holding dose `d` (mL/m²), target or not, for target dose `t_dose`.
#[inline]
pub fn reward(d: f32, is_target: bool, t_dose: f32) -> f32 {
    if is_target {
        let e = (d - t_dose) / t_dose;
        1.0 - e * e
    } else {
        let e = d / t_dose;
        -(e * e)
    }
}

/// Squared normalised error of one texel, `((d − t)/T)²` with `t = T` on target texels and 0
/// elsewhere (the summand of the MSE metric).
#[inline]
pub fn squared_error(d: f32, is_target: bool, t_dose: f32) -> f32 {
    let t = if is_target { t_dose } else { 0.0 };
    let e = (d - t) / t_dose;
    e * e
}

/// Whether a target texel counts as covered: its dose is within ±50 % of the target
/// (reward ≥ 0.75). Non-target texels are never covered.
#[inline]
pub fn is_covered(d: f32, is_target: bool, t_dose: f32) -> bool {
    is_target && (d - t_dose).abs() <= 0.5 * t_dose
}

/// Task score from the sum of rewards and the number of target texels.
#[inline]
pub fn task_score(reward_sum: f64, n_target: usize) -> f64 {
    if n_target == 0 { 0.0 } else { reward_sum / n_target as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f32 = 20.0;

    #[test]
    fn target_reward_at_the_checkpoints() {
        // 0, T/2, T, 1.5T, 2T, 3T
        let expect = [(0.0, 0.0), (0.5, 0.75), (1.0, 1.0), (1.5, 0.75), (2.0, 0.0), (3.0, -3.0)];
        for (k, r) in expect {
            let got = reward(k * T, true, T);
            assert!((got - r).abs() < 1e-6, "target r({k}T) = {got}, want {r}");
        }
    }

    #[test]
    fn non_target_reward_at_the_checkpoints() {
        let expect =
            [(0.0, 0.0), (0.5, -0.25), (1.0, -1.0), (1.5, -2.25), (2.0, -4.0), (3.0, -9.0)];
        for (k, r) in expect {
            let got = reward(k * T, false, T);
            assert!((got - r).abs() < 1e-6, "non-target r({k}T) = {got}, want {r}");
        }
    }

    #[test]
    fn squared_error_and_coverage() {
        assert_eq!(squared_error(T, true, T), 0.0);
        assert_eq!(squared_error(0.0, true, T), 1.0);
        assert_eq!(squared_error(2.0 * T, false, T), 4.0);
        assert!(is_covered(0.5 * T, true, T));
        assert!(is_covered(1.5 * T, true, T));
        assert!(!is_covered(0.49 * T, true, T));
        assert!(!is_covered(T, false, T));
    }

    #[test]
    fn perfect_score_is_one() {
        let rewards = [reward(T, true, T), reward(T, true, T), reward(0.0, false, T)];
        let s = task_score(rewards.iter().map(|&r| r as f64).sum(), 2);
        assert_eq!(s, 1.0);
    }
}
