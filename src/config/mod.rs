//! The run configuration.
//!
//! Every field has a default; `assets/holospray.toml` lists them all with their meaning and a test
//! holds that file and [`Config::default`] together. A user file needs only the fields it changes.
//! Unknown fields are refused (a typo must not silently fall back to a default).

use serde::{Deserialize, Serialize};
use std::path::Path;

mod lab;
mod validate;

pub use lab::*;

/// Everything that determines a run, apart from the seed and the pattern given on the command line.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub sim: SimConfig,
    pub mannequin: MannequinConfig,
    pub target: TargetConfig,
    pub nozzle: NozzleConfig,
    pub spray_model: SprayModelConfig,
    pub deposition: DepositionConfig,
    pub mocap: MocapConfig,
    pub headset: HeadsetConfig,
    pub calibration: CalibrationConfig,
    pub participant: ParticipantConfig,
    pub assist: AssistConfig,
    pub record: RecordConfig,
    pub rerun: RerunConfig,
    /// Live lab hardware (`holospray live --config lab.toml`); unused in simulation.
    pub lab: LabConfig,
    /// The placement check of a calibration (seed §III-B, `holospray placement`).
    pub placement: PlacementConfig,
    /// What the headset shows beside the dose colours.
    pub view: ViewConfig,
}

/// What the headset shows the person beside the dose colours (the WebXR page and hl2ss). Each
/// can be switched off, for a study that wants the seed's own view; the trial's files (its
/// metrics and recording hold the configuration) say which were on. Nothing here changes what
/// a trial computes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ViewConfig {
    /// A short status line in view: calibrating, the trial and its mode, paused, tracking lost.
    pub status: bool,
    /// The aim point and the spray's predicted footprint on the surface (a ring), where the
    /// nozzle will be in the middle of the next `aim_ahead_s`.
    pub aim_ring: bool,
    /// How far ahead the footprint looks, seconds (it is drawn for the nozzle's pose half of
    /// this ahead, carried by its velocity).
    pub aim_ahead_s: f64,
    /// In auto mode: the gantry's planned offset beside its present one.
    pub gantry_plan: bool,
}

impl Default for ViewConfig {
    fn default() -> Self {
        Self { status: true, aim_ring: true, aim_ahead_s: 0.2, gantry_plan: true }
    }
}

/// The placement check: a tracked box put where its hologram is shown, at targets drawn in a
/// volume within reach; and the simulated person who does it in `placement --simulate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlacementConfig {
    /// The object's name as a tracked body: what `lab.vrpn.bodies` calls it (`body = "cube"`),
    /// and the name in recordings and logs.
    pub object: String,
    /// Targets per check.
    pub targets: usize,
    /// The box the object's centre is placed in, mocap frame, metres.
    pub volume_min_m: [f64; 3],
    pub volume_max_m: [f64; 3],
    /// Standing on the table (turned about the vertical only), or any orientation.
    pub upright: bool,
    /// The object's edge lengths (a box; equal edges make its symmetries), metres.
    pub object_size_m: [f64; 3],
    /// Holding the object this still for this long confirms a placement.
    pub hold_s: f64,
    pub hold_mm: f64,
    pub hold_mrad: f64,
    /// The mean errors a calibration passes within.
    pub threshold_mm: f64,
    pub threshold_mrad: f64,
    /// The simulated person's eyes while placing, mocap frame, metres.
    pub eye_m: [f64; 3],
    /// The simulated person's errors (see `holospray_placement::placer` for the sources).
    pub placer_depth_bias_mm: [f64; 2],
    pub placer_depth_sd_mm: f64,
    pub placer_lateral_sd_mm: f64,
    pub placer_rotation_sd_mrad: f64,
}

impl Default for PlacementConfig {
    fn default() -> Self {
        Self {
            object: "cube".into(),
            targets: 10,
            volume_min_m: [0.35, 0.775, -0.2],
            volume_max_m: [0.65, 0.775, 0.2],
            upright: true,
            object_size_m: [0.05, 0.05, 0.05],
            hold_s: 1.5,
            hold_mm: 1.0,
            hold_mrad: 5.0,
            threshold_mm: 10.0,
            threshold_mrad: 20.0,
            eye_m: [0.5, 1.55, 0.55],
            placer_depth_bias_mm: [0.0, 10.0],
            placer_depth_sd_mm: 3.0,
            placer_lateral_sd_mm: 1.5,
            placer_rotation_sd_mrad: 8.0,
        }
    }
}

