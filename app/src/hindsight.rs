//! The ceilings: `replay --mode hindsight-valve`'s schedule (the valve-only modes'), and
//! `hindsight-gantry`'s (the valve and the gantry).

use crate::{TrialSetup, run_to_end};
use holospray_assist::hindsight_mode::{
    GANTRY_CELL_M, GantrySearch, HindsightSchedule, MotionProbePlugin, ValveLog, ValveLogPlugin,
    gantry_problem, valve_problem,
};

/// What the schedule's search found, in the spray model's prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScheduleFound {
    /// Steps on which the valve could open.
    pub steps: usize,
    /// The predicted final MSE in the target box: of the schedule, of manual's (open on every
    /// step it could), and the bound no schedule goes below, with the schedule's gap to it (a
    /// fraction of its MSE).
    pub objective: f64,
    pub manual: f64,
    pub bound: f64,
    pub gap: f64,
}

/// The valve schedule of `replay --mode hindsight-valve`: a first replay of the recording under
/// manual notes each step's nozzle frame and whether the valve may open
/// ([`MotionProbePlugin`]); the schedule with the least predicted final MSE in the target box is
/// found from there ([`holospray_assist::hindsight::ValveProblem`], from manual's schedule and
/// from the relaxation's).
pub fn valve_schedule(
    rec: &std::sync::Arc<holospray_record::Recording>,
) -> Result<(HindsightSchedule, ScheduleFound), String> {
    let mut probe = TrialSetup::replay(rec.clone(), Some("manual".into()))
        .and_then(|t| t.build_app_with(|g| g.add(MotionProbePlugin)))
        .map_err(|e| e.to_string())?;
    run_to_end(&mut probe);
    let Some((problem, steps)) = valve_problem(probe.world()) else {
        return Err("hindsight-valve needs a pattern with target texels and a trial in which the \
                    valve could open (the trigger held): this recording has nothing to schedule"
            .into());
    };
    schedule_of(probe.world(), problem, &steps)
}

/// The schedule the search finds for a probed replay's motion and gantry path (the world after
/// a replay with [`MotionProbePlugin`], and its [`valve_problem`]): the valve's open steps, and
/// the gantry at each step where the probe saw it (so the path is followed exactly).
pub fn schedule_of(
    world: &bevy::prelude::World,
    problem: holospray_assist::hindsight::ValveProblem,
    steps: &[u64],
) -> Result<(HindsightSchedule, ScheduleFound), String> {
    let manual = vec![true; steps.len()];
    let s = problem.solve(&manual);
    let open = steps.iter().zip(&s.open).filter(|(_, o)| **o).map(|(k, _)| *k).collect();
    let probe = world.resource::<holospray_assist::hindsight_mode::MotionProbe>();
    let gantry = probe.0.iter().map(|p| (p.step, p.offset)).collect();
    let found = ScheduleFound {
        steps: steps.len(),
        objective: s.objective,
        manual: problem.objective(&manual),
        bound: s.bound,
        gap: s.gap(),
    };
    Ok((HindsightSchedule { open, gantry }, found))
}

/// What the gantry search found on a motion, in the spray model's prediction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GantryFound {
    /// The search's own problem (the grid, a valve per block, the planner's coarser spray
    /// model): its plan's predicted final MSE, and the bound no plan of that problem goes below
    /// (NaN when not asked for). `exact`: the plan's set-points on the path they make, with the
    /// valve searched again per step by the full spray model.
    pub objective: f64,
    pub exact: f64,
    pub bound: f64,
}

/// Frank–Wolfe iterations of the gantry search's bound.
const BOUND_ITERATIONS: usize = 200;

