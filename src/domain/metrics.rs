//! Trial metrics (seed §V-B, DESIGN §4 "Trials and metrics").
//!
//! - score `S = Σ r / N_target` (see [`super::reward`]);
//! - MSE per texel in the bounding box of the target patch: the atlas-space box around the
//!   pattern's target texels, surface texels only, `mean(((d − t)/T)²)` with `t = T` on target
//!   texels and 0 elsewhere;
//! - time from 10 % to 90 %, on one of three bases ([`TimeBasis`]): of the final score, of
//!   the maximum score, of the final coverage;
//! - coverage: the fraction of target texels within ±50 % of the target dose.

use super::atlas::Atlas;
use super::reward::{is_covered, reward, squared_error, task_score};
use serde::Serialize;

/// Inclusive atlas-space box `[x0, y0, x1, y1]`.
pub type Bbox = [u32; 4];

/// The box around the target texels that lie on the surface.
pub fn target_bbox(atlas: &Atlas, is_target: &[bool]) -> Option<Bbox> {
    let mut b: Option<Bbox> = None;
    for (t, _) in atlas.texels.iter().zip(is_target).filter(|(_, target)| **target) {
        b = Some(match b {
            None => [t.ix, t.iy, t.ix, t.iy],
            Some([x0, y0, x1, y1]) => [x0.min(t.ix), y0.min(t.iy), x1.max(t.ix), y1.max(t.iy)],
        });
    }
    b
}

/// Whether atlas cell `(x, y)` lies in `bbox`.
#[inline]
pub fn in_bbox(bbox: &Bbox, x: u32, y: u32) -> bool {
    x >= bbox[0] && x <= bbox[2] && y >= bbox[1] && y <= bbox[3]
}

/// The dose-map metrics at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DoseSummary {
    pub score: f64,
    pub reward_sum: f64,
    pub n_target: usize,
    pub mse_bbox: f64,
    pub n_bbox: usize,
    pub coverage: f64,
}

/// Computes every dose-map metric from scratch. `is_target[k]` and `doses[k]` belong to
/// `atlas.texels[k]`.
pub fn summarise(
    atlas: &Atlas,
    is_target: &[bool],
    doses: &[f32],
    t_dose: f32,
    bbox: Option<Bbox>,
) -> DoseSummary {
    let (mut reward_sum, mut n_target, mut covered) = (0.0f64, 0usize, 0usize);
    let (mut se_sum, mut n_bbox) = (0.0f64, 0usize);
    for ((t, &target), &d) in atlas.texels.iter().zip(is_target).zip(doses) {
        reward_sum += reward(d, target, t_dose) as f64;
        n_target += target as usize;
        covered += is_covered(d, target, t_dose) as usize;
        if bbox.is_some_and(|b| in_bbox(&b, t.ix, t.iy)) {
            se_sum += squared_error(d, target, t_dose) as f64;
            n_bbox += 1;
        }
    }
    DoseSummary {
        score: task_score(reward_sum, n_target),
        reward_sum,
        n_target,
        mse_bbox: if n_bbox == 0 { 0.0 } else { se_sum / n_bbox as f64 },
        n_bbox,
        coverage: if n_target == 0 { 0.0 } else { covered as f64 / n_target as f64 },
    }
}

/// What the 10 % and 90 % of a trial's 10→90 % time are fractions of. The seed's text (§V-C)
/// says the final coverage, its fig. 6 caption the maximum score; holospray also keeps the final
/// score, on which a trial that ends below zero has no time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TimeBasis {
    FinalScore,
    MaxScore,
    FinalCoverage,
}

impl TimeBasis {
    /// The three, in the order the tables show them.
    pub const ALL: [TimeBasis; 3] =
        [TimeBasis::FinalScore, TimeBasis::MaxScore, TimeBasis::FinalCoverage];

    /// Its name on the command line (`--time-basis`).
    #[must_use]
    pub const fn name(self) -> &'static str {
        match self {
            TimeBasis::FinalScore => "final-score",
            TimeBasis::MaxScore => "max-score",
            TimeBasis::FinalCoverage => "final-coverage",
        }
    }

    /// What it measures, in words (for captions).
    #[must_use]
    pub const fn describe(self) -> &'static str {
        match self {
            TimeBasis::FinalScore => "10 % to 90 % of the final score",
            TimeBasis::MaxScore => "10 % to 90 % of the maximum score",
            TimeBasis::FinalCoverage => "10 % to 90 % of the final coverage",
        }
    }

    /// The basis named `name`.
    pub fn parse(name: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|b| b.name() == name).ok_or_else(|| {
            format!(
                "no time basis `{name}`: use final-score, max-score or final-coverage (the \
                 seed's text)"
            )
        })
    }

    /// The 10→90 % time of a trial on this basis, from its `(t, score, coverage)` samples in
    /// time order.
    #[must_use]
    pub fn time(self, series: &[(f64, f64, f64)]) -> Option<f64> {
        let score: Vec<(f64, f64)> = series.iter().map(|&(t, s, _)| (t, s)).collect();
        match self {
            TimeBasis::FinalScore => time_10_90(&score),
            TimeBasis::MaxScore => {
                let max = score.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
                time_10_90_of(&score, max)
            }
            TimeBasis::FinalCoverage => {
                let cov: Vec<(f64, f64)> = series.iter().map(|&(t, _, c)| (t, c)).collect();
                time_10_90(&cov)
            }
        }
    }
}

