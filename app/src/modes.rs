//! `holospray modes`: every registered assistance mode on the same simulated people's motion.
//!
//! For each study seed and each of its simulated participants, the participant's manual trial
//! of each pattern is run exactly as `holospray study` runs it (the same trial seed, so the
//! benchmark's manual rows are the study's), recorded, and replayed under every other mode the
//! app is built with (counterfactual replay: the same motion, trigger and stop, another mode
//! deciding the valve and the gantry). The ceilings that know the motion in advance are
//! replayed too (`hindsight-valve`: the search's schedule, or the schedule a causal valve-only
//! mode ran on the same motion when that scores better in the particles, as
//! [`BenchRow::schedule_from`] says; `hindsight-gantry`: the best of that, the gantry search
//! (started from it and from the gantry modes' own schedules), and any causal mode's own
//! schedule). Each mode's MSE in the target box, 10→90 % time of the
//! final score and liquid used are averaged per seed, then over seeds with a 95 % confidence
//! interval (Student's t over the seeds' means); a mode's efficiency is
//! `(MSE_manual − MSE_mode) / (MSE_manual − MSE_ceiling)` per seed, the ceiling being the
//! non-causal mode of the same freedom ([`Freedom`]).
//!
//! A third-party mode is benchmarked by adding its plugin with the `edit` of [`run_bench`] (the
//! way [`crate::TrialSetup::build_app_with`] adds any plugin).

use crate::shard::Shard;
use crate::study::{self, MODES, TrialSpec};
use crate::{Scene, TrialSetup, load_scene, run_to_end};
use bevy::app::PluginGroupBuilder;
use holospray::components::{AssistModeInfo, AssistRegistry, Freedom, TrialMetrics};
use holospray::config::Config;
use holospray::domain::mask::BUILTIN_PATTERNS;
use holospray::domain::stats::mean_ci95;
use holospray_assist::hindsight_mode::{
    GANTRY_CELL_M, HindsightGantryPlugin, HindsightSchedule, HindsightValvePlugin,
    MotionProbePlugin, ValveLog, ValveLogPlugin, gantry_problem,
};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// Changes the plugin group of every trial and replay (a third-party mode's plugin added).
pub type Edit = dyn Fn(PluginGroupBuilder) -> PluginGroupBuilder + Sync;

/// What a benchmark runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchPlan {
    /// Study seeds (each its own sample of simulated people).
    pub seeds: Vec<u64>,
    /// Simulated participants per seed.
    pub participants: u32,
    /// Only the participants this shard owns ([`Shard::owns`]).
    pub shard: Option<Shard>,
}

/// One participant's manual motion on one pattern: the unit of work (one recording, replayed
/// under every mode).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BenchItem {
    pub seed: u64,
    pub participant: u32,
    /// Index into [`BUILTIN_PATTERNS`].
    pub pattern: usize,
}

impl BenchPlan {
    /// The items, in a fixed order (seed, participant, pattern).
    #[must_use]
    pub fn items(&self) -> Vec<BenchItem> {
        let mut out = Vec::new();
        for &seed in &self.seeds {
            for participant in 0..self.participants {
                if self.shard.is_some_and(|s| !s.owns(participant)) {
                    continue;
                }
                for pattern in 0..BUILTIN_PATTERNS.len() {
                    out.push(BenchItem { seed, participant, pattern });
                }
            }
        }
        out
    }
}

/// One mode on one participant's motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchRow {
    pub seed: u64,
    /// 1-based, as in the study's files.
    pub participant: u32,
    pub pattern: String,
    pub mode: String,
    pub mse_bbox: f64,
    /// 10→90 % of the final score, s (`None` when the final score is not positive).
    pub time_10_90_s: Option<f64>,
    /// Liquid the valve let out, mL.
    pub liquid_ml: f64,
    pub duration_s: f64,
    /// A ceiling's row: whose schedule it is — `search` (hindsight-valve's search),
    /// `hindsight-valve (…)` (that row's schedule, in hindsight-gantry's row), `gantry search`,
    /// or the causal mode whose own schedule scored better in the particles; empty for other
    /// modes.
    pub schedule_from: String,
}

impl BenchRow {
    fn of(item: &BenchItem, mode: &str, m: &TrialMetrics) -> Self {
        Self {
            seed: item.seed,
            participant: item.participant + 1,
            pattern: BUILTIN_PATTERNS[item.pattern].to_string(),
            mode: mode.to_string(),
            mse_bbox: m.mse_bbox,
            time_10_90_s: m.time_10_90_final_score_s,
            liquid_ml: m.volume_emitted_ml,
            duration_s: m.duration_s,
            schedule_from: String::new(),
        }
    }
}

