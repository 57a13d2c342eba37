//! The Bevy adapter: one exclusive system in [`FrameSystems::Present`] gathers the step's
//! numbers; a logging thread, which owns the stream, makes every Rerun call (Rerun's time is
//! per thread, so all of them come from that one thread).
//!
//! Entities (Y up, metres, the mocap frame is `world`):
//! - `world/mannequin` (its mocap pose) with `world/mannequin/mesh`: the mesh, textured with the
//!   dose colours (the texture is re-sent at `rerun.dose_hz` when a dose changed);
//! - `world/robot` and `world/robot/nozzle` (the nozzle on its gantry, in the robot's frame);
//! - `world/particles`: the particles in flight;
//! - `world/headset_marker` (`P_r`), `world/headset_world` (the registered `T_ho`), and under it
//!   `headset` (`P_h`) with its display frustum `headset/display`;
//! - `world/validation_object`: the placement check's tracked object, when the trial tracks it
//!   (its box, green), and `world/placement_target`: the check's target on show (the object's
//!   box where it is meant to go, magenta, labelled with its number; replaced at each target, cleared after the last);
//! - `plots/…`: score, coverage, MSE in the target box, gantry offset, valve, calibration
//!   residuals and error; `events`: trial start and stop, mode switches, calibration.
//!
//! Timelines: `sim_time` (seconds of simulation) and `frame` (the fixed step).

use crate::columns::Batch;
use crate::sink::RerunSink;
use crate::texture::DoseTexture;
use bevy::prelude::*;
use holospray::components::*;
use holospray::convert::iso_parts as parts;
use holospray::systems::{FrameSystems, due};
use holospray::threads::{Background, Closing, Sent, Worker};
use rerun::RecordingStream;
use rerun::blueprint::{
    Blueprint, Horizontal, Spatial3DView, TextLogView, TimeSeriesView, Vertical,
};

/// Application id of every holospray log (the viewer groups recordings under it).
pub const APPLICATION_ID: &str = "holospray";

/// Opens the log of one run, named `name` (a trial, a replay), with the layout the viewer
/// opens on: the 3D view beside the time series over the event log.
pub fn open_stream(sink: &RerunSink, name: &str) -> Result<RecordingStream, String> {
    let blueprint = Blueprint::new(Horizontal::new([
        Spatial3DView::new("scene").with_origin("/world").into(),
        Vertical::new([
            TimeSeriesView::new("score, coverage, MSE").with_origin("/plots").into(),
            TextLogView::new("events").with_origin("/events").into(),
        ])
        .with_row_shares([2.0, 1.0])
        .into(),
    ]))
    .with_auto_views(false);
    let builder = rerun::RecordingStreamBuilder::new(APPLICATION_ID)
        .recording_name(name)
        .with_blueprint(blueprint);
    if let RerunSink::Spawn = sink {
        // Not from a background thread: the viewer process would inherit its priority.
        return builder.spawn().map_err(|e| {
            format!(
                "cannot start a Rerun viewer: {e}. Install it (`pip install rerun-sdk==0.36.3` \
                 puts `rerun` on the PATH), or use `--rerun save FILE.rrd`"
            )
        });
    }
    // Made on a background thread, so that the threads Rerun starts for it (its batcher, its
    // file writer or network client) run below the frame loop's priority too.
    holospray::threads::in_background(|| match sink {
        RerunSink::Save(path) => {
            // As the MCAP does: the folder is made (`--out o --rerun save o/t.rrd` on a fresh o).
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir).map_err(|e| {
                    format!("cannot create {} for the Rerun log: {e}", dir.display())
                })?;
            }
            builder
                .save(path)
                .map_err(|e| format!("cannot write the Rerun log {}: {e}", path.display()))
        }
        RerunSink::Spawn => unreachable!("handled above"),
        RerunSink::Connect(url) => {
            // The SDK would buffer and retry in the background; a researcher wants to know now.
            let addr = crate::sink::socket_addr(url)?;
            std::net::TcpStream::connect_timeout(&addr, std::time::Duration::from_secs(2))
                .map_err(|e| {
                    format!(
                        "nothing answers at {url} ({e}): start a viewer there first (`rerun`, \
                         or `rerun --port {} --save FILE.rrd` without a display)",
                        addr.port()
                    )
                })?;
            builder
                .connect_grpc_opts(url.clone())
                .map_err(|e| format!("cannot connect to the Rerun viewer at {url}: {e}"))
        }
    })
}

