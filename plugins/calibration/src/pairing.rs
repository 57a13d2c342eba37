//! Pairing the headset's stream with the motion capture's (DESIGN §4 "Calibration"): each headset
//! sample is matched to the mocap stream at the same instant by interpolation, after the clocks
//! are aligned, and kept only once the marker has moved the hold-off since the last kept pair.

use crate::se3::{Pose, interpolate};

/// One pose on its source's own clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped {
    /// Seconds on the source's clock.
    pub t: f64,
    pub pose: Pose,
}

/// A matched measurement: `P_h` and `P_r` at the same instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pair {
    /// Headset clock time of the pair.
    pub t: f64,
    /// Optical centre in the headset's world frame.
    pub p_h: Pose,
    /// Headset marker in the mocap frame.
    pub p_r: Pose,
}

/// The pose of a time-ordered stream at time `t`, interpolated between the two samples around
/// it; `None` outside the stream or when those two are further apart than `max_gap` seconds.
pub fn sample_at(stream: &[Stamped], t: f64, max_gap: f64) -> Option<Pose> {
    let i = stream.partition_point(|s| s.t <= t);
    if i == 0 {
        return None;
    }
    let a = &stream[i - 1];
    if a.t == t {
        return Some(a.pose);
    }
    let b = stream.get(i)?;
    let gap = b.t - a.t;
    if gap <= 0.0 || gap > max_gap || gap.is_nan() {
        return None;
    }
    Some(interpolate(&a.pose, &b.pose, (t - a.t) / gap))
}

/// The velocity of a stream's body at time `t` in its own frame, `[v; ω]` (m/s, rad/s), such
/// that its pose a small `ε` later is `P(t) · Exp(ξ ε)`: the central difference of the
/// interpolated poses `h` seconds either side, `v = R(t)ᵀ (p(t+h) − p(t−h)) / 2h`,
/// `ω = log(R(t−h)ᵀ R(t+h)) / 2h`.
pub fn twist_at(
    stream: &[Stamped],
    t: f64,
    h: f64,
    max_gap: f64,
) -> Option<nalgebra::Vector6<f64>> {
    let (a, b, c) = (
        sample_at(stream, t - h, max_gap)?,
        sample_at(stream, t, max_gap)?,
        sample_at(stream, t + h, max_gap)?,
    );
    let v = b.rotation.inverse() * (c.translation.vector - a.translation.vector) / (2.0 * h);
    let w = (a.rotation.inverse() * c.rotation).scaled_axis() / (2.0 * h);
    Some(nalgebra::Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z))
}

/// Pairs every headset sample with the mocap stream at `t + clock_offset` (mocap clock minus
/// headset clock); keeps a pair only when the marker has moved at least `hold_off` metres since
/// the last kept one.
pub fn pair_streams(
    headset: &[Stamped],
    mocap: &[Stamped],
    clock_offset: f64,
    hold_off: f64,
    max_gap: f64,
) -> Vec<Pair> {
    let mut pairs: Vec<Pair> = Vec::new();
    for h in headset {
        let Some(p_r) = sample_at(mocap, h.t + clock_offset, max_gap) else { continue };
        if let Some(last) = pairs.last()
            && (p_r.translation.vector - last.p_r.translation.vector).norm() < hold_off
        {
            continue;
        }
        pairs.push(Pair { t: h.t, p_h: h.pose, p_r });
    }
    pairs
}

/// The clock offset found between two streams.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockOffset {
    /// Mocap clock minus headset clock, seconds: the mocap sample of headset time `t` is at
    /// `t + offset_s`.
    pub offset_s: f64,
    /// Normalised correlation of the two angular-speed profiles at that offset (1 is a perfect
    /// match; below ~0.5 the estimate is not to be trusted).
    pub correlation: f64,
}