/// The modes a benchmark runs: every mode registered in the trial's app with `edit` applied,
/// and the ceilings (`hindsight-valve`, `hindsight-gantry`), in registration order.
pub fn bench_modes(config: &Config, edit: &Edit) -> Result<Vec<AssistModeInfo>, String> {
    let scene = load_scene(config).map_err(|e| e.to_string())?;
    let app = TrialSetup::new(config, &scene, crate::Source::participant(0))
        .build_app_with(|g| edit(g).add(HindsightValvePlugin).add(HindsightGantryPlugin))
        .map_err(|e| e.to_string())?;
    let modes = app.world().resource::<AssistRegistry>().modes.clone();
    if !modes.iter().any(|m| m.name == "manual") {
        return Err("the benchmark replays manual motions: the app needs the manual mode".into());
    }
    Ok(modes)
}

/// The manual trial of `item`, exactly as `holospray study` runs it.
fn manual_spec(item: &BenchItem, participants: u32) -> TrialSpec {
    study::plan(participants, item.seed, &MODES)
        .into_iter()
        .find(|s| {
            s.participant == item.participant
                && s.mode == "manual"
                && s.pattern == BUILTIN_PATTERNS[item.pattern]
        })
        .expect("every participant has a manual trial of every pattern")
}

/// Runs one item: the manual trial (recorded into `work`, read back, deleted), then a replay
/// under each other mode.
fn run_item(
    base: &Config,
    scene: &Scene,
    item: &BenchItem,
    participants: u32,
    modes: &[AssistModeInfo],
    edit: &Edit,
    work: &Path,
) -> Result<Vec<BenchRow>, String> {
    let spec = manual_spec(item, participants);
    let dir = work.join(format!("s{}", item.seed));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let path = dir.join(study::recording_name(&spec));
    let mut c = base.clone();
    c.sim.seed = spec.seed;
    c.assist.mode = "manual".into();
    c.target.pattern = spec.pattern.clone();
    let mover = crate::Mover::Participant { index: spec.participant, traits_seed: Some(item.seed) };
    let source = crate::Source::Simulated {
        mover,
        headset: crate::SimHeadset::None,
        robot: crate::Actuator::Model,
    };
    let probes = |g: PluginGroupBuilder| edit(g).add(ValveLogPlugin).add(MotionProbePlugin);
    let mut app = TrialSetup::new(&c, scene, source)
        .recorded(Some(path.clone()))
        .build_app_with(probes)
        .map_err(|e| e.to_string())?;
    run_to_end(&mut app);
    if let Some(e) = crate::recording_error(&app) {
        return Err(format!("{}: {e}", path.display()));
    }
    let manual = holospray::systems::trial_metrics(app.world());
    let manual_log = app.world().resource::<ValveLog>().0.clone();
    // The valve search on manual's path, and the gantry search's problem (the same spray
    // model's columns where the gantry stays at centre).
    let gantry_search = gantry_problem(app.world(), GANTRY_CELL_M);
    let manual_search = match &gantry_search {
        Some(gs) => {
            Some(crate::hindsight::schedule_of(app.world(), gs.valve.clone(), &gs.steps)?.0)
        }
        None => None,
    };
    drop(app);
    let rec = holospray_record::Recording::open(&path);
    let _ = std::fs::remove_file(&path);
    let rec = Arc::new(rec.map_err(|e| format!("{}: {e}", path.display()))?);
    // One replay of the recording under `mode` (a ceiling following `schedule`): its metrics,
    // and its valve and gantry as they ran.
    let replay = |mode: &str, schedule: Option<HindsightSchedule>| {
        let mut app = TrialSetup::replay(rec.clone(), Some(mode.to_string()))
            .and_then(|t| {
                t.build_app_with(|g| probes(g).add(HindsightValvePlugin).add(HindsightGantryPlugin))
            })
            .map_err(|e| e.to_string())?;
        if let Some(s) = schedule {
            app.insert_resource(s);
        }
        run_to_end(&mut app);
        let log = app.world().resource::<ValveLog>().0.clone();
        Ok::<_, String>((holospray::systems::trial_metrics(app.world()), log))
    };
    let mut ran: Vec<Option<BenchRow>> = vec![None; modes.len()];
    // What each causal mode ran (its MSE and schedule): the ceilings' further candidates.
    let mut own: Vec<(String, Freedom, f64, HindsightSchedule)> = Vec::new();
    for (i, m) in modes.iter().enumerate().filter(|(_, m)| m.causal) {
        let (metrics, log) = if m.name == "manual" {
            (manual.clone(), manual_log.clone())
        } else {
            replay(&m.name, None)?
        };
        own.push((m.name.clone(), m.freedom, metrics.mse_bbox, log));
        ran[i] = Some(BenchRow::of(item, &m.name, &metrics));
    }
    // The valve-only ceiling: the search on the centre path, or a valve-only mode's own
    // schedule when it scores better.
    let mut valve_best: Option<(TrialMetrics, String)> = None;
    if let Some(i) = modes.iter().position(|m| m.name == HindsightValvePlugin::NAME) {
        let name = HindsightValvePlugin::NAME;
        let Some(found) = manual_search.clone() else {
            return Err("hindsight-valve: this motion has nothing to schedule (no target, or the \
                        trigger never held)"
                .into());
        };
        let (mut best, _) = replay(name, Some(found))?;
        let mut from = "search".to_string();
        for (who, _, mse, log) in own.iter().filter(|o| o.1 == Freedom::Valve) {
            if *mse < best.mse_bbox {
                let (metrics, _) = replay(name, Some(log.clone()))?;
                if metrics.mse_bbox < best.mse_bbox {
                    best = metrics;
                    from.clone_from(who);
                }
            }
        }
        ran[i] = Some(BenchRow { schedule_from: from.clone(), ..BenchRow::of(item, name, &best) });
        valve_best = Some((best, from));
    }
    // The ceiling of the valve and the gantry: the gantry search, the valve-only ceiling (the
    // centre path), or any causal mode's own schedule when it scores better.
    if let Some(i) = modes.iter().position(|m| m.name == HindsightGantryPlugin::NAME) {
        let name = HindsightGantryPlugin::NAME;
        let mut best: Option<(TrialMetrics, String)> =
            valve_best.map(|(m, from)| (m, format!("hindsight-valve ({from})")));
        // The gantry search, from the valve search's schedule and the gantry modes' own, its
        // valve searched again on the path its set-points make.
        if let Some(gs) = &gantry_search {
            let mut starts: Vec<HindsightSchedule> = manual_search.iter().cloned().collect();
            starts
                .extend(own.iter().filter(|o| o.1 == Freedom::ValveAndGantry).map(|o| o.3.clone()));
            let (planned, _) = crate::hindsight::gantry_search(gs, &starts, false);
            let (metrics, _) = replay(name, Some(planned))?;
            if best.as_ref().is_none_or(|b| metrics.mse_bbox < b.0.mse_bbox) {
                best = Some((metrics, "gantry search".into()));
            }
        }
        for (who, _, mse, log) in &own {
            if best.as_ref().is_none_or(|b| *mse < b.0.mse_bbox) {
                let (metrics, _) = replay(name, Some(log.clone()))?;
                if best.as_ref().is_none_or(|b| metrics.mse_bbox < b.0.mse_bbox) {
                    best = Some((metrics, who.clone()));
                }
            }
        }
        if let Some((m, from)) = best {
            ran[i] = Some(BenchRow { schedule_from: from, ..BenchRow::of(item, name, &m) });
        }
    }
    let rows = ran.into_iter().flatten().collect();
    Ok(rows)
}