/// The largest seed, 2⁵³ − 1: every seed holospray writes (trials.csv, metrics.json, the
/// recordings) is below 2⁵³, where a double holds every whole number, so spreadsheets, R, pandas
/// and JavaScript read it back exact.
pub const MAX_SEED: u64 = (1 << 53) - 1;

/// The most particles a second the nozzle may emit (`nozzle.particle_rate_hz`): 50 times the
/// default. A particle lives about 0.1 s in flight, so this keeps some 10⁵ in flight (a few MB);
/// a rate of 10⁹ would ask for millions a step and the memory to hold them.
pub const MAX_PARTICLE_RATE_HZ: f32 = 1_000_000.0;

/// A seed from the command line: a whole number from 0 to [`MAX_SEED`].
///
/// ```
/// use holospray::config::parse_seed;
/// assert_eq!(parse_seed("42"), Ok(42));
/// assert!(parse_seed("9007199254740992").unwrap_err().contains("2^53"));
/// ```
pub fn parse_seed(s: &str) -> Result<u64, String> {
    let v: u64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a seed: give a whole number from 0 to {MAX_SEED}"))?;
    if v > MAX_SEED {
        return Err(format!(
            "{v} is above the largest seed, {MAX_SEED} (2^53 - 1): seeds stay below 2^53 so \
             that spreadsheets and R read them back exact"
        ));
    }
    Ok(v)
}

/// Clock and run length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Seed of every random draw of the run, at most [`MAX_SEED`].
    pub seed: u64,
    /// Fixed simulation rate, steps per second.
    pub timestep_hz: f64,
    /// Longest trial, seconds (the participant usually stops earlier).
    pub max_duration_s: f64,
}

/// The sprayed object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MannequinConfig {
    /// `"builtin"` for the generated torso-neck-head bust, or a path to a `.gltf`, `.glb` or
    /// `.obj` file with UVs (atlas convention: u right, v down, as glTF; OBJ's v is flipped).
    pub mesh: String,
    /// Atlas resolution in texels (width = height).
    pub atlas_size: u32,
    /// Where the mannequin's origin stands in the world (mocap) frame, metres.
    pub position: [f32; 3],
    /// Rotation of the mannequin about the world's up (Y) axis, degrees.
    pub yaw_deg: f32,
}

/// The target pattern and dose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TargetConfig {
    /// `area`, `strips`, `islands` (the seed's fig. 9) or a path to a PNG mask over the atlas
    /// (a pixel is target when its luminance is at least 50 %).
    pub pattern: String,
    /// Target dose T, mL/m² (1 mL/m² is a 1 µm film).
    pub dose_ml_per_m2: f32,
}

/// The robot's nozzle and gantry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NozzleConfig {
    /// Cone half-angle α, degrees; directions are Gaussian about the axis with σ = α/2,
    /// truncated at α.
    pub cone_half_angle_deg: f32,
    /// Flow Q while the valve is open, mL/s.
    pub flow_rate_ml_per_s: f32,
    /// Particles emitted per second while the valve is open (each carries Q / rate mL).
    pub particle_rate_hz: f32,
    /// Particle speed, m/s (straight flight).
    pub particle_speed_m_per_s: f32,
    /// Particle range, metres; a particle that has not hit the mannequin by then is missed volume.
    pub range_m: f32,
    /// Gantry travel (full stroke, centred on the mount), metres.
    pub gantry_travel_m: f32,
    /// Gantry maximum speed, m/s.
    pub gantry_max_speed_m_per_s: f32,
    /// Nozzle position at gantry centre in the robot's body frame, metres.
    pub mount_offset_m: [f32; 3],
}

/// The deterministic twin of the spray used for prediction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SprayModelConfig {
    /// Rings of equal probability in the cone.
    pub rings: u32,
    /// Directions per ring.
    pub per_ring: u32,
}

/// How particle hits follow a moving mannequin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DepositionConfig {
    /// Particles in flight are cast again when the mannequin has moved more than this at any
    /// point of its bounding sphere since their cast, metres (the bound on a landing's error).
    pub recast_tolerance_m: f32,
}

