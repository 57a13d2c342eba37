//! A trial's composition as one typed value, and the plugin group that builds its app.
//!
//! [`TrialSetup`] says what a trial is made of: where the robot's motion comes from and how it
//! is tracked ([`Source`]), which headset it streams to, which robot link it drives and what
//! it writes ([`Outputs`]). The combinations that cannot work are not expressible: the
//! simulated headset exists only with the simulated motion capture (its marker is not in a
//! lab's), a trial has one headset, and a replay brings its own inputs.
//!
//! [`TrialPlugins`] turns a setup into plugins, in the manner of Bevy's `DefaultPlugins`: its
//! [`PluginGroupBuilder`] can swap a part for another with `.set(…)` or
//! `.disable::<…>().add(…)`:
//!
//! ```no_run
//! # use bevy::prelude::*;
//! # use holospray_app::trial::{TrialPlugins, TrialSetup, Source};
//! # fn f(setup: TrialSetup, my_mover: impl Plugin) {
//! let mut app = App::new();
//! app.add_plugins(
//!     TrialPlugins(setup).build().disable::<holospray_sim::SimParticipantPlugin>().add(my_mover),
//! );
//! # }
//! ```

use crate::{Scene, SetupError, check_mode, finish_headless};
use bevy::app::{App, PluginGroup, PluginGroupBuilder};
use bevy::prelude::*;
use bevy::time::{TimePlugin, TimeUpdateStrategy};
use holospray::components::{MannequinSurface, RunConfig};
use holospray::config::Config;
use std::path::PathBuf;
use std::sync::Arc;

/// Who moves the robot when the motion capture is simulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mover {
    /// The simulated participant `index` (from 0; its own random streams), its traits drawn
    /// from `traits_seed` (a study keeps one person across trials), or from the run's seed.
    Participant { index: u32, traits_seed: Option<u64> },
    /// The mirror's mouse and keyboard, worked by participant `index` (from 0; for the trial's
    /// names).
    Desk { index: u32 },
}

impl Default for Mover {
    fn default() -> Self {
        Mover::Participant { index: 0, traits_seed: None }
    }
}

/// A real headset's link.
#[derive(Clone)]
pub enum RealHeadset {
    /// Browsers on the built-in WebXR page: the server (one for a whole session, so a headset
    /// stays connected across trials) and its pairing token.
    WebXr { server: Arc<holospray_headset::server::Server>, token: String },
    /// A HoloLens 2 running hl2ss.
    Hl2ss(Arc<holospray_headset::hl2ss::link::Hl2ssLink>),
}

impl std::fmt::Debug for RealHeadset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RealHeadset::WebXr { server, .. } => write!(f, "WebXr({})", server.addr),
            RealHeadset::Hl2ss(_) => f.write_str("Hl2ss"),
        }
    }
}

/// The headset of a trial on the simulated motion capture.
#[derive(Clone, Debug, Default)]
pub enum SimHeadset {
    /// None: the trial has no headset.
    #[default]
    None,
    /// The simulated headset, calibrated against the simulated motion capture.
    Simulated,
    /// A real headset (its poses are the headset's `P_h`).
    Real(RealHeadset),
}

/// What takes the robot's commands.
#[derive(Clone, Default)]
pub enum Actuator {
    /// The core's model of the valve and the gantry.
    #[default]
    Model,
    /// The device on its serial link (the model still runs; the device takes the commands).
    Serial(Arc<holospray_lab::robot_link::RobotLink>),
}

impl std::fmt::Debug for Actuator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Actuator::Model => f.write_str("Model"),
            Actuator::Serial(link) => write!(f, "Serial({})", link.port),
        }
    }
}

/// Where a trial's inputs come from.
#[derive(Clone)]
pub enum Source {
    /// The simulated motion capture, of `mover`.
    Simulated { mover: Mover, headset: SimHeadset, robot: Actuator },
    /// The lab's motion capture over VRPN: a real person moves the robot (the robot's trigger
    /// is the device's, when there is one).
    Lab {
        vrpn: Arc<holospray_lab::vrpn_link::VrpnLink>,
        headset: Option<RealHeadset>,
        robot: Actuator,
    },
    /// A recording's inputs, replayed; under `mode` instead of the recorded modes when given.
    Replay { recording: Arc<holospray_record::Recording>, mode: Option<String> },
}

