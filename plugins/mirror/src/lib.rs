#![doc = include_str!("../README.md")]
//!
//! ## The crate
//!
//! The desktop mirror: the AR view on a monitor, with what the researcher needs beside it.
//!
//! - [`runner`] — the trial being shown: an ordinary headless trial app (built by the app
//!   crate, so the mirror's trial is `simulate`'s trial), stepped in real time; the controls
//!   (mode switch, stop, new trial) act on it. No rendering: the tests drive it headless.
//! - [`view`] — the 3D scene (mannequin in its dose colours, robot and nozzle on the gantry,
//!   particles, headset and frustum, frames) and the orbit and through-the-headset cameras.
//! - [`panels`] — the egui panels and live plots.
//! - [`capture`] — `--screenshot FILE --frames N`.
//! - [`desk`] — the robot driven from the mouse and keyboard; [`study`] — a study session
//!   with people, step by step (the app crate's session behind [`study::SessionBook`]).
//! - [`shared`] — what those share: the state, the layout and the frame's order
//!   ([`MirrorSystems`]); a leaf, so no module imports one that imports it back. Each module
//!   adds its own systems (`plugin(app)`).
//!
//! The window's app owns the trial app as a non-send resource ([`runner::TrialRunner`]); each
//! frame it steps the trial, gathers what to show ([`shared::Shown`]) and draws it.

pub mod capture;
pub mod desk;
pub mod panels;
pub mod runner;
pub mod shared;
pub mod study;
pub mod view;

pub use capture::Capture;
pub use runner::{Driver, OutputClosers, TrialChoice, TrialFactory, TrialRunner};
pub use shared::{MirrorSystems, ViewCamera};

use bevy::prelude::*;
use bevy::window::WindowResolution;
use bevy_egui::EguiPlugin;

/// The mirror's systems; needs the [`TrialRunner`] inserted as a non-send resource first.
pub struct MirrorPlugin {
    pub capture: Option<Capture>,
    pub camera: ViewCamera,
    /// Set from outside to close the window (the terminal's Ctrl-C): the trial is stopped and
    /// its recording closed as when the window is closed.
    pub interrupt: Option<&'static std::sync::atomic::AtomicBool>,
}

impl Plugin for MirrorPlugin {
    fn build(&self, app: &mut App) {
        let setup = app
            .world()
            .get_non_send::<TrialRunner>()
            .expect("insert the TrialRunner before adding MirrorPlugin")
            .setup
            .clone();
        app.add_plugins(EguiPlugin::default())
            // The panels get a camera of their own (see view::setup).
            .insert_resource(bevy_egui::EguiGlobalSettings {
                auto_create_primary_context: false,
                ..default()
            })
            .insert_resource(ClearColor(Color::srgb(0.08, 0.09, 0.1)))
            .insert_resource(self.camera)
            .init_resource::<shared::Shown>()
            .init_resource::<shared::PointerOverUi>()
            .init_resource::<shared::DeskControls>()
            .configure_sets(
                Update,
                (
                    MirrorSystems::Input,
                    MirrorSystems::Step,
                    MirrorSystems::Session,
                    MirrorSystems::Gather,
                    MirrorSystems::Scene,
                    MirrorSystems::Draw,
                    MirrorSystems::Overlay,
                    MirrorSystems::Camera,
                )
                    .chain(),
            )
            .add_systems(Last, close_on_exit);
        runner::plugin(app);
        study::plugin(app);
        view::plugin(app);
        desk::plugin(app);
        panels::plugin(app, &setup);
        if let Some(flag) = self.interrupt {
            app.add_systems(Update, move |mut exit: MessageWriter<AppExit>| {
                if flag.load(std::sync::atomic::Ordering::SeqCst) {
                    exit.write(AppExit::Success);
                }
            });
        }
        if let Some(c) = &self.capture {
            app.insert_resource(c.clone());
            capture::add(app);
        }
    }
}

/// The window and renderer plugins the mirror runs on.
pub fn window_plugins(title: &str) -> bevy::app::PluginGroupBuilder {
    DefaultPlugins.set(WindowPlugin {
        primary_window: Some(Window {
            title: title.to_string(),
            resolution: WindowResolution::new(1280, 720),
            ..default()
        }),
        ..default()
    })
}

/// Closes the trial (its recording, its log) when the window's app exits.
fn close_on_exit(
    mut exit: MessageReader<AppExit>,
    mut runner: NonSendMut<TrialRunner>,
    study: Option<NonSend<study::StudySession>>,
) {
    if exit.read().next().is_some() {
        runner::close(&mut runner.app);
        if let Some(line) = study.and_then(|s| s.closing()) {
            eprintln!("holospray: {line}");
        }
    }
}