/// The simulated motion capture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MocapConfig {
    /// Sample rate of the mocap system, Hz.
    pub rate_hz: f64,
    /// Offset of the mocap clock from simulation time, seconds (its own clock).
    pub clock_offset_s: f64,
    /// Delay between a sample's instant and its arrival, seconds.
    pub latency_s: f64,
    /// Position noise, standard deviation per axis, metres.
    pub position_noise_m: f32,
    /// Rotation noise, standard deviation per axis (small angle), radians.
    pub rotation_noise_rad: f32,
    /// Probability that a drop-out starts at a given sample.
    pub dropout_probability: f64,
    /// Mean length of a drop-out, seconds.
    pub dropout_mean_s: f64,
    /// A body with no sample newer than this is stale (its valve closes), seconds.
    pub max_gap_s: f64,
    /// A running trial whose robot or mannequin has been stale this long is paused, for the
    /// researcher to resume once tracking is back, seconds (0: never).
    pub stale_pause_s: f64,
}

/// The simulated headset: its own drifting world frame, noise, clock and rate, and the hidden
/// offset between its optical centre and the marker the mocap tracks on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HeadsetConfig {
    /// Pose rate of the headset, Hz.
    pub rate_hz: f64,
    /// Headset clock minus mocap clock, seconds (what calibration must find; tens of ms is
    /// normal between two streams stamped on arrival).
    pub clock_offset_s: f64,
    /// Pose noise of the headset's own tracking, standard deviation per axis: metres, radians.
    pub position_noise_m: f64,
    pub rotation_noise_rad: f64,
    /// Drift of the headset's world frame: random walk, per √second, per axis: metres, radians.
    pub drift_position_m: f64,
    pub drift_rotation_rad: f64,
    /// Relocalisations: sudden jumps of the world frame, per minute on average, and their size.
    pub jumps_per_minute: f64,
    pub jump_m: f64,
    pub jump_rad: f64,
    /// The hidden optical-centre-to-marker offset `T_ro` of the simulated wearer: the optical
    /// centre's position in the marker's frame (metres) and its rotation (degrees about X, Y, Z).
    pub optical_centre_in_marker_m: [f64; 3],
    pub optical_centre_in_marker_deg: [f64; 3],
    /// The display's field of view, degrees horizontal and vertical (drawn as the headset's
    /// frustum; HoloLens 2: 43 × 29).
    pub fov_deg: [f64; 2],
}

/// Registering the headset to the mocap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationConfig {
    /// Pairs collected for the batch solve.
    pub pairs: usize,
    /// A pair is kept only when the marker has moved this far since the last kept one, metres.
    pub hold_off_m: f64,
    /// No pair is interpolated across a gap in the mocap stream larger than this, seconds.
    pub max_gap_s: f64,
    /// Clock offsets searched, ± seconds around zero (or around the streams' median time
    /// difference for recorded files with clocks of unrelated epochs).
    pub max_clock_offset_s: f64,
    /// Fewest pairs the solve accepts.
    pub min_pairs: usize,
    /// Smallest head rotation (standard deviation about the main axis), degrees.
    pub min_rotation_deg: f64,
    /// Smallest head rotation about the second axis, degrees.
    pub min_second_axis_deg: f64,
    /// Online drift filter after the batch: `kalman` (the drift's model, from the batch's
    /// covariance, drift rate and pair noise) or `exponential` (the seed's eqs. 10–11, with
    /// `filter_f` or `filter_time_constant_s`).
    pub tracking: TrackingFilter,
    /// Exponential drift filter: the coefficient f per sample (the seed's 0.01) …
    pub filter_f: f64,
    /// … or, when above zero, a time constant in seconds (f = 1 − e^(−Δt/τ)), independent of the
    /// headset's rate.
    pub filter_time_constant_s: f64,
    /// The headset frame's drift, a random walk per axis per √second: metres and radians. The
    /// batch follows the frame over the walk at this rate, or at the multiple of it (0 to 10)
    /// that the walk's own pairs make clearly more likely, and registers the frame at the walk's
    /// end. Set them from a measurement of your headset; 0 follows no drift.
    pub drift_m_per_sqrt_s: f64,
    pub drift_rad_per_sqrt_s: f64,
    /// Stop collecting as soon as the registration's predicted 95 % bound of the hologram
    /// error is under this, mm (0: collect `pairs` pairs). At least `min_pairs` are collected,
    /// at most `pairs`.
    pub stop_at_mm: f64,
    /// The same for the rotation, mrad (0: no condition on it).
    pub stop_at_mrad: f64,
    /// A registration kept with the headset's spatial anchor (the WebXR `anchors` feature) is
    /// restored in a later session within this, seconds (0: never).
    pub anchor_valid_s: f64,
    /// Fresh pairs a restored registration is checked against before it is trusted.
    pub anchor_check_pairs: usize,
    /// It is trusted when their RMS position residual is within this many times the batch
    /// solve's own, and at least `anchor_check_min_mm`.
    pub anchor_check_factor: f64,
    pub anchor_check_min_mm: f64,
}