/// Angular speed of a stream, rad/s: the rotation between the samples 25 ms before and after
/// each sample over the time between them (a baseline of 50 ms averages the pose noise down
/// without blurring head motion, which stays below a few hertz).
fn angular_speed(stream: &[Stamped]) -> Vec<(f64, f64)> {
    // At least one sample either side: a 30 Hz stream's samples are 33 ms apart.
    let mut gaps: Vec<f64> = stream.windows(2).map(|w| w[1].t - w[0].t).collect();
    gaps.sort_by(f64::total_cmp);
    let spacing = gaps.get(gaps.len() / 2).copied().unwrap_or(0.0);
    let half = 0.025f64.max(1.01 * spacing);
    let mut out = Vec::with_capacity(stream.len());
    let (mut lo, mut hi) = (0usize, 0usize);
    for (i, s) in stream.iter().enumerate() {
        while lo < i && stream[lo].t < s.t - half {
            lo += 1;
        }
        hi = hi.max(i);
        while hi + 1 < stream.len() && stream[hi + 1].t <= s.t + half {
            hi += 1;
        }
        let (a, b) = (&stream[lo], &stream[hi]);
        if b.t - a.t < half {
            continue;
        }
        out.push((0.5 * (a.t + b.t), a.pose.rotation.angle_to(&b.pose.rotation) / (b.t - a.t)));
    }
    out
}

/// Linear interpolation of a time-ordered `(t, value)` series.
fn value_at(series: &[(f64, f64)], t: f64) -> Option<f64> {
    let i = series.partition_point(|s| s.0 <= t);
    if i == 0 || i >= series.len() {
        return None;
    }
    let (a, b) = (series[i - 1], series[i]);
    Some(a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0))
}

/// Estimates the clock offset by aligning the angular-speed profiles of the two streams (the
/// marker and the optical centre are one rigid body, so they turn at the same speed whatever the
/// frames): the normalised cross-correlation of the two profiles over offsets within
/// `prior ± max_lag` — first on a 20 ms grid, then on a 1 ms grid around the best, refined by a
/// parabola through the best offset and its neighbours. `prior` is what is known beforehand
/// (0 for two clocks that agree roughly; the difference of the streams' median times for clocks
/// with unrelated epochs). `None` when the streams overlap for less than two seconds or the head
/// did not turn.
pub fn estimate_clock_offset(
    headset: &[Stamped],
    mocap: &[Stamped],
    prior: f64,
    max_lag: f64,
) -> Option<ClockOffset> {
    let (wh, wm) = (angular_speed(headset), angular_speed(mocap));
    if wh.len() < 10 || wm.len() < 10 {
        return None;
    }
    let coarse = correlate(&wh, &wm, prior, max_lag, 0.020)?;
    let fine = correlate(&wh, &wm, coarse.offset_s, 0.040, 0.001)?;
    Some(fine)
}

/// The best offset in `centre ± range` on a grid of `step` seconds.
fn correlate(
    wh: &[(f64, f64)],
    wm: &[(f64, f64)],
    centre: f64,
    range: f64,
    step: f64,
) -> Option<ClockOffset> {
    // Headset-time grid where the mocap profile exists for every offset tried.
    let (m0, m1) = (wm[0].0, wm[wm.len() - 1].0);
    let h0 = wh[0].0.max(m0 - centre + range);
    let h1 = wh[wh.len() - 1].0.min(m1 - centre - range);
    let dt = 0.002;
    let n = ((h1 - h0) / dt).floor();
    if n.is_nan() || n < 2.0 / dt {
        return None;
    }
    let grid: Vec<f64> = (0..n as usize).map(|i| h0 + i as f64 * dt).collect();
    let hv: Vec<f64> = grid.iter().map(|&t| value_at(wh, t).unwrap_or(0.0)).collect();
    let hm = hv.iter().sum::<f64>() / hv.len() as f64;
    let hs: Vec<f64> = hv.iter().map(|v| v - hm).collect();
    let hn = hs.iter().map(|v| v * v).sum::<f64>().sqrt();
    if hn <= 1e-9 {
        return None;
    }
    let lags = (range / step).round() as i64;
    let scores: Vec<f64> = (-lags..=lags)
        .map(|l| {
            let offset = centre + l as f64 * step;
            let mv: Vec<f64> =
                grid.iter().map(|&t| value_at(wm, t + offset).unwrap_or(0.0)).collect();
            let mm = mv.iter().sum::<f64>() / mv.len() as f64;
            let (mut dot, mut mn) = (0.0, 0.0);
            for (a, b) in hs.iter().zip(&mv) {
                dot += a * (b - mm);
                mn += (b - mm) * (b - mm);
            }
            if mn > 0.0 { dot / (hn * mn.sqrt()) } else { f64::NEG_INFINITY }
        })
        .collect();
    let (best, &score) = scores.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
    if !score.is_finite() {
        return None;
    }
    let mut offset = centre + (best as i64 - lags) as f64 * step;
    if best > 0 && best + 1 < scores.len() {
        let (a, b, c) = (scores[best - 1], scores[best], scores[best + 1]);
        let denom = a - 2.0 * b + c;
        if a.is_finite() && c.is_finite() && denom < 0.0 {
            offset += 0.5 * (a - c) / denom * step;
        }
    }
    Some(ClockOffset { offset_s: offset, correlation: score })
}

