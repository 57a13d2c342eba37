//! The tests of a within-participant comparison of conditions, computed as SciPy computes them
//! (`scipy.stats.friedmanchisquare`, `scipy.stats.wilcoxon` with its defaults), so a study's
//! statistics can be checked against SciPy on the same numbers: the Friedman test over
//! participants with Kendall's W, pairwise Wilcoxon signed-rank tests with the effect size `r`,
//! and Holm's correction of a family of p-values.
//!
//! The distributions (χ², normal) are `statrs`'s; the exact null distribution of the
//! signed-rank statistic and the sign-flip enumeration SciPy uses for a small sample with ties
//! or zeros are written here, as SciPy writes them (a recursion over the ranks; all `2ⁿ`
//! flips), since no maintained crate offers them.

use statrs::distribution::{ChiSquared, ContinuousCDF, Normal, StudentsT};

/// Why a test cannot be computed on the numbers given.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StatsError {
    /// Fewer conditions than the test needs.
    TooFewConditions { needed: usize, got: usize },
    /// No block (participant) with a value for every condition, or no pair.
    NoData,
    /// Blocks of different lengths, or two samples of different lengths.
    Ragged,
    /// A value that is not a finite number.
    NotFinite,
}

impl std::fmt::Display for StatsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TooFewConditions { needed, got } => {
                write!(f, "the test needs at least {needed} conditions, got {got}")
            }
            Self::NoData => write!(f, "no participant has a value for every condition"),
            Self::Ragged => write!(f, "the samples are not paired (different lengths)"),
            Self::NotFinite => write!(f, "a value is not a finite number"),
        }
    }
}

impl std::error::Error for StatsError {}

/// Average ranks (1-based) of `x`, ties sharing the mean of their ranks, and the sizes of the
/// tie groups (groups of one included), as SciPy's `rankdata(method="average")`.
///
/// ```
/// use holospray::domain::stats::rank_average;
/// let (r, groups) = rank_average(&[3.0, 2.0, 1.0, 2.0]);
/// assert_eq!(r, vec![4.0, 2.5, 1.0, 2.5]);
/// assert_eq!(groups, vec![1, 2, 1]);
/// ```
#[must_use]
pub fn rank_average(x: &[f64]) -> (Vec<f64>, Vec<usize>) {
    let mut order: Vec<usize> = (0..x.len()).collect();
    // Stable, as NumPy's argsort(stable=True); the values are finite here.
    order.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut ranks = vec![0.0; x.len()];
    let mut groups = Vec::new();
    let mut i = 0;
    while i < order.len() {
        let mut j = i + 1;
        while j < order.len() && x[order[j]] == x[order[i]] {
            j += 1;
        }
        let count = j - i;
        // SciPy: the ordinal rank of the first, plus (count − 1) / 2.
        let rank = (i + 1) as f64 + (count as f64 - 1.0) / 2.0;
        for &k in &order[i..j] {
            ranks[k] = rank;
        }
        groups.push(count);
        i = j;
    }
    (ranks, groups)
}

/// The Friedman test of `k ≥ 3` conditions over `n` blocks.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Friedman {
    /// `χ²_F`, tie-corrected.
    pub statistic: f64,
    /// Degrees of freedom, `k − 1`.
    pub df: usize,
    /// P-value: the χ² distribution's survival function at the statistic.
    pub p: f64,
    /// Blocks (participants).
    pub n: usize,
    /// Kendall's coefficient of concordance, `W = χ²_F / (n (k − 1))`, from 0 (no agreement
    /// between the blocks' orders) to 1.
    pub kendall_w: f64,
}