/// The online drift filter ([`CalibrationConfig::tracking`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackingFilter {
    /// An error-state Kalman filter of the frame as a random walk.
    #[default]
    Kalman,
    /// The seed's exponential average.
    Exponential,
}

/// The simulated participant. Each participant draws its own values from these ranges
/// (uniform between the two numbers); see `plugins/sim/src/participant/mod.rs` for the sources.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParticipantConfig {
    /// Hand speed along a sweep, m/s.
    pub speed_m_per_s: [f32; 2],
    /// Distance held between nozzle and surface, metres.
    pub standoff_m: [f32; 2],
    /// Spacing between sweep lines, metres.
    pub pass_spacing_m: [f32; 2],
    /// Visual reaction time for pressing and releasing the trigger, seconds.
    pub reaction_time_s: [f32; 2],
    /// Timing error when anticipating a patch edge the participant sees coming (positive: late),
    /// seconds.
    pub anticipation_error_s: [f32; 2],
    /// Physiological tremor amplitude (8–12 Hz), metres.
    pub tremor_amplitude_m: [f32; 2],
    /// Slow positional wander of the hand (standard deviation), metres.
    pub wander_m: [f32; 2],
    /// Fraction of the target dose at which the participant sees a texel as done.
    pub done_fraction: [f32; 2],
    /// Seconds before the first movement (orienting to the task).
    pub start_delay_s: [f32; 2],
    /// A sweep over a patch that raises the visible completion (the fraction of target texels
    /// that look done) by less than this makes the participant give that patch up; it stops when
    /// no patch it has not given up on still looks unfinished.
    pub min_progress: f32,
    /// Patches still to do smaller than this many texels are ignored (too small to see).
    pub min_patch_texels: u32,
}

/// What a recording (MCAP) keeps besides the inputs, and how often.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordConfig {
    /// Dose-map snapshots (image and raw doses) per second; one more at the end.
    pub dose_snapshot_hz: f64,
    /// Frame transforms (mannequin, robot, nozzle, headset) per second.
    pub transforms_hz: f64,
    /// Score, coverage and MSE per second.
    pub score_hz: f64,
}

/// What the Rerun logger sends (`--rerun`), and how often. Nothing here changes a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RerunConfig {
    /// Poses of the bodies, the nozzle and the headset per second.
    pub transforms_hz: f64,
    /// Positions of the particles in flight per second.
    pub particles_hz: f64,
    /// Score, coverage, MSE, gantry, valve and calibration residuals per second.
    pub scalars_hz: f64,
    /// Dose-colour textures of the mannequin per second (only when a dose changed; one more
    /// at the end).
    pub dose_hz: f64,
    /// The time series are gathered for this long, seconds of simulation, and sent as columns
    /// (a viewer sees them this much later): for a viewer (`spawn`, `connect`).
    pub batch_s: f64,
    /// The same for a saved `.rrd` (`save`), which nobody watches live: longer batches are
    /// fewer Arrow chunks, each of which costs Rerun's file writer about 0.1 ms. A process
    /// killed mid-trial loses up to this much of the log (the MCAP keeps the rest).
    pub file_batch_s: f64,
}

impl Default for RerunConfig {
    fn default() -> Self {
        Self {
            transforms_hz: 30.0,
            particles_hz: 30.0,
            scalars_hz: 10.0,
            dose_hz: 2.0,
            batch_s: 0.5,
            file_batch_s: 2.0,
        }
    }
}

impl Default for RecordConfig {
    fn default() -> Self {
        Self { dose_snapshot_hz: 1.0, transforms_hz: 30.0, score_hz: 10.0 }
    }
}

