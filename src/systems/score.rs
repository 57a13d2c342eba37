//! `Score`: the task metrics by difference, the score series, the trial's phase; and the final
//! metrics of a trial computed from scratch.

use crate::components::*;
use crate::domain::metrics::{TimeBasis, summarise};
use crate::domain::reward::{is_covered, reward, squared_error, task_score};
use bevy::prelude::*;

/// Copies the changed texels' doses into the [`DoseMirror`].
pub fn update_dose_mirror(
    mut mirror: ResMut<DoseMirror>,
    mut changed: MessageReader<DosesChanged>,
    texels: Query<(&Texel, &Dose)>,
) {
    for &entity in changed.read().flat_map(|m| &m.texels) {
        if let Ok((t, d)) = texels.get(entity)
            && let Some(slot) = mirror.0.get_mut(t.index as usize)
        {
            *slot = d.0;
        }
    }
}

/// A paused running trial's step is not the trial's time: counted, first in `Score` (after
/// every source has had its say this step).
pub fn count_paused_time(mut state: ResMut<TrialState>) {
    if state.paused && state.phase == TrialPhase::Running {
        state.paused_steps += 1;
    }
}

/// Updates each changed texel's reward, error and coverage, and the sums by the difference
/// (a texel reported twice in a step is simply updated twice: the second difference is zero);
/// appends this step's point to the score series.
pub fn update_task_score(
    clock: Res<TrialClock>,
    state: Res<TrialState>,
    pattern: Res<TargetPattern>,
    mut score: ResMut<TaskScore>,
    mut changed: MessageReader<DosesChanged>,
    mut texels: Query<(&Dose, &TargetDose, &mut TexelScore)>,
) {
    let t_dose = pattern.dose;
    let (mut dr, mut dse, mut dcov) = (0.0f64, 0.0f64, 0i64);
    for &entity in changed.read().flat_map(|m| &m.texels) {
        let Ok((dose, target, mut ts)) = texels.get_mut(entity) else { continue };
        let is_target = target.0 > 0.0;
        let r = reward(dose.0, is_target, t_dose);
        let se = squared_error(dose.0, is_target, t_dose);
        let cov = is_covered(dose.0, is_target, t_dose);
        dr += (r - ts.reward) as f64;
        if ts.in_bbox {
            dse += (se - ts.squared_error) as f64;
        }
        dcov += cov as i64 - ts.covered as i64;
        ts.reward = r;
        ts.squared_error = se;
        ts.covered = cov;
    }
    score.reward_sum += dr;
    score.squared_error_sum += dse;
    score.n_covered = (score.n_covered as i64 + dcov) as usize;
    let sample = ScoreSample {
        t: state.scored_t(&clock),
        score: task_score(score.reward_sum, score.n_target),
        coverage: if score.n_target == 0 {
            0.0
        } else {
            score.n_covered as f64 / score.n_target as f64
        },
        mse_bbox: if score.n_bbox == 0 {
            0.0
        } else {
            score.squared_error_sum / score.n_bbox as f64
        },
    };
    score.series.push(sample);
}

/// Running → Draining on a stop request or at the longest trial; Draining → Finished when no
/// particle is left in flight.
pub fn update_trial_phase(
    clock: Res<TrialClock>,
    config: Res<RunConfig>,
    ledger: Res<VolumeLedger>,
    mut state: ResMut<TrialState>,
) {
    let t = clock.t();
    let scored = state.scored_t(&clock);
    match state.phase {
        TrialPhase::Running => {
            let reason = state.stop_request.take().or_else(|| {
                (scored + 0.5 * clock.dt >= config.0.sim.max_duration_s)
                    .then_some(StopReason::MaxDuration)
            });
            if let Some(reason) = reason {
                state.phase = TrialPhase::Draining;
                state.stop_reason = Some(reason);
                state.t_stop = Some(t);
            }
        }
        TrialPhase::Draining => {
            let in_flight =
                ledger.particles_emitted - ledger.particles_landed - ledger.particles_missed;
            if in_flight == 0 {
                state.phase = TrialPhase::Finished;
            }
        }
        TrialPhase::Finished => {}
    }
}

/// The trial's metrics, computed from scratch from the texels (in atlas order), the ledger and
/// the score series.
pub fn trial_metrics(world: &World) -> TrialMetrics {
    let surface = world.resource::<MannequinSurface>().0.clone();
    let pattern = world.resource::<TargetPattern>();
    let index = world.resource::<TexelIndex>();
    let score = world.resource::<TaskScore>();
    let ledger = world.resource::<VolumeLedger>();
    let state = world.resource::<TrialState>();
    let clock = world.resource::<TrialClock>();
    let t_dose = pattern.dose;
    let doses: Vec<f32> =
        index.entities.iter().map(|&e| world.get::<Dose>(e).map_or(0.0, |d| d.0)).collect();
    let summary = summarise(&surface.atlas, &pattern.is_target, &doses, t_dose, score.bbox);
    let series: Vec<(f64, f64, f64)> =
        score.series.for_times().map(|s| (s.t, s.score, s.coverage)).collect();
    let mut on_target = 0.0f64;
    let (mut over_non, mut over_target) = (0usize, 0usize);
    for ((t, &is_target), &d) in surface.atlas.texels.iter().zip(&pattern.is_target).zip(&doses) {
        if is_target {
            on_target += d as f64 * t.area as f64;
            over_target += (d > 1.5 * t_dose) as usize;
        } else {
            over_non += (d > 0.5 * t_dose) as usize;
        }
    }
    let dropouts = {
        let mut q = world.try_query::<&Tracking>().expect("Tracking is registered");
        q.iter(world).map(|t| t.dropouts).sum()
    };
    TrialMetrics {
        score: summary.score,
        mse_bbox: summary.mse_bbox,
        time_10_90_final_score_s: TimeBasis::FinalScore.time(&series),
        time_10_90_max_score_s: TimeBasis::MaxScore.time(&series),
        time_10_90_final_coverage_s: TimeBasis::FinalCoverage.time(&series),
        coverage: summary.coverage,
        volume_emitted_ml: ledger.emitted,
        volume_deposited_ml: ledger.deposited,
        volume_missed_ml: ledger.missed,
        volume_airborne_ml: ledger.airborne,
        volume_on_target_ml: on_target,
        duration_s: state.t_stop.unwrap_or(clock.t()) - state.paused_s(clock),
        spray_time_s: ledger.valve_open_s,
        stop_reason: state.stop_reason,
        n_target_texels: summary.n_target,
        n_bbox_texels: summary.n_bbox,
        n_texels: doses.len(),
        n_overdosed_nontarget: over_non,
        n_overdosed_target: over_target,
        particles_emitted: ledger.particles_emitted,
        particles_landed: ledger.particles_landed,
        particles_missed: ledger.particles_missed,
        particles_unmapped: ledger.particles_unmapped,
        mocap_dropouts: dropouts,
        paused_s: state.paused_s(clock),
    }
}
