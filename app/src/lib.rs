#![doc = include_str!("../README.md")]
//!
//! ## The crate
//!
//! The holospray app: assembles the core and the plugins, and runs trials. The CLI
//! (`src/main.rs`) and the integration tests both build apps here, so what the tests exercise
//! is what the user runs.

pub mod analysis;
pub mod calibration;
pub mod cli;
pub mod cmd;
pub mod hindsight;
pub mod mirror_cmd;
pub mod modes;
pub mod out_dir;
pub mod output;
pub mod placement;
mod pool;
pub mod report;
pub mod session;
pub mod shard;
pub mod study;
pub mod trial;

pub use trial::{
    Actuator, Mover, Outputs, RealHeadset, SimHeadset, Source, TrialPlugins, TrialSetup,
};

use bevy::app::App;
use bevy::prelude::*;
use holospray::components::*;
use holospray::config::Config;
use holospray::domain::mask::{MaskError, TargetMask, builtin_png};
use holospray::domain::mesh::{MeshError, builtin_mannequin};
use holospray::domain::surface::Surface;
use std::path::Path;
use std::sync::Arc;

/// What stops a run from being set up, with what to do about it.
#[derive(Debug)]
pub enum SetupError {
    Config(String),
    Mesh {
        source: String,
        error: MeshError,
    },
    Mask {
        source: String,
        error: MaskError,
    },
    Io(String),
    UnknownMode {
        mode: String,
        known: Vec<String>,
    },
    /// A mode that knows the trial's motion in advance, asked for where there is no recording.
    NotCausal {
        mode: String,
    },
}

impl std::fmt::Display for SetupError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SetupError::Config(e) => f.write_str(e),
            SetupError::Mesh { source, error } => write!(f, "mesh {source}: {error}"),
            SetupError::Mask { source, error } => write!(f, "target pattern {source}: {error}"),
            SetupError::Io(e) => f.write_str(e),
            SetupError::UnknownMode { mode, known } => {
                write!(f, "unknown assistance mode `{mode}`: this build has {}", known.join(", "))
            }
            SetupError::NotCausal { mode } => write!(
                f,
                "`{mode}` is not causal (it needs the trial's whole motion in advance): it runs \
                 only in a replay, `holospray replay trial.mcap --mode {mode}`"
            ),
        }
    }
}

impl std::error::Error for SetupError {}

/// The mannequin surface and the target pattern of a run, loaded and checked.
#[derive(Clone)]
pub struct Scene {
    pub surface: Arc<Surface>,
    pub pattern: TargetPattern,
}

/// Loads the configured mesh and builds its atlas.
pub fn load_surface(config: &Config) -> Result<Arc<Surface>, SetupError> {
    let source = config.mannequin.mesh.clone();
    let mesh = if source == "builtin" {
        builtin_mannequin()
    } else {
        holospray::domain::mesh_io::load_mesh(Path::new(&source))
            .map_err(|error| SetupError::Mesh { source: source.clone(), error })?
    };
    let surface = Surface::new(mesh, config.mannequin.atlas_size)
        .map_err(|error| SetupError::Mesh { source, error })?;
    Ok(Arc::new(surface))
}

/// Loads the target pattern (`area`, `strips`, `islands` or a PNG path) over `surface`'s atlas.
pub fn load_pattern(config: &Config, surface: &Surface) -> Result<TargetPattern, SetupError> {
    let name = config.target.pattern.clone();
    let err = |error| SetupError::Mask { source: name.clone(), error };
    let bytes: Vec<u8> = match builtin_png(&name) {
        Some(b) => b.to_vec(),
        None if name.to_ascii_lowercase().ends_with(".png") => std::fs::read(&name)
            .map_err(|e| SetupError::Io(format!("cannot read target mask {name}: {e}")))?,
        None => return Err(err(MaskError::UnknownPattern(name.clone()))),
    };
    let atlas = &surface.atlas;
    let mask = TargetMask::from_png(&bytes, atlas.width, atlas.height).map_err(err)?;
    mask.check_against(atlas).map_err(err)?;
    Ok(TargetPattern {
        name: name.clone(),
        is_target: atlas.texels.iter().map(|t| mask.is_target(t.ix, t.iy)).collect(),
        dose: config.target.dose_ml_per_m2,
        resampled_from: mask.resampled_from,
    })
}

/// Loads everything a run needs from the configuration.
pub fn load_scene(config: &Config) -> Result<Scene, SetupError> {
    config.validate().map_err(|e| SetupError::Config(e.0))?;
    let surface = load_surface(config)?;
    let pattern = load_pattern(config, &surface)?;
    Ok(Scene { surface, pattern })
}