impl Default for Source {
    fn default() -> Self {
        Source::Simulated {
            mover: Mover::default(),
            headset: SimHeadset::None,
            robot: Actuator::Model,
        }
    }
}

impl Source {
    /// The simulated participant `index`, nothing else.
    #[must_use]
    pub fn participant(index: u32) -> Self {
        Source::Simulated {
            mover: Mover::Participant { index, traits_seed: None },
            headset: SimHeadset::None,
            robot: Actuator::Model,
        }
    }

    /// The participant's index the trial's names and files use (0 in the lab).
    #[must_use]
    pub fn participant_index(&self) -> u32 {
        match self {
            Source::Simulated {
                mover: Mover::Participant { index, .. } | Mover::Desk { index },
                ..
            } => *index,
            Source::Replay { recording, .. } => recording.run.participant,
            _ => 0,
        }
    }
}

/// What a trial writes besides its metrics.
#[derive(Default)]
pub struct Outputs {
    /// The MCAP recording's path.
    pub record: Option<PathBuf>,
    /// The Rerun logger, its log opened ([`crate::open_rerun`]).
    pub rerun: Option<holospray_rerun::RerunPlugin>,
    /// The placement check runs in the trial ([`holospray_placement::PlacementPlugin`]).
    pub placement: Option<holospray_placement::plugin::Start>,
    /// The registration a real headset's calibration starts from (the last trial's, in a
    /// session): see [`TrialSetup::with_registration`].
    pub registration: Option<holospray_calibration::Registration>,
}

/// Everything a trial is made of.
pub struct TrialSetup {
    /// The configuration (seed, pattern and mode included).
    pub config: Config,
    /// The mannequin and the target pattern, loaded from the configuration.
    pub scene: Scene,
    pub source: Source,
    pub outputs: Outputs,
}

impl TrialSetup {
    /// A trial of `source` with no outputs.
    #[must_use]
    pub fn new(config: &Config, scene: &Scene, source: Source) -> Self {
        Self { config: config.clone(), scene: scene.clone(), source, outputs: Outputs::default() }
    }

    /// A replay of `recording` (its configuration, seed and inputs), under `mode` instead of
    /// the recorded modes when given.
    pub fn replay(
        recording: Arc<holospray_record::Recording>,
        mode: Option<String>,
    ) -> Result<Self, SetupError> {
        let config = recording.run.config.clone();
        let scene = crate::load_scene(&config)?;
        Ok(Self::new(&config, &scene, Source::Replay { recording, mode }))
    }

    /// Recorded to `path`.
    #[must_use]
    pub fn recorded(mut self, path: Option<PathBuf>) -> Self {
        self.outputs.record = path;
        self
    }

    /// Logged to Rerun when `sink` is given, under the trial's name ([`Self::run_name`]); an
    /// unusable sink is refused here, before the run.
    pub fn with_rerun(
        mut self,
        sink: Option<&holospray_rerun::RerunSink>,
    ) -> Result<Self, SetupError> {
        self.outputs.rerun = crate::open_rerun(sink, &self.run_name())?;
        Ok(self)
    }

    /// With the placement check ([`holospray_placement::PlacementPlugin`]): refused unless the
    /// lab's motion capture tracks `placement.object` (the simulated sources and a replay have
    /// no such object; `holospray placement --simulate` is the check in simulation).
    pub fn with_placement(
        mut self,
        start: holospray_placement::plugin::Start,
    ) -> Result<Self, SetupError> {
        check_placement_object(&self.config, matches!(self.source, Source::Lab { .. }))?;
        self.outputs.placement = Some(start);
        Ok(self)
    }

    /// A real headset on the lab's sources starts registered as `registration` left it (the
    /// last trial's on the same headset): no new walk; a `Recalibrate` asks for one. Ignored
    /// by the simulated headset, whose world frame is each trial's own.
    #[must_use]
    pub fn with_registration(
        mut self,
        registration: Option<holospray_calibration::Registration>,
    ) -> Self {
        self.outputs.registration = registration;
        self
    }

