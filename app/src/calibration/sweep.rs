//! `--sweep`: the registration error against the number of pairs (the seed's fig. 3),
//! interruptible and resumable.

use super::*;

/// One row of the sweep.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    pub pairs: usize,
    pub repetitions: usize,
    pub error_mm_mean: f64,
    pub error_mm_sd: f64,
    pub error_mrad_mean: f64,
    pub error_mrad_sd: f64,
    pub residual_mm_mean: f64,
    pub collection_s_mean: f64,
    /// The mean of the solves' own predicted hologram error (the model's expectation of
    /// `error_mm_mean`), mm.
    pub predicted_mm_mean: f64,
    pub refused: usize,
}

/// One calibration of the sweep: a walk's first `pairs` pairs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    pub error_mm: f64,
    pub error_mrad: f64,
    pub residual_mm: f64,
    pub collection_s: f64,
    /// The solve's own predicted hologram error, mm (`None` when it gives none).
    pub predicted_mm: Option<f64>,
}

/// A sweep's work and what of it is done: one walk per repetition, each calibrated at every
/// pair count (`None` where it was refused). Saved as `DIR/sweep.json` after each walk, so that
/// `calibrate --sweep --resume DIR` runs only the walks that are missing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepState {
    pub holospray_version: String,
    pub seed: u64,
    pub counts: Vec<usize>,
    pub config: Config,
    /// Per repetition: its outcome at each count, once the walk is done.
    pub walks: Vec<Option<Vec<Option<Outcome>>>>,
}

impl SweepState {
    /// A sweep of `repetitions` walks, none done.
    #[must_use]
    pub fn new(config: &Config, seed: u64, counts: &[usize], repetitions: usize) -> Self {
        Self {
            holospray_version: holospray::VERSION.into(),
            seed,
            counts: counts.to_vec(),
            config: config.clone(),
            walks: vec![None; repetitions],
        }
    }

    /// Walks not done yet.
    #[must_use]
    pub fn missing(&self) -> usize {
        self.walks.iter().filter(|w| w.is_none()).count()
    }
}

/// One walk of the sweep (walk `rep` is seed·1000 + rep; the same walk for every pair count, its
/// first N pairs), or `None` if `stop` was raised before it finished.
fn sweep_walk(
    config: &Config,
    seed: u64,
    counts: &[usize],
    rep: usize,
    stop: &std::sync::atomic::AtomicBool,
) -> Option<Vec<Option<Outcome>>> {
    use std::sync::atomic::Ordering;
    let max = counts.iter().copied().max().unwrap_or(0);
    let streams = simulated_walk(config, seed * 1000 + rep as u64, max);
    let mut out = Vec::with_capacity(counts.len());
    for &n in counts {
        if stop.load(Ordering::SeqCst) {
            return None;
        }
        let mut o = CalibrateOptions::from_config(&config.calibration);
        o.pairs = Some(n);
        o.solve.min_pairs = o.solve.min_pairs.min(n);
        out.push(calibrate(&streams.headset, &streams.mocap, &o).ok().and_then(|r| {
            let end = r.pairs.last()?.t - streams.headset[0].t;
            let (error_mm, error_mrad) =
                hologram_error(&r.solution.t_ho, &streams.truth.t_ho_at(end));
            Some(Outcome {
                error_mm,
                error_mrad,
                residual_mm: r.solution.residual_mm,
                collection_s: r.collection_s,
                predicted_mm: r.prediction.map(|p| p.error_mm),
            })
        }));
    }
    Some(out)
}

/// Runs the walks `state` is missing on two threads, calling `saved` with the state after each
/// walk that finishes (in the order they finish). When `stop` is raised, no walk starts and the
/// running ones are abandoned at their next pair count; `state` then holds what finished.
pub fn run_sweep(
    state: &mut SweepState,
    stop: &std::sync::atomic::AtomicBool,
    mut saved: impl FnMut(&SweepState),
) {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let todo: Vec<usize> = (0..state.walks.len()).filter(|&r| state.walks[r].is_none()).collect();
    let next = AtomicUsize::new(0);
    let (config, seed, counts) = (state.config.clone(), state.seed, state.counts.clone());
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::scope(|s| {
        for _ in 0..2 {
            let (tx, todo, next, config, counts) = (tx.clone(), &todo, &next, &config, &counts);
            s.spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    let Some(&rep) = todo.get(next.fetch_add(1, Ordering::SeqCst)) else { break };
                    if let Some(w) = sweep_walk(config, seed, counts, rep, stop) {
                        let _ = tx.send((rep, w));
                    }
                }
            });
        }
        drop(tx);
        for (rep, w) in rx {
            state.walks[rep] = Some(w);
            saved(state);
        }
    });
}