/// The lab's hardware links of a run (made outside the trial app, so the mirror's trials
/// share them).
#[derive(Clone, Default)]
pub struct LabLinks {
    pub vrpn: Option<std::sync::Arc<holospray_lab::vrpn_link::VrpnLink>>,
    pub robot: Option<std::sync::Arc<holospray_lab::robot_link::RobotLink>>,
}

impl std::fmt::Debug for LabLinks {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LabLinks")
            .field("vrpn", &self.vrpn.as_ref().map(|v| v.config.server.clone()))
            .field("robot", &self.robot.as_ref().map(|r| r.port.clone()))
            .finish()
    }
}

impl LabLinks {
    /// The source of a trial on these links, with the robot's device when there is one: the
    /// lab's motion capture when there is one (with `headset` if it is a real one: the
    /// simulated headset's marker is not in a lab's mocap), else the simulated motion capture
    /// of `mover` with `headset`.
    #[must_use]
    pub fn source(&self, mover: Mover, headset: SimHeadset) -> Source {
        let robot = self.robot.clone().map_or(Actuator::Model, Actuator::Serial);
        match &self.vrpn {
            Some(vrpn) => Source::Lab {
                vrpn: vrpn.clone(),
                headset: match headset {
                    SimHeadset::Real(h) => Some(h),
                    SimHeadset::None | SimHeadset::Simulated => None,
                },
                robot,
            },
            None => Source::Simulated { mover, headset, robot },
        }
    }
}

/// Starts the links `config.lab` asks for (they connect in the background and reconnect on
/// their own).
pub fn lab_links(config: &Config) -> LabLinks {
    let vrpn = config.lab.vrpn.as_ref().map(|v| {
        let trackers = v
            .bodies
            .iter()
            .map(|b| {
                let [rx, ry, rz] = b.offset_deg.map(f64::to_radians);
                holospray_lab::vrpn_link::TrackerSpec {
                    device: b.tracker.clone(),
                    sensor: b.sensor,
                    offset: nalgebra::Isometry3::from_parts(
                        nalgebra::Translation3::from(nalgebra::Vector3::from(b.offset_m)),
                        nalgebra::UnitQuaternion::from_euler_angles(rx, ry, rz),
                    ),
                }
            })
            .collect();
        std::sync::Arc::new(holospray_lab::vrpn_link::VrpnLink::start(
            holospray_lab::vrpn_link::VrpnLinkConfig {
                server: v.server.clone(),
                up: v.up,
                trackers,
                max_speed: v.max_speed_m_per_s,
                max_turn: v.max_turn_rad_per_s,
                relock_s: v.relock_s,
                max_backoff_s: v.max_backoff_s,
            },
        ))
    });
    let robot =
        config.lab.robot.as_ref().map(|r| {
            std::sync::Arc::new(holospray_lab::robot_link::RobotLink::start(&r.port, r.baud))
        });
    LabLinks { vrpn, robot }
}

/// The name a trial's Rerun log gets in the viewer.
pub fn run_name(config: &Config, participant: u32) -> String {
    format!(
        "{}-{}-seed{}-p{:02}",
        config.target.pattern,
        config.assist.mode,
        config.sim.seed,
        participant + 1
    )
}

/// The Rerun logger of a trial named `name`, its log opened, when `sink` is given; an unusable
/// sink is refused before the run starts.
pub fn open_rerun(
    sink: Option<&holospray_rerun::RerunSink>,
    name: &str,
) -> Result<Option<holospray_rerun::RerunPlugin>, SetupError> {
    let Some(sink) = sink else { return Ok(None) };
    let stream = holospray_rerun::open_stream(sink, name).map_err(SetupError::Io)?;
    let to_file = matches!(sink, holospray_rerun::RerunSink::Save(_));
    Ok(Some(holospray_rerun::RerunPlugin::new(stream, to_file)))
}

/// Finishes a headless app: plugins' `finish` and `cleanup`, and every schedule on the
/// single-threaded executor. A headless trial is a chain of small systems, where the
/// multi-threaded executor's hand-offs cost more than they save (211 µs against 125 µs for an
/// idle frame, measured); parallelism comes from running trials side by side instead.
pub fn finish_headless(app: &mut App) {
    app.finish();
    app.cleanup();
    let mut schedules = app.world_mut().resource_mut::<Schedules>();
    for (_, schedule) in schedules.iter_mut() {
        schedule.set_executor(bevy::ecs::schedule::SingleThreadedExecutor::new());
    }
}