/// The assistance mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AssistConfig {
    /// Name of the mode at start: `manual`, `semi_auto`, `auto` (more modes register themselves
    /// as plugins).
    pub mode: String,
    /// semi_auto and auto: the robot sprays only while the person holds the trigger (an
    /// enable); when false the trigger is ignored.
    pub trigger_enables: bool,
    /// semi_auto and auto: the valve opens when the predicted net gain of the next step is more
    /// than this fraction of its total change (Σ Δr / Σ |Δr| > h) and closes when it is below −h.
    pub hysteresis: f32,
    /// semi_auto and auto: in the predicted gain, what a target texel loses by going past the
    /// target dose counts this many times over (1: the plain ΔS). Liquid on the surface cannot
    /// be taken back, while a texel left short can still be filled on a later pass, so the
    /// robot waits for a pass that does not overlap what is done.
    pub overdose_weight: f32,
    /// auto: how far ahead the gantry is planned, seconds.
    pub horizon_s: f32,
    /// auto: length of one step of a plan, seconds.
    pub plan_step_s: f32,
    /// auto: gantry plans compared each frame (targets evenly over the travel).
    pub candidates: u32,
    /// auto: the coarser spray model used for planning (rings × directions per ring).
    pub plan_rings: u32,
    pub plan_per_ring: u32,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self { seed: 1, timestep_hz: 120.0, max_duration_s: 240.0 }
    }
}

impl Default for MannequinConfig {
    fn default() -> Self {
        Self { mesh: "builtin".into(), atlas_size: 256, position: [0.0, 0.9, 0.0], yaw_deg: 0.0 }
    }
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self { pattern: "area".into(), dose_ml_per_m2: 20.0 }
    }
}

impl Default for NozzleConfig {
    fn default() -> Self {
        Self {
            cone_half_angle_deg: 12.0,
            flow_rate_ml_per_s: 0.12,
            particle_rate_hz: 20_000.0,
            particle_speed_m_per_s: 8.0,
            range_m: 0.6,
            gantry_travel_m: 0.06,
            gantry_max_speed_m_per_s: 0.25,
            mount_offset_m: [0.0, 0.0, -0.05],
        }
    }
}

impl Default for SprayModelConfig {
    fn default() -> Self {
        Self { rings: 6, per_ring: 12 }
    }
}

impl Default for DepositionConfig {
    fn default() -> Self {
        Self { recast_tolerance_m: 0.003 }
    }
}

impl Default for MocapConfig {
    fn default() -> Self {
        Self {
            rate_hz: 240.0,
            clock_offset_s: 1234.5,
            latency_s: 0.004,
            position_noise_m: 0.0005,
            rotation_noise_rad: 0.001,
            dropout_probability: 0.002,
            dropout_mean_s: 0.03,
            max_gap_s: 0.1,
            stale_pause_s: 2.0,
        }
    }
}

impl Default for HeadsetConfig {
    fn default() -> Self {
        Self {
            rate_hz: 60.0,
            clock_offset_s: -0.040,
            position_noise_m: 0.002,
            rotation_noise_rad: 0.003,
            drift_position_m: 0.0005,
            drift_rotation_rad: 0.0002,
            jumps_per_minute: 0.5,
            jump_m: 0.05,
            jump_rad: 0.017,
            optical_centre_in_marker_m: [0.0, -0.085, -0.035],
            optical_centre_in_marker_deg: [4.0, -2.0, 1.0],
            fov_deg: [43.0, 29.0],
        }
    }
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self {
            pairs: 500,
            hold_off_m: 0.005,
            max_gap_s: 0.02,
            max_clock_offset_s: 0.5,
            min_pairs: 50,
            min_rotation_deg: 10.0,
            min_second_axis_deg: 3.0,
            tracking: TrackingFilter::Kalman,
            filter_f: 0.01,
            filter_time_constant_s: 0.0,
            drift_m_per_sqrt_s: 0.0005,
            drift_rad_per_sqrt_s: 0.0002,
            stop_at_mm: 0.0,
            stop_at_mrad: 0.0,
            anchor_valid_s: 3600.0,
            anchor_check_pairs: 30,
            anchor_check_factor: 3.0,
            anchor_check_min_mm: 2.0,
        }
    }
}

