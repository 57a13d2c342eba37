//! The batch solve with the headset frame's drift in it: `T_ho(t)` a random walk, `T_ro` fixed,
//! followed over the walk's pairs in time order by a Kalman filter, so the registration is the
//! frame at the walk's *end* and its covariance is the uncertainty of that frame.
//!
//! Linearised about the batch's answer `(T̂_ho, T̂_ro)`: the frame at pair `i` is
//! `T̂_ho · Exp(δᵢ)` and the offset `T̂_ro · Exp(γ)`; pair `i`'s loop residual is then
//!
//! `rᵢ ≈ rᵢ⁰ + Ad(P_hᵢ⁻¹)·δᵢ − γ`, with noise `vᵢ ~ N(0, R)`,
//!
//! and the frame's drift is `δᵢ₊₁ = δᵢ + wᵢ`, `wᵢ ~ N(0, Q·Δtᵢ)`, `Q = diag(σ_t², σ_t², σ_t², σ_r²,
//! σ_r², σ_r²)` per second (the rates of [`DriftRate`], per axis per √s, as the headset drifts:
//! a right-multiplied step of `T_ho`). The state `[δ; γ]` (12 numbers, `γ` with no process noise)
//! is filtered from a wide prior; at the last pair the filter's estimate is the maximum a
//! posteriori estimate of the whole linear model given all pairs, so `T̂_ho·Exp(δ_N)` is the
//! frame at the walk's end, `T̂_ro·Exp(γ)` the offset with the drift taken out, and the filter's
//! covariance of `δ_N` the registration's.
//!
//! `R` is estimated from the pairs: half the covariance of consecutive residuals' differences
//! (the drift is slow and cancels in a difference; the noise of two pairs adds). A pair whose
//! innovation is beyond [`GATE`] (its Mahalanobis distance squared) is left out as an outlier.
//!
//! [`follow_fitted`] also tries a frame that creeps: `δᵢ₊₁ = δᵢ + v·Δtᵢ + wᵢ` with `v` a constant
//! velocity of the frame, the state `[δ; γ; v]` (18 numbers), and takes it when the pairs are
//! more likely so ([`Followed::creep`]); and a headset whose own pose wanders and comes back
//! ([`Wander`]): a correlated part `u` of each residual, `rᵢ ≈ rᵢ⁰ + Ad(P_hᵢ⁻¹)·δᵢ − γ + uᵢ`,
//! the state `[δ; γ; u]` ([`Followed::wander`]), which the tracking filter then carries
//! ([`WanderState`]).

use crate::pairing::Pair;
use crate::se3::{Pose, local, residual, retract, skew};
use nalgebra::{Matrix6, SMatrix, SVector, Vector6};

/// The covariance of the state `[δ; γ]`: `T_ho`'s increment, then `T_ro`'s (m, rad).
pub type M12 = SMatrix<f64, 12, 12>;
type V12 = SVector<f64, 12>;
type M6x12 = SMatrix<f64, 6, 12>;

/// How fast the headset's world frame wanders, per axis per √s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriftRate {
    /// Translation, m/√s.
    pub translation_m: f64,
    /// Rotation, rad/√s.
    pub rotation_rad: f64,
}

/// `T_ro` known from an earlier calibration of the same marker on the same headset (its
/// [`Followed::t_ro`] and [`Followed::t_ro_covariance`]): the prior of `γ` instead of a wide one.
/// The marker is screwed to the headset, so what a long walk once measured holds for every
/// session until the marker is moved; a walk then only has `T_ho` to find.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerPrior {
    pub t_ro: Pose,
    /// Covariance of its error as a right-multiplied increment `[ρ; φ]` (m, rad).
    pub covariance: Matrix6<f64>,
}

/// The squared Mahalanobis distance beyond which a walk's own `T_ro` and a [`MarkerPrior`]
/// disagree (χ² with 6 degrees of freedom: 1 in 1000 when the marker has not moved).
pub const MARKER_GATE: f64 = 22.46;

impl MarkerPrior {
    /// The squared Mahalanobis distance between this prior and a walk's own `T_ro` with its
    /// covariance: `γᵀ (P_prior + P_walk)⁻¹ γ`, `γ` the increment from the walk's to the prior's.
    #[must_use]
    pub fn distance2(&self, t_ro: &Pose, covariance: &Matrix6<f64>) -> f64 {
        let g = local(t_ro, &self.t_ro);
        let s = self.covariance + covariance;
        s.cholesky().map_or(f64::INFINITY, |c| g.dot(&c.solve(&g)))
    }
}

/// Innovations whose squared Mahalanobis distance is beyond this are outliers (χ² with 6 degrees
/// of freedom: 1 in 10⁶ of honest pairs).
pub const GATE: f64 = 35.9;

/// The frame at the walk's end.
#[derive(Debug, Clone, PartialEq)]
pub struct Followed {
    /// `T_ho` at the last pair.
    pub t_ho: Pose,
    /// `T_ro` with the drift taken out.
    pub t_ro: Pose,
    /// Covariance of `T_ho`'s error at the last pair, as a right-multiplied increment `[ρ; φ]`
    /// (m, rad).
    pub covariance: Matrix6<f64>,
    /// Covariance of `T_ro`'s error the same way (what a later walk takes as its
    /// [`MarkerPrior`]).
    pub t_ro_covariance: Matrix6<f64>,
    /// The covariance of both at the last pair, `[δ; γ]` with the two above its diagonal
    /// blocks (what the tracking filter goes on from: their errors are correlated).
    pub joint_covariance: M12,
    /// The noise covariance of a pair's residual that was used.
    pub noise: Matrix6<f64>,
    /// Pairs left out by the gate.
    pub gated: usize,
    /// The drift rate followed with.
    pub rate: DriftRate,
    /// With the frame's creep modelled ([`follow_fitted`]): its estimated constant velocity, a
    /// right-multiplied increment of `T_ho` per second `[ρ; φ]` (m/s, rad/s).
    pub creep: Option<Vector6<f64>>,
    /// With the headset's wander modelled ([`follow_fitted`]): its time constant and size.
    pub wander: Option<Wander>,
    /// With the wander: its state at the last pair, what the tracking filter goes on from.
    pub wander_state: Option<WanderState>,
    /// The random walk's rate that follows this walk's frame best without a creep: what the
    /// tracking filter, which has no creep in its state, goes on with ([`follow_fitted`]); with
    /// the wander, the wander's own (the tracking filter carries the wander).
    pub tracking_rate: DriftRate,
    /// The log-likelihood of all the pairs' innovations under that rate (up to a constant;
    /// after a jump, with the frame re-seeded wide at it).
    pub log_likelihood: f64,
    /// The time of the first of [`JUMP_RUN`] pairs in a row beyond the gate: the frame jumped
    /// there (a relocalisation), and the answer is the frame before it.
    pub jump_at: Option<f64>,
}

/// Pairs in a row beyond [`GATE`] that make a jump of the frame rather than outliers, when
/// nearly all (9 in 10) of the [`JUMP_CONFIRM`] pairs from the first of them are beyond it too
/// (so a jump in the walk's last half second is left to the tracking filter's detector) and
/// their one-pair estimates agree on one frame away from the filtered one.
pub const JUMP_RUN: usize = 5;
/// See [`JUMP_RUN`].
pub const JUMP_CONFIRM: usize = 30;

/// The multiples of a prior drift rate [`follow_fitted`] chooses from.
pub const RATE_SCALES: [f64; 6] = [0.0, 0.1, 0.3, 1.0, 3.0, 10.0];

