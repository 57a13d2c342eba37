//! The ceiling of the valve-only modes: `replay --mode hindsight-valve`'s schedule.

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
    let manual = vec![true; steps.len()];
    let s = problem.solve(&manual);
    let open = steps.iter().zip(&s.open).filter(|(_, o)| **o).map(|(k, _)| *k).collect();
    let found = ScheduleFound {
        steps: steps.len(),
        objective: s.objective,
        manual: problem.objective(&manual),
        bound: s.bound,
        gap: s.gap(),
    };
    Ok((HindsightSchedule(open), found))
}
