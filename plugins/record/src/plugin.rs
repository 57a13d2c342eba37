//! The recorder, in [`FrameSystems::Present`]: writes each step's inputs and the run's outputs.

use crate::format::*;
use crate::writer::{Closing, PoseRecord, RecordError, Recorder};
use base64::Engine as _;
use bevy::math::Isometry3d;
use bevy::prelude::*;
use foxglove::messages::log::Level;
use foxglove::messages::{CompressedImage, FrameTransform, FrameTransforms, Log, Timestamp};
use holospray::components::*;
use holospray::domain::dose_texture::DoseTexture;
use holospray::systems::{FrameSystems, due};
use std::path::PathBuf;

/// Records the trial to an MCAP file.
pub struct RecordPlugin {
    pub path: PathBuf,
}

impl Plugin for RecordPlugin {
    fn build(&self, app: &mut App) {
        let recorder = Recorder::create(&self.path);
        app.insert_resource(RecordState {
            recorder: None,
            closing: None,
            error: None,
            started: false,
            last: Last::default(),
            bodies: Vec::new(),
            nozzle: None,
            picture: Default::default(),
        });
        match recorder {
            Ok(r) => app.world_mut().resource_mut::<RecordState>().recorder = Some(r),
            Err(e) => app.world_mut().resource_mut::<RecordState>().error = Some(e.to_string()),
        }
        app.add_systems(FixedUpdate, record_step.in_set(FrameSystems::Present));
    }
}

/// The recorder and what it last wrote. (`Default`: no recording.)
#[derive(Resource, Default)]
pub struct RecordState {
    pub recorder: Option<Recorder>,
    /// The recording after the trial's last frame, while its writer closes the file.
    closing: Option<Closing>,
    /// The first error (the recording stops; the trial goes on).
    pub error: Option<String>,
    started: bool,
    last: Last,
    /// The tracked bodies, by id.
    bodies: Vec<RecordedBody>,
    /// The robot's nozzle.
    nozzle: Option<Entity>,
    /// The dose snapshots' picture, kept between snapshots and repainted where the doses
    /// changed (made and used on the writer thread only).
    picture: Picture,
}

/// A tracked body as the recording names it.
struct RecordedBody {
    entity: Entity,
    /// Its pose topic.
    topic: String,
    name: String,
    is_headset: bool,
}

/// What the valve message carries besides its step.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ValveState {
    open: bool,
    setpoint: f32,
    offset: f32,
}

type Picture = std::sync::Arc<std::sync::Mutex<Option<DoseTexture>>>;

#[derive(Default)]
struct Last {
    trigger: Option<bool>,
    mode: Option<String>,
    valve: Option<ValveState>,
    calibration: Option<String>,
    phase: Option<TrialPhase>,
    /// Written only when it changes from running unpaused.
    paused: bool,
}

impl RecordState {
    /// Writes the summary and closes the file (the trial's end, or Ctrl-C), or waits for the
    /// writer to have closed it (after the trial's last frame); returns its path. An error is
    /// kept in [`RecordState::error`] too. `None` once closed.
    pub fn finish(&mut self) -> Option<Result<PathBuf, RecordError>> {
        self.finish_in_background();
        let result = self.closing.take().map(Closing::wait);
        if let Some(Err(e)) = &result {
            self.error.get_or_insert(e.to_string());
        }
        result
    }

    /// Tells the writer to write the summary and close the file, without waiting for it.
    fn finish_in_background(&mut self) {
        if let Some(r) = self.recorder.take() {
            self.closing = Some(r.finish_in_background());
        }
    }

    /// Whether the file is still being written (not yet closed by [`RecordState::finish`]).
    pub fn is_open(&self) -> bool {
        self.recorder.is_some() || self.closing.is_some()
    }
}

fn ts(ns: i64) -> Timestamp {
    crate::writer::timestamp(ns)
}