    /// The name the trial's Rerun log has in the viewer: pattern, mode, seed and participant
    /// (a replay's prefixed `replay-`, and suffixed `-as-MODE` under another mode).
    #[must_use]
    pub fn run_name(&self) -> String {
        let base = crate::run_name(&self.config, self.source.participant_index());
        match &self.source {
            Source::Replay { mode, .. } => format!(
                "replay-{base}{}",
                mode.as_ref().map(|m| format!("-as-{m}")).unwrap_or_default()
            ),
            _ => base,
        }
    }

    /// The mode the trial starts in (a replay's override, or the configuration's).
    #[must_use]
    pub fn mode(&self) -> &str {
        match &self.source {
            Source::Replay { mode: Some(m), .. } => m,
            _ => &self.config.assist.mode,
        }
    }

    /// The trial's headless app: [`TrialPlugins`], the mode checked against the registry, and
    /// every schedule on the single-threaded executor ([`finish_headless`]).
    pub fn build_app(self) -> Result<App, SetupError> {
        self.build_app_with(|g| g)
    }

    /// As [`Self::build_app`], with the plugin group changed by `edit` first (a part swapped with
    /// `.set`, or `.disable::<…>().add(…)`).
    pub fn build_app_with(
        self,
        edit: impl FnOnce(PluginGroupBuilder) -> PluginGroupBuilder,
    ) -> Result<App, SetupError> {
        let mode = self.mode().to_string();
        let replay = matches!(self.source, Source::Replay { .. });
        let mut app = App::new();
        app.add_plugins(edit(TrialPlugins(self).build()));
        check_mode(&app, &mode)?;
        let registry = app.world().resource::<holospray::components::AssistRegistry>();
        if !replay && registry.modes.iter().any(|m| m.name == mode && !m.causal) {
            return Err(SetupError::NotCausal { mode });
        }
        finish_headless(&mut app);
        Ok(app)
    }
}

/// Whether the placement check can run: its object `placement.object` must be one of the
/// bodies of the lab's motion capture (`lab` says whether the trial's source is the lab's).
pub fn check_placement_object(config: &Config, lab: bool) -> Result<(), SetupError> {
    let object = &config.placement.object;
    let named =
        config.lab.vrpn.as_ref().is_some_and(|v| v.bodies.iter().any(|b| &b.body == object));
    if lab && named {
        return Ok(());
    }
    let why = if lab {
        format!(
            "the lab's motion capture does not track it: add it to lab.vrpn.bodies \
             ({{ body = \"{object}\", tracker = \"…\" }}, with the tracker's name on the VRPN \
             server), or name the tracked object in placement.object"
        )
    } else {
        "only the lab's motion capture tracks it (a lab.vrpn section naming it); the check in \
         simulation is `holospray placement --simulate`"
            .to_string()
    };
    Err(SetupError::Config(format!(
        "the placement check needs its object `{object}` tracked: {why}"
    )))
}

/// What every trial has, whatever its source: the clock (one fixed step per `update()`), the
/// configuration and scene as resources, the core, deposition and the assistance modes.
pub struct TrialCorePlugins {
    pub config: Config,
    pub scene: Scene,
}

impl PluginGroup for TrialCorePlugins {
    fn build(self) -> PluginGroupBuilder {
        PluginGroupBuilder::start::<Self>()
            .add(TimePlugin)
            .add(TrialResourcesPlugin { config: self.config, scene: self.scene })
            .add(holospray::systems::HolosprayCorePlugin)
            .add(holospray_deposition::DepositionPlugin)
            .add(holospray_assist::AssistModesPlugin)
    }
}

/// The trial's configuration and scene as resources, and a clock of one fixed step per
/// `update()`.
pub struct TrialResourcesPlugin {
    pub config: Config,
    pub scene: Scene,
}

impl Plugin for TrialResourcesPlugin {
    fn build(&self, app: &mut App) {
        let dt = std::time::Duration::from_secs_f64(self.config.dt());
        app.insert_resource(TimeUpdateStrategy::ManualDuration(dt))
            .insert_resource(RunConfig(self.config.clone()))
            .insert_resource(MannequinSurface(self.scene.surface.clone()))
            .insert_resource(self.scene.pattern.clone());
    }
}

/// The headset's entity for a real headset (or the lab's headset marker), whose poses come
/// from its link: the simulated headset spawns its own.
pub struct RealHeadsetPlugin;