/// The difference of the two streams' median times: a first guess of the clock offset when the
/// two clocks have unrelated epochs and the streams cover the same motion.
pub fn median_time_difference(headset: &[Stamped], mocap: &[Stamped]) -> Option<f64> {
    let (h, m) = (headset.get(headset.len() / 2)?, mocap.get(mocap.len() / 2)?);
    Some(m.t - h.t)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn stream(rate: f64, t0: f64, t1: f64, clock: f64) -> Vec<Stamped> {
        // A head turning with a non-periodic speed profile, at `rate` Hz, stamped on a clock
        // `clock` seconds ahead of true time.
        let n = ((t1 - t0) * rate) as usize;
        (0..n)
            .map(|i| {
                let tau = t0 + i as f64 / rate;
                let yaw = 0.6 * (1.3 * tau).sin() + 0.2 * (3.1 * tau).sin();
                let pitch = 0.3 * (0.7 * tau + 1.0).sin();
                Stamped {
                    t: tau + clock,
                    pose: Pose::from_parts(
                        Translation3::new(tau * 0.5, 1.6, 0.0),
                        UnitQuaternion::from_euler_angles(0.0, pitch, yaw),
                    ),
                }
            })
            .collect()
    }

    #[test]
    fn interpolation_and_gaps() {
        let s = stream(100.0, 0.0, 1.0, 0.0);
        let p = sample_at(&s, 0.105, 0.02).unwrap();
        assert!((p.translation.vector.x - 0.0525).abs() < 1e-9);
        assert!(sample_at(&s, -0.1, 0.02).is_none());
        assert!(sample_at(&s, 0.105, 0.005).is_none(), "gap of 10 ms over a 5 ms limit");
    }

    #[test]
    fn hold_off_spaces_the_pairs() {
        let h = stream(60.0, 0.0, 4.0, 0.0);
        let m = stream(240.0, 0.0, 4.0, 0.0);
        // 0.5 m/s: 8.3 mm a headset sample, so a 5 mm hold-off keeps them all, 20 mm every third.
        assert_eq!(pair_streams(&h, &m, 0.0, 0.005, 0.02).len(), h.len());
        let sparse = pair_streams(&h, &m, 0.0, 0.02, 0.02);
        assert!((sparse.len() as f64 - h.len() as f64 / 3.0).abs() < 2.0, "{}", sparse.len());
    }

    #[test]
    fn a_40_ms_offset_is_found() {
        let h = stream(60.0, 0.0, 8.0, 0.0);
        let m = stream(240.0, -1.0, 9.0, 0.040);
        let c = estimate_clock_offset(&h, &m, 0.0, 0.2).unwrap();
        assert!((c.offset_s - 0.040).abs() < 0.002, "{c:?}");
        assert!(c.correlation > 0.99);
        // A clock with another epoch (mocap started its clock 1000 s earlier).
        let m = stream(240.0, -1.0, 9.0, 1000.040);
        let prior = median_time_difference(&h, &m).unwrap();
        let c = estimate_clock_offset(&h, &m, prior, 2.0).unwrap();
        assert!((c.offset_s - 1000.040).abs() < 0.002, "{c:?}");
    }
}

/// A clock offset found again against known transforms ([`realign_clock`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Realigned {
    /// Mocap time − headset time, seconds.
    pub offset_s: f64,
    /// Its standard error, seconds: how well the motion of the reports fixed it.
    pub se_s: f64,
}