/// Runs the plan on `threads` threads (recordings in `work`, each deleted once replayed),
/// calling `progress(done, total)` from the calling thread as items finish. After Ctrl-C
/// ([`crate::INTERRUPTED`]) no new item starts; the rows of the finished ones are returned
/// with `false` (not complete). Rows come in the plan's order whatever the threads did.
pub fn run_bench(
    base: &Config,
    plan: &BenchPlan,
    threads: usize,
    work: &Path,
    edit: &Edit,
    mut progress: impl FnMut(usize, usize),
) -> Result<(Vec<AssistModeInfo>, Vec<BenchRow>, bool), String> {
    let modes = bench_modes(base, edit)?;
    let scenes = crate::pool::pattern_scenes(base)?;
    let items = plan.items();
    let results = crate::pool::run_jobs(
        items.len(),
        threads,
        |i| {
            let item = &items[i];
            run_item(base, &scenes[item.pattern], item, plan.participants, &modes, edit, work)
        },
        |d| progress(d, items.len()),
    );
    let mut rows = Vec::new();
    let mut complete = true;
    for r in results {
        match r {
            Some(Ok(r)) => rows.extend(r),
            Some(Err(e)) => return Err(e),
            None => complete = false,
        }
    }
    Ok((modes, rows, complete))
}

