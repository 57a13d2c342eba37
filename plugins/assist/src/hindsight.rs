//! The best a valve schedule could do on a motion known in advance (plain Rust): the ceiling
//! that a causal mode, which sees only the present, is measured against.
//!
//! With the whole trial's nozzle poses known, step `k`'s deposit if the valve is open is a
//! column `a_k` (the spray model's prediction of `Q·dt` from that step's pose), and the final
//! doses are `D = D₀ + Σ_k u_k·a_k` with `u_k ∈ {0, 1}`. The objective is the MSE over the
//! texels counted (the target box's, as the MSE metric counts them):
//!
//! `f(u) = (1/n) Σ_i ((D_i − t_i) / T)²`, `t_i = T` on target texels and 0 elsewhere.
//!
//! That is a least-squares problem in binary unknowns. [`ValveProblem::solve`] relaxes it to
//! `u ∈ [0, 1]` (convex) and solves that by coordinate descent; the relaxed optimum is a
//! *lower bound* of any schedule, certified by the Frank–Wolfe gap
//! `f(u) + Σ_k min_{v∈[0,1]} g_k·(v − u_k)` (`g = ∇f`), which holds at any `u`. The schedule is
//! then the relaxed answer rounded, improved by single flips (each flip that lowers `f`, until
//! none does), and the same from the caller's starting schedule; the better one is kept. The
//! gap between its `f` and the bound says how close to optimal it is.

pub mod gantry;

pub use gantry::{GantryPlan, GantryProblem, SearchEffort};

/// A step's deposit as a sorted sparse column over `n` texels: entries on the same texel added
/// up, zeros and texels outside `0..n` left out.
fn sparse_column(deposit: impl IntoIterator<Item = (u32, f64)>, n: u32) -> Vec<(u32, f64)> {
    let mut col: Vec<(u32, f64)> =
        deposit.into_iter().filter(|&(k, d)| k < n && d != 0.0).collect();
    col.sort_by_key(|e| e.0);
    col.dedup_by(|b, a| {
        if a.0 == b.0 {
            a.1 += b.1;
            true
        } else {
            false
        }
    });
    col
}

/// A valve schedule's problem: the doses there are, the targets, and each step's column.
#[derive(Debug, Clone, PartialEq)]
pub struct ValveProblem {
    start: Vec<f64>,
    target: Vec<f64>,
    t_dose: f64,
    columns: Vec<Vec<(u32, f64)>>,
}

/// A schedule found by [`ValveProblem::solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// Per step: the valve open.
    pub open: Vec<bool>,
    /// `f` of this schedule.
    pub objective: f64,
    /// No schedule's `f` is below this (the relaxation's certified bound).
    pub bound: f64,
}

impl Schedule {
    /// How far above the bound, as a fraction of the objective (0: provably optimal).
    #[must_use]
    pub fn gap(&self) -> f64 {
        if self.objective > 0.0 {
            (self.objective - self.bound).max(0.0) / self.objective
        } else {
            0.0
        }
    }
}

impl ValveProblem {
    /// A problem over the texels counted: their doses now (`start`), whether each is a target,
    /// and the target dose `t_dose`; no steps yet.
    #[must_use]
    pub fn new(start: Vec<f64>, is_target: &[bool], t_dose: f64) -> Self {
        assert_eq!(start.len(), is_target.len(), "a dose and a target flag per texel");
        let target = is_target.iter().map(|&t| if t { t_dose } else { 0.0 }).collect();
        Self { start, target, t_dose, columns: Vec::new() }
    }

    /// Adds a step whose open valve would deposit `deposit` (`(texel, dose)`, texels of the
    /// counted set; entries on the same texel add up, entries outside it are left out).
    /// Returns its index.
    pub fn push_step(&mut self, deposit: impl IntoIterator<Item = (u32, f64)>) -> usize {
        let col = sparse_column(deposit, self.start.len() as u32);
        self.columns.push(col);
        self.columns.len() - 1
    }

    /// Steps added.
    #[must_use]
    pub fn steps(&self) -> usize {
        self.columns.len()
    }

    /// Step `k`'s column (`(texel, dose)`, sorted by texel).
    #[must_use]
    pub fn column(&self, k: usize) -> &[(u32, f64)] {
        &self.columns[k]
    }

