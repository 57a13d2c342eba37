#![doc = include_str!("../README.md")]
//!
//! ## The crate
//!
//! Assistance modes (DESIGN §4 "Assistance modes", seed §V).
//!
//! A mode is a plugin: it registers its name with
//! [`AssistAppExt::register_assist_mode`] and adds one system to [`AssistSystems::Mode`] that
//! runs only while it is the [`ActiveAssist`] mode (`run_if(assist_is(NAME))`). The system writes
//! the valve ([`Valve`]) and the gantry set-point ([`GantrySetpoint`]); the core then holds the
//! gantry within its travel and speed. A new mode needs nothing outside its own file and one
//! `add_plugins` line.

pub mod auto;
mod common;
pub mod hindsight;
pub mod hindsight_mode;
pub mod predict;
pub mod semi_auto;

pub use auto::AutoAssistPlugin;
pub use semi_auto::SemiAutoAssistPlugin;

use bevy::prelude::*;
use holospray::components::*;
use holospray::systems::{AssistAppExt, AssistSystems, assist_is};

/// **manual**: the person's trigger goes straight to the valve; the nozzle stays at gantry
/// centre.
pub struct ManualAssistPlugin;

impl ManualAssistPlugin {
    pub const NAME: &'static str = "manual";
}

impl Plugin for ManualAssistPlugin {
    fn build(&self, app: &mut App) {
        app.register_assist_mode_info(
            AssistModeInfo::new(
                Self::NAME,
                "the person's trigger opens the valve; the nozzle stays at gantry centre",
            )
            .valve_only(),
        )
        .add_systems(
            FixedUpdate,
            manual_assist.in_set(AssistSystems::Mode).run_if(assist_is(Self::NAME)),
        );
    }
}

/// Valve = the person's trigger; gantry set-point = centre.
pub fn manual_assist(mut nozzles: Query<(&UserTrigger, &mut Valve, &mut GantrySetpoint)>) {
    for (user, mut valve, mut setpoint) in &mut nozzles {
        valve.set_if_neq(Valve(user.0));
        setpoint.set_if_neq(GantrySetpoint(0.0));
    }
}

/// Every built-in assistance mode: `manual`, `semi_auto`, `auto`.
pub struct AssistModesPlugin;

impl Plugin for AssistModesPlugin {
    fn build(&self, app: &mut App) {
        app.add_plugins((ManualAssistPlugin, SemiAutoAssistPlugin, AutoAssistPlugin));
    }
}