/// A mean over seeds with its 95 % confidence interval's half-width (`None` for one seed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    pub mean: f64,
    pub ci95: Option<f64>,
}

impl Estimate {
    fn of(per_seed: &[f64]) -> Self {
        let (mean, ci95) = mean_ci95(per_seed);
        Self { mean, ci95 }
    }

    /// `0.123 ± 0.004` (or the mean alone).
    #[must_use]
    pub fn show(&self, decimals: usize) -> String {
        match self.ci95 {
            Some(h) => format!("{:.*} ± {:.*}", decimals, self.mean, decimals, h),
            None => format!("{:.*}", decimals, self.mean),
        }
    }
}

/// One mode on one pattern (or `all` of them) over the benchmark.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModeSummary {
    pub pattern: String,
    pub mode: String,
    pub causal: bool,
    pub seeds: usize,
    pub trials: usize,
    pub mse: Estimate,
    /// Over the seeds' means of the trials where it is defined.
    pub time_10_90_s: Option<Estimate>,
    pub liquid_ml: Estimate,
    /// Against [`Self::ceiling`]; `None` for a ceiling itself, or with no ceiling of this
    /// mode's freedom in the benchmark.
    pub efficiency: Option<Estimate>,
    pub ceiling: Option<String>,
}

/// The non-causal mode a mode of `freedom` is measured against.
fn ceiling_of(modes: &[AssistModeInfo], freedom: Freedom) -> Option<&AssistModeInfo> {
    modes.iter().find(|m| !m.causal && m.freedom == freedom)
}

/// The summary: per pattern and over all patterns (`all`), per mode in registration order.
#[must_use]
pub fn summarise(modes: &[AssistModeInfo], rows: &[BenchRow]) -> Vec<ModeSummary> {
    let mut seeds: Vec<u64> = rows.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let mut groups: Vec<Option<&str>> = BUILTIN_PATTERNS.iter().map(|p| Some(*p)).collect();
    groups.push(None);
    let mut out = Vec::new();
    for group in groups {
        let of = |mode: &str, seed: u64| -> Vec<&BenchRow> {
            rows.iter()
                .filter(|r| r.mode == mode && r.seed == seed)
                .filter(|r| group.is_none_or(|p| r.pattern == p))
                .collect()
        };
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let seed_means = |mode: &str, f: &dyn Fn(&BenchRow) -> Option<f64>| -> Vec<f64> {
            seeds
                .iter()
                .filter_map(|&s| {
                    let v: Vec<f64> = of(mode, s).into_iter().filter_map(f).collect();
                    (!v.is_empty()).then(|| mean(&v))
                })
                .collect()
        };
        let mse = |mode: &str| seed_means(mode, &|r| Some(r.mse_bbox));
        for m in modes {
            let trials: usize = seeds.iter().map(|&s| of(&m.name, s).len()).sum();
            if trials == 0 {
                continue;
            }
            let ceiling = if m.causal { ceiling_of(modes, m.freedom) } else { None };
            let efficiency = ceiling.and_then(|c| {
                let (manual, mode, top) = (mse("manual"), mse(&m.name), mse(&c.name));
                let per_seed: Vec<f64> = manual
                    .iter()
                    .zip(&mode)
                    .zip(&top)
                    .filter(|((a, _), c)| (*a - *c).abs() > 1e-12)
                    .map(|((a, b), c)| (a - b) / (a - c))
                    .collect();
                (per_seed.len() == manual.len() && !per_seed.is_empty())
                    .then(|| Estimate::of(&per_seed))
            });
            let time = seed_means(&m.name, &|r| r.time_10_90_s);
            out.push(ModeSummary {
                pattern: group.unwrap_or("all").to_string(),
                mode: m.name.clone(),
                causal: m.causal,
                seeds: seeds.len(),
                trials,
                mse: Estimate::of(&mse(&m.name)),
                time_10_90_s: (!time.is_empty()).then(|| Estimate::of(&time)),
                liquid_ml: Estimate::of(&seed_means(&m.name, &|r| Some(r.liquid_ml))),
                efficiency,
                ceiling: ceiling.map(|c| c.name.clone()),
            });
        }
    }
    out
}