/// The gantry search on a probed motion ([`gantry_problem`] of it, and the schedules of modes
/// that ran on it as further starts), as a schedule of set-points and valve; with the bound
/// when `with_bound`. The schedule's set-points are the plan's cells; its valve is searched again
/// on the path the core's limits make of them ([`GantrySearch::exact`]).
pub fn gantry_search(
    search: &GantrySearch,
    starts: &[HindsightSchedule],
    with_bound: bool,
) -> (HindsightSchedule, GantryFound) {
    let inits: Vec<_> = starts.iter().map(|s| search.start_of(s)).collect();
    let plan = search.problem.solve(&inits);
    let bound = if with_bound {
        search.problem.bound(BOUND_ITERATIONS).0.min(plan.objective)
    } else {
        f64::NAN
    };
    let (schedule, exact) = search.exact(&search.schedule(&plan));
    (schedule, GantryFound { objective: plan.objective, exact, bound })
}

/// The ceiling of the gantry modes on one recording ([`gantry_schedule`]).
#[derive(Debug, Clone)]
pub struct GantryCeiling {
    /// The best schedule, whose it is, and its replayed MSE.
    pub schedule: HindsightSchedule,
    pub from: &'static str,
    pub mse: f64,
    /// Every candidate's replayed MSE.
    pub candidates: Vec<(&'static str, f64)>,
    /// What the gantry search predicted, with its bound.
    pub found: GantryFound,
}

/// The schedule of `replay --mode hindsight-gantry`: the best, in the particles, of the
/// valve-only ceiling's schedule (the gantry at centre, [`valve_schedule`]), auto's own as it
/// ran on the motion ([`ValveLogPlugin`]), and the gantry search ([`gantry_search`], from
/// those two, the constant paths and its bound's best vertex).
pub fn gantry_schedule(
    rec: &std::sync::Arc<holospray_record::Recording>,
) -> Result<GantryCeiling, String> {
    use holospray_assist::hindsight_mode::HindsightGantryPlugin;
    let nothing = "hindsight-gantry: this recording has nothing to schedule (no target, or the \
                   trigger never held)";
    let mut manual = TrialSetup::replay(rec.clone(), Some("manual".into()))
        .and_then(|t| t.build_app_with(|g| g.add(MotionProbePlugin)))
        .map_err(|e| e.to_string())?;
    run_to_end(&mut manual);
    let search = gantry_problem(manual.world(), GANTRY_CELL_M).ok_or(nothing)?;
    let (centre, _) = schedule_of(manual.world(), search.valve.clone(), &search.steps)?;
    drop(manual);
    // auto as it ran on this motion: a start of the search, and a candidate.
    let mut auto = TrialSetup::replay(rec.clone(), Some("auto".into()))
        .and_then(|t| t.build_app_with(|g| g.add(ValveLogPlugin)))
        .map_err(|e| e.to_string())?;
    run_to_end(&mut auto);
    let auto_mse = holospray::systems::trial_metrics(auto.world()).mse_bbox;
    let own = auto.world().resource::<ValveLog>().0.clone();
    drop(auto);
    let (searched, found) = gantry_search(&search, &[centre.clone(), own.clone()], true);
    let mut best: Option<(HindsightSchedule, &'static str, f64)> = None;
    let mut candidates = Vec::new();
    for (schedule, from) in
        [(centre, "hindsight-valve's"), (own, "auto's own"), (searched, "the gantry search's")]
    {
        let mse = if from == "auto's own" {
            auto_mse
        } else {
            let mut app = TrialSetup::replay(rec.clone(), Some(HindsightGantryPlugin::NAME.into()))
                .and_then(|t| t.build_app_with(|g| g.add(HindsightGantryPlugin)))
                .map_err(|e| e.to_string())?;
            app.insert_resource(schedule.clone());
            run_to_end(&mut app);
            holospray::systems::trial_metrics(app.world()).mse_bbox
        };
        candidates.push((from, mse));
        if best.as_ref().is_none_or(|b| mse < b.2) {
            best = Some((schedule, from, mse));
        }
    }
    let (schedule, from, mse) = best.ok_or("hindsight-gantry: no schedule")?;
    Ok(GantryCeiling { schedule, from, mse, candidates, found })
}