/// How much more likely (log-likelihood, nats) another rate must make the pairs than the prior
/// rate to be chosen over it: a likelihood ratio of e² ≈ 7.4. Over 300 simulated walks (whose
/// drift is the prior's) it raised the bound's coverage from 286 to 289 (mm) and 277 to 278
/// (mrad); on the 80 walks of [`crate::walks`] (no drift) the median error went from 1.03 to
/// 1.05 mm, where 4 nats gave 1.11 and left one walk behind OpenCV's Shah by more than 0.5 mm.
pub const PRIOR_MARGIN: f64 = 2.0;

/// The priors of the frame's creep [`follow_fitted`] chooses from, as multiples of the drift's
/// prior rate read per second instead of per √s (one standard deviation per axis: with the
/// default 0.5 mm/√s and 0.2 mrad/√s, 0.5 mm/s and 0.2 mrad/s, and ten times that).
pub const CREEP_SCALES: [f64; 2] = [1.0, 10.0];

/// [`follow`] at the multiple of `prior` ([`RATE_SCALES`]; none, for a frame that does not
/// drift), with or without a creep of the frame, under which the pairs are most likely: the
/// prior's own rate without creep unless another beats it by [`PRIOR_MARGIN`]. The rate is
/// measured on the walk itself, so a headset that drifts less than its prior is not followed
/// with more noise than it has, and one that drifts more is not under-followed.
///
/// The creep is a constant velocity `v` of the frame on top of its random walk, `δᵢ₊₁ = δᵢ +
/// v·Δtᵢ + wᵢ`, six more numbers of the state with a prior of [`CREEP_SCALES`]. The
/// likelihoods are of the innovations, so each model's is the pairs' probability with its
/// unknowns integrated over their prior, and the six more numbers are paid for: a walk whose
/// frame only wanders is not given a creep it does not have.
///
/// The headset's wander ([`Wander`]) is tried too, at each of [`WANDER_TAUS_S`] whose size
/// [`wander_scale`] finds at least [`MIN_WANDER_SCALE`], and taken when the pairs are
/// [`WANDER_MARGIN`] more likely so than with the random walk chosen alone.
#[must_use]
pub fn follow_fitted(
    pairs: &[Pair],
    t_ho: &Pose,
    t_ro: &Pose,
    prior: DriftRate,
    marker: Option<&MarkerPrior>,
) -> Option<Followed> {
    fit_models(pairs, t_ho, t_ro, prior, marker, true)
}

/// [`follow_fitted`], trying the wander only when `wander` is set.
pub(crate) fn fit_models(
    pairs: &[Pair],
    t_ho: &Pose,
    t_ro: &Pose,
    prior: DriftRate,
    marker: Option<&MarkerPrior>,
    wander: bool,
) -> Option<Followed> {
    let (residuals, noise) = linearised(pairs, t_ho, t_ro)?;
    let scaled = |k: f64| DriftRate {
        translation_m: k * prior.translation_m,
        rotation_rad: k * prior.rotation_rad,
    };
    let at = |k: f64, extra: Extra| match extra {
        Extra::None => {
            filter_pass::<12>(pairs, t_ho, t_ro, scaled(k), extra, marker, &residuals, noise)
        }
        _ => filter_pass::<18>(pairs, t_ho, t_ro, scaled(k), extra, marker, &residuals, noise),
    };
    let wanders: Vec<Extra> = WANDER_TAUS_S
        .iter()
        .filter(|_| wander)
        .filter_map(|&tau_s| {
            let scale = wander_scale(pairs, &residuals, &noise, tau_s)?;
            (scale >= MIN_WANDER_SCALE).then_some(Extra::Wander(Wander { tau_s, scale }))
        })
        .collect();
    let passes: Vec<(bool, Followed)> = RATE_SCALES
        .iter()
        .flat_map(|&k| {
            // A creep or a wander with a random walk faster than the prior's is not tried:
            // where the creep won, its walk was never faster (141 walks of the second
            // generator's creeping frames), and each 18-number pass costs more than two of 12.
            let extras: Vec<Extra> = if k <= 1.0 {
                CREEP_SCALES
                    .iter()
                    .map(|&c| Extra::Creep(scaled(c)))
                    .chain(wanders.clone())
                    .collect()
            } else {
                Vec::new()
            };
            std::iter::once(Extra::None).chain(extras).map(move |e| (k, e))
        })
        .filter_map(|(k, e)| at(k, e).map(|f| ((k, e) == (1.0, Extra::None), f)))
        .collect();
    let prior_fit = passes.iter().find(|(prior, _)| *prior).map(|(_, f)| f)?;
    let likelier =
        |a: &Followed, than: &Followed| a.log_likelihood > than.log_likelihood + PRIOR_MARGIN;
    let most_likely = |kind: fn(&Followed) -> bool| {
        passes
            .iter()
            .filter(|(prior, f)| !prior && kind(f))
            .map(|(_, f)| f)
            .max_by(|a, b| a.log_likelihood.total_cmp(&b.log_likelihood))
    };
    let walk = most_likely(|f| f.creep.is_none() && f.wander.is_none())
        .filter(|b| likelier(b, prior_fit))
        .unwrap_or(prior_fit);
    let creep = most_likely(|f| f.creep.is_some()).filter(|b| likelier(b, walk));
    let wander = most_likely(|f| f.wander.is_some())
        .filter(|b| b.log_likelihood > walk.log_likelihood + WANDER_MARGIN);
    let mut best = [creep, wander]
        .into_iter()
        .flatten()
        .max_by(|a, b| a.log_likelihood.total_cmp(&b.log_likelihood))
        .unwrap_or(walk)
        .clone();
    // The tracking filter has the wander in its state, not the creep.
    if best.wander.is_none() {
        best.tracking_rate = walk.rate;
    }
    Some(best)
}

/// One error-state Kalman update of the frame `t_ho` and the offset `t_ro` by one pair, `p` the
/// covariance of their right-multiplied increments `[δ; γ]`: the innovation is the pair's loop
/// residual `r`, `H = [Ad(P_h⁻¹), −I]`, and
///
/// `S = H·P·Hᵀ + R`, `K = P·Hᵀ·S⁻¹`, `[δ; γ] = −K·r`, `P ← P − K·H·P`.
///
/// With `p`'s `γ` rows and columns zero, `T_ro` is held as it is. Returns the innovation's
/// squared Mahalanobis distance, or `None` (and no change) when it is beyond [`GATE`] or not
/// finite.
pub fn update_joint(
    t_ho: &mut Pose,
    t_ro: &mut Pose,
    p: &mut M12,
    pair: &Pair,
    noise: &Matrix6<f64>,
) -> Option<f64> {
    let r = residual(t_ho, t_ro, &pair.p_h, &pair.p_r);
    let a = adjoint_inverse(&pair.p_h);
    let hp: M6x12 = a * p.fixed_rows::<6>(0) - p.fixed_rows::<6>(6);
    let s = hp.fixed_columns::<6>(0) * a.transpose() - hp.fixed_columns::<6>(6) + noise;
    let chol = s.cholesky()?;
    let innovation = -r;
    let d2 = innovation.dot(&chol.solve(&innovation));
    if !d2.is_finite() || d2 > GATE {
        return None;
    }
    let w = chol.solve(&hp);
    let x: V12 = w.transpose() * innovation;
    *t_ho = retract(t_ho, &x.fixed_rows::<6>(0).into_owned());
    *t_ro = retract(t_ro, &x.fixed_rows::<6>(6).into_owned());
    *p -= hp.transpose() * w;
    *p = (*p + p.transpose()) * 0.5;
    Some(d2)
}

