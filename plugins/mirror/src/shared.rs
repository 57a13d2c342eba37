//! What the mirror's modules share: the state and the layout that the view, the panels and
//! the desk read and write, and the order their systems run in. A leaf: it imports none of
//! them.

use bevy::prelude::*;
use holospray::components::Nozzle;
use holospray_sim::desk::{Aim, DeskCommand};

/// The order of the mirror's frame (`Update`), chained: the desk's input, the trial stepped,
/// the study's session, what to show gathered from the trial, the scene synced and drawn, the
/// desk's aim over it, the camera moved.
#[derive(SystemSet, Debug, Clone, PartialEq, Eq, Hash)]
pub enum MirrorSystems {
    Input,
    Step,
    Session,
    Gather,
    Scene,
    Draw,
    Overlay,
    Camera,
}

/// Which camera the view renders from.
#[derive(Resource, Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ViewCamera {
    /// Orbit about the mannequin (left drag turns, right drag pans, wheel zooms).
    #[default]
    Orbit,
    /// At the headset's eye, as the current registration places it (`T_ho · P_h`).
    Headset,
}

/// The camera the mirror renders with.
#[derive(Component)]
pub struct MirrorCamera;

/// What the view shows of the trial this frame, gathered once from the trial's world.
#[derive(Resource, Debug, Clone, Default)]
pub struct Shown {
    pub mannequin: Option<Isometry3d>,
    pub robot: Option<Isometry3d>,
    pub nozzle: Option<Nozzle>,
    pub valve_open: bool,
    pub headset_marker: Option<Isometry3d>,
    /// `T_ho · P_h`, when the headset is registered.
    pub eye: Option<Isometry3d>,
    pub t_ho: Option<Isometry3d>,
    /// Particles in flight: position and unit direction of flight.
    pub particles: Vec<(Vec3, Vec3)>,
    /// The placement check's object, when the trial tracks it: its pose and its box's size.
    pub validation: Option<(Isometry3d, Vec3)>,
    /// The placement check's target on show: where the object is meant to go, and its box.
    pub target: Option<(Isometry3d, Vec3)>,
}

/// What the panels take from the 3D view this frame.
#[derive(Resource, Debug, Default)]
pub struct PointerOverUi {
    /// The pointer is over a panel (the orbit camera and the desk leave the mouse to it).
    pub pointer: bool,
    /// A panel's text field has the keyboard (the desk's keys are ignored).
    pub keyboard: bool,
}

pub(crate) const PANEL_WIDTH: f32 = 330.0;
pub(crate) const PLOTS_HEIGHT: f32 = 190.0;

/// The desk's controls, kept across frames (and across trials: a new trial starts with the
/// same stand-off and tilt).
#[derive(Resource, Debug, Clone, Copy)]
pub struct DeskControls {
    pub standoff_m: f32,
    /// Pitch and yaw off the normal, radians.
    pub tilt: [f32; 2],
    /// The panel's trigger button is held down.
    pub button: bool,
    /// Space is held down.
    pub key: bool,
    /// Where the cursor last pointed on the mannequin (the robot holds it when the cursor
    /// leaves the mannequin).
    pub aim: Option<Aim>,
    /// The cursor is over the mannequin now.
    pub hovering: bool,
}

impl Default for DeskControls {
    fn default() -> Self {
        Self {
            standoff_m: 0.15,
            tilt: [0.0, 0.0],
            button: false,
            key: false,
            aim: None,
            hovering: false,
        }
    }
}

impl DeskControls {
    pub fn trigger(&self) -> bool {
        self.button || self.key
    }

    pub fn command(&self) -> DeskCommand {
        DeskCommand {
            aim: self.aim,
            standoff_m: self.standoff_m,
            tilt: self.tilt,
            trigger: self.trigger(),
        }
        .clamped()
    }
}
