//! Predicting what spraying would do to the score (plain Rust): the gain of a predicted deposit,
//! on top of the doses there are and of what a plan has already sprayed.

use holospray::domain::reward::reward;

/// Per-texel additions on top of the doses, dense over the atlas with the list of texels
/// touched (so clearing costs what was touched, and sums come out in a fixed order).
#[derive(Debug, Clone, Default)]
pub struct Overlay {
    delta: Vec<f32>,
    touched: Vec<u32>,
}

impl Overlay {
    /// An empty overlay over `n` texels.
    pub fn new(n: usize) -> Self {
        Self { delta: vec![0.0; n], touched: Vec::new() }
    }

    /// Makes it cover `n` texels and empties it.
    pub fn reset(&mut self, n: usize) {
        if self.delta.len() != n {
            self.delta = vec![0.0; n];
            self.touched.clear();
        } else {
            self.clear();
        }
    }

    pub fn clear(&mut self) {
        for &k in &self.touched {
            self.delta[k as usize] = 0.0;
        }
        self.touched.clear();
    }

    #[inline]
    pub fn get(&self, k: u32) -> f32 {
        self.delta[k as usize]
    }

    #[inline]
    pub fn add(&mut self, k: u32, d: f32) {
        let slot = &mut self.delta[k as usize];
        if *slot == 0.0 {
            self.touched.push(k);
        }
        *slot += d;
    }

    /// Adds everything of `other` into this one.
    pub fn merge(&mut self, other: &Overlay) {
        for &k in &other.touched {
            self.add(k, other.delta[k as usize]);
        }
    }
}

/// What a predicted deposit would do: the net change of the summed reward, and the sum of the
/// absolute changes (how much it touches at all).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Gain {
    pub net: f64,
    pub total: f64,
}

impl Gain {
    /// `net / total` in [−1, 1]: +1 all good, −1 all harm, 0 nothing or as much of each.
    pub fn quality(&self) -> f64 {
        if self.total > 0.0 { self.net / self.total } else { 0.0 }
    }
}

/// The gain of `deposit` (`(texel, dose increase)` entries, as the spray model gives them) on
/// top of `doses` plus `base`; the deposit is left in `scratch` (cleared first) so the caller can
/// keep it. Entries on the same texel compound in order.
///
/// Each entry changes its texel's reward by `Δr = r(d + Δd) − r(d)`; a target texel's loss
/// (`Δr < 0`: dose past the target) counts `overdose_weight` times, `w·Δr` (1: the plain sum of
/// the reward's changes). `net` sums the weighted changes, `total` their sizes.
pub fn gain_of(
    deposit: &[(u32, f32)],
    doses: &[f32],
    base: Option<&Overlay>,
    is_target: &[bool],
    t_dose: f32,
    overdose_weight: f64,
    scratch: &mut Overlay,
) -> Gain {
    scratch.clear();
    let mut g = Gain::default();
    for &(k, dd) in deposit {
        let d = doses[k as usize] + base.map_or(0.0, |b| b.get(k)) + scratch.get(k);
        let target = is_target[k as usize];
        let dr = (reward(d + dd, target, t_dose) - reward(d, target, t_dose)) as f64;
        let dr = if target && dr < 0.0 { overdose_weight * dr } else { dr };
        g.net += dr;
        g.total += dr.abs();
        scratch.add(k, dd);
    }
    g
}

/// The valve with hysteresis: opens when the quality of the next step's gain is above `h`,
/// closes when it is below `−h`, keeps its state in between.
pub fn valve_with_hysteresis(open: bool, gain: &Gain, h: f64) -> bool {
    let q = gain.quality();
    if gain.total <= 0.0 {
        return false; // nothing would land
    }
    if open { q >= -h } else { q > h }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: f32 = 20.0;

    #[test]
    fn spraying_a_dry_target_gains_a_full_one_loses_skin_loses() {
        let is_target = [true, true, false];
        let mut s = Overlay::new(3);
        let dry = gain_of(&[(0, 5.0)], &[0.0, 20.0, 0.0], None, &is_target, T, 1.0, &mut s);
        assert!(dry.net > 0.0 && dry.quality() == 1.0);
        let full = gain_of(&[(1, 5.0)], &[0.0, 20.0, 0.0], None, &is_target, T, 1.0, &mut s);
        assert!(full.net < 0.0);
        let skin = gain_of(&[(2, 5.0)], &[0.0, 20.0, 0.0], None, &is_target, T, 1.0, &mut s);
        assert!(skin.net < 0.0 && skin.quality() == -1.0);
        // Entries compound: two halves on a dry target are one whole.
        let halves = gain_of(&[(0, 10.0), (0, 10.0)], &[0.0; 3], None, &is_target, T, 1.0, &mut s);
        let whole = gain_of(&[(0, 20.0)], &[0.0; 3], None, &is_target, T, 1.0, &mut s);
        assert!((halves.net - whole.net).abs() < 1e-6);
        // A base overlay counts as dose already there.
        let mut base = Overlay::new(3);
        base.add(0, 20.0);
        let on_base = gain_of(&[(0, 5.0)], &[0.0; 3], Some(&base), &is_target, T, 1.0, &mut s);
        assert!((on_base.net - full.net).abs() < 1e-6);
    }

    #[test]
    fn hysteresis_holds_the_valve_between_the_thresholds() {
        let g = |q: f64| Gain { net: q, total: 1.0 };
        assert!(!valve_with_hysteresis(false, &g(0.05), 0.1));
        assert!(valve_with_hysteresis(false, &g(0.2), 0.1));
        assert!(valve_with_hysteresis(true, &g(-0.05), 0.1));
        assert!(!valve_with_hysteresis(true, &g(-0.2), 0.1));
        assert!(!valve_with_hysteresis(true, &Gain::default(), 0.1), "nothing lands: shut");
    }
}