/// The covariance of a frame that has no better prior: 10 cm, 0.1 rad.
pub const WIDE: f64 = 0.01;

/// `p` (of `[δ; γ]`, or `[δ; γ; v]` with the creep) with the frame's block wide and
/// uncorrelated with the rest (a frame that is new: at the start, after a jump), the rest as it
/// was.
#[must_use]
pub fn frame_widened<const N: usize>(p: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    let mut q = *p;
    q.fixed_view_mut::<6, N>(0, 0).fill(0.0);
    q.fixed_view_mut::<N, 6>(0, 0).fill(0.0);
    q.fixed_view_mut::<6, 6>(0, 0).fill_diagonal(WIDE);
    q
}

/// A step of the frame fitted to a window of pairs ([`fit_step`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepFit {
    /// The step, a right-multiplied increment of `T_ho` `[ρ; φ]` (m, rad).
    pub step: Vector6<f64>,
    /// The generalised likelihood ratio of a step against none, `2·ln Λ`: χ² with 6 degrees of
    /// freedom while the frame has not moved.
    pub step_chi2: f64,
    /// What one step leaves unexplained: χ² with `6·(k − 1)` degrees of freedom when one step
    /// explains all `k` pairs.
    pub misfit_chi2: f64,
}

/// The covariance of `[δ; γ; u]` (the frame's, the offset's and the wander's part of the
/// residual, [`Wander`]), or of `[δ; γ; Δ]` in [`fit_step`]'s filter with the step in it.
pub type M18 = SMatrix<f64, 18, 18>;
type V18 = SVector<f64, 18>;

/// A Kalman filter's wander ([`Wander`]) while it tracks: the wander's part `u` of the next
/// pair's residual, the covariance `p` of `[δ; γ; u]`, and the wander's stationary covariance
/// `cov` (`c·R`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WanderState {
    pub wander: Wander,
    pub cov: Matrix6<f64>,
    pub u: Vector6<f64>,
    pub p: M18,
}

impl WanderState {
    /// The time update over `dt`: `u ← a·u`, `u`'s rows and columns of `p` times `a`,
    /// `(1 − a²)·cov` added to its block (`a = e^{−Δt/τ}`), and the drift's `q·dt` to the
    /// frame's diagonal.
    pub fn advance(&mut self, q: &Vector6<f64>, dt: f64) {
        let a = (-dt.max(0.0) / self.wander.tau_s).exp();
        self.u *= a;
        self.p.fixed_rows_mut::<6>(12).scale_mut(a);
        self.p.fixed_columns_mut::<6>(12).scale_mut(a);
        let mut block = self.p.fixed_view_mut::<6, 6>(12, 12);
        block += self.cov * (1.0 - a * a);
        for k in 0..6 {
            self.p[(k, k)] += q[k] * dt.max(0.0);
        }
    }

    /// [`update_joint`] with the wander: `H = [Ad(P_h⁻¹), −I, I]` and the innovation
    /// `−(r + u)`; `u` is updated with the frame and the offset.
    pub fn update(
        &mut self,
        t_ho: &mut Pose,
        t_ro: &mut Pose,
        pair: &Pair,
        noise: &Matrix6<f64>,
    ) -> Option<f64> {
        let r = residual(t_ho, t_ro, &pair.p_h, &pair.p_r);
        let a = adjoint_inverse(&pair.p_h);
        let p = &self.p;
        let hp: SMatrix<f64, 6, 18> =
            a * p.fixed_rows::<6>(0) - p.fixed_rows::<6>(6) + p.fixed_rows::<6>(12);
        let s = hp.fixed_columns::<6>(0) * a.transpose() - hp.fixed_columns::<6>(6)
            + hp.fixed_columns::<6>(12)
            + noise;
        let chol = s.cholesky()?;
        let innovation = -(r + self.u);
        let d2 = innovation.dot(&chol.solve(&innovation));
        if !d2.is_finite() || d2 > GATE {
            return None;
        }
        let w = chol.solve(&hp);
        let x: V18 = w.transpose() * innovation;
        *t_ho = retract(t_ho, &x.fixed_rows::<6>(0).into_owned());
        *t_ro = retract(t_ro, &x.fixed_rows::<6>(6).into_owned());
        self.u += x.fixed_rows::<6>(12);
        self.p -= hp.transpose() * w;
        self.p = (self.p + self.p.transpose()) * 0.5;
        Some(d2)
    }

    /// The covariance of `[δ; γ]` alone.
    #[must_use]
    pub fn joint(&self) -> M12 {
        self.p.fixed_view::<12, 12>(0, 0).into_owned()
    }
}

/// The one step `Δ` of the frame at `window`'s first pair that best explains its pairs, from the
/// state `(t_ho, t_ro)` with covariance `p` (of `[δ; γ]`), pair noise `noise` and the drift's
/// `q` per second ([`process_noise`]).
///
/// Two Kalman filters run over the window from that state: the model's own (`H = [A, −I]`,
/// `A = Ad(P_h⁻¹)`), and one with the step as six more unknowns of a wide prior
/// (`H = [A, −I, A]`). Their summed normalised innovations `Σ νᵢᵀ·Sᵢ⁻¹·νᵢ` are `N₀` and `N_Δ`;
/// then `step_chi2 = N₀ − N_Δ`, the step's generalised likelihood ratio, and
/// `misfit_chi2 = N_Δ`. Both filters carry the state's uncertainty and its correlation between
/// the pairs, so a frame that is still poorly known (early in a walk) does not pass for a step.
/// `None` for an empty window or a singular `Sᵢ`.
#[must_use]
pub fn fit_step(
    window: &[Pair],
    t_ho: &Pose,
    t_ro: &Pose,
    p: &M12,
    noise: &Matrix6<f64>,
    q: &Vector6<f64>,
) -> Option<StepFit> {
    fit_step_of::<12, 18>(window, t_ho, t_ro, p, None, noise, q)
}

/// [`fit_step`] from a wandering state ([`WanderState`]): both filters carry the wander,
/// `H = [A, −I, I]` and `[A, −I, I, A]`, from its `u` and covariance.
#[must_use]
pub fn fit_step_wandering(
    window: &[Pair],
    t_ho: &Pose,
    t_ro: &Pose,
    w: &WanderState,
    noise: &Matrix6<f64>,
    q: &Vector6<f64>,
) -> Option<StepFit> {
    fit_step_of::<18, 24>(window, t_ho, t_ro, &w.p, Some(w), noise, q)
}