/// The clock offset (mocap time − headset time) that best fits known transforms, for a
/// registration carried into a trial whose clocks were mapped afresh: the transforms hold, the
/// few milliseconds between the two mappings do not. Each report's error against the
/// registration, `eᵢ(δ) = [t; ½ m·φ]` of `T̂⁻¹·P_r(tᵢ + δ)·T_ro·P_h(tᵢ)⁻¹` (translation, and the
/// rotation vector at a half-metre reach), is least-squared over `δ` within `around ± span` by
/// Gauss–Newton from `around`, each `eᵢ` linear in `δ` with the slope `Jᵢ = ∂eᵢ/∂δ` of the
/// motion (central differences over ±20 ms: over less, the mocap's own noise between two
/// samples looks like motion):
///
/// `δ ← δ − Σ Jᵢ·eᵢ / Σ|Jᵢ|²`, and its standard error `σ_δ = √(Σ (Jᵢ·eᵢ)²) / Σ|Jᵢ|²`
///
/// (the sandwich form, from the reports' own residuals: it takes no noise model, and the
/// translation's and rotation's noise differ). A head that hardly moves fixes the offset
/// poorly, and says so. `None` when no report pairs.
///
/// ```
/// use holospray_calibration::pairing::{Stamped, realign_clock};
/// use holospray_calibration::se3::Pose;
/// use nalgebra::{Translation3, UnitQuaternion, Vector3};
/// let head = |t: f64| {
///     Pose::from_parts(
///         Translation3::new(0.3 * (1.3 * t).sin(), 1.6, 0.2 * (0.7 * t).cos()),
///         UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.5 * (1.7 * t).sin()),
///     )
/// };
/// // The mocap's clock 12 ms ahead: its sample at τ is the head at τ − 0.012.
/// let mocap: Vec<Stamped> =
///     (0..600).map(|k| k as f64 / 240.0).map(|t| Stamped { t, pose: head(t - 0.012) }).collect();
/// let headset: Vec<Stamped> =
///     (10..140).map(|k| k as f64 / 60.0).map(|t| Stamped { t, pose: head(t) }).collect();
/// let r = realign_clock(&headset, &mocap, &Pose::identity(), &Pose::identity(), 0.0, 0.05, 0.1)
///     .unwrap();
/// assert!((r.offset_s - 0.012).abs() < 1e-4 && r.se_s < 1e-4);
/// ```
#[must_use]
pub fn realign_clock(
    headset: &[Stamped],
    mocap: &[Stamped],
    t_ho: &Pose,
    t_ro: &Pose,
    around: f64,
    span: f64,
    max_gap: f64,
) -> Option<Realigned> {
    let error = |h: &Stamped, d: f64| {
        sample_at(mocap, h.t + d, max_gap).map(|p_r| {
            let mut e = crate::se3::local(t_ho, &(p_r * *t_ro * h.pose.inverse()));
            e.fixed_rows_mut::<3>(3).scale_mut(0.5);
            e
        })
    };
    // Gauss–Newton from `around`: each report's error is linear in the offset over a few ms,
    // with the slope of the motion over ±20 ms (over less, the interpolated marker moves with
    // the mocap's own noise between two samples, (0.5 mm · √2) / 4 ms ≈ 0.2 m/s at 240 Hz, and
    // the least squares would chase it).
    let h = 0.02;
    let mut offset_s = around;
    let mut se_s = f64::INFINITY;
    for _ in 0..10 {
        let (mut slope, mut pull, mut spread, mut n) = (0.0, 0.0, 0.0, 0usize);
        for r in headset {
            if let (Some(e), Some(lo), Some(hi)) =
                (error(r, offset_s), error(r, offset_s - h), error(r, offset_s + h))
            {
                let j = (hi - lo) / (2.0 * h);
                slope += j.norm_squared();
                pull += j.dot(&e);
                spread += j.dot(&e).powi(2);
                n += 1;
            }
        }
        if n == 0 {
            return None;
        }
        se_s = if slope > 0.0 { spread.sqrt() / slope } else { f64::INFINITY };
        if slope <= 0.0 {
            break;
        }
        let next = (offset_s - pull / slope).clamp(around - span, around + span);
        let step = (next - offset_s).abs();
        offset_s = next;
        if step < 1e-5 {
            break;
        }
    }
    Some(Realigned { offset_s, se_s })
}

