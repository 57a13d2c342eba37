//! The run: configuration, clock, state, volume ledger, score, and shared read-only scene data.

use crate::config::Config;
use crate::domain::metrics::Bbox;
use crate::domain::spray;
use crate::domain::surface::Surface;
use bevy::prelude::*;
use serde::Serialize;
use std::sync::Arc;

/// Who drove the trial: the participant's index, the seed of its traits, and the traits as JSON
/// (inserted by whichever source drives the robot: the simulated participant, a replay).
#[derive(Resource, Debug, Clone, Default, PartialEq)]
pub struct ParticipantInfo {
    pub index: u32,
    pub traits_seed: Option<u64>,
    pub traits: Option<serde_json::Value>,
}

/// The configuration of the run.
#[derive(Resource, Debug, Clone)]
pub struct RunConfig(pub Config);

/// The simulation clock: the step counter of the fixed timestep.
#[derive(Resource, Debug, Clone, Copy, PartialEq)]
pub struct TrialClock {
    /// Steps completed (the current step's index once `Ingest` has advanced it).
    pub step: u64,
    /// Step length, seconds.
    pub dt: f64,
}

impl TrialClock {
    /// Simulation time of the current step, seconds.
    pub fn t(&self) -> f64 {
        self.step as f64 * self.dt
    }
}

/// Where simulation time is on the wall clock, for live sources that stamp their reports'
/// arrivals with [`std::time::Instant`]s: updated by every step (in `IngestSystems::Clock`);
/// see [`WallAnchor`](crate::domain::clock_sync::WallAnchor).
#[derive(Resource, Debug, Clone)]
pub struct WallClock(pub crate::domain::clock_sync::WallAnchor);

impl Default for WallClock {
    fn default() -> Self {
        Self(crate::domain::clock_sync::WallAnchor::new(crate::domain::clock_sync::WALL_WINDOW_S))
    }
}

impl WallClock {
    /// The instant `at` on the simulation clock, seconds (none before the first step).
    #[must_use]
    pub fn sim_time(&self, at: std::time::Instant) -> Option<f64> {
        self.0.sim_time(at)
    }
}

/// A session's trial: its place among its participant's scored trials, `(number from 1, of)`
/// (set by the session that runs it; none for a trial run on its own).
#[derive(Resource, Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SessionTrial(pub Option<(usize, usize)>);

/// Tracking lost: since when the robot or the mannequin has been stale, and whether the trial
/// was paused for it (until the researcher resumes it).
#[derive(Resource, Debug, Clone, Default, PartialEq)]
pub struct TrackingWatch {
    /// Simulation time the current stale spell began (none while tracked).
    pub stale_since: Option<f64>,
    /// The trial is paused because tracking was lost.
    pub paused_trial: bool,
    /// Times the trial was paused for it.
    pub pauses: u32,
}

/// Why a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The participant saw no more reasonable progress to make.
    ParticipantDone,
    /// The configured longest trial was reached.
    MaxDuration,
    /// Stopped from outside (the operator, a test).
    Operator,
    /// The placement check placed its last target (`--placement`).
    PlacementDone,
}

impl StopReason {
    /// Every reason, in declaration order.
    pub const ALL: [StopReason; 4] =
        [Self::ParticipantDone, Self::MaxDuration, Self::Operator, Self::PlacementDone];

    /// Its name in the files (`trials.csv`, the recording's stop message, `metrics.json`).
    #[must_use]
    pub fn key(self) -> &'static str {
        match self {
            Self::ParticipantDone => "participant_done",
            Self::MaxDuration => "max_duration",
            Self::Operator => "operator",
            Self::PlacementDone => "placement_done",
        }
    }

    /// The reason named `key`, if any.
    #[must_use]
    pub fn from_key(key: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.key() == key)
    }

    /// What it means, for the terminal and the logs.
    #[must_use]
    pub fn describe(self) -> &'static str {
        match self {
            Self::ParticipantDone => "the participant saw no more progress to make",
            Self::MaxDuration => "the longest trial was reached",
            Self::Operator => "stopped by the operator",
            Self::PlacementDone => "the placement check placed its last target",
        }
    }
}