/// [`fit_step`] over a state of `N` numbers (`[δ; γ]`, or `[δ; γ; u]` with `wander`), the step
/// filter's `M = N + 6`.
fn fit_step_of<const N: usize, const M: usize>(
    window: &[Pair],
    t_ho: &Pose,
    t_ro: &Pose,
    p: &SMatrix<f64, N, N>,
    wander: Option<&WanderState>,
    noise: &Matrix6<f64>,
    q: &Vector6<f64>,
) -> Option<StepFit> {
    // A wide prior of the step: 1 m and 1 rad.
    const WIDE_STEP: f64 = 1.0;
    let first = window.first()?;
    let (mut x0, mut p0) = (SVector::<f64, N>::zeros(), *p);
    let (mut x1, mut p1) = (SVector::<f64, M>::zeros(), SMatrix::<f64, M, M>::zeros());
    p1.fixed_view_mut::<N, N>(0, 0).copy_from(p);
    p1.fixed_view_mut::<6, 6>(N, N).fill_diagonal(WIDE_STEP);
    if let Some(w) = wander {
        x0.fixed_rows_mut::<6>(12).copy_from(&w.u);
        x1.fixed_rows_mut::<6>(12).copy_from(&w.u);
    }
    let (mut n0, mut n1) = (0.0, 0.0);
    let mut last_t = first.t;
    for pair in window {
        let dt = (pair.t - last_t).max(0.0);
        last_t = pair.t;
        for k in 0..6 {
            p0[(k, k)] += q[k] * dt;
            p1[(k, k)] += q[k] * dt;
        }
        if let Some(w) = wander {
            let a = (-dt / w.wander.tau_s).exp();
            let add = w.cov * (1.0 - a * a);
            x0.fixed_rows_mut::<6>(12).scale_mut(a);
            p0.fixed_rows_mut::<6>(12).scale_mut(a);
            p0.fixed_columns_mut::<6>(12).scale_mut(a);
            let mut b0 = p0.fixed_view_mut::<6, 6>(12, 12);
            b0 += add;
            x1.fixed_rows_mut::<6>(12).scale_mut(a);
            p1.fixed_rows_mut::<6>(12).scale_mut(a);
            p1.fixed_columns_mut::<6>(12).scale_mut(a);
            let mut b1 = p1.fixed_view_mut::<6, 6>(12, 12);
            b1 += add;
        }
        let r = residual(t_ho, t_ro, &pair.p_h, &pair.p_r);
        let a = adjoint_inverse(&pair.p_h);
        // Without the step, and with it.
        let mut h0 = SMatrix::<f64, 6, N>::zeros();
        h0.fixed_view_mut::<6, 6>(0, 0).copy_from(&a);
        h0.fixed_view_mut::<6, 6>(0, 6).copy_from(&-Matrix6::<f64>::identity());
        if wander.is_some() {
            h0.fixed_view_mut::<6, 6>(0, 12).fill_diagonal(1.0);
        }
        n0 += linear_update(&mut x0, &mut p0, &h0, &r, noise)?;
        let mut h1 = SMatrix::<f64, 6, M>::zeros();
        h1.fixed_view_mut::<6, N>(0, 0).copy_from(&h0);
        h1.fixed_view_mut::<6, 6>(0, N).copy_from(&a);
        n1 += linear_update(&mut x1, &mut p1, &h1, &r, noise)?;
    }
    let fit = StepFit {
        step: x1.fixed_rows::<6>(N).into_owned(),
        step_chi2: (n0 - n1).max(0.0),
        misfit_chi2: n1,
    };
    (fit.step_chi2.is_finite() && fit.misfit_chi2.is_finite()).then_some(fit)
}

/// One linear Kalman update of the state `x` with covariance `p` by a pair whose residual at
/// the linearisation point is `r`, seen through `h`: `ν = −(r + h·x)`, `S = h·p·hᵀ + R`,
/// `x ← x + K·ν`, `p ← p − K·h·p` with `K = p·hᵀ·S⁻¹`. Returns `νᵀ·S⁻¹·ν`; `None` (and no
/// change) for a singular `S`.
fn linear_update<const N: usize>(
    x: &mut SVector<f64, N>,
    p: &mut SMatrix<f64, N, N>,
    h: &SMatrix<f64, 6, N>,
    r: &Vector6<f64>,
    noise: &Matrix6<f64>,
) -> Option<f64> {
    let nu = -(r + h * *x);
    let hp = h * *p;
    let c = (hp * h.transpose() + noise).cholesky()?;
    let nis = nu.dot(&c.solve(&nu));
    let w = c.solve(&hp);
    *x += w.transpose() * nu;
    *p -= hp.transpose() * w;
    Some(nis)
}

/// The drift's covariance per second of a rate: `diag(σ_t², σ_t², σ_t², σ_r², σ_r², σ_r²)`.
#[must_use]
pub fn process_noise(rate: DriftRate) -> Vector6<f64> {
    let (t, r) = (rate.translation_m.powi(2), rate.rotation_rad.powi(2));
    Vector6::new(t, t, t, r, r, r)
}

/// Whether `window`'s one-pair estimates `P_r·T_ro·P_h⁻¹` agree on one frame that is away from
/// `frame`: their median deviation from it (where the person is, [`crate::jump::deviation`])
/// over [`crate::jump::JumpDetection`]'s smallest jump, and their median deviation from their
/// own mean under half of that. A clock error or a glitch scatters them with the motion.
fn is_a_step(window: &[Pair], frame: &Pose, t_ro: &Pose) -> bool {
    use crate::jump::deviation;
    let estimates: Vec<(Pose, nalgebra::Point3<f64>)> = window
        .iter()
        .map(|p| (p.p_r * t_ro * p.p_h.inverse(), nalgebra::Point3::from(p.p_r.translation.vector)))
        .collect();
    let Some(first) = estimates.first() else { return false };
    let mean = estimates
        .iter()
        .skip(1)
        .enumerate()
        .fold(first.0, |m, (i, e)| crate::se3::interpolate(&m, &e.0, 1.0 / (i as f64 + 2.0)));
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let away = median(estimates.iter().map(|(e, at)| deviation(e, frame, at)).collect());
    let spread = median(estimates.iter().map(|(e, at)| deviation(e, &mean, at)).collect());
    away > crate::jump::JumpDetection::default().min_m && spread < 0.5 * away
}

/// `Ad(P⁻¹)` restricted to what the residual needs: `[[Rᵀ, −Rᵀ·[t]ₓ], [0, Rᵀ]]`.
fn adjoint_inverse(p: &Pose) -> Matrix6<f64> {
    let rt = p.rotation.to_rotation_matrix().matrix().transpose();
    let mut a = Matrix6::zeros();
    a.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
    a.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-rt * skew(&p.translation.vector)));
    a.fixed_view_mut::<3, 3>(3, 3).copy_from(&rt);
    a
}

/// The noise covariance of a pair's residual: `½·Cov(rᵢ₊₁ − rᵢ)`, leaving out differences more
/// than 5 times the median's size (outliers). `None` with fewer than 10 pairs.
#[must_use]
pub fn residual_noise(residuals: &[Vector6<f64>]) -> Option<Matrix6<f64>> {
    if residuals.len() < 10 {
        return None;
    }
    let d: Vec<Vector6<f64>> = residuals.windows(2).map(|w| w[1] - w[0]).collect();
    let mut norms: Vec<f64> = d.iter().map(|v| v.norm()).collect();
    norms.sort_by(f64::total_cmp);
    let limit = 5.0 * norms[norms.len() / 2];
    let (mut c, mut n) = (Matrix6::zeros(), 0.0);
    for v in d.iter().filter(|v| v.norm() <= limit) {
        c += v * v.transpose();
        n += 1.0;
    }
    (n >= 5.0).then(|| c / (2.0 * n))
}

/// Follows the frame over `pairs` (time order) from the batch's `t_ho`, `t_ro`, with `T_ro`'s
/// prior from `marker` when given (else wide). `None` with fewer than 10 pairs or when the noise
/// cannot be estimated.
#[must_use]
pub fn follow(
    pairs: &[Pair],
    t_ho: &Pose,
    t_ro: &Pose,
    rate: DriftRate,
    marker: Option<&MarkerPrior>,
) -> Option<Followed> {
    let (residuals, noise) = linearised(pairs, t_ho, t_ro)?;
    filter_pass::<12>(pairs, t_ho, t_ro, rate, Extra::None, marker, &residuals, noise)
}