/// Time from the first moment the score reaches 10 % of its final value to the first moment it
/// reaches 90 % of it, crossings interpolated linearly between samples. `series` is
/// `(time, score)` in time order; the final score is its last value. `None` when the final score
/// is not positive (there is no progress to time).
///
/// ```
/// use holospray::domain::metrics::time_10_90;
/// // 10 % of 1.0 is crossed at 0.5 s, 90 % at 2.8 s.
/// let t = time_10_90(&[(0.0, 0.0), (1.0, 0.2), (2.0, 0.5), (3.0, 1.0)]).unwrap();
/// assert!((t - 2.3).abs() < 1e-12);
/// ```
#[must_use]
pub fn time_10_90(series: &[(f64, f64)]) -> Option<f64> {
    time_10_90_of(series, series.last()?.1)
}

/// Time from the first moment `series` reaches 10 % of `reference` to the first moment it
/// reaches 90 % of it, crossings interpolated linearly between samples; `None` when `reference`
/// is not positive or a level is never reached.
#[must_use]
pub fn time_10_90_of(series: &[(f64, f64)], reference: f64) -> Option<f64> {
    let last = reference;
    if series.is_empty() || last.is_nan() || last <= 0.0 {
        return None;
    }
    let crossing = |level: f64| -> Option<f64> {
        let (t0, s0) = series[0];
        if s0 >= level {
            return Some(t0);
        }
        series.windows(2).find_map(|w| {
            let ((ta, sa), (tb, sb)) = (w[0], w[1]);
            (sa < level && sb >= level).then(|| ta + (tb - ta) * (level - sa) / (sb - sa))
        })
    };
    Some(crossing(0.9 * last)? - crossing(0.1 * last)?)
}

/// One point of the score-over-time series: the trial's scored time, score, coverage and MSE in
/// the target's box after a step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ScoreSample {
    pub t: f64,
    pub score: f64,
    pub coverage: f64,
    pub mse_bbox: f64,
}

/// A trial's score series, one [`ScoreSample`] a step, kept in what its readers need rather than
/// whole, so that a trial's memory grows with its progress and its samples a second, not with
/// its steps:
///
/// - [`sampled`](Self::sampled): every `every`-th step's sample (steps `every − 1`,
///   `2·every − 1`, …: the series metrics.json writes, 10 a second of scored time);
/// - [`for_times`](Self::for_times): what the 10 → 90 % times need, exactly: the first sample,
///   every sample that is a strict new maximum of the score or of the coverage together with the
///   sample before it, and the last sample. The first sample to reach a level `L` that the first
///   sample does not is a strict new maximum (every sample before it is below `L`), and
///   [`time_10_90_of`] interpolates between it and the sample before it; the final value, the
///   maximum and every earlier window are kept or below `L`. So [`TimeBasis::time`] of this
///   list equals, bit for bit, its value on the whole series;
/// - [`last`](Self::last): the newest sample.
///
/// ```
/// use holospray::domain::metrics::{ScoreSample, ScoreSeries, TimeBasis};
/// let mut s = ScoreSeries::new(2);
/// let mut whole = Vec::new();
/// for (k, score) in [0.0, 0.3, 0.2, 0.2, 0.6, 0.5, 0.9, 0.4].into_iter().enumerate() {
///     let p = ScoreSample { t: k as f64, score, coverage: score / 2.0, mse_bbox: 0.0 };
///     s.push(p);
///     whole.push((p.t, p.score, p.coverage));
/// }
/// assert_eq!(s.sampled().iter().map(|p| p.t).collect::<Vec<_>>(), [1.0, 3.0, 5.0, 7.0]);
/// let kept: Vec<_> = s.for_times().map(|p| (p.t, p.score, p.coverage)).collect();
/// assert_eq!(kept.len(), 7); // sample 2 (0.2, after 0.3) is neither a maximum nor before one
/// for basis in TimeBasis::ALL {
///     assert_eq!(basis.time(&kept), basis.time(&whole));
/// }
/// assert_eq!(s.last().unwrap().score, 0.4);
/// ```
#[derive(Debug, Clone)]
pub struct ScoreSeries {
    every: usize,
    steps: u64,
    sampled: Vec<ScoreSample>,
    records: Vec<ScoreSample>,
    last: Option<ScoreSample>,
    /// Whether `last` is the newest entry of `records`.
    last_kept: bool,
    max_score: f64,
    max_coverage: f64,
}