/// Where the trial is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialPhase {
    /// Spraying allowed.
    Running,
    /// Stopped: the valve is shut and the particles still in flight land.
    Draining,
    /// Nothing left in flight; the metrics are final.
    Finished,
}

/// The trial's state. Anyone may set `stop_request` and `paused`; the core acts on them in
/// `Score`.
#[derive(Resource, Debug, Clone, Copy, PartialEq)]
pub struct TrialState {
    pub phase: TrialPhase,
    pub stop_request: Option<StopReason>,
    pub stop_reason: Option<StopReason>,
    /// Simulation time at which spraying stopped.
    pub t_stop: Option<f64>,
    /// Paused by the researcher: the valve is shut and the trial's scored time stands still
    /// (the steps, the sources and the recording go on; the recording marks it).
    pub paused: bool,
    /// Steps spent paused while running.
    pub paused_steps: u64,
}

impl TrialState {
    /// The trial's own time at the end of `clock`'s current step: the steps not paused. The
    /// score series, the 10→90 % time, the longest trial and the duration count this time.
    #[must_use]
    pub fn scored_t(&self, clock: &TrialClock) -> f64 {
        clock.step.saturating_sub(self.paused_steps) as f64 * clock.dt
    }

    /// Time spent paused, seconds.
    #[must_use]
    pub fn paused_s(&self, clock: &TrialClock) -> f64 {
        self.paused_steps as f64 * clock.dt
    }
}

/// Where the liquid went, mL. Always `emitted = deposited + missed + airborne` (to rounding).
#[derive(Resource, Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct VolumeLedger {
    pub emitted: f64,
    pub deposited: f64,
    pub missed: f64,
    pub airborne: f64,
    pub particles_emitted: u64,
    pub particles_landed: u64,
    pub particles_missed: u64,
    /// Hits whose UV found no texel (zero on a mesh the atlas accepted); counted in `missed`.
    pub particles_unmapped: u64,
    /// Time the valve was open, seconds.
    pub valve_open_s: f64,
}

/// The running task metrics, updated by difference as texels change.
#[derive(Resource, Debug, Clone, Default)]
pub struct TaskScore {
    pub reward_sum: f64,
    pub n_target: usize,
    pub squared_error_sum: f64,
    pub n_bbox: usize,
    pub n_covered: usize,
    /// Atlas-space box around the target texels.
    pub bbox: Option<Bbox>,
    /// The steps' samples, kept as their readers need them: metrics.json's 10 a second, the
    /// 10 → 90 % times' records, the newest.
    pub series: ScoreSeries,
}

pub use crate::domain::metrics::{ScoreSample, ScoreSeries};

/// The mannequin's surface (mesh, BVH, atlas), shared read-only by deposition and prediction.
#[derive(Resource, Clone)]
pub struct MannequinSurface(pub Arc<Surface>);

/// The target pattern of the trial.
#[derive(Resource, Debug, Clone)]
pub struct TargetPattern {
    /// `area`, `strips`, `islands` or the mask file's path.
    pub name: String,
    /// Per atlas texel (same order as the atlas's texels): target or not.
    pub is_target: Vec<bool>,
    /// Target dose T, mL/m².
    pub dose: f32,
    /// Size of the source image when it was resampled to the atlas.
    pub resampled_from: Option<(u32, u32)>,
}

/// Every texel's dose in atlas order, a dense copy of the texels' [`crate::components::Dose`]
/// kept current in `Score` from [`crate::components::DosesChanged`]: for the systems that read
/// thousands of doses a frame (prediction, the simulated participant) without an entity look-up
/// each.
#[derive(Resource, Debug, Clone, Default)]
pub struct DoseMirror(pub Vec<f32>);

/// Atlas texel index → texel entity.
#[derive(Resource, Debug, Clone, Default)]
pub struct TexelIndex {
    pub entities: Vec<Entity>,
}

