//! What the headset shows beside the dose colours (`[view]`): the status line, the aim point
//! with the spray's footprint, and the gantry's plan; computed once for every transport.

use crate::protocol::{WireAim, WireGantry};
use bevy::prelude::*;
use holospray::components::*;
use holospray::convert::{from_parry, local_frame};
use holospray::domain::session::{Calibrating, StatusFacts, status_line};

/// Points on the footprint's ring.
pub const RING_POINTS: usize = 24;
/// The ring and the aim point are drawn this far off the surface toward the nozzle, metres
/// (clear of the surface's own depth).
pub const OFF_SURFACE_M: f32 = 0.003;

/// What the view is made from.
#[derive(bevy::ecs::system::SystemParam)]
pub struct ViewInputs<'w, 's> {
    config: Res<'w, RunConfig>,
    model: Option<Res<'w, SprayModel>>,
    surface: Res<'w, MannequinSurface>,
    watch: Option<Res<'w, TrackingWatch>>,
    session: Option<Res<'w, SessionTrial>>,
    alignment: Option<Res<'w, WorldAlignment>>,
    nozzles: Query<'w, 's, (&'static NozzlePose, &'static Nozzle, &'static GantrySetpoint)>,
    robots: Query<'w, 's, (&'static Pose, &'static PoseHistory, &'static Tracking), With<Robot>>,
    mannequin: Query<'w, 's, &'static Pose, With<Mannequin>>,
}

impl ViewInputs<'_, '_> {
    /// The view's settings.
    pub fn settings(&self) -> &holospray::config::ViewConfig {
        &self.config.0.view
    }

    /// The status line (`view.status`).
    pub fn line(&self, mode: &str, state: &TrialState) -> Option<String> {
        if !self.settings().status {
            return None;
        }
        let calibrating = match self.alignment.as_ref().map(|a| &a.status) {
            Some(CalibrationStatus::Collecting { pairs, target }) => {
                Calibrating::Collecting { pairs: *pairs, target: *target }
            }
            Some(CalibrationStatus::Refused { .. }) => Calibrating::Refused,
            Some(CalibrationStatus::Checking { .. }) => Calibrating::Checking,
            _ => Calibrating::No,
        };
        Some(status_line(&StatusFacts {
            mode,
            trial: self.session.as_ref().and_then(|s| s.0),
            calibrating,
            paused: state.paused,
            tracking_lost: self.watch.as_ref().is_some_and(|w| w.stale_since.is_some()),
            over: state.phase != TrialPhase::Running,
        }))
    }

    /// The aim point and the footprint ring (`view.aim_ring`) for the nozzle's pose half of
    /// `view.aim_ahead_s` ahead (carried by the robot's velocities), in the mannequin's frame;
    /// none while the nozzle is not tracked or misses the mannequin.
    pub fn aim(&self) -> Option<WireAim> {
        let view = self.settings();
        if !view.aim_ring {
            return None;
        }
        let model = self.model.as_ref()?;
        let (nozzle, _, _) = self.nozzles.iter().next()?;
        let (robot, history, tracking) = self.robots.iter().next()?;
        if !nozzle.tracked || tracking.stale {
            return None;
        }
        let mannequin = self.mannequin.iter().next()?;
        let dt = (0.5 * view.aim_ahead_s) as f32;
        let arm = Vec3::from(nozzle.current.translation - robot.0.translation);
        let ahead = crate::motion(history, tracking)
            .map_or(nozzle.current, |m| m.at(arm).carry(&nozzle.current, dt));
        let frame = local_frame(&mannequin.0.inverse(), &ahead);
        let range = self.config.0.nozzle.range_m;
        let f = model.0.footprint(&self.surface.0, &frame, range, RING_POINTS)?;
        let origin = from_parry(frame.origin);
        let lift = |p: Vec3| (p + (origin - p).normalize_or_zero() * OFF_SURFACE_M).to_array();
        Some(WireAim {
            aim: lift(from_parry(f.aim)),
            ring: f.ring.into_iter().map(|p| p.map(|p| lift(from_parry(p)))).collect(),
        })
    }

    /// The gantry's present and planned offsets (`view.gantry_plan`), once the trial's mode has
    /// moved the gantry (`used` remembers it).
    pub fn gantry(&self, used: &mut bool) -> Option<WireGantry> {
        if !self.settings().gantry_plan {
            return None;
        }
        let (_, nozzle, setpoint) = self.nozzles.iter().next()?;
        *used |= setpoint.0 != 0.0 || nozzle.gantry_offset != 0.0;
        used.then_some(WireGantry {
            offset: nozzle.gantry_offset,
            planned: setpoint.0.clamp(-0.5 * nozzle.travel, 0.5 * nozzle.travel),
            travel: nozzle.travel,
        })
    }
}
