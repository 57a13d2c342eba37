//! The best a valve *and gantry* schedule could do on a motion known in advance (plain Rust):
//! the ceiling of the gantry modes.
//!
//! The gantry's offset is put on a grid of `cells` positions and held for a block of steps
//! (the caller makes a block as long as the gantry needs to cross one cell at its top speed);
//! from one block to the next it moves at most one cell (`|c_{b+1} − c_b| ≤ 1`), and it starts
//! at the centre cell. Step `s` (in block `b(s)`) deposits the column `a_{s,c}` of the cell it
//! is in when its valve is open, so the final doses are `D = D₀ + Σ_s u_s·a_{s, c_{b(s)}}` and
//! the objective is the valve problem's ([`super::ValveProblem`]):
//!
//! `f(c, u) = (1/n) Σ_i ((D_i − t_i) / T)²`.
//!
//! [`GantryProblem::bound`] bounds it from below: the minimum of `f` over the convex hull of
//! every feasible path's and valve's doses, by Frank–Wolfe, whose linear step is a shortest
//! path over the blocks and whose gap certifies the bound at any iterate.
//! [`GantryProblem::solve_with`] searches it: the constant paths (a ramp from the centre to a
//! cell, then held), the caller's paths and the bound's best vertex are each given a valve
//! (the valve problem's search on that path, roughly; the best two in full); from the best,
//! window by window (lengths and rounds per [`SearchEffort`], each window at two phases),
//! every detour a window can make and still join the path at its ends (toward each cell at
//! one cell a block, back in time for the window's end), with the window's valve improved by
//! single flips, is kept when it lowers `f`; after each round the valve is searched again on
//! the whole path.
//!
//! On 40 random problems of 3 cells × 6 blocks of 2 steps (every path and valve tried) the
//! quick effort finds the optimum on 37 and is at worst 26 % above it; the thorough effort
//! finds it on all 40 (the tests below).

use super::sparse_column;

/// Passes of the valve relaxation's coordinate descent: for every start roughly, for the best
/// two and after each round.
const ROUGH_PASSES: usize = 5;
const START_PASSES: usize = 30;

/// How hard [`GantryProblem::solve_with`] searches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchEffort {
    /// Frank–Wolfe iterations ([`GantryProblem::bound`]) whose best vertex is one more start.
    pub vertex_iterations: usize,
    /// Rounds over the windows (fewer when a round changes nothing).
    pub rounds: usize,
    /// Window lengths, blocks, each at phases 0 and half its length.
    pub windows: &'static [usize],
    /// Passes of single valve flips in each detour tried.
    pub flip_passes: usize,
}

impl SearchEffort {
    /// What `hindsight-gantry` and the benchmark use: one round of windows of 16, 4 and 1
    /// blocks.
    pub const QUICK: Self =
        Self { vertex_iterations: 10, rounds: 1, windows: &[16, 4, 1], flip_passes: 3 };
    /// Rounds until nothing changes (8 at most) over windows of 64 blocks down to 1.
    pub const THOROUGH: Self = Self {
        vertex_iterations: 40,
        rounds: 8,
        windows: &[64, 32, 16, 8, 4, 2, 1],
        flip_passes: 50,
    };
}

/// One step the valve may open: its block and a column per cell.
#[derive(Debug, Clone, PartialEq)]
struct Step {
    block: usize,
    columns: Vec<Vec<(u32, f64)>>,
}

/// The gantry and valve problem of a motion: the doses there are, the targets, the grid and
/// each step's columns.
#[derive(Debug, Clone, PartialEq)]
pub struct GantryProblem {
    start: Vec<f64>,
    target: Vec<f64>,
    t_dose: f64,
    cells: usize,
    centre: usize,
    blocks: usize,
    steps: Vec<Step>,
}

/// A path and valve found by [`GantryProblem::solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct GantryPlan {
    /// Per block: the cell the gantry is in.
    pub cells: Vec<usize>,
    /// Per step (in the order they were pushed): the valve open.
    pub open: Vec<bool>,
    /// `f` of this plan.
    pub objective: f64,
}