fn pose_record(frame: &'static str, ns: i64, p: &Isometry3d) -> PoseRecord {
    let (translation, rotation) = holospray::convert::iso_parts(p);
    PoseRecord { frame, ns, translation, rotation }
}

fn transform(parent: &str, child: &str, ns: i64, p: &Isometry3d) -> FrameTransform {
    let m = crate::writer::pose_in_frame(&pose_record("", ns, p));
    let pose = m.pose.unwrap_or_default();
    FrameTransform {
        timestamp: m.timestamp,
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: pose.position,
        rotation: pose.orientation,
    }
}

fn log(level: Level, ns: i64, message: String) -> Log {
    Log {
        timestamp: Some(ts(ns)),
        level: level as i32,
        message,
        name: "holospray".into(),
        file: String::new(),
        line: 0,
    }
}

/// One step of recording.
pub fn record_step(world: &mut World) {
    // Taken out of its slot, not removed from the world: a resource removed and inserted again
    // moves between archetypes every step.
    let Some(mut slot) = world.get_resource_mut::<RecordState>() else { return };
    let mut state = std::mem::take(&mut *slot);
    // Hand the messages to the writer every 0.1 s (each hand-over wakes its thread).
    let clock = *world.resource::<TrialClock>();
    let hand_over = due(clock.step, clock.dt, 10.0)
        || world.resource::<TrialState>().phase == TrialPhase::Finished;
    if state.recorder.is_some()
        && let Err(e) = write_step(world, &mut state).and_then(|()| match &mut state.recorder {
            Some(r) if hand_over => r.flush(),
            _ => Ok(()),
        })
    {
        state.error.get_or_insert(e.to_string());
        state.recorder = None; // stop recording; the trial goes on
    }
    *world.resource_mut::<RecordState>() = state;
}

fn ns_f(t: f64) -> i64 {
    (t * 1e9).round() as i64
}