    /// Texels counted.
    #[must_use]
    pub fn texels(&self) -> usize {
        self.start.len()
    }

    /// The residual `D − t` of a schedule with weights `u` (0 or 1, or between).
    fn residual(&self, u: impl Fn(usize) -> f64) -> Vec<f64> {
        let mut r: Vec<f64> = self.start.iter().zip(&self.target).map(|(d, t)| d - t).collect();
        for (k, col) in self.columns.iter().enumerate() {
            let w = u(k);
            if w != 0.0 {
                for &(i, a) in col {
                    r[i as usize] += w * a;
                }
            }
        }
        r
    }

    fn f_of(&self, r: &[f64]) -> f64 {
        if r.is_empty() {
            return 0.0;
        }
        let t2 = self.t_dose * self.t_dose;
        r.iter().map(|e| e * e).sum::<f64>() / (t2 * r.len() as f64)
    }

    /// `f` of a schedule.
    #[must_use]
    pub fn objective(&self, open: &[bool]) -> f64 {
        self.f_of(&self.residual(|k| if open.get(k).copied().unwrap_or(false) { 1.0 } else { 0.0 }))
    }

    /// `a_k · r` and `a_k · a_k`.
    fn dots(col: &[(u32, f64)], r: &[f64]) -> (f64, f64) {
        col.iter().fold((0.0, 0.0), |(ar, aa), &(i, a)| (ar + a * r[i as usize], aa + a * a))
    }

    /// The relaxation `u ∈ [0, 1]` by coordinate descent from `u`, `passes` at most, and its
    /// certified lower bound.
    fn relaxed(&self, u: &mut [f64], passes: usize) -> f64 {
        let mut r = self.residual(|k| u[k]);
        for _ in 0..passes {
            let mut moved = 0.0f64;
            for (k, col) in self.columns.iter().enumerate() {
                let (ar, aa) = Self::dots(col, &r);
                if aa <= 0.0 {
                    continue;
                }
                let next = (u[k] - ar / aa).clamp(0.0, 1.0);
                let d = next - u[k];
                if d != 0.0 {
                    for &(i, a) in col {
                        r[i as usize] += d * a;
                    }
                    u[k] = next;
                    moved = moved.max(d.abs());
                }
            }
            if moved < 1e-9 {
                break;
            }
        }
        // Frank–Wolfe: f(u*) ≥ f(u) + min over the box of ∇f(u)·(v − u).
        let scale = 2.0 / (self.t_dose * self.t_dose * r.len().max(1) as f64);
        let gap: f64 = self
            .columns
            .iter()
            .enumerate()
            .map(|(k, col)| {
                let g = scale * Self::dots(col, &r).0;
                if g < 0.0 { g * (1.0 - u[k]) } else { -g * u[k] }
            })
            .sum();
        (self.f_of(&r) + gap).max(0.0)
    }

    /// Single flips from `open` while one lowers `f`; returns `f`.
    fn flips(&self, open: &mut [bool]) -> f64 {
        let mut r = self.residual(|k| if open[k] { 1.0 } else { 0.0 });
        loop {
            let mut changed = false;
            for (k, col) in self.columns.iter().enumerate() {
                let (ar, aa) = Self::dots(col, &r);
                // Change of Σ r² by turning step k on (+) or off (−).
                let delta = if open[k] { aa - 2.0 * ar } else { aa + 2.0 * ar };
                if delta < -1e-12 * (1.0 + aa) {
                    let s = if open[k] { -1.0 } else { 1.0 };
                    for &(i, a) in col {
                        r[i as usize] += s * a;
                    }
                    open[k] = !open[k];
                    changed = true;
                }
            }
            if !changed {
                return self.f_of(&r);
            }
        }
    }

    /// The best schedule found (see the module's text) and the bound no schedule goes below;
    /// `init` is a schedule to start the search from as well (the recorded one, say).
    #[must_use]
    pub fn solve(&self, init: &[bool]) -> Schedule {
        self.solve_with(init, 500)
    }