impl GantryProblem {
    /// A problem over the texels counted (their doses now, whether each is a target, the
    /// target dose), with `cells` gantry cells of which `centre` is where the gantry starts,
    /// over `blocks` blocks; no steps yet.
    #[must_use]
    pub fn new(
        start: Vec<f64>,
        is_target: &[bool],
        t_dose: f64,
        cells: usize,
        centre: usize,
        blocks: usize,
    ) -> Self {
        assert_eq!(start.len(), is_target.len(), "a dose and a target flag per texel");
        assert!(cells > 0 && centre < cells, "the centre is one of at least one cell");
        let target = is_target.iter().map(|&t| if t { t_dose } else { 0.0 }).collect();
        Self { start, target, t_dose, cells, centre, blocks, steps: Vec::new() }
    }

    /// Adds a step of `block` with one deposit per cell (`(texel, dose)` entries as
    /// [`super::ValveProblem::push_step`] takes them). Returns its index.
    pub fn push_step<C, I>(&mut self, block: usize, columns: C) -> usize
    where
        C: IntoIterator<Item = I>,
        I: IntoIterator<Item = (u32, f64)>,
    {
        let n = self.start.len() as u32;
        let columns: Vec<_> = columns.into_iter().map(|c| sparse_column(c, n)).collect();
        assert_eq!(columns.len(), self.cells, "one column per cell");
        assert!(block < self.blocks, "block {block} of {}", self.blocks);
        self.steps.push(Step { block, columns });
        self.steps.len() - 1
    }

    /// Steps added.
    #[must_use]
    pub fn steps(&self) -> usize {
        self.steps.len()
    }

    /// Blocks.
    #[must_use]
    pub fn blocks(&self) -> usize {
        self.blocks
    }

    /// Whether `cells` is a path the gantry can take: a cell per block, from the centre, at
    /// most one cell a block.
    #[must_use]
    pub fn feasible(&self, cells: &[usize]) -> bool {
        cells.len() == self.blocks
            && cells.iter().all(|&c| c < self.cells)
            && cells
                .iter()
                .scan(self.centre, |prev, &c| {
                    let ok = prev.abs_diff(c) <= 1;
                    *prev = c;
                    Some(ok)
                })
                .all(|ok| ok)
    }

    /// The path nearest to `wanted` (a cell per block) that the gantry can take: each block
    /// moves one cell toward it at most.
    #[must_use]
    pub fn follow(&self, wanted: &[usize]) -> Vec<usize> {
        let mut at = self.centre;
        (0..self.blocks)
            .map(|b| {
                let w = wanted.get(b).copied().unwrap_or(at).min(self.cells - 1);
                at = if w > at {
                    at + 1
                } else if w < at {
                    at - 1
                } else {
                    at
                };
                at
            })
            .collect()
    }

    fn residual(&self, cells: &[usize], open: &[bool]) -> Vec<f64> {
        let mut r: Vec<f64> = self.start.iter().zip(&self.target).map(|(d, t)| d - t).collect();
        for (s, step) in self.steps.iter().enumerate() {
            if open[s] {
                for &(i, a) in &step.columns[cells[step.block]] {
                    r[i as usize] += a;
                }
            }
        }
        r
    }

    fn f_of(&self, r: &[f64]) -> f64 {
        if r.is_empty() {
            return 0.0;
        }
        r.iter().map(|e| e * e).sum::<f64>() / (self.t_dose * self.t_dose * r.len() as f64)
    }

    /// `f` of a path (a cell per block) and valve (per step).
    #[must_use]
    pub fn objective(&self, cells: &[usize], open: &[bool]) -> f64 {
        self.f_of(&self.residual(cells, open))
    }

    fn dots(col: &[(u32, f64)], r: &[f64]) -> (f64, f64) {
        col.iter().fold((0.0, 0.0), |(ar, aa), &(i, a)| (ar + a * r[i as usize], aa + a * a))
    }

    fn add(col: &[(u32, f64)], r: &mut [f64], w: f64) {
        for &(i, a) in col {
            r[i as usize] += w * a;
        }
    }