fn write_step(world: &mut World, state: &mut RecordState) -> Result<(), RecordError> {
    let clock = *world.resource::<TrialClock>();
    let (step, dt) = (clock.step, clock.dt);
    let log_ns = step_ns(step, dt);
    let rec = state.recorder.as_mut().expect("checked");
    if !state.started {
        state.started = true;
        let config = world.resource::<RunConfig>().0.clone();
        // The tracked bodies (they do not change during a trial), by id.
        let mut q = world.query::<(Entity, &TrackedBody, &PoseSamples, Has<Headset>)>();
        let mut rows: Vec<_> = q
            .iter(world)
            .map(|(e, b, inbox, h)| (b.id, e, b.name.clone(), inbox.clock_offset, h))
            .collect();
        rows.sort_by_key(|r| r.0);
        let bodies: Vec<Body> = rows
            .iter()
            .map(|(id, _, name, offset, _)| Body {
                id: *id,
                name: name.clone(),
                topic: format!("{MOCAP_PREFIX}{name}"),
                clock_offset: *offset,
            })
            .collect();
        state.nozzle = world.query_filtered::<Entity, With<Nozzle>>().iter(world).next();
        state.bodies = rows
            .iter()
            .zip(&bodies)
            .map(|((_, e, name, _, h), b)| RecordedBody {
                entity: *e,
                topic: b.topic.clone(),
                name: name.clone(),
                is_headset: *h,
            })
            .collect();
        let who = world.get_resource::<ParticipantInfo>().cloned().unwrap_or_default();
        let run = Run {
            format: FORMAT,
            holospray_version: holospray::VERSION.into(),
            config: config.clone(),
            participant: who.index + 1,
            traits_seed: who.traits_seed,
            participant_traits: who.traits,
            bodies,
            dt,
        };
        // The inputs of step 0 are none; the run info is logged at time 0.
        rec.json(RUN, "holospray.Run", 0, &run)?;
        rec.proto(
            LOG,
            0,
            0,
            &log(
                Level::Info,
                0,
                format!(
                    "trial start: pattern {}, mode {}, seed {}",
                    config.target.pattern, config.assist.mode, config.sim.seed
                ),
            ),
        )?;
    }
    for RecordedBody { entity, topic, is_headset, .. } in &state.bodies {
        let Some(arrivals) = world.get::<Arrivals>(*entity) else { continue };
        for s in &arrivals.samples {
            let ns = ns_f(s.t_source);
            rec.pose(topic, log_ns, ns.max(0) as u64, pose_record("mocap", ns, &s.pose))?;
        }
        if *is_headset {
            for s in &arrivals.headset {
                let ns = ns_f(s.t_source);
                rec.pose(
                    HEADSET,
                    log_ns,
                    ns.max(0) as u64,
                    pose_record("headset_world", ns, &s.pose),
                )?;
            }
        }
    }
    // The person's trigger, the mode, the valve and gantry.
    let nozzle = state.nozzle.and_then(|e| {
        let w = &*world;
        Some((
            w.get::<UserTrigger>(e)?.0,
            w.get::<Valve>(e)?.0,
            w.get::<GantrySetpoint>(e)?.0,
            w.get::<Nozzle>(e)?.gantry_offset,
            w.get::<NozzlePose>(e)?.current,
        ))
    });
    if let Some((user, valve, setpoint, offset, _)) = nozzle {
        if state.last.trigger != Some(user) {
            state.last.trigger = Some(user);
            rec.json(TRIGGER, "holospray.Trigger", log_ns, &TriggerMsg { step, pressed: user })?;
        }
        let now = ValveState { open: valve, setpoint, offset };
        if state.last.valve != Some(now) {
            state.last.valve = Some(now);
            rec.json(
                VALVE,
                "holospray.Valve",
                log_ns,
                &ValveMsg {
                    step,
                    open: valve,
                    gantry_setpoint_m: setpoint,
                    gantry_offset_m: offset,
                },
            )?;
        }
    }
    if state.last.mode.as_deref() != Some(world.resource::<ActiveAssist>().0.as_str()) {
        let mode = world.resource::<ActiveAssist>().0.clone();
        if state.last.mode.is_some() {
            rec.proto(
                LOG,
                log_ns,
                log_ns,
                &log(Level::Info, log_ns as i64, format!("mode switch to {mode}")),
            )?;
        }
        state.last.mode = Some(mode.clone());
        rec.json(MODE, "holospray.Mode", log_ns, &ModeMsg { step, mode })?;
    }
    let trial = *world.resource::<TrialState>();
    if trial.paused != state.last.paused && trial.phase == TrialPhase::Running {
        state.last.paused = trial.paused;
        rec.json(PAUSE, "holospray.Pause", log_ns, &PauseMsg { step, paused: trial.paused })?;
        let what = if trial.paused { "paused" } else { "resumed" };
        let text = format!(
            "trial {what} at {:.2} s ({:.2} s of the trial's time)",
            clock.t(),
            trial.scored_t(&clock)
        );
        rec.proto(LOG, log_ns, log_ns, &log(Level::Info, log_ns as i64, text))?;
    }
    // Stop.
    if state.last.phase != Some(trial.phase) {
        if trial.phase == TrialPhase::Draining {
            let reason = trial.stop_reason.unwrap_or(StopReason::Operator).key();
            rec.json(STOP, "holospray.Stop", log_ns, &StopMsg { step, reason: reason.into() })?;
            rec.proto(
                LOG,
                log_ns,
                log_ns,
                &log(
                    Level::Info,
                    log_ns as i64,
                    format!("trial stop: {reason} at {:.2} s", clock.t()),
                ),
            )?;
        }
        state.last.phase = Some(trial.phase);
    }
    // Calibration.
    if let Some(a) = world.get_resource::<WorldAlignment>() {
        let unchanged = match (&a.status, state.last.calibration.as_deref()) {
            (CalibrationStatus::Idle, Some("idle")) => true,
            (CalibrationStatus::Collecting { .. }, Some("collecting")) => true,
            (CalibrationStatus::Tracking { .. }, Some("tracking")) => true,
            (CalibrationStatus::Checking { .. }, Some("checking")) => true,
            (CalibrationStatus::Refused { message, .. }, Some(last)) => {
                last.strip_prefix("refused: ") == Some(message.as_str())
            }
            _ => false,
        };
        if !unchanged {
            let status = match &a.status {
                CalibrationStatus::Idle => "idle".to_string(),
                CalibrationStatus::Collecting { .. } => "collecting".to_string(),
                CalibrationStatus::Refused { message, .. } => format!("refused: {message}"),
                CalibrationStatus::Tracking { .. } => "tracking".to_string(),
                CalibrationStatus::Checking { .. } => "checking".to_string(),
            };
            if status == "tracking" {
                rec.proto(
                    LOG,
                    log_ns,
                    log_ns,
                    &log(
                        Level::Info,
                        log_ns as i64,
                        format!(
                            "calibration solved: {:.2} mm, {:.2} mrad RMS over {} pairs",
                            a.quality.residual_mm, a.quality.residual_mrad, a.quality.pairs
                        ),
                    ),
                )?;
            }
            rec.json(
                CALIBRATION,
                "holospray.Calibration",
                log_ns,
                &CalibrationMsg {
                    step,
                    status: status.clone(),
                    pairs: a.quality.pairs,
                    residual_mm: a.quality.residual_mm,
                    residual_mrad: a.quality.residual_mrad,
                    clock_offset_s: a.quality.clock_offset_s,
                    error_mm: a.quality.error_mm,
                },
            )?;
            state.last.calibration = Some(status);
        }
    }
    // Transforms.
    let r = world.resource::<RunConfig>().0.record.clone();
    if due(step, dt, r.transforms_hz) {
        let mut transforms = Vec::new();
        for RecordedBody { entity, name, .. } in &state.bodies {
            if let Some(pose) = world.get::<Pose>(*entity) {
                transforms.push(transform("mocap", name, log_ns as i64, &pose.0));
            }
        }
        if let Some((_, _, _, _, nozzle_pose)) = nozzle {
            transforms.push(transform("mocap", "nozzle", log_ns as i64, &nozzle_pose));
        }
        if let Some(t_ho) = world.get_resource::<WorldAlignment>().and_then(|a| a.t_ho) {
            transforms.push(transform("mocap", "headset_world", log_ns as i64, &t_ho));
        }
        rec.proto(TF, log_ns, log_ns, &FrameTransforms { transforms })?;
    }
    if due(step, dt, r.score_hz)
        && let Some(s) = world.resource::<TaskScore>().series.last()
    {
        rec.json(
            SCORE,
            "holospray.Score",
            log_ns,
            &ScoreMsg { t: s.t, score: s.score, coverage: s.coverage, mse_bbox: s.mse_bbox },
        )?;
    }
    let finished = trial.phase == TrialPhase::Finished;
    if due(step, dt, r.dose_snapshot_hz) || finished {
        write_doses(world, rec, state.picture.clone(), log_ns, clock.t())?;
    }
    if finished {
        let metrics = holospray::systems::trial_metrics(world);
        rec.json(METRICS, "holospray.Metrics", log_ns, &metrics)?;
        rec.proto(
            LOG,
            log_ns,
            log_ns,
            &log(Level::Info, log_ns as i64, format!("trial finished: score {:.3}", metrics.score)),
        )?;
        // The writer closes the file on its thread; `finish` waits for it (the end of
        // `run_to_end`, the mirror's runner), so this frame does not.
        state.finish_in_background();
    }
    Ok(())
}

