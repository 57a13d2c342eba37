//! Assistance-mode registry.

use bevy::prelude::*;

/// One registered assistance mode.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AssistModeInfo {
    /// The name selected by `ActiveAssist` and on the command line.
    pub name: String,
    /// One line for `--help`, the mirror and the logs.
    pub description: String,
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