/// The Friedman test over `blocks`, each one block's values for the `k` conditions in the same
/// order:
///
/// `χ²_F = (12 / (n k (k+1)) Σ_j R_j² − 3 n (k+1)) / (1 − Σ (t³ − t) / (n k (k² − 1)))`
///
/// with `R_j` the sum over blocks of condition `j`'s rank within its block and `t` the sizes
/// of the tie groups within blocks; `p = P(χ²_{k−1} ≥ χ²_F)`. As
/// `scipy.stats.friedmanchisquare(*conditions)`. Every block tied throughout gives NaN.
///
/// ```
/// use holospray::domain::stats::friedman;
/// // Three participants who all order the conditions the same way.
/// let f = friedman(&[vec![1.0, 2.0, 3.0], vec![1.5, 2.5, 3.5], vec![0.1, 0.2, 0.3]]).unwrap();
/// assert!((f.statistic - 6.0).abs() < 1e-12);
/// assert!((f.p - (-3.0f64).exp()).abs() < 1e-12);
/// assert!((f.kendall_w - 1.0).abs() < 1e-12);
/// ```
pub fn friedman(blocks: &[Vec<f64>]) -> Result<Friedman, StatsError> {
    let n = blocks.len();
    let Some(k) = blocks.first().map(Vec::len) else { return Err(StatsError::NoData) };
    if k < 3 {
        return Err(StatsError::TooFewConditions { needed: 3, got: k });
    }
    if blocks.iter().any(|b| b.len() != k) {
        return Err(StatsError::Ragged);
    }
    if blocks.iter().flatten().any(|v| !v.is_finite()) {
        return Err(StatsError::NotFinite);
    }
    let mut sums = vec![0.0; k];
    let mut ties = 0.0;
    for b in blocks {
        let (r, groups) = rank_average(b);
        for (s, r) in sums.iter_mut().zip(r) {
            *s += r;
        }
        for t in groups {
            let t = t as f64;
            ties += t * (t * t - 1.0);
        }
    }
    let (nf, kf) = (n as f64, k as f64);
    let c = 1.0 - ties / (kf * (kf * kf - 1.0) * nf);
    let ssbn: f64 = sums.iter().map(|s| s * s).sum();
    let statistic = (12.0 / (kf * nf * (kf + 1.0)) * ssbn - 3.0 * nf * (kf + 1.0)) / c;
    let df = k - 1;
    let p = if statistic.is_finite() {
        ChiSquared::new(df as f64).map_or(f64::NAN, |d| d.sf(statistic))
    } else {
        f64::NAN
    };
    Ok(Friedman { statistic, df, p, n, kendall_w: statistic / (nf * (kf - 1.0)) })
}

/// How a signed-rank p-value was found (SciPy's `method="auto"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WilcoxonMethod {
    /// The exact null distribution of `W⁺` (at most 50 pairs, no ties, no zero difference).
    Exact,
    /// Every one of the `2ⁿ` sign flips (at most 13 pairs, with ties or zeros).
    Permutation,
    /// The normal approximation, tie-corrected, without continuity correction.
    Normal,
}

/// A Wilcoxon signed-rank test of paired samples.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Wilcoxon {
    /// `min(W⁺, W⁻)`, as SciPy reports it for a two-sided test.
    pub statistic: f64,
    /// Two-sided p-value.
    pub p: f64,
    /// `(W⁺ − μ) / σ` of the normal approximation (positive: the first sample tends higher).
    pub z: f64,
    /// Effect size `z / √n`, from −1 to 1 (n the non-zero differences).
    pub r: f64,
    /// Pairs with a non-zero difference (the test's `n`).
    pub n: usize,
    /// Pairs whose difference is zero (dropped, `zero_method="wilcox"`).
    pub zeros: usize,
    pub method: WilcoxonMethod,
}

/// SciPy's threshold of the exact test, pairs (zeros included).
const EXACT_MAX_PAIRS: usize = 50;
/// SciPy enumerates every sign flip while `2ⁿ` is at most its 9 999 resamples.
const PERMUTATION_MAX_PAIRS: usize = 13;

