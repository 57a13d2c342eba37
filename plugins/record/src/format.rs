//! The recording format: what each channel of a holospray MCAP holds.
//!
//! Foxglove's well-known schemas (protobuf) where they fit, so Foxglove and Rerun's MCAP import
//! show them; holospray's own (JSON, with a JSON Schema each) for the rest. Message log times are
//! simulation time in nanoseconds; every input is logged at the step it drove.
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/holospray/run` | `holospray.Run` (JSON) | once, first: version, configuration, seed, participant and its traits |
//! | `/mocap/<body>` | `foxglove.PoseInFrame` | every mocap sample as it arrived: the body in frame `mocap`, stamped by the mocap's clock |
//! | `/headset/pose` | `foxglove.PoseInFrame` | every report of the headset: its optical centre in frame `headset_world`, stamped by its clock |
//! | `/input/trigger` | `holospray.Trigger` (JSON) | the person's trigger, at the start and at each change |
//! | `/input/mode` | `holospray.Mode` (JSON) | the assistance mode, at the start and at each switch |
//! | `/input/stop` | `holospray.Stop` (JSON) | when and why the trial was stopped |
//! | `/input/pause` | `holospray.Pause` (JSON) | the researcher paused or resumed the trial (only when it happened) |
//! | `/tf` | `foxglove.FrameTransforms` | mocap → mannequin, robot, headset marker; robot → nozzle; mocap → headset_world (`T_ho`, once solved) |
//! | `/output/valve` | `holospray.Valve` (JSON) | the valve, the gantry set-point and position, at each change |
//! | `/output/score` | `holospray.Score` (JSON) | score, coverage, MSE in the target box |
//! | `/output/calibration` | `holospray.Calibration` (JSON) | the calibration's status and quality, at each change |
//! | `/output/dose_image` | `foxglove.CompressedImage` | the dose map in the colour scheme (PNG, one pixel a texel) |
//! | `/output/dose` | `holospray.Doses` (JSON) | every texel's dose, mL/m², little-endian f32 in atlas order, base64 |
//! | `/output/metrics` | `holospray.Metrics` (JSON) | the final metrics, once, last |
//! | `/log` | `foxglove.Log` | events: trial start and stop, mode switches, calibration solved |

use serde::{Deserialize, Serialize};

pub const RUN: &str = "/holospray/run";
pub const MOCAP_PREFIX: &str = "/mocap/";
pub const HEADSET: &str = "/headset/pose";
pub const TRIGGER: &str = "/input/trigger";
pub const MODE: &str = "/input/mode";
pub const STOP: &str = "/input/stop";
pub const PAUSE: &str = "/input/pause";
pub const TF: &str = "/tf";
pub const VALVE: &str = "/output/valve";
pub const SCORE: &str = "/output/score";
pub const CALIBRATION: &str = "/output/calibration";
pub const DOSE_IMAGE: &str = "/output/dose_image";
pub const DOSE: &str = "/output/dose";
pub const METRICS: &str = "/output/metrics";
pub const LOG: &str = "/log";

/// The profile written in the MCAP header.
pub const PROFILE: &str = "holospray";

/// The version of [`Run`] written: 2 numbers participants from 1 (as `trials.csv`, file names and
/// `metrics.json` do); 1, which the reader still accepts, numbered them from 0.
pub const FORMAT: u32 = 2;

/// The first message: what the run was.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Run {
    pub format: u32,
    pub holospray_version: String,
    pub config: holospray::config::Config,
    /// In the file, the participant's number from 1 (from 0 in format 1); read back by
    /// [`crate::reader`], the index from 0 that the simulation uses.
    pub participant: u32,
    pub traits_seed: Option<u64>,
    /// The simulated participant's traits, if one drove the trial (as `metrics.json` has them).
    pub participant_traits: Option<serde_json::Value>,
    /// Tracked bodies: id, name, the topic of their samples.
    pub bodies: Vec<Body>,
    /// Step length, seconds.
    pub dt: f64,
}

/// A tracked body in the recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub id: u32,
    pub name: String,
    pub topic: String,
    /// Its source clock minus simulation time, seconds.
    pub clock_offset: f64,
}

/// The trial paused (`true`) or resumed at `step`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PauseMsg {
    pub step: u64,
    pub paused: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TriggerMsg {
    pub step: u64,
    pub pressed: bool,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModeMsg {
    pub step: u64,
    pub mode: String,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StopMsg {
    pub step: u64,
    pub reason: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValveMsg {
    pub step: u64,
    pub open: bool,
    pub gantry_setpoint_m: f32,
    pub gantry_offset_m: f32,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScoreMsg {
    pub t: f64,
    pub score: f64,
    pub coverage: f64,
    pub mse_bbox: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationMsg {
    pub step: u64,
    pub status: String,
    pub pairs: usize,
    pub residual_mm: f64,
    pub residual_mrad: f64,
    pub clock_offset_s: f64,
    pub error_mm: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DosesMsg {
    pub t: f64,
    pub width: u32,
    pub height: u32,
    pub texels: usize,
    /// Little-endian f32 per texel, in atlas order, base64.
    pub doses_f32le_base64: String,
}

/// The JSON Schema of each of holospray's own messages (kept short: the field list).
pub fn json_schema(name: &str) -> String {
    let fields: &[(&str, &str)] = match name {
        "holospray.Run" => &[
            ("format", "integer"),
            ("holospray_version", "string"),
            ("config", "object"),
            ("participant", "integer"),
            ("bodies", "array"),
            ("dt", "number"),
        ],
        "holospray.Trigger" => &[("step", "integer"), ("pressed", "boolean")],
        "holospray.Mode" => &[("step", "integer"), ("mode", "string")],
        "holospray.Stop" => &[("step", "integer"), ("reason", "string")],
        "holospray.Pause" => &[("step", "integer"), ("paused", "boolean")],
        "holospray.Valve" => &[
            ("step", "integer"),
            ("open", "boolean"),
            ("gantry_setpoint_m", "number"),
            ("gantry_offset_m", "number"),
        ],
        "holospray.Score" => {
            &[("t", "number"), ("score", "number"), ("coverage", "number"), ("mse_bbox", "number")]
        }
        "holospray.Calibration" => &[
            ("step", "integer"),
            ("status", "string"),
            ("pairs", "integer"),
            ("residual_mm", "number"),
            ("residual_mrad", "number"),
            ("clock_offset_s", "number"),
        ],
        "holospray.Doses" => &[
            ("t", "number"),
            ("width", "integer"),
            ("height", "integer"),
            ("texels", "integer"),
            ("doses_f32le_base64", "string"),
        ],
        "holospray.Metrics" => {
            &[("score", "number"), ("mse_bbox", "number"), ("coverage", "number")]
        }
        _ => &[],
    };
    let props: Vec<String> =
        fields.iter().map(|(f, t)| format!("\"{f}\":{{\"type\":\"{t}\"}}")).collect();
    format!("{{\"title\":\"{name}\",\"type\":\"object\",\"properties\":{{{}}}}}", props.join(","))
}

/// Simulation time of a step, nanoseconds (the log time of what drove that step).
pub fn step_ns(step: u64, dt: f64) -> u64 {
    (step as f64 * dt * 1e9).round() as u64
}

/// The step of a log time.
pub fn ns_step(ns: u64, dt: f64) -> u64 {
    (ns as f64 * 1e-9 / dt).round() as u64
}
