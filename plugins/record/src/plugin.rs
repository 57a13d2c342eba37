//! The recorder, in [`FrameSystems::Present`]: writes each step's inputs and the run's outputs.

use crate::format::*;
use crate::writer::{RecordError, Recorder};
use base64::Engine as _;
use bevy::math::Isometry3d;
use bevy::prelude::*;
use foxglove::messages::{
    CompressedImage, FrameTransform, FrameTransforms, Log, PoseInFrame, Quaternion, Timestamp,
    Vector3,
};
use holospray::components::*;
use holospray::systems::FrameSystems;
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
            error: None,
            started: false,
            last: Last::default(),
        });
        match recorder {
            Ok(r) => app.world_mut().resource_mut::<RecordState>().recorder = Some(r),
            Err(e) => app.world_mut().resource_mut::<RecordState>().error = Some(e.to_string()),
        }
        app.add_systems(FixedUpdate, record_step.in_set(FrameSystems::Present));
    }
}

/// The recorder and what it last wrote.
#[derive(Resource)]
pub struct RecordState {
    pub recorder: Option<Recorder>,
    /// The first error (the recording stops; the trial goes on).
    pub error: Option<String>,
    started: bool,
    last: Last,
}

#[derive(Default)]
struct Last {
    trigger: Option<bool>,
    mode: Option<String>,
    valve: Option<(bool, f32, f32)>,
    calibration: Option<String>,
    phase: Option<TrialPhase>,
}

impl RecordState {
    /// Writes the summary and closes the file (the trial's end, or Ctrl-C). Returns its path.
    pub fn finish(&mut self) -> Option<Result<PathBuf, RecordError>> {
        self.recorder.take().map(Recorder::finish)
    }
}