/// The two-sided Wilcoxon signed-rank test of `x` against `y` (paired), as
/// `scipy.stats.wilcoxon(x, y)` with its defaults (`zero_method="wilcox"`, no continuity
/// correction, `method="auto"`): the differences `d = x − y`, zeros dropped, ranked by `|d|`;
/// `W⁺ = Σ_{d>0} rank`, `W⁻ = Σ_{d<0} rank`; with `n` non-zero differences,
/// `μ = n (n+1) / 4` and `σ² = n (n+1) (2n+1) / 24 − Σ (t³ − t) / 48`.
///
/// ```
/// use holospray::domain::stats::{wilcoxon, WilcoxonMethod};
/// // Six pairs, the first sample higher in all: the exact p is 2 / 2⁶.
/// let w = wilcoxon(&[2.0, 3.0, 5.0, 8.0, 9.0, 12.0], &[1.0; 6]).unwrap();
/// assert_eq!((w.statistic, w.method), (0.0, WilcoxonMethod::Exact));
/// assert!(w.statistic.is_sign_positive(), "0, not −0 (as JSON writes it)");
/// assert!((w.p - 2.0 / 64.0).abs() < 1e-15);
/// ```
pub fn wilcoxon(x: &[f64], y: &[f64]) -> Result<Wilcoxon, StatsError> {
    if x.len() != y.len() {
        return Err(StatsError::Ragged);
    }
    if x.is_empty() {
        return Err(StatsError::NoData);
    }
    if x.iter().chain(y).any(|v| !v.is_finite()) {
        return Err(StatsError::NotFinite);
    }
    let all: Vec<f64> = x.iter().zip(y).map(|(a, b)| a - b).collect();
    let d: Vec<f64> = all.iter().copied().filter(|&v| v != 0.0).collect();
    let zeros = all.len() - d.len();
    let n = d.len();
    let abs: Vec<f64> = d.iter().map(|v| v.abs()).collect();
    let (ranks, groups) = rank_average(&abs);
    // `+ 0.0`: the empty sum of f64 is −0.0, which stats.json would write as `-0.0`.
    let w_plus = d.iter().zip(&ranks).filter(|(v, _)| **v > 0.0).map(|(_, r)| r).sum::<f64>() + 0.0;
    let w_minus =
        d.iter().zip(&ranks).filter(|(v, _)| **v < 0.0).map(|(_, r)| r).sum::<f64>() + 0.0;
    let has_ties = groups.iter().any(|&t| t > 1);
    let nf = n as f64;
    let mean = nf * (nf + 1.0) * 0.25;
    let tie_correct: f64 = groups
        .iter()
        .map(|&t| {
            let t = t as f64;
            t * t * t - t
        })
        .sum();
    let se = ((nf * (nf + 1.0) * (2.0 * nf + 1.0) - tie_correct / 2.0) / 24.0).sqrt();
    let z = (w_plus - mean) / se;
    let method = if all.len() > EXACT_MAX_PAIRS {
        WilcoxonMethod::Normal
    } else if !(has_ties || zeros > 0) {
        WilcoxonMethod::Exact
    } else if all.len() <= PERMUTATION_MAX_PAIRS {
        WilcoxonMethod::Permutation
    } else {
        WilcoxonMethod::Normal
    };
    let p = match method {
        WilcoxonMethod::Exact => {
            let dist = SignedRankDistribution::new(n);
            (2.0 * dist.sf(w_plus.floor() as i64).min(dist.cdf(w_plus.ceil() as i64)))
                .clamp(0.0, 1.0)
        }
        WilcoxonMethod::Permutation => sign_flip_p(&d, &ranks, w_plus),
        WilcoxonMethod::Normal => {
            // Two-sided: 2 (1 − Φ(|z|)).
            2.0 * Normal::standard().sf(z.abs())
        }
    };
    Ok(Wilcoxon { statistic: w_plus.min(w_minus), p, z, r: z / nf.sqrt(), n, zeros, method })
}

/// The exact null distribution of `W⁺` for `n` untied, non-zero differences: each of the
/// `2ⁿ` sign patterns equally likely.
struct SignedRankDistribution {
    /// `P(W⁺ = w)`, `w = 0 ..= n (n+1) / 2`.
    pmf: Vec<f64>,
    mean: f64,
}

impl SignedRankDistribution {
    /// The recursion of SciPy's `_get_wilcoxon_distr`: adding rank `k` halves every
    /// probability and shifts a copy by `k`, so the floating-point values are SciPy's own.
    fn new(n: usize) -> Self {
        let mut c = vec![1.0];
        for k in 1..=n {
            let m = c.len();
            let mut next = vec![0.0; k * (k + 1) / 2 + 1];
            for (i, v) in c.iter().enumerate() {
                next[i] = v * 0.5;
            }
            let len = next.len();
            for (i, v) in c.iter().enumerate() {
                next[len - m + i] += v * 0.5;
            }
            c = next;
        }
        Self { pmf: c, mean: n as f64 * (n as f64 + 1.0) / 4.0 }
    }

    fn sum(&self, from: i64, to: i64) -> f64 {
        let last = self.pmf.len() as i64 - 1;
        let (from, to) = (from.max(0), to.min(last));
        if from > to {
            return 0.0;
        }
        self.pmf[from as usize..=to as usize].iter().sum()
    }

    /// `P(W⁺ ≤ k)`: below the mean the lower tail summed, above it one minus the upper, as
    /// SciPy's `WilcoxonDistribution.cdf`.
    fn cdf(&self, k: i64) -> f64 {
        if k as f64 <= self.mean { self.sum(0, k) } else { 1.0 - self.sum(k + 1, i64::MAX) }
    }

