//! Assistance-mode registry.

use bevy::prelude::*;

/// One registered assistance mode.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AssistModeInfo {
    /// The name selected by `ActiveAssist` and on the command line.
    pub name: String,
    /// One line for `--help`, the mirror and the logs.
    pub description: String,
    /// What the mode commands: the valve only (the nozzle stays at gantry centre), or the valve
    /// and the gantry. A benchmark measures a mode against the ceiling of the same freedom.
    pub freedom: Freedom,
    /// Whether the mode decides from what has happened so far. A mode that is not causal knows
    /// the trial's motion in advance (a ceiling, found from a recording): it runs only in a
    /// replay, never in a live or simulated trial.
    pub causal: bool,
}

/// What an assistance mode commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Freedom {
    /// The valve; the nozzle stays at gantry centre.
    Valve,
    /// The valve and the gantry's set-point.
    ValveAndGantry,
}

impl AssistModeInfo {
    /// A causal mode that may command the valve and the gantry (what
    /// `register_assist_mode` registers).
    #[must_use]
    pub fn new(name: &str, description: &str) -> Self {
        Self {
            name: name.into(),
            description: description.into(),
            freedom: Freedom::ValveAndGantry,
            causal: true,
        }
    }

    /// The same, commanding the valve only.
    #[must_use]
    pub fn valve_only(mut self) -> Self {
        self.freedom = Freedom::Valve;
        self
    }

    /// The same, not causal (a ceiling that knows the trial's motion in advance).
    #[must_use]
    pub fn with_hindsight(mut self) -> Self {
        self.causal = false;
        self
    }
}

/// Every assistance mode the app was built with, in registration order.
#[derive(Resource, Debug, Clone, Default)]
pub struct AssistRegistry {
    pub modes: Vec<AssistModeInfo>,
}

/// The name of the running assistance mode. May change while running; the new mode acts from the
/// next `Assist` pass.
#[derive(Resource, Debug, Clone, PartialEq, Eq)]
pub struct ActiveAssist(pub String);