/// Logs the run to `stream` (see [`open_stream`]).
pub struct RerunPlugin {
    /// Taken by `build` (the app's [`RerunState`] holds the only handle, so that finishing
    /// the state closes the log).
    pub stream: std::sync::Mutex<Option<RecordingStream>>,
    /// The log goes to a file (`rerun.file_batch_s` then, not `rerun.batch_s`).
    pub to_file: bool,
}

impl RerunPlugin {
    pub fn new(stream: RecordingStream, to_file: bool) -> Self {
        Self { stream: std::sync::Mutex::new(Some(stream)), to_file }
    }
}

impl Plugin for RerunPlugin {
    fn build(&self, app: &mut App) {
        let stream = self.stream.lock().ok().and_then(|mut s| s.take());
        let worker = stream.map(|rec| {
            Background::start("rerun logger", QUEUE, Logger { rec, texture: None })
                .map_err(|e| format!("cannot start the Rerun logger: {e}"))
        });
        let error = match &worker {
            Some(Err(e)) => Some(e.clone()),
            _ => None,
        };
        app.insert_resource(RerunState {
            worker: worker.and_then(Result::ok),
            closing: None,
            error,
            started: false,
            texture: None,
            last: Last::default(),
            batch: Batch::default(),
            batch_started: 0,
            to_file: self.to_file,
            scene: None,
            dropped: 0,
        })
        .add_systems(FixedUpdate, log_step.in_set(FrameSystems::Present));
    }
}

/// What the frame loop hands the logging thread.
enum Work {
    Start {
        surface: std::sync::Arc<holospray::domain::surface::Surface>,
        doses: Vec<f32>,
        is_target: Vec<bool>,
        t_dose: f32,
        fov_deg: [f64; 2],
        text: String,
        /// The placement check's object's box (edge lengths), when the trial tracks it.
        validation: Option<[f32; 3]>,
    },
    /// The placement check's target now shown (its number, pose and box), or none.
    Target {
        step: u64,
        t: f64,
        shown: Option<(usize, [f32; 3], [f32; 4], [f32; 3])>,
    },
    /// The doses now: the texture is repainted where they changed, and sent if any did.
    Texture {
        step: u64,
        t: f64,
        doses: Vec<f32>,
    },
    Batch(Batch),
    Event {
        step: u64,
        t: f64,
        text: String,
        warn: bool,
    },
}

/// The logging thread: it owns the stream and makes every Rerun call (so the frame loop only
/// gathers numbers), in the order it is given them.
struct Logger {
    rec: RecordingStream,
    texture: Option<Painted>,
}

/// The dose texture as last sent, with what it is painted from.
struct Painted {
    texture: DoseTexture,
    is_target: Vec<bool>,
    /// The target dose, mL/m².
    t_dose: f32,
}

/// What the logging thread gives back: its result and the texture as last sent.
type Logged = (Result<(), String>, Option<DoseTexture>);

/// Hand-overs queued before new ones are dropped (a viewer that cannot keep up must not stall
/// the trial).
const QUEUE: usize = 256;

impl Worker for Logger {
    type Item = Work;
    type Error = String;
    type Output = Logged;

    fn take(&mut self, w: Work) -> Result<(), String> {
        do_work(&self.rec, w, &mut self.texture).map_err(|e| format!("Rerun logging stopped: {e}"))
    }

    fn close(self, mut result: Result<(), String>) -> Logged {
        let rec = self.rec;
        match rec.flush_with_timeout(std::time::Duration::from_secs(20)) {
            Ok(()) => drop(rec), // a saved file gets its footer here
            Err(e) => {
                // A viewer that went away: dropping the stream would wait for it forever.
                std::mem::forget(rec);
                result = result.and(Err(format!("the Rerun log was not fully sent: {e}")));
            }
        }
        (result, self.texture.map(|p| p.texture))
    }
}

