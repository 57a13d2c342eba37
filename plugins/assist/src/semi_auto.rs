//! **semi_auto** (seed §V-A): the robot opens the valve whenever the simulation predicts that
//! spraying for the next step raises the task score; the nozzle stays at gantry centre.
//!
//! Each step the [`SprayModel`] predicts the deposit of `Q·dt` from the nozzle's current pose;
//! the valve opens when its net reward gain is more than `assist.hysteresis` of its total change
//! and closes when it is below minus that (so a nozzle hovering on a patch edge does not
//! chatter). With `assist.trigger_enables` the person's trigger must be held too.

use crate::common::ValveRule;
use crate::predict::Overlay;
use bevy::prelude::*;
use holospray::components::*;
use holospray::systems::{AssistAppExt, AssistSystems, assist_is};

/// The semi-automatic mode.
pub struct SemiAutoAssistPlugin;

impl SemiAutoAssistPlugin {
    pub const NAME: &'static str = "semi_auto";
}

impl Plugin for SemiAutoAssistPlugin {
    fn build(&self, app: &mut App) {
        app.register_assist_mode_info(
            AssistModeInfo::new(
                Self::NAME,
                "the robot opens the valve when spraying the next step is predicted to raise the \
                 score",
            )
            .valve_only(),
        )
        .add_systems(
            FixedUpdate,
            semi_auto_assist.in_set(AssistSystems::Mode).run_if(assist_is(Self::NAME)),
        );
    }
}

/// Scratch space of a predictive mode.
#[derive(Default)]
pub struct Scratch {
    pub deposit: Vec<(u32, f32)>,
    pub overlay: Overlay,
}

/// Valve = predicted gain of the next step (with hysteresis, and the trigger as enable).
pub fn semi_auto_assist(
    config: Res<RunConfig>,
    clock: Res<TrialClock>,
    surface: Res<MannequinSurface>,
    model: Res<SprayModel>,
    mirror: Res<DoseMirror>,
    pattern: Res<TargetPattern>,
    mannequin: Query<&Pose, With<Mannequin>>,
    robots: Query<&Pose, With<Robot>>,
    mut nozzles: Query<(&ChildOf, &Nozzle, &UserTrigger, &mut Valve, &mut GantrySetpoint)>,
    mut scratch: Local<Scratch>,
) -> Result {
    let a = &config.0.assist;
    let rule = ValveRule {
        world_to_local: mannequin.single()?.0.inverse(),
        model: &model.0,
        surface: &surface.0,
        doses: &mirror.0,
        pattern: &pattern,
        range_m: config.0.nozzle.range_m,
        dt: clock.dt as f32,
        hysteresis: a.hysteresis as f64,
        overdose_weight: a.overdose_weight as f64,
    };
    scratch.overlay.reset(mirror.0.len());
    for (parent, nozzle, user, mut valve, mut setpoint) in &mut nozzles {
        setpoint.set_if_neq(GantrySetpoint(0.0));
        let enabled = user.0 || !a.trigger_enables;
        let Ok(robot) = robots.get(parent.parent()) else { continue };
        if !enabled {
            valve.set_if_neq(Valve(false));
            continue;
        }
        let Scratch { deposit, overlay } = &mut *scratch;
        let open = rule.open(valve.0, &robot.0, nozzle, deposit, overlay);
        valve.set_if_neq(Valve(open));
    }
    Ok(())
}