/// The pairs' residuals at the batch's answer and their noise ([`residual_noise`]): what every
/// rate's pass shares.
fn linearised(
    pairs: &[Pair],
    t_ho: &Pose,
    t_ro: &Pose,
) -> Option<(Vec<Vector6<f64>>, Matrix6<f64>)> {
    let residuals: Vec<Vector6<f64>> =
        pairs.iter().map(|p| residual(t_ho, t_ro, &p.p_h, &p.p_r)).collect();
    let noise = residual_noise(&residuals)?;
    Some((residuals, noise))
}

/// What a pass models beside the frame's random walk: six more numbers of its state.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Extra {
    /// Nothing: the state is `[δ; γ]`.
    None,
    /// The frame's creep, of this prior per axis per second: `[δ; γ; v]`.
    Creep(DriftRate),
    /// The headset's wander ([`Wander`]): `[δ; γ; u]`.
    Wander(Wander),
}

/// A wander of the headset's own pose on top of its white noise: a part `u` of each pair's
/// residual that is correlated from pair to pair and comes back, a first-order Gauss–Markov
/// (Ornstein–Uhlenbeck) process `uᵢ₊₁ = aᵢ·uᵢ + eᵢ`, `aᵢ = exp(−Δtᵢ/τ)`,
/// `eᵢ ~ N(0, (1 − aᵢ²)·c·R)`: stationary covariance `c·R`, `R` the white noise's. A tracker
/// whose error drifts off and is pulled back by its map looks so over seconds; a random walk of
/// the frame would follow it, and end the walk wherever the wander happened to be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wander {
    /// Time constant, s.
    pub tau_s: f64,
    /// Its covariance as a multiple of the white noise's.
    pub scale: f64,
}

/// The wanders' time constants [`follow_fitted`] tries, s.
pub const WANDER_TAUS_S: [f64; 3] = [0.25, 0.75, 2.0];

/// How much more likely (nats) a wander must make the pairs than the random walk chosen without
/// one: its time constant and size are fitted to the pairs, not integrated over a prior as the
/// creep's velocity is, so it pays for them (about ½·ln n nats each, n the pairs). Over 100
/// walks of holospray's simulator, the sweep's and the 80 of [`crate::walks`] (no wander) the
/// wander gained at most 3.3; on those 80 with a wander of 1 mm and 1.5 mrad at 0.5 s, at least
/// 6.3.
pub const WANDER_MARGIN: f64 = 5.0;

/// A wander whose estimated covariance is under this multiple of the white noise's is not
/// tried ([`wander_scale`]).
pub const MIN_WANDER_SCALE: f64 = 0.05;

/// The covariance of a wander of time constant `tau_s` as a multiple of the white noise `noise`
/// ([`residual_noise`]), from the residuals' variogram: with
/// `Γ(L) = ½·Cov(rᵢ₊L − rᵢ) = R + c·R·(1 − e^{−L·Δt/τ})` (the drift's share, slow, left in), at
/// the lag `L` nearest `2τ` and `Δt` the pairs' median spacing,
/// `c = (tr(R⁻¹·Γ(L))/6 − 1) / (1 − e^{−L·Δt/τ})`. Differences more than 5 times the median's
/// size are left out, as in [`residual_noise`]. `None` without enough pairs at that lag.
#[must_use]
pub fn wander_scale(
    pairs: &[Pair],
    residuals: &[Vector6<f64>],
    noise: &Matrix6<f64>,
    tau_s: f64,
) -> Option<f64> {
    let mut dts: Vec<f64> = pairs.windows(2).map(|w| w[1].t - w[0].t).collect();
    if dts.len() < 10 {
        return None;
    }
    dts.sort_by(f64::total_cmp);
    let dt = dts[dts.len() / 2];
    let lag = ((2.0 * tau_s / dt).round() as usize).max(1);
    if residuals.len() < lag + 20 {
        return None;
    }
    let d: Vec<Vector6<f64>> =
        residuals.iter().zip(&residuals[lag..]).map(|(a, b)| b - a).collect();
    let mut norms: Vec<f64> = d.iter().map(|v| v.norm()).collect();
    norms.sort_by(f64::total_cmp);
    let limit = 5.0 * norms[norms.len() / 2];
    let (mut g, mut n) = (Matrix6::zeros(), 0.0);
    for v in d.iter().filter(|v| v.norm() <= limit) {
        g += v * v.transpose();
        n += 1.0;
    }
    let ratio = noise.cholesky()?.solve(&(g / (2.0 * n))).trace() / 6.0;
    let c = (ratio - 1.0) / (1.0 - (-(lag as f64) * dt / tau_s).exp());
    c.is_finite().then_some(c)
}