impl Default for ScoreSeries {
    fn default() -> Self {
        Self::new(1)
    }
}

impl ScoreSeries {
    /// An empty series that keeps every `every`-th step's sample in [`sampled`](Self::sampled)
    /// (at least every one).
    #[must_use]
    pub fn new(every: usize) -> Self {
        Self {
            every: every.max(1),
            steps: 0,
            sampled: Vec::new(),
            records: Vec::new(),
            last: None,
            last_kept: false,
            max_score: f64::NEG_INFINITY,
            max_coverage: f64::NEG_INFINITY,
        }
    }

    /// Steps a kept sample for a series of `per_second` samples a second at `timestep_hz`:
    /// `round(timestep_hz / per_second)`, at least 1.
    #[must_use]
    pub fn every_for(timestep_hz: f64, per_second: f64) -> usize {
        (timestep_hz / per_second).round().max(1.0) as usize
    }

    /// Appends one step's sample.
    pub fn push(&mut self, p: ScoreSample) {
        self.steps += 1;
        if self.steps.is_multiple_of(self.every as u64) {
            self.sampled.push(p);
        }
        // The first sample, and each strict new maximum with the sample before it.
        if self.records.is_empty() || p.score > self.max_score || p.coverage > self.max_coverage {
            if let (false, Some(before)) = (self.last_kept, self.last) {
                self.records.push(before);
            }
            self.records.push(p);
            self.last_kept = true;
        } else {
            self.last_kept = false;
        }
        self.max_score = self.max_score.max(p.score);
        self.max_coverage = self.max_coverage.max(p.coverage);
        self.last = Some(p);
    }

    /// The newest sample.
    #[must_use]
    pub fn last(&self) -> Option<&ScoreSample> {
        self.last.as_ref()
    }

    /// Every `every`-th step's sample, in time order.
    #[must_use]
    pub fn sampled(&self) -> &[ScoreSample] {
        &self.sampled
    }

    /// The samples the 10 → 90 % times need, in time order (see the type's docs).
    pub fn for_times(&self) -> impl Iterator<Item = &ScoreSample> {
        let tail = (!self.last_kept).then_some(self.last.as_ref()).flatten();
        self.records.iter().chain(tail)
    }