    /// Single valve flips of the steps `range` on `cells`, while one lowers `Σ r²`; `r` is kept
    /// current.
    fn flips(
        &self,
        cells: &[usize],
        open: &mut [bool],
        r: &mut [f64],
        range: std::ops::Range<usize>,
        passes: usize,
    ) {
        for _ in 0..passes {
            let mut changed = false;
            for s in range.clone() {
                let col = &self.steps[s].columns[cells[self.steps[s].block]];
                let (ar, aa) = Self::dots(col, r);
                let delta = if open[s] { aa - 2.0 * ar } else { aa + 2.0 * ar };
                if delta < -1e-12 * (1.0 + aa) {
                    Self::add(col, r, if open[s] { -1.0 } else { 1.0 });
                    open[s] = !open[s];
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
    }

    /// The valve problem of the path `cells`, solved ([`super::ValveProblem::solve`], from
    /// `open` as well): its valve and `f`.
    fn valve_on(&self, cells: &[usize], open: &[bool], passes: usize) -> (Vec<bool>, f64) {
        let valve = super::ValveProblem {
            start: self.start.clone(),
            target: self.target.clone(),
            t_dose: self.t_dose,
            columns: self.steps.iter().map(|s| s.columns[cells[s.block]].clone()).collect(),
        };
        let s = valve.solve_with(open, passes);
        (s.open, s.objective)
    }

    /// The steps of blocks `b0..b1` (steps are pushed in block order).
    fn steps_of(&self, b0: usize, b1: usize) -> std::ops::Range<usize> {
        let lo = self.steps.partition_point(|s| s.block < b0);
        let hi = self.steps.partition_point(|s| s.block < b1);
        lo..hi
    }

    /// Every window's detours, once over all windows of length `len` whose edges are at
    /// `phase + m·len`; `r` is kept current. Returns whether anything changed.
    fn detours(
        &self,
        len: usize,
        phase: usize,
        flip_passes: usize,
        cells: &mut [usize],
        open: &mut [bool],
        r: &mut [f64],
    ) -> bool {
        let mut changed = false;
        let mut b0 = 0;
        while b0 < self.blocks {
            let b1 = if b0 < phase { phase } else { b0 + len }.min(self.blocks);
            let range = self.steps_of(b0, b1);
            let (w0, w1) = (b0, b1);
            b0 = b1;
            if range.is_empty() {
                continue;
            }
            let entry = if w0 == 0 { self.centre } else { cells[w0 - 1] };
            let exit = (w1 < self.blocks).then(|| cells[w1]);
            // The texels any of the window's columns touch: the only ones it changes.
            let mut touched: Vec<u32> = range
                .clone()
                .flat_map(|s| self.steps[s].columns.iter().flatten().map(|e| e.0))
                .collect();
            touched.sort_unstable();
            touched.dedup();
            let energy = |r: &[f64]| touched.iter().map(|&i| r[i as usize].powi(2)).sum::<f64>();
            let here = cells[w0..w1].to_vec();
            let here_open = open[range.clone()].to_vec();
            let mut best = (energy(r), None::<(Vec<usize>, Vec<bool>)>);
            for s in range.clone() {
                if open[s] {
                    Self::add(&self.steps[s].columns[cells[self.steps[s].block]], r, -1.0);
                }
            }
            let without: Vec<f64> = touched.iter().map(|&i| r[i as usize]).collect();
            let mut shape = here.clone();
            for goal in 0..self.cells {
                for (j, cell) in cells[w0..w1].iter_mut().enumerate() {
                    // Reachable from the entry in j + 1 blocks, and back to the exit in time.
                    let (mut lo, mut hi) =
                        (entry.saturating_sub(j + 1), (entry + j + 1).min(self.cells - 1));
                    if let Some(x) = exit {
                        let left = w1 - w0 - j;
                        lo = lo.max(x.saturating_sub(left));
                        hi = hi.min(x + left);
                    }
                    *cell = goal.clamp(lo, hi.max(lo));
                }
                if cells[w0..w1] == here[..] || (goal > 0 && cells[w0..w1] == shape[..]) {
                    continue;
                }
                shape.copy_from_slice(&cells[w0..w1]);
                for s in range.clone() {
                    if open[s] {
                        Self::add(&self.steps[s].columns[cells[self.steps[s].block]], r, 1.0);
                    }
                }
                self.flips(cells, open, r, range.clone(), flip_passes);
                let e = energy(r);
                if e < best.0 * (1.0 - 1e-12) {
                    best = (e, Some((cells[w0..w1].to_vec(), open[range.clone()].to_vec())));
                }
                for (&i, &v) in touched.iter().zip(&without) {
                    r[i as usize] = v;
                }
                open[range.clone()].copy_from_slice(&here_open);
            }
            match best.1 {
                Some((c, o)) => {
                    cells[w0..w1].copy_from_slice(&c);
                    open[range.clone()].copy_from_slice(&o);
                    changed = true;
                }
                None => cells[w0..w1].copy_from_slice(&here),
            }
            for s in range {
                if open[s] {
                    Self::add(&self.steps[s].columns[cells[self.steps[s].block]], r, 1.0);
                }
            }
        }
        changed
    }

    /// The best path and valve found with [`SearchEffort::QUICK`] (see the module's text)
    /// from the constant paths and from each of `inits` (a path the gantry can take, as
    /// [`Self::follow`] makes it, and a valve per step).
    #[must_use]
    pub fn solve(&self, inits: &[(Vec<usize>, Vec<bool>)]) -> GantryPlan {
        self.solve_with(inits, SearchEffort::QUICK)
    }

    /// [`Self::solve`] with the effort said.
    #[must_use]
    pub fn solve_with(
        &self,
        inits: &[(Vec<usize>, Vec<bool>)],
        effort: SearchEffort,
    ) -> GantryPlan {
        if self.steps() == 0 {
            let cells = self.follow(&[]);
            let objective = self.objective(&cells, &[]);
            return GantryPlan { cells, open: Vec::new(), objective };
        }
        let mut starts: Vec<(Vec<usize>, Vec<bool>)> = (0..self.cells)
            .map(|c| (self.follow(&vec![c; self.blocks]), vec![true; self.steps()]))
            .collect();
        let (_, vertex) = self.bound(effort.vertex_iterations);
        for (cells, open) in inits.iter().chain([&(vertex.cells, vertex.open)]) {
            if self.feasible(cells) && open.len() == self.steps() {
                starts.push((cells.clone(), open.clone()));
            }
        }
        // Every start's valve roughly, the best two's as the valve problem does.
        let mut rough: Vec<(f64, Vec<usize>, Vec<bool>)> = starts
            .into_iter()
            .map(|(cells, open)| {
                let (open, e) = self.valve_on(&cells, &open, ROUGH_PASSES);
                (e, cells, open)
            })
            .collect();
        rough.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (mut cells, mut open, _) = rough
            .into_iter()
            .take(2)
            .map(|(_, cells, open)| {
                let (open, e) = self.valve_on(&cells, &open, START_PASSES);
                (cells, open, e)
            })
            .min_by(|a, b| a.2.total_cmp(&b.2))
            .expect("a start");
        let mut r = self.residual(&cells, &open);
        for _round in 0..effort.rounds {
            let mut changed = false;
            for &len in effort.windows {
                let phases = if len > 1 { vec![0, len / 2] } else { vec![0] };
                for phase in phases {
                    changed |=
                        self.detours(len, phase, effort.flip_passes, &mut cells, &mut open, &mut r);
                }
            }
            let (o, e) = self.valve_on(&cells, &open, START_PASSES);
            if e < self.f_of(&r) {
                open = o;
                r = self.residual(&cells, &open);
            }
            if !changed {
                break;
            }
        }
        let objective = self.f_of(&r);
        GantryPlan { cells, open, objective }
    }

    /// No path the gantry can take on the grid, with any valve, has `f` below this: the
    /// minimum of `f` over the convex hull of every path's and valve's doses, by `iterations`
    /// of Frank–Wolfe, certified by its gap (`f(w) + min_v ∇f(w)·(v − w)`, which holds at any
    /// `w`). Its linear step is a shortest path over the blocks (each step of a block open in
    /// a cell where that lowers the linearised `f`). Returns the bound and the best vertex
    /// met (a path and a valve the gantry can take).
    #[must_use]
    pub fn bound(&self, iterations: usize) -> (f64, GantryPlan) {
        let (k, nb) = (self.cells, self.blocks);
        let r0: Vec<f64> = self.start.iter().zip(&self.target).map(|(d, t)| d - t).collect();
        let scale = 1.0 / (self.t_dose * self.t_dose * r0.len().max(1) as f64);
        let mut r = r0.clone();
        let mut dw = vec![0.0f64; r.len()];
        let mut dv = vec![0.0f64; r.len()];
        let mut g = vec![0.0f64; self.steps() * k];
        let mut value = vec![0.0f64; nb * k];
        let mut from = vec![0usize; nb * k];
        let mut bound = 0.0f64;
        let mut best: Option<GantryPlan> = None;
        for _ in 0..iterations.max(1) {
            for (s, step) in self.steps.iter().enumerate() {
                for c in 0..k {
                    g[s * k + c] = Self::dots(&step.columns[c], &r).0;
                }
            }
            // The linear step: over blocks, the cheapest path of Σ_s min(0, a_{s,c}·r).
            value.fill(0.0);
            for s in 0..self.steps() {
                let b = self.steps[s].block;
                for c in 0..k {
                    value[b * k + c] += g[s * k + c].min(0.0);
                }
            }
            for b in 0..nb {
                for c in 0..k {
                    let (prev, cost) = if b == 0 {
                        if c.abs_diff(self.centre) <= 1 {
                            (self.centre, 0.0)
                        } else {
                            (c, f64::INFINITY)
                        }
                    } else {
                        (c.saturating_sub(1)..=(c + 1).min(k - 1))
                            .map(|p| (p, value[(b - 1) * k + p]))
                            .min_by(|x, y| x.1.total_cmp(&y.1))
                            .expect("a neighbour")
                    };
                    value[b * k + c] += cost;
                    from[b * k + c] = prev;
                }
            }
            let Some((mut c, least)) = (0..k)
                .map(|c| (c, value[(nb.max(1) - 1) * k + c]))
                .min_by(|x, y| x.1.total_cmp(&y.1))
            else {
                break;
            };
            if nb == 0 {
                break;
            }
            let mut cells = vec![0usize; nb];
            for b in (0..nb).rev() {
                cells[b] = c;
                c = from[b * k + c];
            }
            let open: Vec<bool> = self
                .steps
                .iter()
                .enumerate()
                .map(|(s, st)| g[s * k + cells[st.block]] < 0.0)
                .collect();
            // The gap at w: ∇(Σ r²)·(v − w) = 2 (least − r·dw).
            let energy: f64 = r.iter().map(|e| e * e).sum();
            let rw: f64 = r.iter().zip(&dw).map(|(a, b)| a * b).sum();
            bound = bound.max(scale * (energy + 2.0 * (least - rw)));
            // The vertex's doses, its own f, and the line search toward it.
            dv.fill(0.0);
            for (s, st) in self.steps.iter().enumerate() {
                if open[s] {
                    Self::add(&st.columns[cells[st.block]], &mut dv, 1.0);
                }
            }
            let fv = scale * r0.iter().zip(&dv).map(|(a, b)| (a + b).powi(2)).sum::<f64>();
            if best.as_ref().is_none_or(|p| fv < p.objective) {
                best = Some(GantryPlan { cells, open, objective: fv });
            }
            let (mut dr, mut dd) = (0.0, 0.0);
            for i in 0..r.len() {
                let d = dv[i] - dw[i];
                dr += d * r[i];
                dd += d * d;
            }
            if dd <= 0.0 {
                break;
            }
            let gamma = (-dr / dd).clamp(0.0, 1.0);
            for i in 0..r.len() {
                let d = gamma * (dv[i] - dw[i]);
                dw[i] += d;
                r[i] += d;
            }
        }
        let plan = best.unwrap_or_else(|| {
            let cells = self.follow(&[]);
            let open = vec![false; self.steps()];
            let objective = self.objective(&cells, &open);
            GantryPlan { cells, open, objective }
        });
        (bound.max(0.0).min(plan.objective), plan)
    }
}

#[cfg(test)]
mod tests {
    use super::super::ValveProblem;
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A strip of texels, half of them target; a step at cell `c` sprays a few neighbours of
    /// its centre shifted by `c − centre` times `shift` texels.
    fn random_problem(
        seed: u64,
        texels: usize,
        cells: usize,
        blocks: usize,
        per_block: usize,
        shift: i64,
    ) -> GantryProblem {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let is_target: Vec<bool> =
            (0..texels).map(|i| i >= texels / 4 && i < 3 * texels / 4).collect();
        let centre = cells / 2;
        let mut p = GantryProblem::new(vec![0.0; texels], &is_target, 20.0, cells, centre, blocks);
        for b in 0..blocks {
            for _ in 0..per_block {
                let c0 = rng.random_range(0..texels) as i64;
                let amounts: Vec<f64> = (0..5).map(|_| rng.random_range(2.0..9.0)).collect();
                let columns: Vec<Vec<(u32, f64)>> = (0..cells as i64)
                    .map(|c| {
                        let at = c0 + (c - centre as i64) * shift;
                        (-2i64..=2)
                            .filter(|d| (0..texels as i64).contains(&(at + d)))
                            .map(|d| {
                                (
                                    (at + d) as u32,
                                    amounts[(d + 2) as usize] / (1.0 + d.abs() as f64),
                                )
                            })
                            .collect()
                    })
                    .collect();
                p.push_step(b, columns);
            }
        }
        p
    }

    /// Every path on the grid and every valve: the optimum.
    fn exhaustive(p: &GantryProblem) -> f64 {
        let (k, nb, ns) = (p.cells, p.blocks, p.steps());
        let mut best = f64::INFINITY;
        let mut cells = vec![0usize; nb];
        let paths = k.pow(nb as u32);
        for code in 0..paths {
            let mut x = code;
            for c in cells.iter_mut() {
                *c = x % k;
                x /= k;
            }
            if !p.feasible(&cells) {
                continue;
            }
            for m in 0u32..1 << ns {
                let open: Vec<bool> = (0..ns).map(|s| m >> s & 1 == 1).collect();
                best = best.min(p.objective(&cells, &open));
            }
        }
        best
    }

    #[test]
    fn on_small_cases_it_finds_the_optimum_and_the_bound_holds() {
        let cases = 40;
        // Per effort: cases solved to the optimum, and the worst ratio to it.
        let mut found = [(0u32, 1.0f64); 2];
        for seed in 0..cases {
            // 3 cells, 6 blocks of 2 steps: 12 valve steps and every path.
            let p = random_problem(seed, 16, 3, 6, 2, 3);
            let best = exhaustive(&p);
            let (bound, vertex) = p.bound(500);
            assert!(bound <= best + 1e-12, "seed {seed}: bound {bound} over the optimum {best}");
            assert!(p.feasible(&vertex.cells) && vertex.objective >= best - 1e-12);
            for (i, effort) in [SearchEffort::QUICK, SearchEffort::THOROUGH].into_iter().enumerate()
            {
                let plan = p.solve_with(&[], effort);
                assert!(p.feasible(&plan.cells), "seed {seed}: {:?}", plan.cells);
                assert!((plan.objective - p.objective(&plan.cells, &plan.open)).abs() < 1e-12);
                assert!(plan.objective >= best - 1e-12);
                found[i].0 += (plan.objective <= best + 1e-12) as u32;
                found[i].1 = found[i].1.max(plan.objective / best);
            }
        }
        eprintln!(
            "optimal on {} (quick) and {} (thorough) of {cases} small cases, at worst {:.4} and \
             {:.4} × the optimum",
            found[0].0, found[1].0, found[0].1, found[1].1
        );
        assert!(found[1].0 >= 35 && found[1].1 <= 1.05, "{found:?}");
        // The quick effort (the benchmark's) misses the optimum on a few, by up to a quarter.
        assert!(found[0].0 >= 35 && found[0].1 <= 1.30, "{found:?}");
    }

    #[test]
    fn one_cell_is_the_valve_problem() {
        let p = random_problem(3, 60, 1, 40, 3, 0);
        let mut v = ValveProblem::new(
            vec![0.0; 60],
            &p.target.iter().map(|&t| t > 0.0).collect::<Vec<_>>(),
            20.0,
        );
        for s in &p.steps {
            v.push_step(s.columns[0].clone());
        }
        let (plan, valve) = (p.solve(&[]), v.solve(&[]));
        let (bound, _) = p.bound(500);
        // Two lower bounds of one problem: Frank–Wolfe's comes within 1 % of coordinate descent's.
        assert!(bound <= valve.objective && bound >= 0.99 * valve.bound, "{bound} {}", valve.bound);
        assert!(plan.objective <= valve.objective * 1.02 + 1e-12);
    }

    #[test]
    fn a_target_off_centre_is_reached_with_the_gantry() {
        // The motion sprays left of the targets; the gantry's right cells reach them.
        let p = random_problem(11, 120, 7, 80, 3, 12);
        let centre = p.follow(&vec![p.centre; p.blocks]);
        let at_centre = {
            let mut v = ValveProblem::new(
                vec![0.0; 120],
                &p.target.iter().map(|&t| t > 0.0).collect::<Vec<_>>(),
                20.0,
            );
            for s in &p.steps {
                v.push_step(s.columns[p.centre].clone());
            }
            v.solve(&[]).objective
        };
        let plan = p.solve(&[(centre, vec![true; p.steps()])]);
        let (bound, _) = p.bound(300);
        eprintln!("centre {at_centre:.5}, searched {:.5}, bound {bound:.5}", plan.objective);
        assert!(plan.objective < at_centre && bound <= plan.objective);
        assert!(plan.cells.iter().any(|&c| c != p.centre));
    }
}