    /// `P(W⁺ ≥ k)`, as SciPy's `WilcoxonDistribution.sf`.
    fn sf(&self, k: i64) -> f64 {
        if k as f64 <= self.mean { self.sum(k, i64::MAX) } else { 1.0 - self.sum(0, k - 1) }
    }
}

/// The two-sided p-value of `W⁺` over every sign flip of the differences `d` (their ranks
/// fixed), with SciPy's `permutation_test` tolerance of `100 ε |W⁺|` for equal values.
fn sign_flip_p(d: &[f64], ranks: &[f64], w_plus: f64) -> f64 {
    let n = d.len();
    let total = 1u64 << n;
    let gamma = (f64::EPSILON * 100.0 * w_plus).abs();
    let (mut less, mut greater) = (0u64, 0u64);
    for mask in 0..total {
        // Bit i set: difference i positive in this flip. The ranks are the same for every flip.
        let w: f64 = (0..n).filter(|i| mask >> i & 1 == 1).map(|i| ranks[i]).sum();
        if w <= w_plus + gamma {
            less += 1;
        }
        if w >= w_plus - gamma {
            greater += 1;
        }
    }
    let (less, greater) = (less as f64 / total as f64, greater as f64 / total as f64);
    (2.0 * less.min(greater)).clamp(0.0, 1.0)
}

/// Holm's step-down correction of a family of p-values, in their order:
/// `p̃_(i) = max_{j ≤ i} min(1, (m − j + 1) p_(j))` over the p-values sorted ascending.
/// A NaN stays NaN and is not counted in `m`.
///
/// ```
/// use holospray::domain::stats::holm;
/// let p = holm(&[0.01, 0.04, 0.03]);
/// // 3 · 0.01; then max(3 · 0.01, 2 · 0.03) for the second smallest, and the largest after it.
/// assert!((p[0] - 0.03).abs() < 1e-15 && (p[2] - 0.06).abs() < 1e-15);
/// assert_eq!(p[1], p[2]);
/// ```
#[must_use]
pub fn holm(p: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..p.len()).filter(|&i| !p[i].is_nan()).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let m = order.len();
    let mut out = vec![f64::NAN; p.len()];
    let mut running: f64 = 0.0;
    for (j, &i) in order.iter().enumerate() {
        running = running.max(((m - j) as f64 * p[i]).min(1.0));
        out[i] = running;
    }
    out
}

/// The median of `x` (the mean of the middle two for an even count; NaN when empty).
#[must_use]
pub fn median(x: &[f64]) -> f64 {
    let mut v: Vec<f64> = x.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => (v[n / 2 - 1] + v[n / 2]) / 2.0,
    }
}

