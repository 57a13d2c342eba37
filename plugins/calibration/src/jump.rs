//! What a jump of the headset's frame is: how far a new estimate of the frame deviates from the
//! old where the person is, how many noise scales and pairs in a row make a deviation a jump,
//! and the thresholds of the Kalman filter's step test. Shared by the filter that follows the
//! frame and by the drift model of the walk.

use crate::se3::Pose;

/// How jumps of the headset's frame are told from noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JumpDetection {
    /// Pairs in a row that must deviate (the deviation test), and the step test's window.
    pub samples: usize,
    /// The deviation test's: how many noise scales a deviation must pass.
    pub sigmas: f64,
    /// The deviation test's smallest deviation that counts, metres.
    pub min_m: f64,
    /// With the Kalman filter's step test ([`crate::drift::fit_step`] over `samples` pairs):
    /// the chance that a window of pairs with no step passes it.
    pub step_probability: f64,
    /// The step test's smallest step, where the person is ([`deviation`]), metres: a smaller
    /// one is left to the filter, which follows it sooner than a re-seed would settle.
    pub min_step_m: f64,
}

impl Default for JumpDetection {
    fn default() -> Self {
        Self { samples: 5, sigmas: 4.0, min_m: 0.015, step_probability: 1e-9, min_step_m: 0.005 }
    }
}

/// The deviation of `new` from `old` where the person is (at mocap point `at`): the point's
/// displacement under `new · old⁻¹` plus the rotation angle times 1 m, metres.
#[must_use]
pub fn deviation(new: &Pose, old: &Pose, at: &nalgebra::Point3<f64>) -> f64 {
    let d = new * old.inverse();
    (d * at - at).norm() + d.rotation.angle()
}

/// The step test's χ² thresholds for `config`: the step's (6 degrees of freedom, passed with
/// probability [`JumpDetection::step_probability`] when the frame has not moved) and the
/// misfit's (`6·(samples − 1)`, failed with probability 10⁻⁴ by a window one step explains).
///
/// ```
/// use holospray_calibration::jump::{JumpDetection, step_thresholds};
/// // scipy.stats.chi2.isf(1e-9, 6) and chi2.isf(1e-4, 24).
/// let (step, misfit) = step_thresholds(&JumpDetection::default());
/// assert!((step - 53.345).abs() < 1e-3 && (misfit - 58.613).abs() < 1e-3);
/// ```
#[must_use]
pub fn step_thresholds(config: &JumpDetection) -> (f64, f64) {
    use statrs::distribution::{ChiSquared, ContinuousCDF};
    let above = |df: usize, p: f64| {
        ChiSquared::new(df as f64).map_or(f64::INFINITY, |c| c.inverse_cdf(1.0 - p))
    };
    (above(6, config.step_probability), above(6 * (config.samples.max(2) - 1), 1e-4))
}
