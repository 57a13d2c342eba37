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

/// The Kalman filter's step test ([`crate::drift::fit_step`]) with its χ² thresholds for a
/// [`JumpDetection`]: the step's (6 degrees of freedom, passed with probability
/// [`JumpDetection::step_probability`] when the frame has not moved) and the misfit's
/// (`6·(samples − 1)`, failed with probability 10⁻⁴ by a window one step explains). Shared by
/// the tracking filter and the walk's drift model.
///
/// ```
/// use holospray_calibration::jump::{JumpDetection, StepTest};
/// // scipy.stats.chi2.isf(1e-9, 6) and chi2.isf(1e-4, 24).
/// let t = StepTest::new(JumpDetection::default());
/// assert!((t.step_chi2 - 53.345).abs() < 1e-3 && (t.misfit_chi2 - 58.613).abs() < 1e-3);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepTest {
    pub config: JumpDetection,
    pub step_chi2: f64,
    pub misfit_chi2: f64,
}

impl Default for StepTest {
    fn default() -> Self {
        Self::new(JumpDetection::default())
    }
}

impl StepTest {
    #[must_use]
    pub fn new(config: JumpDetection) -> Self {
        use statrs::distribution::{ChiSquared, ContinuousCDF};
        let above = |df: usize, p: f64| {
            ChiSquared::new(df as f64).map_or(f64::INFINITY, |c| c.inverse_cdf(1.0 - p))
        };
        Self {
            config,
            step_chi2: above(6, config.step_probability),
            misfit_chi2: above(6 * (config.samples.max(2) - 1), 1e-4),
        }
    }

    /// The window's length.
    #[must_use]
    pub fn samples(&self) -> usize {
        self.config.samples.max(2)
    }

    /// Whether a window whose pairs' innovations sum to the χ² `nis` can hold a step at all
    /// (the step's χ² is at most theirs): most windows need no [`StepTest::run`].
    #[must_use]
    pub fn could_hold(&self, nis: f64) -> bool {
        nis > self.step_chi2
    }

    /// The step fitted to `window` from the state `(t_ho, t_ro)` with covariance `p`, pair
    /// noise `noise` and the drift's `q` ([`crate::drift::fit_step`]): the frame after it, and
    /// whether it is a jump (its χ² over the step's threshold, its misfit within the misfit's,
    /// and at least [`JumpDetection::min_step_m`] at the window's last marker position).
    #[must_use]
    pub fn run(
        &self,
        window: &[crate::pairing::Pair],
        t_ho: &Pose,
        t_ro: &Pose,
        p: &crate::drift::M12,
        noise: &nalgebra::Matrix6<f64>,
        q: &nalgebra::Vector6<f64>,
    ) -> Option<(Pose, bool)> {
        let fit = crate::drift::fit_step(window, t_ho, t_ro, p, noise, q)?;
        self.judge(window, t_ho, &fit)
    }

    /// [`StepTest::run`] from a wandering state ([`crate::drift::fit_step_wandering`]).
    #[must_use]
    pub fn run_wandering(
        &self,
        window: &[crate::pairing::Pair],
        t_ho: &Pose,
        t_ro: &Pose,
        wander: &crate::drift::WanderState,
        noise: &nalgebra::Matrix6<f64>,
        q: &nalgebra::Vector6<f64>,
    ) -> Option<(Pose, bool)> {
        let fit = crate::drift::fit_step_wandering(window, t_ho, t_ro, wander, noise, q)?;
        self.judge(window, t_ho, &fit)
    }

    /// The frame after `fit`'s step from `t_ho`, and whether the step is a jump.
    fn judge(
        &self,
        window: &[crate::pairing::Pair],
        t_ho: &Pose,
        fit: &crate::drift::StepFit,
    ) -> Option<(Pose, bool)> {
        let stepped = crate::se3::retract(t_ho, &fit.step);
        let at = nalgebra::Point3::from(window.last()?.p_r.translation.vector);
        let jumped = fit.step_chi2 > self.step_chi2
            && fit.misfit_chi2 < self.misfit_chi2
            && deviation(&stepped, t_ho, &at) >= self.config.min_step_m;
        Some((stepped, jumped))
    }
}