/// A `holospray.Doses` message as JSON, written directly: the same bytes as serialising
/// [`DosesMsg`] (base64 needs no escaping, so the long string skips serde's escaping pass).
pub fn doses_json(t: f64, width: u32, height: u32, doses: &[f32]) -> Vec<u8> {
    let mut raw = Vec::with_capacity(doses.len() * 4);
    for d in doses {
        raw.extend_from_slice(&d.to_le_bytes());
    }
    let t = serde_json::to_string(&t).unwrap_or_else(|_| "null".into());
    let mut out = format!(
        r#"{{"t":{t},"width":{width},"height":{height},"texels":{},"doses_f32le_base64":""#,
        doses.len()
    );
    base64::engine::general_purpose::STANDARD.encode_string(&raw, &mut out);
    out.push_str("\"}");
    out.into_bytes()
}

/// Queues a dose snapshot: the doses are copied here, and encoded (raw doses as base64, the
/// colour map as PNG) on the writer thread.
fn write_doses(
    world: &World,
    rec: &mut Recorder,
    picture: Picture,
    log_ns: u64,
    t: f64,
) -> Result<(), RecordError> {
    let doses = world.resource::<DoseMirror>().0.clone();
    let surface = world.resource::<MannequinSurface>().0.clone();
    let pattern = world.resource::<TargetPattern>();
    let (is_target, t_dose) = (pattern.is_target.clone(), pattern.dose);
    rec.deferred(Box::new(move |sink| {
        let atlas = &surface.atlas;
        sink.json_bytes(
            DOSE,
            "holospray.Doses",
            log_ns,
            &doses_json(t, atlas.width, atlas.height, &doses),
        )?;
        // Only the atlas (the legend is for people reading the PNG).
        let png = {
            // `atlas_rgb`'s pixels, repainted where the doses changed since the last snapshot.
            let mut picture =
                picture.lock().map_err(|_| RecordError("dose image: painter failed".into()))?;
            let img = match picture.as_mut() {
                Some(img) => {
                    img.update(&doses, &is_target, t_dose);
                    img
                }
                None => picture.insert(DoseTexture::with_bleed(
                    atlas,
                    &doses,
                    &is_target,
                    t_dose,
                    0,
                    holospray::domain::dose_image::BACKGROUND,
                )),
            };
            let mut out = Vec::new();
            let encoder = image::codecs::png::PngEncoder::new_with_quality(
                &mut out,
                image::codecs::png::CompressionType::Fast,
                image::codecs::png::FilterType::Adaptive,
            );
            image::ImageEncoder::write_image(
                encoder,
                &img.rgb,
                img.width,
                img.height,
                image::ExtendedColorType::Rgb8,
            )
            .map_err(|e| RecordError(format!("dose image: {e}")))?;
            out
        };
        sink.proto(
            DOSE_IMAGE,
            log_ns,
            log_ns,
            &CompressedImage {
                timestamp: Some(ts(log_ns as i64)),
                frame_id: "atlas".into(),
                data: png.into(),
                format: "png".into(),
            },
        )
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn doses_json_is_the_serialised_message() {
        let doses = [0.0f32, 1.5, -0.25, 1e-7, f32::MAX, 20.0, 3.0e5];
        for t in [0.0, 0.1, 12.345678901234, 1e-9, 59.99999999999] {
            let direct = doses_json(t, 4, 2, &doses);
            let raw: Vec<u8> = doses.iter().flat_map(|d| d.to_le_bytes()).collect();
            let msg = crate::format::DosesMsg {
                t,
                width: 4,
                height: 2,
                texels: doses.len(),
                doses_f32le_base64: base64::engine::general_purpose::STANDARD.encode(&raw),
            };
            assert_eq!(
                String::from_utf8(direct.clone()).unwrap(),
                serde_json::to_string(&msg).unwrap()
            );
            let back: crate::format::DosesMsg = serde_json::from_slice(&direct).unwrap();
            assert_eq!(back, msg);
        }
    }
}