    /// [`Self::solve`] with the relaxation's coordinate descent cut at `passes` (its bound
    /// holds all the same, looser).
    #[must_use]
    pub fn solve_with(&self, init: &[bool], passes: usize) -> Schedule {
        let mut from_init: Vec<bool> =
            (0..self.steps()).map(|k| init.get(k).copied().unwrap_or(false)).collect();
        let mut u: Vec<f64> = from_init.iter().map(|&o| if o { 1.0 } else { 0.0 }).collect();
        let bound = self.relaxed(&mut u, passes);
        let mut rounded: Vec<bool> = u.iter().map(|&x| x >= 0.5).collect();
        let f_rounded = self.flips(&mut rounded);
        let f_init = self.flips(&mut from_init);
        let (open, objective) =
            if f_init < f_rounded { (from_init, f_init) } else { (rounded, f_rounded) };
        Schedule { open, objective, bound: bound.min(objective) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A strip of texels, half of them target, and steps each spraying a few neighbours.
    fn random_problem(seed: u64, texels: usize, steps: usize) -> ValveProblem {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let is_target: Vec<bool> =
            (0..texels).map(|i| i >= texels / 4 && i < 3 * texels / 4).collect();
        let mut p = ValveProblem::new(vec![0.0; texels], &is_target, 20.0);
        for _ in 0..steps {
            let c = rng.random_range(0..texels) as i64;
            let col: Vec<(u32, f64)> = (-2i64..=2)
                .filter(|d| (0..texels as i64).contains(&(c + d)))
                .map(|d| ((c + d) as u32, rng.random_range(2.0..9.0) / (1.0 + d.abs() as f64)))
                .collect();
            p.push_step(col);
        }
        p
    }

    #[test]
    fn on_small_cases_it_finds_the_optimum_and_the_bound_holds() {
        let (mut optimal, mut worst, cases) = (0, 1.0f64, 40);
        for seed in 0..cases {
            let p = random_problem(seed, 16, 14);
            let s = p.solve(&[]);
            // Every one of the 2^14 schedules.
            let best = (0u32..1 << 14)
                .map(|m| p.objective(&(0..14).map(|k| m >> k & 1 == 1).collect::<Vec<_>>()))
                .fold(f64::INFINITY, f64::min);
            assert!(
                s.bound <= best + 1e-12,
                "seed {seed}: bound {} over the optimum {best}",
                s.bound
            );
            assert!(s.objective >= best - 1e-12);
            assert!((s.objective - p.objective(&s.open)).abs() < 1e-12);
            assert!(
                s.objective <= 1.05 * best + 1e-9,
                "seed {seed}: {} against {best}",
                s.objective
            );
            optimal += (s.objective <= best + 1e-12) as u32;
            worst = worst.max(s.objective / best);
        }
        eprintln!("optimal on {optimal} of {cases} small cases, at worst {worst:.4} × the optimum");
        // Single flips from two starts are not exhaustive, but nearly.
        assert!(optimal >= 30, "optimal on {optimal} of {cases}");
    }

    #[test]
    fn columns_that_fill_the_target_exactly_reach_zero() {
        // Two target texels, each filled by one step; a third step sprays skin only.
        let mut p = ValveProblem::new(vec![0.0, 0.0, 0.0], &[true, true, false], 20.0);
        p.push_step([(0, 20.0)]);
        p.push_step([(1, 12.0), (1, 8.0)]);
        p.push_step([(2, 5.0), (7, 1.0)]);
        let s = p.solve(&[false, false, true]);
        assert_eq!(s.open, vec![true, true, false]);
        assert!(s.objective < 1e-15 && s.bound <= s.objective && s.gap() == 0.0);
        // Nothing sprayed: both targets missing, (1 + 1 + 0) / 3.
        assert!((p.objective(&[false; 3]) - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn on_a_larger_problem_the_gap_to_the_bound_is_small() {
        let p = random_problem(7, 400, 600);
        let s = p.solve(&[]);
        let all_open = p.objective(&vec![true; 600]);
        assert!(s.objective < all_open && s.bound <= s.objective);
        eprintln!("600 steps: f {:.5}, bound {:.5}, gap {:.4}", s.objective, s.bound, s.gap());
        assert!(s.gap() < 0.05, "gap {} (f {}, bound {})", s.gap(), s.objective, s.bound);
    }
}
