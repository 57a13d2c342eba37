//! The ceilings: `replay --mode hindsight-valve`'s schedule (the valve-only modes'), and
//! `hindsight-gantry`'s (the valve and the gantry).

use crate::{TrialSetup, run_to_end};
use holospray_assist::hindsight_mode::{HindsightSchedule, MotionProbePlugin, valve_problem};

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

/// The schedule of `replay --mode hindsight-gantry`: the better, in the particles, of the
/// valve-only ceiling's schedule (the gantry at centre, [`valve_schedule`]) and the search's
/// schedule on auto's gantry path (a replay under auto with [`MotionProbePlugin`] notes its
/// path). It is the best known for auto's freedom on this motion, not a search over gantry
/// paths. Returns it with whose it is (`at centre` or `on auto's path`) and its replayed MSE.
pub fn gantry_schedule(
    rec: &std::sync::Arc<holospray_record::Recording>,
) -> Result<(HindsightSchedule, &'static str, f64), String> {
    use holospray_assist::hindsight_mode::HindsightGantryPlugin;
    let (centre, _) = valve_schedule(rec)?;
    let mut probe = TrialSetup::replay(rec.clone(), Some("auto".into()))
        .and_then(|t| t.build_app_with(|g| g.add(MotionProbePlugin)))
        .map_err(|e| e.to_string())?;
    run_to_end(&mut probe);
    let Some((problem, steps)) = valve_problem(probe.world()) else {
        return Err("hindsight-gantry: this recording has nothing to schedule".into());
    };
    let (on_path, _) = schedule_of(probe.world(), problem, &steps)?;
    let mut best: Option<(HindsightSchedule, &'static str, f64)> = None;
    for (schedule, from) in [(centre, "at centre"), (on_path, "on auto's path")] {
        let mut app = TrialSetup::replay(rec.clone(), Some(HindsightGantryPlugin::NAME.into()))
            .and_then(|t| t.build_app_with(|g| g.add(HindsightGantryPlugin)))
            .map_err(|e| e.to_string())?;
        app.insert_resource(schedule.clone());
        run_to_end(&mut app);
        let mse = holospray::systems::trial_metrics(app.world()).mse_bbox;
        if best.as_ref().is_none_or(|b| mse < b.2) {
            best = Some((schedule, from, mse));
        }
    }
    best.ok_or_else(|| "hindsight-gantry: no schedule".into())
}