/// The deterministic twin of the spray used for prediction.
#[derive(Resource, Debug, Clone)]
pub struct SprayModel(pub spray::SprayModel);

/// The final metrics of a trial (what `metrics.json` holds besides the configuration).
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct TrialMetrics {
    pub score: f64,
    pub mse_bbox: f64,
    /// 10→90 % of the final score, s; `null` when the final score is not positive.
    #[serde(alias = "time_10_90_s")]
    pub time_10_90_final_score_s: Option<f64>,
    /// 10→90 % of the maximum score, s (the seed's fig. 6 caption); `null` when the score
    /// never rose above zero.
    #[serde(default)]
    pub time_10_90_max_score_s: Option<f64>,
    /// 10→90 % of the final coverage, s (the seed's text, §V-C); `null` when nothing ended
    /// covered.
    #[serde(default)]
    pub time_10_90_final_coverage_s: Option<f64>,
    pub coverage: f64,
    pub volume_emitted_ml: f64,
    pub volume_deposited_ml: f64,
    pub volume_missed_ml: f64,
    pub volume_airborne_ml: f64,
    /// Volume on target texels, mL.
    pub volume_on_target_ml: f64,
    pub duration_s: f64,
    pub spray_time_s: f64,
    pub stop_reason: Option<StopReason>,
    pub n_target_texels: usize,
    pub n_bbox_texels: usize,
    pub n_texels: usize,
    /// Non-target texels holding more than half the target dose.
    pub n_overdosed_nontarget: usize,
    /// Target texels holding more than 1.5 T.
    pub n_overdosed_target: usize,
    pub particles_emitted: u64,
    pub particles_landed: u64,
    pub particles_missed: u64,
    pub particles_unmapped: u64,
    pub mocap_dropouts: u32,
    /// Time paused by the researcher, seconds (not in `duration_s`; absent when none).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub paused_s: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// One number of [`TrialMetrics`], by name: the one list of them that the study's tables, its
/// figures and the replay's comparison read.
///
/// ```
/// use holospray::components::{Metric, TrialMetrics};
/// assert_eq!(Metric::MseBbox.key(), "mse_bbox");
/// assert_eq!(Metric::Score.column(), "final_score");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Metric {
    Score,
    MseBbox,
    Time10To90FinalScore,
    Time10To90MaxScore,
    Time10To90FinalCoverage,
    Coverage,
    VolumeEmitted,
    VolumeDeposited,
    VolumeOnTarget,
    Duration,
    SprayTime,
    OverdosedTarget,
    OverdosedNontarget,
}

impl Metric {
    /// Every metric, in the order `metrics.json` holds them.
    pub const ALL: [Metric; 13] = [
        Metric::Score,
        Metric::MseBbox,
        Metric::Time10To90FinalScore,
        Metric::Time10To90MaxScore,
        Metric::Time10To90FinalCoverage,
        Metric::Coverage,
        Metric::VolumeEmitted,
        Metric::VolumeDeposited,
        Metric::VolumeOnTarget,
        Metric::Duration,
        Metric::SprayTime,
        Metric::OverdosedTarget,
        Metric::OverdosedNontarget,
    ];

    /// The 10→90 % time on `basis`.
    #[must_use]
    pub const fn time_10_90(basis: crate::domain::metrics::TimeBasis) -> Self {
        use crate::domain::metrics::TimeBasis;
        match basis {
            TimeBasis::FinalScore => Metric::Time10To90FinalScore,
            TimeBasis::MaxScore => Metric::Time10To90MaxScore,
            TimeBasis::FinalCoverage => Metric::Time10To90FinalCoverage,
        }
    }