impl Plugin for RealHeadsetPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(
            Startup,
            holospray::systems::spawn_headset
                .after(holospray::systems::spawn_scene)
                .before(holospray_sim::attach_sim_mocap),
        );
    }
}

/// The placement check's tracked object, when the lab's motion capture tracks it (its
/// `lab.vrpn.bodies` name `placement.object`).
pub struct ValidationObjectPlugin;

impl Plugin for ValidationObjectPlugin {
    fn build(&self, app: &mut App) {
        app.add_systems(
            Startup,
            holospray::systems::spawn_validation_object.after(holospray::systems::spawn_scene),
        );
    }
}

/// The plugins of a trial, from its [`TrialSetup`], in this order: [`TrialCorePlugins`]; the
/// recorder and the Rerun
/// logger; the source (simulated mocap and its mover, or the lab's VRPN, or the replay), the
/// robot link, the headset.
pub struct TrialPlugins(pub TrialSetup);

impl PluginGroup for TrialPlugins {
    fn build(self) -> PluginGroupBuilder {
        let TrialSetup { config, scene, source, mut outputs } = self.0;
        let outputs_registration = outputs.registration.take();
        let mut g = PluginGroupBuilder::start::<Self>()
            .add_group(TrialCorePlugins { config: config.clone(), scene });
        if let Some(path) = outputs.record {
            g = g.add(holospray_record::RecordPlugin { path });
        }
        if let Some(rerun) = outputs.rerun {
            g = g.add(rerun);
        }
        if let Some(start) = outputs.placement {
            g = g.add(holospray_placement::PlacementPlugin { start });
        }
        let real = |g: PluginGroupBuilder, headset: Option<RealHeadset>| match headset {
            Some(RealHeadset::Hl2ss(link)) => {
                g.add(RealHeadsetPlugin).add(holospray_headset::Hl2ssPlugin { link })
            }
            Some(RealHeadset::WebXr { server, token }) => g
                .add(RealHeadsetPlugin)
                .add(holospray_headset::HeadsetLinkPlugin { transport: server, token }),
            None => g,
        };
        match source {
            Source::Simulated { mover, headset, robot } => {
                g = g.add(holospray_sim::SimMocapPlugin);
                g = match mover {
                    Mover::Desk { .. } => g.add(holospray_sim::DeskDrivePlugin),
                    Mover::Participant { index, traits_seed } => {
                        g.add(holospray_sim::SimParticipantPlugin {
                            participant: index,
                            traits_seed,
                        })
                    }
                };
                if let Actuator::Serial(link) = robot {
                    // A simulated person: the device only takes commands.
                    g = g.add(holospray_lab::RobotLinkPlugin { link, trigger_from_device: false });
                }
                match headset {
                    SimHeadset::None => g,
                    SimHeadset::Simulated => g
                        .add(holospray_sim::SimHeadsetPlugin::default())
                        .add(holospray_calibration::CalibrationPlugin::default()),
                    SimHeadset::Real(h) => real(g, Some(h)),
                }
            }
            Source::Lab { vrpn, headset, robot } => {
                let bodies: Vec<String> = config
                    .lab
                    .vrpn
                    .as_ref()
                    .map(|v| v.bodies.iter().map(|b| b.body.clone()).collect())
                    .unwrap_or_default();
                let marker = bodies.iter().any(|b| b == "headset");
                if bodies.contains(&config.placement.object) {
                    g = g.add(ValidationObjectPlugin);
                }
                g = g.add(holospray_lab::VrpnPlugin { link: vrpn, bodies });
                if let Actuator::Serial(link) = robot {
                    // A real person holds the handle: its trigger is the device's.
                    g = g.add(holospray_lab::RobotLinkPlugin { link, trigger_from_device: true });
                }
                match headset {
                    None if marker => g.add(RealHeadsetPlugin),
                    // The headset's own poses and its marker's: calibrated, and registered.
                    Some(h) if marker => {
                        real(g, Some(h)).add(holospray_calibration::CalibrationPlugin {
                            from: outputs_registration,
                        })
                    }
                    h => real(g, h),
                }
            }
            Source::Replay { recording, mode } => {
                if !recording.headset.is_empty() {
                    g = g.add(holospray_calibration::CalibrationPlugin::default());
                }
                g.add(holospray_record::ReplayPlugin { recording, mode })
            }
        }
    }
}