/// The seed's fig. 3 from a finished sweep: registration error against the number of pairs.
#[must_use]
pub fn sweep_rows(state: &SweepState) -> Vec<SweepRow> {
    let done: Vec<&Vec<Option<Outcome>>> = state.walks.iter().flatten().collect();
    state
        .counts
        .iter()
        .enumerate()
        .map(|(i, &n)| {
            let ok: Vec<Outcome> = done.iter().filter_map(|r| r[i]).collect();
            let stat = |f: fn(&Outcome) -> f64| {
                let k = ok.len().max(1) as f64;
                let mean = ok.iter().map(f).sum::<f64>() / k;
                let var =
                    ok.iter().map(|x| (f(x) - mean).powi(2)).sum::<f64>() / (k - 1.0).max(1.0);
                (mean, var.sqrt())
            };
            let (mm, mm_sd) = stat(|x| x.error_mm);
            let (mrad, mrad_sd) = stat(|x| x.error_mrad);
            SweepRow {
                pairs: n,
                repetitions: ok.len(),
                error_mm_mean: mm,
                error_mm_sd: mm_sd,
                error_mrad_mean: mrad,
                error_mrad_sd: mrad_sd,
                residual_mm_mean: stat(|x| x.residual_mm).0,
                collection_s_mean: stat(|x| x.collection_s).0,
                predicted_mm_mean: stat(|x| x.predicted_mm.unwrap_or(f64::NAN)).0,
                refused: done.len() - ok.len(),
            }
        })
        .collect()
}

/// The seed's fig. 3: registration error against the number of pairs, `repetitions` walks each
/// (walk r is seed·1000 + r; the same walks for every pair count, its first N pairs), all run.
#[must_use]
pub fn sweep(config: &Config, seed: u64, counts: &[usize], repetitions: usize) -> Vec<SweepRow> {
    let mut state = SweepState::new(config, seed, counts, repetitions);
    run_sweep(&mut state, &std::sync::atomic::AtomicBool::new(false), |_| {});
    sweep_rows(&state)
}

/// The sweep as CSV.
pub fn sweep_csv(rows: &[SweepRow]) -> String {
    let mut s = String::from(
        "pairs,repetitions,error_mm_mean,error_mm_sd,error_mrad_mean,error_mrad_sd,residual_mm_mean,collection_s_mean,predicted_mm_mean,refused\n",
    );
    for r in rows {
        s += &format!(
            "{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.3},{:.4},{}\n",
            r.pairs,
            r.repetitions,
            r.error_mm_mean,
            r.error_mm_sd,
            r.error_mrad_mean,
            r.error_mrad_sd,
            r.residual_mm_mean,
            r.collection_s_mean,
            r.predicted_mm_mean,
            r.refused
        );
    }
    s
}

/// The sweep as a chart.
pub fn sweep_png(rows: &[SweepRow], repetitions: usize) -> Result<Vec<u8>, String> {
    let series = |name: &str, colour, f: fn(&SweepRow) -> (f64, f64)| Series {
        name: name.into(),
        colour,
        points: rows.iter().map(|r| Point { x: r.pairs as f64, y: f(r).0, err: f(r).1 }).collect(),
        joined: true,
    };
    LineChart {
        title: format!("Registration error against pairs ({repetitions} walks each, mean ± SD)"),
        x_label: "pose pairs".into(),
        y_label: "error (mm, mrad)".into(),
        series: vec![
            series("position (mm)", PALETTE[0], |r| (r.error_mm_mean, r.error_mm_sd)),
            series("angle (mrad)", PALETTE[1], |r| (r.error_mrad_mean, r.error_mrad_sd)),
            series("predicted position (mm)", PALETTE[2], |r| (r.predicted_mm_mean, 0.0)),
        ],
        width: 900,
        height: 540,
    }
    .render()
    .map(|img| img.to_png())
    .map_err(String::from)
}