#[cfg(test)]
mod realign_tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    /// The carried registration, `T_ho` and `T_ro`.
    fn frames() -> (Pose, Pose) {
        let t_ho = Pose::from_parts(
            Translation3::new(0.3, 0.0, -0.2),
            UnitQuaternion::from_euler_angles(0.0, 0.6, 0.0),
        );
        let t_ro = Pose::from_parts(
            Translation3::new(0.0, -0.05, 0.08),
            UnitQuaternion::from_euler_angles(0.1, 0.0, 0.0),
        );
        (t_ho, t_ro)
    }

    #[test]
    fn a_carried_registration_finds_the_clocks_again() {
        let (t_ho, t_ro) = frames();
        let head = |t: f64| {
            Pose::from_parts(
                Translation3::new(0.5 + 0.3 * (1.1 * t).sin(), 1.6, 0.8 + 0.2 * (0.9 * t).sin()),
                UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.6 * (1.5 * t).sin())
                    * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.3 * (2.1 * t).sin()),
            )
        };
        // The mocap's clock 7.3 ms ahead of the headset's: its sample at mocap time τ is the
        // head at headset time τ − 0.0073.
        let offset = 0.0073;
        let mocap: Vec<Stamped> = (0..480)
            .map(|k| {
                let t = k as f64 / 240.0;
                Stamped { t, pose: head(t - offset) * t_ro.inverse() }
            })
            .collect();
        let headset: Vec<Stamped> = (6..100)
            .map(|k| {
                let t = k as f64 / 60.0;
                Stamped { t, pose: t_ho.inverse() * head(t) }
            })
            .collect();
        let found = realign_clock(&headset, &mocap, &t_ho, &t_ro, 0.0, 0.05, 0.1).unwrap();
        assert!((found.offset_s - offset).abs() < 2e-4, "{found:?}");
        // Nothing to pair: no answer.
        assert_eq!(realign_clock(&[], &mocap, &t_ho, &t_ro, 0.0, 0.05, 0.1), None);
    }

    /// With the noise of the lab's streams (mocap 0.5 mm / 1 mrad at 240 Hz, headset 2 mm /
    /// 3 mrad at 60 Hz), a second of walking with the head turning fixes the offset and says
    /// so; a head standing still, or barely swaying, does not, and says that (its offset is
    /// then wherever the noise put the minimum, tens of milliseconds off).
    #[test]
    fn the_offset_s_standard_error_says_whether_the_motion_fixed_it() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut g = move || -> f64 { StandardNormal.sample(&mut rng) };
        let (t_ho, t_ro) = frames();
        let offset = 0.0073;
        for (sway_m, turn_rad, fixed) in [(0.0, 0.0, false), (0.05, 0.05, false), (0.3, 0.6, true)]
        {
            let head = |t: f64| {
                Pose::from_parts(
                    Translation3::new(0.5 + sway_m * (1.1 * t).sin(), 1.6, 0.8 + sway_m * t),
                    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), turn_rad * (1.5 * t).sin())
                        * UnitQuaternion::from_axis_angle(
                            &Vector3::x_axis(),
                            0.5 * turn_rad * (2.1 * t).sin(),
                        ),
                )
            };
            let mut noisy = |p: Pose, sigma_t: f64, sigma_r: f64| {
                Pose::from_parts(
                    Translation3::from(
                        p.translation.vector + Vector3::new(g(), g(), g()) * sigma_t,
                    ),
                    UnitQuaternion::from_scaled_axis(Vector3::new(g(), g(), g()) * sigma_r)
                        * p.rotation,
                )
            };
            let mocap: Vec<Stamped> = (0..480)
                .map(|k| k as f64 / 240.0)
                .map(|t| Stamped { t, pose: noisy(head(t - offset) * t_ro.inverse(), 5e-4, 1e-3) })
                .collect();
            let headset: Vec<Stamped> = (6..66)
                .map(|k| k as f64 / 60.0)
                .map(|t| Stamped { t, pose: noisy(t_ho.inverse() * head(t), 2e-3, 3e-3) })
                .collect();
            let r = realign_clock(&headset, &mocap, &t_ho, &t_ro, 0.0, 0.05, 0.1).unwrap();
            let error = (r.offset_s - offset).abs();
            if fixed {
                assert!(r.se_s < 1e-3 && error < 3.0 * r.se_s, "{sway_m} m, {turn_rad} rad: {r:?}");
            } else {
                assert!(r.se_s > 1e-3, "{sway_m} m, {turn_rad} rad: {r:?}");
            }
        }
    }
}