/// The headless app without sources: [`trial::TrialCorePlugins`] (the clock, the resources,
/// core, deposition and the assistance modes), stepping one fixed timestep per `update()`.
/// Sources are added on top; call [`finish_headless`] before the first `update()`.
pub fn core_app(config: &Config, scene: &Scene) -> App {
    let mut app = App::new();
    app.add_plugins(trial::TrialCorePlugins { config: config.clone(), scene: scene.clone() });
    app
}

/// Refuses a mode name the app has no plugin for.
pub fn check_mode(app: &App, mode: &str) -> Result<(), SetupError> {
    let registry = app.world().resource::<AssistRegistry>();
    if registry.modes.iter().any(|m| m.name == mode) {
        Ok(())
    } else {
        Err(SetupError::UnknownMode {
            mode: mode.to_string(),
            known: registry.modes.iter().map(|m| m.name.clone()).collect(),
        })
    }
}

/// Set by Ctrl-C: the running trial stops (as if the operator stopped it), finishes cleanly and
/// its recording is closed.
pub static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Steps `app` in real time (one step per `dt` of wall time; a slow step makes the trial run
/// behind, not skip) until the trial has finished (the participant stopped, or
/// `sim.max_duration_s` of trial time) or Ctrl-C, which stops it as the operator would; it is
/// then run to its end (particles land). Returns the number of steps and how long the
/// real-time frames took.
pub fn run_in_real_time(app: &mut App) -> (u64, holospray::domain::frame_times::FrameTimes) {
    let dt = app.world().resource::<TrialClock>().dt;
    let start = std::time::Instant::now();
    let mut steps = 0u64;
    let mut times = holospray::domain::frame_times::FrameTimes::new(dt);
    while app.world().resource::<TrialState>().phase == TrialPhase::Running {
        let elapsed = start.elapsed().as_secs_f64();
        if INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst) {
            let mut state = app.world_mut().resource_mut::<TrialState>();
            if state.stop_request.is_none() {
                state.stop_request = Some(StopReason::Operator);
            }
            app.update();
            steps += 1;
            continue;
        }
        if (steps as f64) * dt <= elapsed {
            let frame = std::time::Instant::now();
            app.update();
            times.add(frame.elapsed().as_secs_f64(), elapsed - steps as f64 * dt);
            steps += 1;
        } else {
            std::thread::sleep(std::time::Duration::from_micros(500));
        }
    }
    (steps + run_to_end(app), times)
}

/// Steps `app` until the trial has finished (the participant stopped or the longest trial was
/// reached, and every particle has landed). Ctrl-C ([`INTERRUPTED`]) stops it as the operator
/// would. Returns the number of steps.
pub fn run_to_end(app: &mut App) -> u64 {
    let config = app.world().resource::<RunConfig>().0.clone();
    // Longest trial plus the flight time of the last particles, with a margin; the steps paused
    // are not the trial's time (a replay of a paused trial), within a hundred times that.
    let flight = (config.nozzle.range_m / config.nozzle.particle_speed_m_per_s) as f64;
    let limit = ((config.sim.max_duration_s + flight + 1.0) * config.sim.timestep_hz).ceil() as u64;
    let (mut steps, mut running) = (0, 0);
    while app.world().resource::<TrialState>().phase != TrialPhase::Finished
        && running < limit
        && steps < 100 * limit
    {
        if INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst) {
            let mut state = app.world_mut().resource_mut::<TrialState>();
            if state.phase == TrialPhase::Running && state.stop_request.is_none() {
                state.stop_request = Some(StopReason::Operator);
            }
        }
        app.update();
        steps += 1;
        running += u64::from(!app.world().resource::<TrialState>().paused);
    }
    // A recording still open (the step limit was hit) is closed.
    if let Some(mut r) = app.world_mut().get_resource_mut::<holospray_record::RecordState>() {
        let _ = r.finish();
    }
    if let Some(mut r) = app.world_mut().get_resource_mut::<holospray_rerun::RerunState>()
        && let Err(e) = r.finish()
    {
        r.error.get_or_insert(e);
    }
    steps
}

/// The Rerun logger's problem, if any (the trial went on without it).
pub fn rerun_error(app: &App) -> Option<String> {
    app.world().get_resource::<holospray_rerun::RerunState>().and_then(|r| r.error.clone())
}

/// The recording's problem, if any: the first error it met (the trial went on without it).
pub fn recording_error(app: &App) -> Option<String> {
    app.world().get_resource::<holospray_record::RecordState>().and_then(|r| r.error.clone())
}
