//! The core frame systems every configuration shares, and the schedule (DESIGN §3).
//!
//! One chain of system sets runs each fixed step (in Bevy's `FixedUpdate`):
//!
//! 1. [`FrameSystems::Ingest`] — advance the clock ([`IngestSystems::Clock`]), let the sources
//!    deliver samples ([`IngestSystems::Sources`]: simulated, replayed or live), interpolate them
//!    to the step time and pause a trial whose tracking has been lost for
//!    `mocap.stale_pause_s` ([`IngestSystems::Poses`]).
//! 2. [`FrameSystems::Calibrate`] — keep the headset registered (calibration plugin).
//! 3. [`FrameSystems::Assist`] — the active assistance mode sets the valve and the gantry
//!    set-point ([`AssistSystems::Mode`]); the core then enforces the gantry's travel and speed
//!    and shuts the valve of a stale robot or a stopped trial ([`AssistSystems::Limits`]).
//! 4. [`FrameSystems::Spray`] — emit particles while the valve is open, move them, find their
//!    hits (deposition plugin).
//! 5. [`FrameSystems::Deposit`] — add each landed particle's volume to its texel's dose.
//! 6. [`FrameSystems::Score`] — per-texel reward, task score, the trial's phase.
//! 7. [`FrameSystems::Present`] — colours, headset stream, logs, recording.

mod assist;
mod ingest;
mod present;
mod scene;
mod score;

pub use assist::{AssistAppExt, apply_limits, assist_is, nozzle_world_pose};
pub use ingest::{
    advance_clock, apply_pose_samples, interpolate_pose, note_arrivals, pause_when_tracking_lost,
};
pub use present::update_texel_colours;
pub use scene::{
    HEADSET_ID, MANNEQUIN_ID, ROBOT_ID, VALIDATION_ID, spawn_headset, spawn_scene,
    spawn_validation_object,
};
pub use score::{
    count_paused_time, trial_metrics, update_dose_mirror, update_task_score, update_trial_phase,
};

/// Whether step `step` (of length `dt`) is one of the steps of something done `hz` times a
/// second (every `round(1 / (hz · dt))`-th step from step 0; never when `hz` is 0).
pub fn due(step: u64, dt: f64, hz: f64) -> bool {
    if hz <= 0.0 {
        return false;
    }
    let every = ((1.0 / hz) / dt).round().max(1.0) as u64;
    step.is_multiple_of(every)
}

use crate::components::*;
use bevy::prelude::*;

/// The frame's phases, chained in this order inside `FixedUpdate`.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameSystems {
    Ingest,
    Calibrate,
    Assist,
    Spray,
    Deposit,
    Score,
    Present,
}

/// The steps of [`FrameSystems::Ingest`], chained.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum IngestSystems {
    /// The step counter advances.
    Clock,
    /// Sources push samples into [`PoseSamples`] and set [`UserTrigger`].
    Sources,
    /// Samples are interpolated to the step time into [`Pose`].
    Poses,
}

/// The steps of [`FrameSystems::Assist`], chained.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AssistSystems {
    /// The active mode's system (each mode's system runs only while it is [`ActiveAssist`]).
    Mode,
    /// The core's limits: gantry travel and speed, valve shut when stale, stopped or paused.
    Limits,
}

/// The core: schedule, clock, scene, score and colours.
///
/// Needs the resources [`RunConfig`], [`MannequinSurface`] and [`TargetPattern`] (inserted by
/// the app builder); spawns the scene at `Startup`.
pub struct HolosprayCorePlugin;

impl Plugin for HolosprayCorePlugin {
    fn build(&self, app: &mut App) {
        let config = app
            .world()
            .get_resource::<RunConfig>()
            .expect("insert RunConfig before adding HolosprayCorePlugin")
            .0
            .clone();
        let dt = config.dt();
        app.insert_resource(Time::<Fixed>::from_duration(std::time::Duration::from_secs_f64(dt)))
            .insert_resource(TrialClock { step: 0, dt })
            .init_resource::<WallClock>()
            .init_resource::<TrackingWatch>()
            .insert_resource(TrialState {
                phase: TrialPhase::Running,
                stop_request: None,
                stop_reason: None,
                t_stop: None,
                paused: false,
                paused_steps: 0,
            })
            .insert_resource(ActiveAssist(config.assist.mode.clone()))
            .insert_resource(SprayModel(crate::domain::spray::SprayModel::new(
                config.nozzle.cone_half_angle_deg.to_radians(),
                config.spray_model.rings,
                config.spray_model.per_ring,
            )))
            .init_resource::<AssistRegistry>()
            .init_resource::<VolumeLedger>()
            .init_resource::<TaskScore>()
            .init_resource::<TexelIndex>()
            .add_message::<DosesChanged>()
            .add_message::<Recalibrate>()
            .add_message::<HeadsetAnchor>()
            .add_message::<HeadsetSessionStarted>()
            .init_resource::<CalibrationLog>()
            .add_message::<ConfirmPlacement>()
            .init_resource::<PlacementHologram>()
            .init_resource::<HeadsetPrompt>()
            .init_resource::<WorldAlignment>()
            .configure_sets(
                FixedUpdate,
                (
                    FrameSystems::Ingest,
                    FrameSystems::Calibrate,
                    FrameSystems::Assist,
                    FrameSystems::Spray,
                    FrameSystems::Deposit,
                    FrameSystems::Score,
                    FrameSystems::Present,
                )
                    .chain(),
            )
            .configure_sets(
                FixedUpdate,
                (IngestSystems::Clock, IngestSystems::Sources, IngestSystems::Poses)
                    .chain()
                    .in_set(FrameSystems::Ingest),
            )
            .configure_sets(
                FixedUpdate,
                (AssistSystems::Mode, AssistSystems::Limits).chain().in_set(FrameSystems::Assist),
            )
            .add_systems(Startup, spawn_scene)
            .add_systems(
                FixedUpdate,
                (
                    advance_clock.in_set(IngestSystems::Clock),
                    (note_arrivals, apply_pose_samples, pause_when_tracking_lost)
                        .chain()
                        .in_set(IngestSystems::Poses),
                    apply_limits.in_set(AssistSystems::Limits),
                    (count_paused_time, update_dose_mirror, update_task_score, update_trial_phase)
                        .chain()
                        .in_set(FrameSystems::Score),
                    update_texel_colours.in_set(FrameSystems::Present),
                ),
            );
    }
}