/// One pass of the filter at `rate`, over the state `[δ; γ]` (`N = 12`) or, with an
/// [`Extra`], `[δ; γ; v]` or `[δ; γ; u]` (`N = 18`, see [`follow_fitted`]).
#[allow(clippy::too_many_arguments)]
fn filter_pass<const N: usize>(
    pairs: &[Pair],
    t_ho: &Pose,
    t_ro: &Pose,
    rate: DriftRate,
    extra: Extra,
    marker: Option<&MarkerPrior>,
    residuals: &[Vector6<f64>],
    noise: Matrix6<f64>,
) -> Option<Followed> {
    let extra = if N == 18 { extra } else { Extra::None };
    let creep = matches!(extra, Extra::Creep(_));
    let wander = match extra {
        Extra::Wander(w) => Some(w),
        _ => None,
    };
    // A small floor keeps R invertible on noise-free data.
    let r = noise + Matrix6::identity() * 1e-14;
    let q = process_noise(rate);
    // A wide prior on every increment; the creep's, its own; the wander's, its stationary one.
    let mut x = SVector::<f64, N>::zeros();
    let mut p = SMatrix::<f64, N, N>::identity() * WIDE;
    if let Extra::Creep(c) = extra {
        let (t, w) = (c.translation_m.powi(2), c.rotation_rad.powi(2));
        for (k, v) in [t, t, t, w, w, w].into_iter().enumerate() {
            p[(12 + k, 12 + k)] = v;
        }
    }
    let wander_cov = wander.map(|w| noise * w.scale);
    if let Some(w) = wander_cov {
        p.fixed_view_mut::<6, 6>(12, 12).copy_from(&w);
    }
    if let Some(m) = marker {
        x.fixed_rows_mut::<6>(6).copy_from(&local(t_ro, &m.t_ro));
        p.fixed_view_mut::<6, 6>(6, 6).copy_from(&m.covariance);
    }
    let mut last_t = pairs.first()?.t;
    let mut gated = 0;
    let mut log_likelihood = 0.0;
    let (mut in_a_row, mut jump_at) = (0usize, None);
    // The time update over `dt`: `δ += v·dt` (with the creep: `P ← F·P·Fᵀ`, `F` the identity
    // with `dt·I` from `v` to `δ`), or `u ← a·u` (with the wander: `u`'s rows and columns of `P`
    // times `a`, and `(1 − a²)·c·R` added to its block), then the drift's `Q·dt`.
    let advance = |x: &mut SVector<f64, N>, p: &mut SMatrix<f64, N, N>, dt: f64| {
        if let (Some(w), Some(cov)) = (wander, wander_cov) {
            let a = (-dt / w.tau_s).exp();
            x.fixed_rows_mut::<6>(12).scale_mut(a);
            p.fixed_rows_mut::<6>(12).scale_mut(a);
            p.fixed_columns_mut::<6>(12).scale_mut(a);
            let mut block = p.fixed_view_mut::<6, 6>(12, 12);
            block += cov * (1.0 - a * a);
        }
        if creep && dt > 0.0 {
            let v = x.fixed_rows::<6>(12).into_owned();
            x.fixed_rows_mut::<6>(0).axpy(dt, &v, 1.0);
            let rows = p.fixed_rows::<6>(12) * dt;
            p.fixed_rows_mut::<6>(0).zip_apply(&rows, |a, b| *a += b);
            let cols = p.fixed_columns::<6>(12) * dt;
            p.fixed_columns_mut::<6>(0).zip_apply(&cols, |a, b| *a += b);
        }
        for k in 0..6 {
            p[(k, k)] += q[k] * dt;
        }
    };
    // H = [A, −I, 0] of a pair, A = Ad(P_h⁻¹) (with the wander, [A, −I, I]): H·P, the
    // innovation and S against (x, p).
    let wandering = wander.is_some();
    let measure = |pair: &Pair, r0: &Vector6<f64>, x: &SVector<f64, N>, p: &SMatrix<f64, N, N>| {
        let a = adjoint_inverse(&pair.p_h);
        let mut hp: SMatrix<f64, 6, N> = a * p.fixed_rows::<6>(0) - p.fixed_rows::<6>(6);
        // Predicted residual r⁰ + H·x should be the noise.
        let mut hx = a * x.fixed_rows::<6>(0) - x.fixed_rows::<6>(6);
        if wandering {
            hp += p.fixed_rows::<6>(12);
            hx += x.fixed_rows::<6>(12);
        }
        let innovation = -(r0 + hx);
        let mut s = hp.fixed_columns::<6>(0) * a.transpose() - hp.fixed_columns::<6>(6) + r;
        if wandering {
            s += hp.fixed_columns::<6>(12);
        }
        let chol = s.cholesky()?;
        let d2 = innovation.dot(&chol.solve(&innovation));
        Some((hp, innovation, chol, d2))
    };
    let beyond = |d2: f64| !d2.is_finite() || d2 > GATE;
    // The tracking filter's step test over the last pairs, from the state before them.
    let test = crate::jump::StepTest::default();
    // The state before each of the last pairs, their χ², their index, the log-likelihood before.
    type Kept<const N: usize> = (SVector<f64, N>, SMatrix<f64, N, N>, f64, usize, f64);
    let mut window: std::collections::VecDeque<Kept<N>> = Default::default();
    // At the first jump: the state before it (the answer) and the pairs left out until then.
    let mut answer: Option<(SVector<f64, N>, SMatrix<f64, N, N>, usize)> = None;
    // After a jump the pass goes on from its first pair with the frame re-seeded wide, so that
    // every pass's likelihood is of all the pairs (a new frame paying for its six numbers), and
    // passes are compared on the same pairs; no jump is looked for again up to `quiet_to`.
    let (mut i, mut quiet_to) = (0, 0);
    while i < pairs.len() {
        let (pair, r0) = (&pairs[i], &residuals[i]);
        let dt = (pair.t - last_t).max(0.0);
        last_t = pair.t;
        advance(&mut x, &mut p, dt);
        let Some((hp, innovation, chol, d2)) = measure(pair, r0, &x, &p) else {
            i += 1;
            continue;
        };
        window.push_back((x, p, d2, i, log_likelihood));
        if window.len() > test.samples() {
            window.pop_front();
        }
        // The jump's first pair, the state and log-likelihood before it, when one is found here.
        let mut jumped: Option<(usize, SVector<f64, N>, SMatrix<f64, N, N>, f64)> = None;
        if i >= quiet_to
            && window.len() == test.samples()
            && test.could_hold(window.iter().map(|w| w.2).sum())
        {
            let (xb, pb, _, from, ll) = &window[0];
            let frame = retract(t_ho, &xb.fixed_rows::<6>(0).into_owned());
            let offset = retract(t_ro, &xb.fixed_rows::<6>(6).into_owned());
            // Over the window's fraction of a second the creep moves the frame by microns: the
            // test is the frame's and the offset's.
            let pb12: M12 = pb.fixed_view::<12, 12>(0, 0).into_owned();
            if let Some((_, true)) = test.run(&pairs[*from..=i], &frame, &offset, &pb12, &r, &q) {
                jumped = Some((*from, *xb, *pb, *ll));
            }
        }
        if jumped.is_none() && beyond(d2) {
            gated += 1;
            in_a_row += 1;
            if in_a_row == JUMP_RUN && i >= quiet_to {
                // A jump stays: nearly all of the next JUMP_CONFIRM pairs are beyond the gate of
                // the frame before it too (a wrong clock or a glitch comes and goes with the
                // motion).
                let start = i + 1 - JUMP_RUN;
                let next = &pairs[start..pairs.len().min(start + JUMP_CONFIRM)];
                let far = next
                    .iter()
                    .zip(&residuals[start..])
                    .filter(|&(later, r0)| {
                        let (mut xq, mut pq) = (x, p);
                        advance(&mut xq, &mut pq, (later.t - pair.t).max(0.0));
                        measure(later, r0, &xq, &pq).is_none_or(|m| beyond(m.3))
                    })
                    .count();
                let frame = retract(t_ho, &x.fixed_rows::<6>(0).into_owned());
                let offset = retract(t_ro, &x.fixed_rows::<6>(6).into_owned());
                if next.len() == JUMP_CONFIRM
                    && far * 10 >= JUMP_CONFIRM * 9
                    && is_a_step(next, &frame, &offset)
                {
                    // The state before `start`: the window's first, or (a pair left out by a
                    // singular S in between) the state now.
                    // (The five pairs were left out: the log-likelihood is as before them.)
                    let (xb, pb) = match window.front() {
                        Some(w) if w.3 == start => (w.0, w.1),
                        _ => (x, p),
                    };
                    jumped = Some((start, xb, pb, log_likelihood));
                }
            }
            if jumped.is_none() {
                i += 1;
                continue;
            }
        }
        if let Some((from, xb, pb, ll)) = jumped {
            if answer.is_none() {
                // The frame before the jump is the answer: the state as it was then.
                jump_at = Some(pairs[from].t);
                answer = Some((xb, pb, gated));
            }
            // Re-seeded: the frame wide and apart from the rest, from the jump's first pair on.
            (x, p, log_likelihood) = (xb, frame_widened(&pb), ll);
            window.clear();
            in_a_row = 0;
            quiet_to = i + 1;
            i = from;
            last_t = pairs[from].t;
            // The state is already at pair `from`'s time: fold it in without a time update.
            let (pair, r0) = (&pairs[i], &residuals[i]);
            if let Some((hp, innovation, chol, d2)) = measure(pair, r0, &x, &p) {
                log_likelihood += fold(&mut x, &mut p, &hp, &innovation, &chol, d2);
            }
            i += 1;
            continue;
        }
        in_a_row = 0;
        log_likelihood += fold(&mut x, &mut p, &hp, &innovation, &chol, d2);
        i += 1;
    }
    if let Some((xa, pa, g)) = answer {
        (x, p, gated) = (xa, pa, g);
    }
    let delta = x.fixed_rows::<6>(0).into_owned();
    let gamma = x.fixed_rows::<6>(6).into_owned();
    Some(Followed {
        t_ho: retract(t_ho, &delta),
        t_ro: retract(t_ro, &gamma),
        covariance: p.fixed_view::<6, 6>(0, 0).into_owned(),
        t_ro_covariance: p.fixed_view::<6, 6>(6, 6).into_owned(),
        joint_covariance: p.fixed_view::<12, 12>(0, 0).into_owned(),
        noise,
        gated,
        rate,
        creep: creep.then(|| x.fixed_rows::<6>(12).into_owned()),
        wander,
        wander_state: wander.zip(wander_cov).map(|(wander, cov)| WanderState {
            wander,
            cov,
            u: x.fixed_rows::<6>(12).into_owned(),
            p: p.fixed_view::<18, 18>(0, 0).into_owned(),
        }),
        tracking_rate: rate,
        log_likelihood,
        jump_at,
    })
}