/// The mean of `x` and the half-width of its 95 % confidence interval, Student's t:
/// `x̄ ± t₀.₉₇₅,ₙ₋₁ · s / √n` with `s` the sample standard deviation (as
/// `scipy.stats.t.interval(0.95, n − 1, loc=x̄, scale=sem)`). The half-width is `None` for fewer
/// than two values; the mean is NaN for none.
///
/// ```
/// use holospray::domain::stats::mean_ci95;
/// let (m, h) = mean_ci95(&[1.0, 2.0, 3.0]);
/// assert_eq!(m, 2.0);
/// // t(0.975, 2) = 4.3027, s = 1, n = 3.
/// assert!((h.unwrap() - 4.302_652_7 / 3f64.sqrt()).abs() < 1e-6);
/// assert_eq!(mean_ci95(&[5.0]), (5.0, None));
/// ```
#[must_use]
pub fn mean_ci95(x: &[f64]) -> (f64, Option<f64>) {
    let n = x.len();
    let mean = if n == 0 { f64::NAN } else { x.iter().sum::<f64>() / n as f64 };
    if n < 2 {
        return (mean, None);
    }
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let t = StudentsT::new(0.0, 1.0, (n - 1) as f64).map(|d| d.inverse_cdf(0.975));
    (mean, t.ok().map(|t| t * (var / n as f64).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * a.abs().max(b.abs()) || (a == b)
    }

    #[test]
    fn the_exact_distribution_counts_the_sign_patterns() {
        // n = 3: sums of subsets of {1, 2, 3}: 0,1,2,3,3,4,5,6.
        let d = SignedRankDistribution::new(3);
        let eighths: Vec<f64> = d.pmf.iter().map(|p| p * 8.0).collect();
        assert_eq!(eighths, vec![1.0, 1.0, 1.0, 2.0, 1.0, 1.0, 1.0]);
        assert!(close(d.cdf(2), 3.0 / 8.0, 1e-15));
        assert!(close(d.sf(5), 2.0 / 8.0, 1e-15));
        // The exact and the enumerated p-values agree where both apply.
        let x = [1.3, -0.4, 2.2, 0.9, -1.7, 3.1, 0.2, 1.1];
        let w = wilcoxon(&x, &[0.0; 8]).unwrap();
        assert_eq!(w.method, WilcoxonMethod::Exact);
        let (ranks, _) = rank_average(&x.map(f64::abs));
        let w_plus: f64 = x.iter().zip(&ranks).filter(|(v, _)| **v > 0.0).map(|(_, r)| r).sum();
        assert!(close(w.p, sign_flip_p(&x, &ranks, w_plus), 1e-12), "{}", w.p);
    }

    #[test]
    fn ties_and_zeros_go_to_the_enumeration_then_to_the_normal_approximation() {
        // A zero difference and a tie: SciPy flips signs (n ≤ 13).
        let x = [1.0, 2.0, 2.0, 4.0, 0.0, 3.0];
        let y = [0.0, 0.0, 0.0, 0.0, 0.0, 5.0];
        let w = wilcoxon(&x, &y).unwrap();
        assert_eq!((w.method, w.n, w.zeros), (WilcoxonMethod::Permutation, 5, 1));
        // |d| = 1, 2, 2, 4, 2 → ranks 1, 3, 3, 5, 3; W⁻ = 3 (the −2), W⁺ = 12.
        assert_eq!(w.statistic, 3.0);
        // Of the 32 flips, W⁺ ≥ 12 in 5 (≤ 3 in 5, by symmetry): p = 2 · 5 / 32.
        assert!(close(w.p, 10.0 / 32.0, 1e-15), "{}", w.p);
        // Fourteen pairs with a tie: the normal approximation.
        let x: Vec<f64> = (1..=14).map(|i| f64::from(i).min(13.0)).collect();
        let w = wilcoxon(&x, &[0.5; 14]).unwrap();
        assert_eq!(w.method, WilcoxonMethod::Normal);
        assert!(w.z > 0.0 && w.p < 0.01, "{w:?}");
    }

    #[test]
    fn friedman_corrects_for_ties_and_refuses_what_it_cannot_test() {
        // Ranks (1, 2.5, 2.5), (1, 2, 3): R = (2, 4.5, 5.5); Σ t(t²−1) = 6.
        let f = friedman(&[vec![1.0, 2.0, 2.0], vec![1.0, 2.0, 3.0]]).unwrap();
        let (n, k) = (2.0, 3.0);
        let ssbn = 2.0f64 * 2.0 + 4.5 * 4.5 + 5.5 * 5.5;
        let want = (12.0 / (k * n * (k + 1.0)) * ssbn - 3.0 * n * (k + 1.0))
            / (1.0 - 6.0 / (k * (k * k - 1.0) * n));
        assert!(close(f.statistic, want, 1e-15), "{}", f.statistic);
        assert!(close(f.p, (-want / 2.0).exp(), 1e-12));
        assert_eq!(f.df, 2);
        assert!(friedman(&[vec![1.0, 1.0, 1.0]]).unwrap().statistic.is_nan());
        assert_eq!(
            friedman(&[vec![1.0, 2.0]]),
            Err(StatsError::TooFewConditions { needed: 3, got: 2 })
        );
        assert_eq!(friedman(&[vec![1.0, 2.0, 3.0], vec![1.0]]), Err(StatsError::Ragged));
        assert_eq!(friedman(&[]), Err(StatsError::NoData));
        assert_eq!(friedman(&[vec![1.0, f64::NAN, 3.0]]), Err(StatsError::NotFinite));
    }

    #[test]
    fn holm_steps_down_and_keeps_its_order() {
        let p = holm(&[0.04, f64::NAN, 0.001, 0.5]);
        assert!(close(p[2], 0.003, 1e-15));
        assert!(close(p[0], 0.08, 1e-15));
        assert!(close(p[3], 0.5, 1e-15));
        assert!(p[1].is_nan());
        assert_eq!(median(&[3.0, 1.0, 2.0, 10.0]), 2.5);
    }
}