fn do_work(rec: &RecordingStream, w: Work, texture: &mut Option<Painted>) -> LogResult {
    match w {
        Work::Start { surface, doses, is_target, t_dose, fov_deg, text, validation } => {
            start(rec, &surface, fov_deg, &text)?;
            if let Some(size) = validation {
                rec.log_static(
                    "world/validation_object",
                    &rerun::Boxes3D::from_half_sizes([size.map(|x| x / 2.0)])
                        .with_colors([rerun::Color::from_rgb(80, 230, 130)]),
                )?;
            }
            let tex = DoseTexture::new(&surface.atlas, &doses, &is_target, t_dose);
            *texture = Some(Painted { texture: tex, is_target, t_dose });
            send_texture(rec, texture, 0, 0.0)?;
        }
        Work::Texture { step, t, doses } => {
            if let Some(p) = texture.as_mut() {
                p.texture.update(&doses, &p.is_target, p.t_dose);
            }
            send_texture(rec, texture, step, t)?;
        }
        Work::Target { step, t, shown: Some((number, p, q, size)) } => {
            let rec = at(rec, step, t);
            rec.log(
                "world/placement_target",
                &rerun::Transform3D::from_translation_rotation(p, rerun::Quaternion::from_xyzw(q)),
            )?;
            rec.log(
                "world/placement_target",
                &rerun::Boxes3D::from_half_sizes([size.map(|x| x / 2.0)])
                    .with_colors([rerun::Color::from_rgb(255, 38, 217)])
                    .with_labels([format!("target {number}")]),
            )?;
        }
        Work::Target { step, t, shown: None } => {
            at(rec, step, t).log("world/placement_target", &rerun::Clear::flat())?;
        }
        Work::Batch(mut b) => b.send(rec)?,
        Work::Event { step, t, text, warn } => {
            let level = if warn { rerun::TextLogLevel::WARN } else { rerun::TextLogLevel::INFO };
            at(rec, step, t).log("events", &rerun::TextLog::new(text).with_level(level))?;
        }
    }
    Ok(())
}

fn send_texture(
    rec: &RecordingStream,
    texture: &mut Option<Painted>,
    step: u64,
    t: f64,
) -> LogResult {
    if let Some(Painted { texture: tex, .. }) = texture.as_mut()
        && tex.take_dirty()
    {
        at(rec, step, t).log(
            "world/mannequin/mesh",
            &rerun::Mesh3D::update_fields().with_albedo_texture(
                rerun::datatypes::ImageFormat::rgb8([tex.width, tex.height]),
                tex.rgb.clone(),
            ),
        )?;
    }
    Ok(())
}

/// The logger's frame-loop side, and what it last sent. (`Default`: no log.)
#[derive(Resource, Default)]
pub struct RerunState {
    worker: Option<Background<Logger>>,
    /// The logging thread after the trial's last frame, while it sends the rest and closes.
    closing: Option<Closing<Logger>>,
    /// The first error (logging stops; the trial goes on).
    pub error: Option<String>,
    started: bool,
    /// The final texture, once the log is closed.
    texture: Option<DoseTexture>,
    last: Last,
    batch: Batch,
    /// Step of the oldest row in `batch`.
    batch_started: u64,
    to_file: bool,
    /// The scene's entities (they do not change during a trial), found at the first step.
    scene: Option<SceneEntities>,
    /// Hand-overs dropped because the logging thread was behind.
    dropped: u64,
}