    /// Steps pushed.
    #[must_use]
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Samples held, in all.
    #[must_use]
    pub fn held(&self) -> usize {
        self.sampled.len() + self.records.len() + self.last.is_some() as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::atlas::build_atlas;
    use crate::domain::mesh::SurfaceMesh;

    #[test]
    fn time_10_90_hand_computed() {
        // 10 % of 1.0 is crossed at 0.5 s (0 → 0.2 over 0–1 s), 90 % at 2.8 s (0.5 → 1.0 over
        // 2–3 s).
        let s = [(0.0, 0.0), (1.0, 0.2), (2.0, 0.5), (3.0, 1.0)];
        assert!((time_10_90(&s).unwrap() - 2.3).abs() < 1e-12);
        // A dip after reaching 90 % does not move the first crossing; the final value sets the
        // levels: final 0.5 → 0.05 at 0.25 s, 0.45 at 1.0 + 0.25/0.3 s.
        let s = [(0.0, 0.0), (1.0, 0.2), (2.0, 0.5), (3.0, 0.5)];
        assert!((time_10_90(&s).unwrap() - (1.0 + 0.25 / 0.3 - 0.25)).abs() < 1e-12);
        assert_eq!(time_10_90(&[(0.0, 0.0), (1.0, -0.1)]), None);
        assert_eq!(time_10_90(&[]), None);
    }

    #[test]
    fn the_three_time_bases_hand_computed() {
        // Score rises to 1.0 at 2 s and falls to 0.5 by 3 s; coverage rises to 0.8 at 3 s.
        let s = [(0.0, 0.0, 0.0), (1.0, 0.5, 0.2), (2.0, 1.0, 0.4), (3.0, 0.5, 0.8)];
        // Final score 0.5: 0.05 at 0.1 s, 0.45 at 0.9 s.
        let fs = TimeBasis::FinalScore.time(&s).unwrap();
        assert!((fs - 0.8).abs() < 1e-12, "{fs}");
        // Max score 1.0: 0.1 at 0.2 s, 0.9 at 1.8 s.
        let ms = TimeBasis::MaxScore.time(&s).unwrap();
        assert!((ms - 1.6).abs() < 1e-12, "{ms}");
        // Final coverage 0.8: 0.08 at 0.4 s, 0.72 at 2.8 s.
        let fc = TimeBasis::FinalCoverage.time(&s).unwrap();
        assert!((fc - 2.4).abs() < 1e-12, "{fc}");
        // A trial that ends below zero has a time on its maximum, none on its final score.
        let neg = [(0.0, 0.0, 0.0), (1.0, 0.4, 0.5), (2.0, -0.2, 0.5)];
        assert_eq!(TimeBasis::FinalScore.time(&neg), None);
        assert!(TimeBasis::MaxScore.time(&neg).is_some());
        assert_eq!(TimeBasis::parse("max-score"), Ok(TimeBasis::MaxScore));
        assert!(TimeBasis::parse("coverage").unwrap_err().contains("final-coverage"));
    }

    #[test]
    fn the_kept_series_gives_the_whole_series_times_bit_for_bit() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(25);
        let mut kept_fewer = 0;
        for case in 0..2000 {
            let n = rng.random_range(1..400);
            // Quantised walks (ties with the 10 % and 90 % levels, plateaus, dips) and smooth
            // ones; some that fall below zero.
            let q = [0.0, 0.05, 0.1][case % 3];
            let (mut score, mut coverage) = (0.0f64, 0.0f64);
            let mut series = ScoreSeries::new(rng.random_range(1..20));
            let mut whole = Vec::new();
            for k in 0..n {
                score += rng.random_range(-0.04..0.06);
                coverage = (coverage + rng.random_range(-0.02..0.04)).clamp(0.0, 1.0);
                let quant = |v: f64| if q > 0.0 { (v / q).round() * q } else { v };
                let p = ScoreSample {
                    t: k as f64 / 120.0,
                    score: quant(score),
                    coverage: quant(coverage),
                    mse_bbox: 0.0,
                };
                series.push(p);
                whole.push((p.t, p.score, p.coverage));
            }
            let kept: Vec<_> = series.for_times().map(|p| (p.t, p.score, p.coverage)).collect();
            assert!(kept.len() <= whole.len());
            kept_fewer += (kept.len() < whole.len()) as usize;
            assert!(kept.windows(2).all(|w| w[0].0 < w[1].0), "case {case}: out of order");
            assert_eq!(kept.last(), whole.last());
            for basis in TimeBasis::ALL {
                let (a, b) = (basis.time(&kept), basis.time(&whole));
                assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits), "case {case}, {basis:?}");
            }
            assert_eq!(series.steps(), n as u64);
        }
        assert!(kept_fewer > 1000, "{kept_fewer} of 2000 kept fewer samples");
    }

    #[test]
    fn the_kept_series_samples_as_metrics_json_did() {
        // metrics.json's series: steps every − 1, 2·every − 1, … of the whole.
        let mut s = ScoreSeries::new(ScoreSeries::every_for(120.0, 10.0));
        let whole: Vec<ScoreSample> = (0..1000)
            .map(|k| ScoreSample { t: k as f64, score: 0.0, coverage: 0.0, mse_bbox: k as f64 })
            .collect();
        for &p in &whole {
            s.push(p);
        }
        let old: Vec<_> = whole.iter().skip(11).step_by(12).copied().collect();
        assert_eq!(s.sampled(), &old[..]);
        // A flat series keeps its first sample and its last for the times.
        assert_eq!(s.for_times().count(), 2);
        assert_eq!(s.held(), 83 + 1 + 1);
    }

    #[test]
    fn mse_in_bbox_hand_computed() {
        // A 4×4 atlas over a unit square; targets at (1,1) and (2,1): bbox x 1..=2, y 1..=1.
        let mesh = SurfaceMesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
            uvs: vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]],
            normals: None,
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        let atlas = build_atlas(&mesh, 4, 4).unwrap();
        let t = 20.0;
        let is_target: Vec<bool> =
            atlas.texels.iter().map(|x| x.iy == 1 && (x.ix == 1 || x.ix == 2)).collect();
        let bbox = target_bbox(&atlas, &is_target).unwrap();
        assert_eq!(bbox, [1, 1, 2, 1]);
        // Doses: the targets hold T and T/2; a non-target outside the box holds 3T (it counts in
        // the score, not in the MSE).
        let doses: Vec<f32> = atlas
            .texels
            .iter()
            .map(|x| match (x.ix, x.iy) {
                (1, 1) => t,
                (2, 1) => 0.5 * t,
                (3, 3) => 3.0 * t,
                _ => 0.0,
            })
            .collect();
        let s = summarise(&atlas, &is_target, &doses, t, Some(bbox));
        // MSE = (0² + 0.5²) / 2
        assert!((s.mse_bbox - 0.125).abs() < 1e-12);
        assert_eq!(s.n_bbox, 2);
        // Score = (1 + 0.75 − 9) / 2
        assert!((s.score - (1.0 + 0.75 - 9.0) / 2.0).abs() < 1e-9);
        assert_eq!(s.coverage, 1.0);
    }
}