    /// Its key in `metrics.json` (the field of [`TrialMetrics`]).
    #[must_use]
    pub const fn key(self) -> &'static str {
        match self {
            Metric::Score => "score",
            Metric::MseBbox => "mse_bbox",
            Metric::Time10To90FinalScore => "time_10_90_final_score_s",
            Metric::Time10To90MaxScore => "time_10_90_max_score_s",
            Metric::Time10To90FinalCoverage => "time_10_90_final_coverage_s",
            Metric::Coverage => "coverage",
            Metric::VolumeEmitted => "volume_emitted_ml",
            Metric::VolumeDeposited => "volume_deposited_ml",
            Metric::VolumeOnTarget => "volume_on_target_ml",
            Metric::Duration => "duration_s",
            Metric::SprayTime => "spray_time_s",
            Metric::OverdosedTarget => "n_overdosed_target",
            Metric::OverdosedNontarget => "n_overdosed_nontarget",
        }
    }

    /// Its column in the study's `trials.csv` and `summary.csv`: the key, but `final_score`
    /// for the score (the score at the trial's end, not its maximum).
    #[must_use]
    pub const fn column(self) -> &'static str {
        match self {
            Metric::Score => "final_score",
            other => other.key(),
        }
    }

    /// Its value in `m`; `None` where the trial does not define it (no 10→90 % time of the
    /// final score without a positive final score).
    #[must_use]
    pub fn of(self, m: &TrialMetrics) -> Option<f64> {
        match self {
            Metric::Score => Some(m.score),
            Metric::MseBbox => Some(m.mse_bbox),
            Metric::Time10To90FinalScore => m.time_10_90_final_score_s,
            Metric::Time10To90MaxScore => m.time_10_90_max_score_s,
            Metric::Time10To90FinalCoverage => m.time_10_90_final_coverage_s,
            Metric::Coverage => Some(m.coverage),
            Metric::VolumeEmitted => Some(m.volume_emitted_ml),
            Metric::VolumeDeposited => Some(m.volume_deposited_ml),
            Metric::VolumeOnTarget => Some(m.volume_on_target_ml),
            Metric::Duration => Some(m.duration_s),
            Metric::SprayTime => Some(m.spray_time_s),
            Metric::OverdosedTarget => Some(m.n_overdosed_target as f64),
            Metric::OverdosedNontarget => Some(m.n_overdosed_nontarget as f64),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_metric_reads_the_field_its_key_names() {
        let m = TrialMetrics {
            score: 0.5,
            mse_bbox: 0.25,
            time_10_90_final_score_s: Some(12.5),
            time_10_90_max_score_s: Some(11.5),
            time_10_90_final_coverage_s: Some(10.5),
            coverage: 0.75,
            volume_emitted_ml: 3.0,
            volume_deposited_ml: 2.0,
            volume_missed_ml: 0.5,
            volume_airborne_ml: 0.125,
            volume_on_target_ml: 1.5,
            duration_s: 60.0,
            spray_time_s: 20.0,
            stop_reason: None,
            n_target_texels: 100,
            n_bbox_texels: 200,
            n_texels: 300,
            n_overdosed_nontarget: 7,
            n_overdosed_target: 9,
            particles_emitted: 1,
            particles_landed: 1,
            particles_missed: 0,
            particles_unmapped: 0,
            mocap_dropouts: 0,
            paused_s: 0.0,
        };
        let json = serde_json::to_value(&m).unwrap();
        for metric in Metric::ALL {
            let field = json.get(metric.key()).and_then(|v| v.as_f64());
            assert_eq!(field, metric.of(&m), "{metric:?}");
        }
        let no_time = TrialMetrics { time_10_90_final_score_s: None, ..m };
        assert_eq!(Metric::Time10To90FinalScore.of(&no_time), None);
        // A metrics.json written before the three bases reads with its one time on the final
        // score and the other two undefined.
        let mut old = json.clone();
        let obj = old.as_object_mut().unwrap();
        let t = obj.remove("time_10_90_final_score_s").unwrap();
        obj.remove("time_10_90_max_score_s");
        obj.remove("time_10_90_final_coverage_s");
        obj.insert("time_10_90_s".into(), t);
        let read: TrialMetrics = serde_json::from_value(old).unwrap();
        assert_eq!(read.time_10_90_final_score_s, Some(12.5));
        assert_eq!(read.time_10_90_max_score_s, None);
    }
}