/// Where the logger reads from, so that a step looks entities up instead of querying.
struct SceneEntities {
    /// Tracked bodies with their entity paths.
    bodies: Vec<(Entity, &'static str)>,
    robot: Option<Entity>,
    nozzle: Option<Entity>,
    headset: Option<Entity>,
    particles: QueryState<(&'static SprayParticle, &'static Position)>,
    /// The tracked bodies' tracking state (a body lost and found again).
    tracking: QueryState<(Entity, &'static TrackedBody, &'static Tracking)>,
}

impl SceneEntities {
    fn find(world: &mut World) -> Self {
        let mut q = world.query::<(
            Entity,
            &TrackedBody,
            Has<Mannequin>,
            Has<Robot>,
            Has<Headset>,
            Has<ValidationObject>,
        )>();
        let mut found: Vec<(u32, Entity, &'static str)> = q
            .iter(world)
            .filter_map(|(e, b, m, r, h, v)| {
                let path = if m {
                    "world/mannequin"
                } else if r {
                    "world/robot"
                } else if h {
                    "world/headset_marker"
                } else if v {
                    "world/validation_object"
                } else {
                    return None;
                };
                Some((b.id, e, path))
            })
            .collect();
        found.sort_by_key(|f| f.0);
        let robot = found.iter().find(|f| f.2 == "world/robot").map(|f| f.1);
        let headset = found.iter().find(|f| f.2 == "world/headset_marker").map(|f| f.1);
        let nozzle = world.query_filtered::<Entity, With<Nozzle>>().iter(world).next();
        SceneEntities {
            bodies: found.into_iter().map(|(_, e, p)| (e, p)).collect(),
            robot,
            nozzle,
            headset,
            particles: world.query(),
            tracking: world.query(),
        }
    }
}

#[derive(Default)]
struct Last {
    mode: Option<String>,
    /// The placement target last logged (its number).
    target: Option<usize>,
    phase: Option<TrialPhase>,
    /// The calibration status last logged: its kind, and the refusal's message.
    calibration: Option<(u8, String)>,
    /// Bodies last logged as stale.
    stale: std::collections::HashSet<Entity>,
}

impl RerunState {
    /// The dose-colour texture as last sent (once the log is closed).
    pub fn texture(&self) -> Option<&DoseTexture> {
        self.texture.as_ref()
    }

    /// Whether the log is still open (not yet closed by [`RerunState::finish`]).
    pub fn is_open(&self) -> bool {
        self.worker.is_some() || self.closing.is_some()
    }

    /// Hands `w` to the logging thread; drops it if the thread is behind.
    fn send(&mut self, w: Work) {
        let Some(worker) = &self.worker else { return };
        match worker.try_send(w) {
            Sent::Sent => {}
            Sent::Full => self.dropped += 1,
            Sent::Stopped => {
                // The thread stopped on an error; finishing collects it.
                let _ = self.finish();
            }
        }
    }

    /// Sends what is gathered and tells the logging thread to send everything and close the
    /// log, without waiting for it (the trial's last frame). Idempotent.
    fn finish_in_background(&mut self) {
        let Some(worker) = self.worker.take() else { return };
        let batch = std::mem::take(&mut self.batch);
        worker.send(Work::Batch(batch));
        self.closing = Some(worker.finish_in_background());
    }

