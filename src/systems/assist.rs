//! `Assist`: the registry's run condition, and the limits no mode can exceed.

use crate::components::*;
use bevy::prelude::*;

/// World pose of a nozzle on its robot: `robot · (mount + gantry_offset · Y)` (the robot's body
/// frame: −Z the spray direction, +Y the gantry axis).
pub fn nozzle_world_pose(
    robot: &bevy::math::Isometry3d,
    nozzle: &Nozzle,
    gantry_offset: f32,
) -> bevy::math::Isometry3d {
    *robot * crate::convert::iso(nozzle.mount + Vec3::Y * gantry_offset, Quat::IDENTITY)
}

/// Run condition: true while `name` is the [`ActiveAssist`] mode.
pub fn assist_is(name: &'static str) -> impl Fn(Res<ActiveAssist>) -> bool + Clone {
    move |active: Res<ActiveAssist>| active.0 == name
}

/// Moves the gantry toward its set-point within the travel and the speed limit, and shuts the
/// valve while the robot is stale or the trial is not running.
pub fn apply_limits(
    clock: Res<TrialClock>,
    state: Res<TrialState>,
    robots: Query<&Tracking, With<Robot>>,
    mut nozzles: Query<(&ChildOf, &mut Nozzle, &GantrySetpoint, &mut Valve)>,
) {
    let dt = clock.dt as f32;
    for (parent, mut nozzle, setpoint, mut trigger) in &mut nozzles {
        let half = 0.5 * nozzle.travel;
        let goal = if setpoint.0.is_finite() { setpoint.0.clamp(-half, half) } else { 0.0 };
        let step = nozzle.max_speed * dt;
        let moved = nozzle.gantry_offset + (goal - nozzle.gantry_offset).clamp(-step, step);
        nozzle.gantry_offset = moved.clamp(-half, half);
        let stale = robots.get(parent.parent()).is_ok_and(|t| t.stale);
        if trigger.0 && (stale || state.phase != TrialPhase::Running || state.paused) {
            trigger.0 = false;
        }
    }
}

/// Registering an assistance mode on an [`App`].
pub trait AssistAppExt {
    /// Adds `name` to the [`AssistRegistry`] (once), as a causal mode that may command the valve
    /// and the gantry. A mode plugin calls this in its `build` and adds its system to
    /// [`crate::systems::AssistSystems::Mode`] with `run_if(assist_is(name))`.
    fn register_assist_mode(&mut self, name: &str, description: &str) -> &mut Self {
        self.register_assist_mode_info(AssistModeInfo::new(name, description))
    }

    /// The same with the mode's freedom and causality said ([`AssistModeInfo::valve_only`],
    /// [`AssistModeInfo::with_hindsight`]).
    fn register_assist_mode_info(&mut self, info: AssistModeInfo) -> &mut Self;
}

impl AssistAppExt for App {
    fn register_assist_mode_info(&mut self, info: AssistModeInfo) -> &mut Self {
        let mut registry = self.world_mut().get_resource_or_insert_with(AssistRegistry::default);
        if !registry.modes.iter().any(|m| m.name == info.name) {
            registry.modes.push(info);
        }
        self
    }
}