impl Default for ParticipantConfig {
    fn default() -> Self {
        Self {
            speed_m_per_s: [0.10, 0.22],
            standoff_m: [0.12, 0.18],
            pass_spacing_m: [0.02, 0.035],
            reaction_time_s: [0.19, 0.30],
            anticipation_error_s: [-0.06, 0.06],
            tremor_amplitude_m: [0.0001, 0.0005],
            wander_m: [0.001, 0.004],
            done_fraction: [0.75, 0.95],
            start_delay_s: [0.5, 1.5],
            min_progress: 0.01,
            min_patch_texels: 6,
        }
    }
}

impl Default for AssistConfig {
    fn default() -> Self {
        Self {
            mode: "manual".into(),
            trigger_enables: true,
            hysteresis: 0.1,
            overdose_weight: 32.0,
            horizon_s: 1.0,
            plan_step_s: 0.2,
            candidates: 5,
            plan_rings: 2,
            plan_per_ring: 8,
        }
    }
}

/// What went wrong reading or checking a configuration.
#[derive(Debug)]
pub struct ConfigError(pub String);

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ConfigError {}

impl Config {
    /// Parses a TOML text; missing fields keep their defaults.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let config: Config =
            toml::from_str(text).map_err(|e| ConfigError(format!("configuration: {e}")))?;
        config.validate()?;
        Ok(config)
    }

    /// Reads and parses a TOML file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            ConfigError(format!("cannot read configuration file {}: {e}", path.display()))
        })?;
        Self::from_toml_str(&text).map_err(|e| ConfigError(format!("{}: {}", path.display(), e.0)))
    }

    /// The fixed timestep, seconds.
    pub fn dt(&self) -> f64 {
        1.0 / self.sim.timestep_hz
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_file_documents_exactly_the_defaults() {
        let text = include_str!("../../assets/holospray.toml");
        let parsed = Config::from_toml_str(text).expect("assets/holospray.toml parses");
        assert_eq!(parsed, Config::default());
        // Every field of the defaults appears in the file (the file is the documentation).
        let defaults = toml::to_string(&Config::default()).unwrap();
        for line in defaults.lines().filter(|l| l.contains(" = ")) {
            let key = line.split(" = ").next().unwrap().trim();
            assert!(
                text.lines().any(|l| l.trim_start().starts_with(&format!("{key} ="))),
                "assets/holospray.toml does not document `{key}`"
            );
        }
    }

    #[test]
    fn unknown_fields_and_bad_values_are_refused_with_the_field_name() {
        let e = Config::from_toml_str("[nozzle]\nflow_rate = 1.0\n").unwrap_err();
        assert!(e.0.contains("flow_rate"), "{e}");
        let e = Config::from_toml_str("[sim]\ntimestep_hz = 0\n").unwrap_err();
        assert!(e.0.contains("sim.timestep_hz"), "{e}");
        let e = Config::from_toml_str("[participant]\nspeed_m_per_s = [0.3, 0.1]\n").unwrap_err();
        assert!(e.0.contains("participant.speed_m_per_s"), "{e}");
        let e = Config::from_toml_str("[sim]\nseed = 9007199254740992\n").unwrap_err();
        assert!(e.0.contains("sim.seed") && e.0.contains("2^53"), "{e}");
        assert!(Config::from_toml_str("[sim]\nseed = 9007199254740991\n").is_ok());
        let e = Config::from_toml_str("[nozzle]\nparticle_rate_hz = 1e9\n").unwrap_err();
        assert!(e.0.contains("nozzle.particle_rate_hz must be at most 1000000"), "{e}");
        // An atlas of 10^6 a side would be 10^12 texels: refused with the field and its range.
        let e = Config::from_toml_str("[mannequin]\natlas_size = 1000000\n").unwrap_err();
        assert!(e.0.contains("mannequin.atlas_size must be between 8 and 4096"), "{e}");
        for (field, value) in [
            ("calibration.anchor_valid_s", "-1.0"),
            ("calibration.anchor_check_pairs", "2"),
            ("view.aim_ahead_s", "0.0"),
        ] {
            let (section, key) = field.split_once('.').unwrap();
            let e = Config::from_toml_str(&format!("[{section}]\n{key} = {value}\n")).unwrap_err();
            assert!(e.0.contains(field), "{field}: {e}");
        }
    }
}