/// `modes.csv`: one row per mode and trial.
#[must_use]
pub fn rows_csv(rows: &[BenchRow]) -> String {
    let mut s = String::from(
        "seed,participant,pattern,mode,mse_bbox,time_10_90_final_score_s,liquid_ml,duration_s,\
         schedule_from\n",
    );
    for r in rows {
        s += &format!(
            "{},{},{},{},{},{},{},{},{}\n",
            r.seed,
            r.participant,
            r.pattern,
            r.mode,
            r.mse_bbox,
            r.time_10_90_s.map_or(String::new(), |t| t.to_string()),
            r.liquid_ml,
            r.duration_s,
            r.schedule_from
        );
    }
    s
}

/// `summary.csv`: the summary, one row per pattern and mode.
#[must_use]
pub fn summary_csv(summary: &[ModeSummary]) -> String {
    let opt = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v}"));
    let mut s = String::from(
        "pattern,mode,causal,seeds,trials,mse_mean,mse_ci95,time_10_90_s_mean,time_10_90_s_ci95,\
         liquid_ml_mean,liquid_ml_ci95,efficiency_mean,efficiency_ci95,ceiling\n",
    );
    for m in summary {
        s += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            m.pattern,
            m.mode,
            m.causal,
            m.seeds,
            m.trials,
            m.mse.mean,
            opt(m.mse.ci95),
            opt(m.time_10_90_s.map(|t| t.mean)),
            opt(m.time_10_90_s.and_then(|t| t.ci95)),
            m.liquid_ml.mean,
            opt(m.liquid_ml.ci95),
            opt(m.efficiency.map(|e| e.mean)),
            opt(m.efficiency.and_then(|e| e.ci95)),
            m.ceiling.as_deref().unwrap_or("")
        );
    }
    s
}

/// The summary as a Markdown table (what the assist crate's docs show).
#[must_use]
pub fn summary_table(summary: &[ModeSummary]) -> String {
    let mut s = String::from(
        "| pattern | mode | MSE in the target box | 10→90 % s | liquid mL | efficiency |\n\
         |---|---|---|---|---|---|\n",
    );
    for m in summary {
        let eff = match (&m.efficiency, &m.ceiling, m.causal) {
            _ if m.mode == "manual" => "the baseline".into(),
            (Some(e), Some(c), _) => format!("{} (of {c})", e.show(2)),
            (_, _, false) => "the ceiling".into(),
            _ => "no ceiling of its freedom".into(),
        };
        s += &format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            m.pattern,
            m.mode,
            m.mse.show(4),
            m.time_10_90_s.map_or("—".into(), |t| t.show(1)),
            m.liquid_ml.show(1),
            eff
        );
    }
    s
}

/// The figure: each mode's MSE on a motion as a fraction of manual's on the same motion, by
/// pattern (box plots; manual's own MSE spreads over two orders of magnitude, the ratio does
/// not).
pub fn figure(modes: &[AssistModeInfo], rows: &[BenchRow]) -> Result<Vec<u8>, String> {
    use holospray::domain::figure::{BoxChart, Boxes, PALETTE};
    let mut seeds: Vec<u64> = rows.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let seeds_text = match seeds.as_slice() {
        [one] => format!("seed {one}"),
        many => format!("seeds {}–{}", many[0], many[many.len() - 1]),
    };
    let manual = |r: &BenchRow| {
        rows.iter()
            .find(|m| {
                m.mode == "manual"
                    && m.seed == r.seed
                    && m.participant == r.participant
                    && m.pattern == r.pattern
            })
            .map(|m| m.mse_bbox)
            .filter(|m| *m > 0.0)
    };
    BoxChart {
        title: format!(
            "MSE in the target box as a fraction of manual's on the same motion ({seeds_text})"
        ),
        y_label: "MSE / manual's MSE".into(),
        groups: BUILTIN_PATTERNS.iter().map(|p| p.to_string()).collect(),
        series: modes
            .iter()
            .filter(|m| m.name != "manual" && rows.iter().any(|r| r.mode == m.name))
            .enumerate()
            .map(|(i, m)| Boxes {
                name: m.name.clone(),
                colour: PALETTE[(i + 1) % PALETTE.len()],
                values: BUILTIN_PATTERNS
                    .iter()
                    .map(|p| {
                        rows.iter()
                            .filter(|r| r.mode == m.name && r.pattern == *p)
                            .filter_map(|r| manual(r).map(|d| r.mse_bbox / d))
                            .collect()
                    })
                    .collect(),
            })
            .collect(),
        y_range: None,
        width: 900,
        height: 520,
    }
    .render()
    .map(|img| img.to_png())
    .map_err(String::from)
}