/// One Kalman update of the state `(x, p)` by a pair's innovation with `H·P = hp`, `S = LLᵀ`
/// (`chol`) and `νᵀS⁻¹ν = d2`: `K = P Hᵀ S⁻¹ = (S⁻¹ H P)ᵀ`, `x ← x + K·ν`, `P ← P − K H P`
/// (kept symmetric). Returns the pair's log-likelihood, `−½(ln det S + d2)`.
fn fold<const N: usize>(
    x: &mut SVector<f64, N>,
    p: &mut SMatrix<f64, N, N>,
    hp: &SMatrix<f64, 6, N>,
    innovation: &Vector6<f64>,
    chol: &nalgebra::Cholesky<f64, nalgebra::Const<6>>,
    d2: f64,
) -> f64 {
    let log_det: f64 = chol.l().diagonal().iter().map(|d| 2.0 * d.ln()).sum();
    let w = chol.solve(hp);
    *x += w.transpose() * innovation;
    *p -= hp.transpose() * w;
    *p = (*p + p.transpose()) * 0.5;
    -0.5 * (log_det + d2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    /// `fit_step` on 5 pairs of a walk (2 mm, 3 mrad of noise): a step of the frame of 15 mm and
    /// 7 mrad is found to within the noise of 5 pairs, its χ² far beyond the threshold and one
    /// step explaining the window; with no step its χ² stays in the 10⁻³ tail's bounds.
    #[test]
    fn fit_step_finds_the_step_the_window_took() {
        let still = DriftRate { translation_m: 0.0, rotation_rad: 0.0 };
        let (pairs, truth, t_ro) = drifting_walk(5, still, 1);
        let step = Vector6::new(0.012, -0.008, 0.005, 0.004, -0.006, 0.002);
        let stepped: Vec<Pair> = pairs
            .iter()
            .map(|p| Pair { p_h: retract(&truth[0], &step).inverse() * truth[0] * p.p_h, ..*p })
            .collect();
        let p = M12::identity() * 1e-10;
        let noise = Matrix6::from_diagonal(&Vector6::new(4e-6, 4e-6, 4e-6, 9e-6, 9e-6, 9e-6));
        let q = process_noise(still);
        let fit = fit_step(&stepped, &truth[0], &t_ro, &p, &noise, &q).unwrap();
        let none = fit_step(&pairs, &truth[0], &t_ro, &p, &noise, &q).unwrap();
        assert!((fit.step - step).norm() < 0.004, "{:?} against {step:?}", fit.step);
        assert!(fit.step_chi2 > 100.0 && fit.misfit_chi2 < 58.6, "{fit:?}");
        assert!(none.step_chi2 < 22.5 && none.step.norm() < 0.004, "{none:?}");
    }

    /// A walk whose frame drifts at `rate`, with 2 mm / 3 mrad of headset noise at 60 Hz.
    fn drifting_walk(n: usize, rate: DriftRate, seed: u64) -> (Vec<Pair>, Vec<Pose>, Pose) {
        creeping_walk(n, rate, Vector6::zeros(), seed)
    }

    /// [`drifting_walk`] with the frame creeping at the constant right-multiplied velocity
    /// `creep` (m/s, rad/s) as well.
    fn creeping_walk(
        n: usize,
        rate: DriftRate,
        creep: Vector6<f64>,
        seed: u64,
    ) -> (Vec<Pair>, Vec<Pose>, Pose) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut g = move || -> f64 { StandardNormal.sample(&mut rng) };
        let t_ro = Pose::from_parts(
            Translation3::new(0.01, -0.08, 0.03),
            UnitQuaternion::from_euler_angles(0.2, -0.4, 0.1),
        );
        let mut t_ho = Pose::from_parts(
            Translation3::new(0.4, -0.2, 1.1),
            UnitQuaternion::from_euler_angles(0.05, 1.2, -0.02),
        );
        let dt = 1.0 / 60.0;
        let (mut pairs, mut truth) = (Vec::new(), Vec::new());
        for i in 0..n {
            let t = i as f64 * dt;
            if i > 0 {
                t_ho = retract(&t_ho, &(creep * dt));
                let s = dt.sqrt();
                t_ho *= Pose::from_parts(
                    Translation3::from(Vector3::new(g(), g(), g()) * rate.translation_m * s),
                    UnitQuaternion::from_scaled_axis(
                        Vector3::new(g(), g(), g()) * rate.rotation_rad * s,
                    ),
                );
            }
            let o = Pose::from_parts(
                Translation3::new(1.2 * (0.5 * t).cos(), 1.6, 0.8 * (0.5 * t).sin()),
                UnitQuaternion::from_euler_angles(
                    0.35 * (2.5 * t).sin(),
                    0.5 * t + 0.6 * (2.5 * t).sin(),
                    0.1 * (1.9 * t).sin(),
                ),
            );
            let p_h = t_ho.inverse() * o;
            let p_h = Pose::from_parts(
                Translation3::from(p_h.translation.vector + Vector3::new(g(), g(), g()) * 0.002),
                UnitQuaternion::from_scaled_axis(Vector3::new(g(), g(), g()) * 0.003)
                    * p_h.rotation,
            );
            pairs.push(Pair { t, p_h, p_r: o * t_ro.inverse() });
            truth.push(t_ho);
        }
        (pairs, truth, t_ro)
    }

    /// [`drifting_walk`] of a still frame whose headset pose wanders as well: per axis a
    /// first-order Gauss–Markov process of `mm` and `mrad` with time constant `tau_s`, added as
    /// the white noise is.
    fn wandering_walk(n: usize, mm: f64, mrad: f64, tau_s: f64, seed: u64) -> (Vec<Pair>, Pose) {
        let still = DriftRate { translation_m: 0.0, rotation_rad: 0.0 };
        let (mut pairs, truth, _) = drifting_walk(n, still, seed);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x3a4d_e500);
        let mut g =
            move || Vector3::new(0.0, 0.0, 0.0).map(|_: f64| StandardNormal.sample(&mut rng));
        let a = (-1.0 / (60.0 * tau_s)).exp();
        let b = (1.0 - a * a).sqrt();
        let (mut u, mut w) = (g(), g());
        for p in &mut pairs {
            p.p_h = Pose::from_parts(
                Translation3::from(p.p_h.translation.vector + u * mm * 1e-3),
                UnitQuaternion::from_scaled_axis(w * mrad * 1e-3) * p.p_h.rotation,
            );
            u = u * a + g() * b;
            w = w * a + g() * b;
        }
        (pairs, truth[0])
    }

    /// A still frame seen by a headset whose pose wanders (1 mm and 1.5 mrad per axis, time
    /// constant 0.5 s) on top of its white noise, 10 s walks: the fitted model takes it for a
    /// wander, not for the frame's drift, and registers the frame closer than the model without
    /// the wander, which ends the walk where the wander happened to be (1.46 against 3.46 mm,
    /// median); the frame lies inside its 95 % ellipsoid on 33 of 40 walks (18 without).
    #[test]
    fn a_wandering_headset_is_not_taken_for_drift() {
        let prior = DriftRate { translation_m: 0.0005, rotation_rad: 0.0002 };
        let trials = 40;
        let (mut found, mut inside, mut inside_without) = (0, 0, 0);
        let (mut with, mut without) = (Vec::new(), Vec::new());
        let at = nalgebra::Point3::new(0.0, 1.2, 0.0);
        for seed in 0..trials {
            let (pairs, truth) = wandering_walk(600, 1.0, 1.5, 0.5, 300 + seed);
            let s = crate::solve::solve(&pairs, &Default::default()).expect("solves");
            let f = fit_models(&pairs, &s.t_ho, &s.t_ro, prior, None, true).expect("follows");
            let g = fit_models(&pairs, &s.t_ho, &s.t_ro, prior, None, false).expect("follows");
            found += usize::from(f.wander.is_some());
            let ev = local(&f.t_ho, &truth);
            inside += usize::from(ev.dot(&(f.covariance.try_inverse().unwrap() * ev)) < 12.59);
            let eg = local(&g.t_ho, &truth);
            inside_without +=
                usize::from(eg.dot(&(g.covariance.try_inverse().unwrap() * eg)) < 12.59);
            with.push((truth * at - f.t_ho * at).norm() * 1e3);
            without.push((truth * at - g.t_ho * at).norm() * 1e3);
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let (a, b) = (median(&mut with), median(&mut without));
        eprintln!(
            "wander found on {found} of {trials}; inside the 95 % ellipsoid {inside} \
             ({inside_without} without); error at the end {a:.2} mm with the wander, {b:.2} \
             without (median)"
        );
        assert!(found >= 36, "wander found on {found} of {trials}");
        // Not 95 %: the time constants tried are not the wander's, and the wander is of the
        // headset's pose, not of the residual's; but far more often than without.
        assert!(
            inside >= 30 && inside >= inside_without + 10,
            "inside the 95 % ellipsoid on {inside} of {trials} ({inside_without} without)"
        );
        assert!(a < 0.7 * b, "{a:.2} mm with the wander, {b:.2} without");
    }

    #[test]
    fn the_frame_at_the_end_is_found_and_its_covariance_is_honest() {
        let rate = DriftRate { translation_m: 0.0005, rotation_rad: 0.0002 };
        let mut inside = 0;
        let trials = 40;
        let (mut batch_err, mut followed_err) = (0.0, 0.0);
        for seed in 0..trials {
            let (pairs, truth, _) = drifting_walk(600, rate, seed);
            let s = crate::solve::solve(&pairs, &Default::default()).expect("solves");
            let f = follow(&pairs, &s.t_ho, &s.t_ro, rate, None).expect("follows");
            let end = truth.last().unwrap();
            // The error as an increment of the estimate: est · Exp(e) = truth.
            let ev = local(&f.t_ho, end);
            let m2 = ev.dot(&(f.covariance.try_inverse().unwrap() * ev));
            // χ² with 6 dof: 95 % below 12.59.
            if m2 < 12.59 {
                inside += 1;
            }
            let at = nalgebra::Point3::new(0.0, 1.2, 0.0);
            batch_err += (end * at - s.t_ho * at).norm();
            followed_err += (end * at - f.t_ho * at).norm();
        }
        assert!(followed_err < 0.7 * batch_err, "followed {followed_err} batch {batch_err}");
        // 95 % expected: 34–40 of 40 is within the binomial spread.
        assert!((34..=40).contains(&inside), "{inside} of {trials} inside the 95 % ellipsoid");
    }

    /// A frame that creeps at 1 mm/s and 0.3 mrad/s (and does not wander) over 10 s walks: the
    /// fitted model finds the creep, the frame at the end lies inside its 95 % ellipsoid as
    /// often as it should, and it is much closer than the random walk at the prior rate gets.
    #[test]
    fn a_creeping_frame_is_followed_with_its_creep() {
        let still = DriftRate { translation_m: 0.0, rotation_rad: 0.0 };
        let prior = DriftRate { translation_m: 0.0005, rotation_rad: 0.0002 };
        let creep = Vector6::new(0.0006, -0.0005, 0.0006, 0.0002, 0.0001, -0.0002);
        let trials = 40;
        let (mut found, mut inside) = (0, 0);
        let (mut creep_err, mut walk_err) = (Vec::new(), Vec::new());
        for seed in 0..trials {
            let (pairs, truth, _) = creeping_walk(600, still, creep, 100 + seed);
            let s = crate::solve::solve(&pairs, &Default::default()).expect("solves");
            let f = follow_fitted(&pairs, &s.t_ho, &s.t_ro, prior, None).expect("follows");
            let w = follow(&pairs, &s.t_ho, &s.t_ro, prior, None).expect("follows");
            let end = truth.last().unwrap();
            found += usize::from(f.creep.is_some());
            let ev = local(&f.t_ho, end);
            inside += usize::from(ev.dot(&(f.covariance.try_inverse().unwrap() * ev)) < 12.59);
            let at = nalgebra::Point3::new(0.0, 1.2, 0.0);
            creep_err.push((end * at - f.t_ho * at).norm() * 1e3);
            walk_err.push((end * at - w.t_ho * at).norm() * 1e3);
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let (c, w) = (median(&mut creep_err), median(&mut walk_err));
        println!(
            "creep found on {found} of {trials}; inside the 95 % ellipsoid {inside}; error at the \
             end median {c:.2} mm (the random walk at the prior rate: {w:.2} mm)"
        );
        assert!(found >= 36, "creep found on {found} of {trials}");
        assert!((34..=40).contains(&inside), "{inside} of {trials} inside the 95 % ellipsoid");
        assert!(c < 0.5 * w, "{c:.2} mm with the creep, {w:.2} without");
    }

    #[test]
    fn without_drift_it_agrees_with_the_batch() {
        let rate = DriftRate { translation_m: 0.0, rotation_rad: 0.0 };
        let (pairs, truth, t_ro) = drifting_walk(400, rate, 7);
        let s = crate::solve::solve(&pairs, &Default::default()).unwrap();
        let f = follow(&pairs, &s.t_ho, &s.t_ro, rate, None).unwrap();
        let (dt, dr) = crate::se3::distance(&f.t_ho, &s.t_ho);
        assert!(dt < 2e-4 && dr < 2e-4, "{dt} {dr}");
        let (et, _) = crate::se3::distance(&f.t_ro, &t_ro);
        assert!(et < 2e-3, "{et}");
        let (et, _) = crate::se3::distance(&f.t_ho, &truth[0]);
        assert!(et < 2e-3, "{et}");
        assert_eq!(f.gated, 0);
    }

    #[test]
    fn the_noise_is_estimated_from_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut g = move || -> f64 { StandardNormal.sample(&mut rng) };
        // White noise of 2 on the first component, 1 on the rest, on top of a slow ramp.
        let r: Vec<Vector6<f64>> = (0..4000)
            .map(|i| {
                let ramp = i as f64 * 1e-3;
                Vector6::new(2.0 * g() + ramp, g(), g(), g(), g(), g() - ramp)
            })
            .collect();
        let c = residual_noise(&r).unwrap();
        assert!((c[(0, 0)] - 4.0).abs() < 0.3, "{c}");
        assert!((c[(5, 5)] - 1.0).abs() < 0.1, "{c}");
        assert!(residual_noise(&r[..5]).is_none());
    }
}