fn ts(ns: i64) -> Timestamp {
    let ns = ns.max(0);
    Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn pose_msg(frame: &str, ns: i64, p: &Isometry3d) -> PoseInFrame {
    PoseInFrame {
        timestamp: Some(ts(ns)),
        frame_id: frame.into(),
        pose: Some(foxglove::messages::Pose {
            position: Some(Vector3 {
                x: p.translation.x as f64,
                y: p.translation.y as f64,
                z: p.translation.z as f64,
            }),
            orientation: Some(Quaternion {
                x: p.rotation.x as f64,
                y: p.rotation.y as f64,
                z: p.rotation.z as f64,
                w: p.rotation.w as f64,
            }),
        }),
    }
}

fn transform(parent: &str, child: &str, ns: i64, p: &Isometry3d) -> FrameTransform {
    let m = pose_msg(child, ns, p);
    let pose = m.pose.unwrap_or_default();
    FrameTransform {
        timestamp: m.timestamp,
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: pose.position,
        rotation: pose.orientation,
    }
}

fn log(level: i32, ns: i64, message: String) -> Log {
    Log {
        timestamp: Some(ts(ns)),
        level,
        message,
        name: "holospray".into(),
        file: String::new(),
        line: 0,
    }
}

/// Every `hz` per second, at step `step` of length `dt`.
fn due(step: u64, dt: f64, hz: f64) -> bool {
    if hz <= 0.0 {
        return false;
    }
    let every = ((1.0 / hz) / dt).round().max(1.0) as u64;
    step.is_multiple_of(every)
}

/// One step of recording.
pub fn record_step(world: &mut World) {
    let Some(mut state) = world.remove_resource::<RecordState>() else { return };
    if state.recorder.is_some()
        && let Err(e) = write_step(world, &mut state)
    {
        state.error.get_or_insert(e.to_string());
        state.recorder = None; // stop recording; the trial goes on
    }
    world.insert_resource(state);
}

fn ns_f(t: f64) -> i64 {
    (t * 1e9).round() as i64
}

fn write_step(world: &mut World, state: &mut RecordState) -> Result<(), RecordError> {
    let clock = *world.resource::<TrialClock>();
    let (step, dt) = (clock.step, clock.dt);
    let log_ns = step_ns(step, dt);
    let config = world.resource::<RunConfig>().0.clone();
    let rec = state.recorder.as_mut().expect("checked");
    // Bodies, their samples, their poses.
    let mut bodies = Vec::new();
    let mut q = world.query::<(&TrackedBody, &PoseSamples, &Arrivals, &Pose, Has<Headset>)>();
    let mut rows: Vec<(TrackedBody, f64, Arrivals, Isometry3d, bool)> = q
        .iter(world)
        .map(|(b, inbox, a, p, h)| (b.clone(), inbox.clock_offset, a.clone(), p.0, h))
        .collect();
    rows.sort_by_key(|r| r.0.id);
    for (b, offset, _, _, _) in &rows {
        bodies.push(Body {
            id: b.id,
            name: b.name.clone(),
            topic: format!("{MOCAP_PREFIX}{}", b.name),
            clock_offset: *offset,
        });
    }
    if !state.started {
        state.started = true;
        let who = world.get_resource::<ParticipantInfo>().cloned().unwrap_or_default();
        let run = Run {
            format: 1,
            holospray_version: holospray::VERSION.into(),
            config: config.clone(),
            participant: who.index,
            traits_seed: who.traits_seed,
            participant_traits: who.traits,
            bodies: bodies.clone(),
            dt,
        };
        // The inputs of step 0 are none; the run info is logged at time 0.
        rec.json(RUN, "holospray.Run", 0, &run)?;
        rec.proto(
            LOG,
            0,
            0,
            &log(
                2,
                0,
                format!(
                    "trial start: pattern {}, mode {}, seed {}",
                    config.target.pattern, config.assist.mode, config.sim.seed
                ),
            ),
        )?;
    }
    for ((b, _, arrivals, _, is_headset), body) in rows.iter().zip(&bodies) {
        for s in &arrivals.samples {
            let ns = ns_f(s.t_source);
            rec.proto(&body.topic, log_ns, ns.max(0) as u64, &pose_msg("mocap", ns, &s.pose))?;
        }
        if *is_headset {
            for s in &arrivals.headset {
                let ns = ns_f(s.t_source);
                rec.proto(
                    HEADSET,
                    log_ns,
                    ns.max(0) as u64,
                    &pose_msg("headset_world", ns, &s.pose),
                )?;
            }
        }
        let _ = b;
    }
    // The person's trigger, the mode, the valve and gantry.
    let mut nq = world.query::<(&UserTrigger, &Trigger, &GantrySetpoint, &Nozzle, &NozzlePose)>();
    let nozzle =
        nq.iter(world).next().map(|(u, t, s, n, p)| (u.0, t.0, s.0, n.gantry_offset, p.current));
    if let Some((user, valve, setpoint, offset, _)) = nozzle {
        if state.last.trigger != Some(user) {
            state.last.trigger = Some(user);
            rec.json(TRIGGER, "holospray.Trigger", log_ns, &TriggerMsg { step, pressed: user })?;
        }
        if state.last.valve.is_none_or(|v| v != (valve, setpoint, offset)) {
            state.last.valve = Some((valve, setpoint, offset));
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
    let mode = world.resource::<ActiveAssist>().0.clone();
    if state.last.mode.as_ref() != Some(&mode) {
        if state.last.mode.is_some() {
            rec.proto(
                LOG,
                log_ns,
                log_ns,
                &log(2, log_ns as i64, format!("mode switch to {mode}")),
            )?;
        }
        state.last.mode = Some(mode.clone());
        rec.json(MODE, "holospray.Mode", log_ns, &ModeMsg { step, mode })?;
    }
    // Stop.
    let trial = *world.resource::<TrialState>();
    if state.last.phase != Some(trial.phase) {
        if trial.phase == TrialPhase::Draining {
            let reason = match trial.stop_reason {
                Some(StopReason::ParticipantDone) => "participant_done",
                Some(StopReason::MaxDuration) => "max_duration",
                Some(StopReason::Operator) | None => "operator",
            };
            rec.json(STOP, "holospray.Stop", log_ns, &StopMsg { step, reason: reason.into() })?;
            rec.proto(
                LOG,
                log_ns,
                log_ns,
                &log(2, log_ns as i64, format!("trial stop: {reason} at {:.2} s", clock.t())),
            )?;
        }
        state.last.phase = Some(trial.phase);
    }
    // Calibration.
    if let Some(a) = world.get_resource::<WorldAlignment>() {
        let status = match &a.status {
            CalibrationStatus::Idle => "idle".to_string(),
            CalibrationStatus::Collecting { .. } => "collecting".to_string(),
            CalibrationStatus::Refused { message, .. } => format!("refused: {message}"),
            CalibrationStatus::Tracking { .. } => "tracking".to_string(),
        };
        if state.last.calibration.as_ref() != Some(&status) {
            if status == "tracking" {
                rec.proto(
                    LOG,
                    log_ns,
                    log_ns,
                    &log(
                        2,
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
    let r = &config.record;
    if due(step, dt, r.transforms_hz) {
        let mut transforms = Vec::new();
        for (b, _, _, pose, _) in &rows {
            transforms.push(transform("mocap", &b.name, log_ns as i64, pose));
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
        write_doses(world, rec, log_ns, clock.t())?;
    }
    if finished {
        let metrics = holospray::systems::trial_metrics(world);
        rec.json(METRICS, "holospray.Metrics", log_ns, &metrics)?;
        rec.proto(
            LOG,
            log_ns,
            log_ns,
            &log(2, log_ns as i64, format!("trial finished: score {:.3}", metrics.score)),
        )?;
        if let Some(r) = state.finish() {
            r?;
        }
    }
    Ok(())
}

fn write_doses(world: &World, rec: &mut Recorder, log_ns: u64, t: f64) -> Result<(), RecordError> {
    let mirror = &world.resource::<DoseMirror>().0;
    let surface = world.resource::<MannequinSurface>().0.clone();
    let pattern = world.resource::<TargetPattern>();
    let atlas = &surface.atlas;
    let mut bytes = Vec::with_capacity(mirror.len() * 4);
    for d in mirror {
        bytes.extend_from_slice(&d.to_le_bytes());
    }
    rec.json(
        DOSE,
        "holospray.Doses",
        log_ns,
        &DosesMsg {
            t,
            width: atlas.width,
            height: atlas.height,
            texels: mirror.len(),
            doses_f32le_base64: base64::engine::general_purpose::STANDARD.encode(&bytes),
        },
    )?;
    let img = holospray::domain::dose_image::render_dose_map(
        atlas,
        &pattern.is_target,
        mirror,
        pattern.dose,
        1,
    );
    // Only the atlas (the legend is for people reading the PNG).
    let png = {
        let rows = atlas.height as usize;
        let w = atlas.width as usize;
        let pixels = img.pixels[..rows * w * 3].to_vec();
        let img =
            image::RgbImage::from_raw(atlas.width, atlas.height, pixels).expect("atlas-sized");
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png).map_err(|e| RecordError(e.to_string()))?;
        out.into_inner()
    };
    rec.proto(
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
}