    /// Sends what is gathered, waits for the logging thread to send everything and closes the
    /// log (the trial's end, or Ctrl-C). Idempotent.
    pub fn finish(&mut self) -> Result<(), String> {
        self.finish_in_background();
        let Some(closing) = self.closing.take() else { return Ok(()) };
        let (result, texture) = closing.wait().unwrap_or_else(|e| (Err(e.to_string()), None));
        self.texture = texture;
        let result = if self.dropped > 0 {
            result.and(Err(format!(
                "the Rerun logger fell behind and dropped {} hand-overs (a slow viewer?)",
                self.dropped
            )))
        } else {
            result
        };
        if let Err(e) = &result {
            self.error.get_or_insert(e.clone());
        }
        result
    }
}

/// `rec` with its time set to `step`, `t` (the time series go as columns, with their own
/// times; only the rare row-wise logs need this).
fn at(rec: &RecordingStream, step: u64, t: f64) -> &RecordingStream {
    rec.set_time_sequence("frame", step as i64);
    rec.set_duration_secs("sim_time", t);
    rec
}

type LogResult = Result<(), rerun::RecordingStreamError>;

/// One step of logging: gather this step's numbers; hand them over when due.
pub fn log_step(world: &mut World) {
    // Taken out of its slot, not removed from the world: a resource removed and inserted again
    // moves between archetypes every step.
    let Some(mut slot) = world.get_resource_mut::<RerunState>() else { return };
    let mut state = std::mem::take(&mut *slot);
    if state.worker.is_some() {
        gather(world, &mut state);
        if world.resource::<TrialState>().phase == TrialPhase::Finished {
            // The logging thread closes the log; `finish` waits for it (the end of
            // `run_to_end`, the mirror's runner), so this frame does not.
            state.finish_in_background();
        }
    }
    *world.resource_mut::<RerunState>() = state;
}

fn gather(world: &mut World, state: &mut RerunState) {
    let clock = *world.resource::<TrialClock>();
    let (step, t) = (clock.step, clock.t());
    let r = world.resource::<RunConfig>().0.rerun.clone();
    if !state.started {
        state.started = true;
        state.scene = Some(SceneEntities::find(world));
        let config = &world.resource::<RunConfig>().0;
        let pattern = world.resource::<TargetPattern>();
        let who = world.get_resource::<ParticipantInfo>().cloned().unwrap_or_default();
        let work = Work::Start {
            surface: world.resource::<MannequinSurface>().0.clone(),
            doses: world.resource::<DoseMirror>().0.clone(),
            is_target: pattern.is_target.clone(),
            t_dose: pattern.dose,
            fov_deg: config.headset.fov_deg,
            text: format!(
                "trial start: pattern {}, mode {}, seed {}, participant {}",
                config.target.pattern,
                config.assist.mode,
                config.sim.seed,
                who.index + 1
            ),
            validation: state
                .scene
                .as_ref()
                .is_some_and(|s| s.bodies.iter().any(|b| b.1 == "world/validation_object"))
                .then(|| config.placement.object_size_m.map(|x| x as f32)),
        };
        state.send(work);
    }
    let trial = *world.resource::<TrialState>();
    let finished = trial.phase == TrialPhase::Finished;
    if due(step, clock.dt, r.dose_hz) || finished {
        let doses = world.resource::<DoseMirror>().0.clone();
        state.send(Work::Texture { step, t, doses });
    }
    if state.batch.rows() == 0 {
        state.batch_started = step;
    }
    let scene = state.scene.as_mut().expect("found at the first step");
    if due(step, clock.dt, r.transforms_hz) {
        log_bodies(world, scene, &mut state.batch, step, t);
    }
    if due(step, clock.dt, r.particles_hz) {
        let q = scene.particles.iter(world);
        let points = q.filter(|(p, _)| p.in_flight).map(|(_, x)| x.0.to_array());
        state.batch.points("world/particles", step, t, points);
    }
    if due(step, clock.dt, r.scalars_hz) {
        log_scalars(world, scene, &mut state.batch, step, t);
    }
    let batch_s = if state.to_file { r.file_batch_s } else { r.batch_s };
    if !finished && (step - state.batch_started) as f64 * clock.dt >= batch_s {
        let batch = state.batch.take_reserved();
        state.send(Work::Batch(batch));
    }
    log_events(world, state, &trial, step, t);
    if let Some(h) = world.get_resource::<PlacementHologram>() {
        let now = h.shown.map(|s| s.number);
        if now != state.last.target {
            state.last.target = now;
            let shown = h.shown.map(|s| {
                let (p, q) = parts(&s.pose);
                (s.number, p, q, h.size.to_array())
            });
            state.send(Work::Target { step, t, shown });
        }
    }
}

/// The static part of the log: axes, the mesh, the frustum, the series' names, the first event.
fn start(
    rec: &RecordingStream,
    surface: &holospray::domain::surface::Surface,
    fov_deg: [f64; 2],
    text: &str,
) -> LogResult {
    rec.log_static("world", &rerun::ViewCoordinates::RIGHT_HAND_Y_UP())?;
    let mesh = &surface.mesh;
    let mut m = rerun::Mesh3D::new(mesh.positions.iter().copied())
        .with_triangle_indices(mesh.triangles.iter().map(|t| rerun::TriangleIndices::from(*t)))
        .with_vertex_texcoords(mesh.uvs.iter().copied());
    if let Some(n) = &mesh.normals {
        m = m.with_vertex_normals(n.iter().copied());
    }
    rec.log_static("world/mannequin/mesh", &m)?;
    for (path, length) in
        [("world/robot", 0.05), ("world/robot/nozzle", 0.02), ("world/headset_marker", 0.04)]
    {
        rec.log_static(path, &rerun::TransformAxes3D::new(length))?;
    }
    rec.log_static(
        "world/particles",
        &rerun::Points3D::update_fields()
            .with_radii([0.002])
            .with_colors([rerun::Color::from_rgb(40, 120, 255)]),
    )?;
    let [h, v] = fov_deg;
    let aspect = (h.to_radians() / 2.0).tan() / (v.to_radians() / 2.0).tan();
    rec.log_static(
        "world/headset_world/headset/display",
        &rerun::Pinhole::from_fov_and_aspect_ratio(v.to_radians() as f32, aspect as f32)
            .with_camera_xyz(rerun::components::ViewCoordinates::RUB)
            .with_image_plane_distance(0.3),
    )?;
    for (path, name) in [
        ("plots/score", "score"),
        ("plots/coverage", "coverage"),
        ("plots/mse_bbox", "MSE in the target box"),
        ("plots/gantry_offset_mm", "gantry offset (mm)"),
        ("plots/valve_open", "valve open"),
        ("plots/calibration/residual_mm", "calibration residual (mm)"),
        ("plots/calibration/residual_mrad", "calibration residual (mrad)"),
        ("plots/calibration/error_mm", "hologram error vs truth (mm)"),
    ] {
        rec.log_static(path, &rerun::SeriesLines::new().with_names([name]))?;
    }
    at(rec, 0, 0.0).log("events", &rerun::TextLog::new(text).with_level(rerun::TextLogLevel::INFO))
}

fn log_bodies(world: &World, scene: &SceneEntities, batch: &mut Batch, step: u64, t: f64) {
    for &(entity, path) in &scene.bodies {
        if let Some(pose) = world.get::<Pose>(entity) {
            let (tr, q) = parts(&pose.0);
            batch.pose(path, step, t, tr, q);
        }
    }
    let robot = scene.robot.and_then(|e| world.get::<Pose>(e)).map(|p| p.0);
    let nozzle = scene.nozzle.and_then(|e| world.get::<NozzlePose>(e));
    if let (Some(robot), Some(n)) = (robot, nozzle) {
        let (tr, q) = parts(&(robot.inverse() * n.current));
        batch.pose("world/robot/nozzle", step, t, tr, q);
    }
    if let Some(t_ho) = world.get_resource::<WorldAlignment>().and_then(|a| a.t_ho) {
        let (tr, q) = parts(&t_ho);
        batch.pose("world/headset_world", step, t, tr, q);
    }
    if let Some(p_h) =
        scene.headset.and_then(|e| world.get::<HeadsetPose>(e)).and_then(|h| h.latest)
    {
        let (tr, q) = parts(&p_h.pose);
        batch.pose("world/headset_world/headset", step, t, tr, q);
    }
}

fn log_scalars(world: &World, scene: &SceneEntities, batch: &mut Batch, step: u64, t: f64) {
    if let Some(s) = world.resource::<TaskScore>().series.last().copied() {
        batch.scalar("plots/score", step, t, s.score);
        batch.scalar("plots/coverage", step, t, s.coverage);
        batch.scalar("plots/mse_bbox", step, t, s.mse_bbox);
    }
    let nozzle = scene.nozzle.and_then(|e| Some((world.get::<Nozzle>(e)?, world.get::<Valve>(e)?)));
    if let Some((n, v)) = nozzle {
        batch.scalar("plots/gantry_offset_mm", step, t, n.gantry_offset as f64 * 1e3);
        batch.scalar("plots/valve_open", step, t, v.0 as u8 as f64);
    }
    if let Some(a) = world.get_resource::<WorldAlignment>()
        && matches!(a.status, CalibrationStatus::Tracking { .. })
    {
        let q = a.quality;
        batch.scalar("plots/calibration/residual_mm", step, t, q.residual_mm);
        batch.scalar("plots/calibration/residual_mrad", step, t, q.residual_mrad);
        if let Some(e) = q.error_mm {
            batch.scalar("plots/calibration/error_mm", step, t, e);
        }
    }
}

fn log_events(world: &mut World, state: &mut RerunState, trial: &TrialState, step: u64, t: f64) {
    let event = |state: &mut RerunState, text: String, warn: bool| {
        state.send(Work::Event { step, t, text, warn })
    };
    if state.last.mode.as_deref() != Some(world.resource::<ActiveAssist>().0.as_str()) {
        let mode = world.resource::<ActiveAssist>().0.clone();
        if state.last.mode.is_some() {
            event(state, format!("mode switch to {mode} at {t:.2} s"), false);
        }
        state.last.mode = Some(mode);
    }
    if let Some(a) = world.get_resource::<WorldAlignment>() {
        let key = match &a.status {
            CalibrationStatus::Idle => (0, ""),
            CalibrationStatus::Collecting { .. } => (1, ""),
            CalibrationStatus::Refused { message, .. } => (2, message.as_str()),
            CalibrationStatus::Tracking { .. } => (3, ""),
            CalibrationStatus::Checking { .. } => (4, ""),
        };
        if state.last.calibration.as_ref().is_none_or(|(k, m)| (*k, m.as_str()) != key) {
            let q = a.quality;
            let text = match &a.status {
                CalibrationStatus::Idle => None,
                CalibrationStatus::Collecting { target, .. } => {
                    Some((format!("calibration: collecting {target} pose pairs"), false))
                }
                CalibrationStatus::Refused { message, .. } => {
                    Some((format!("calibration refused: {message}"), true))
                }
                CalibrationStatus::Checking { target, .. } => Some((
                    format!("calibration: checking the anchor's registration on {target} pairs"),
                    false,
                )),
                CalibrationStatus::Tracking { .. } => Some((
                    format!(
                        "calibration solved: {:.2} mm, {:.2} mrad RMS over {} pairs, clock offset {:.1} ms",
                        q.residual_mm,
                        q.residual_mrad,
                        q.pairs,
                        q.clock_offset_s * 1e3
                    ),
                    false,
                )),
            };
            state.last.calibration = Some((key.0, key.1.to_string()));
            if let Some((text, warn)) = text {
                event(state, text, warn);
            }
        }
    }
    // A body lost by the motion capture, and found again.
    let mut changes = Vec::new();
    let scene = state.scene.as_mut().expect("found at the first step");
    for (e, b, tracking) in scene.tracking.iter(world) {
        let was = state.last.stale.contains(&e);
        // Not yet tracked at all (before its first sample) is not a loss.
        if tracking.stale != was && (tracking.last_sample_t.is_some() || was) {
            changes.push((e, b.name.clone(), tracking.stale));
        }
    }
    for (e, name, stale) in changes {
        if stale {
            state.last.stale.insert(e);
            event(state, format!("{name} stale at {t:.2} s: no motion capture sample"), true);
        } else {
            state.last.stale.remove(&e);
            event(state, format!("{name} tracked again at {t:.2} s"), false);
        }
    }
    if state.last.phase != Some(trial.phase) {
        state.last.phase = Some(trial.phase);
        match trial.phase {
            TrialPhase::Draining => {
                let reason = trial.stop_reason.unwrap_or(StopReason::Operator).describe();
                event(state, format!("trial stop at {t:.2} s: {reason}"), false);
            }
            TrialPhase::Finished => {
                let score = world.resource::<TaskScore>().series.last().map_or(0.0, |s| s.score);
                let text = format!(
                    "trial finished: score {score:.3} (pattern {}, mode {})",
                    world.resource::<RunConfig>().0.target.pattern,
                    world.resource::<ActiveAssist>().0
                );
                event(state, text, false);
            }
            TrialPhase::Running => {}
        }
    }
}
