//! The headset and its registration to the motion capture.

use bevy::math::Isometry3d;
use bevy::prelude::*;
use std::collections::VecDeque;

/// Marks the headset's tracked body: its [`crate::components::Pose`] is the marker on the
/// headset in the mocap frame, `P_r`.
#[derive(Component, Debug, Clone, Copy, Default)]
pub struct Headset;

/// One pose the headset reported of itself: its optical centre in its own world frame, `P_h`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadsetSample {
    /// Seconds on the headset's clock: the simulated headset's own, or for a real headset the
    /// device's moved onto the trial's clock by arrival (by its link, as the mocap's are).
    pub t_source: f64,
    pub pose: Isometry3d,
}

/// The headset's inbox (sources push, in time order; the calibration reads and drains it) and
/// its latest pose.
#[derive(Component, Debug, Clone, Default)]
pub struct HeadsetPose {
    pub samples: VecDeque<HeadsetSample>,
    /// The newest `P_h`.
    pub latest: Option<HeadsetSample>,
}

/// The raw mocap samples a body received over the last [`RecentSamples::SECONDS`], kept by
/// `Ingest` for bodies that carry this component (calibration pairs against them).
#[derive(Component, Debug, Clone, Default)]
pub struct RecentSamples {
    pub samples: VecDeque<crate::components::PoseSample>,
}

impl RecentSamples {
    /// How much history is kept, seconds of source time.
    pub const SECONDS: f64 = 3.0;
}

/// Where calibration stands (for the mirror, the logger and the CLI).
#[derive(Debug, Clone, PartialEq, Default)]
pub enum CalibrationStatus {
    /// Not started (no headset, or waiting for a start).
    #[default]
    Idle,
    /// Collecting pose pairs for the batch solve.
    Collecting { pairs: usize, target: usize },
    /// The last batch was refused; collecting again. The message says what motion was missing.
    Refused { message: String, pairs: usize, target: usize },
    /// Solved, and following the drift with the filter.
    Tracking { samples: u64 },
    /// A registration restored from the headset's spatial anchor, checked against fresh pairs
    /// before it is trusted (collection for a walk goes on meanwhile).
    Checking { pairs: usize, target: usize },
}

/// The registration of the headset's world frame to the mocap (DESIGN §2 `WorldAlignment`).
#[derive(Resource, Debug, Clone, Default)]
pub struct WorldAlignment {
    pub status: CalibrationStatus,
    /// Headset world frame in the mocap frame, filtered (`None` until solved).
    pub t_ho: Option<Isometry3d>,
    /// Optical centre in the marker frame (`None` until solved).
    pub t_ro: Option<Isometry3d>,
    pub quality: AlignmentQuality,
}

/// How good the registration is.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AlignmentQuality {
    /// RMS residuals of the batch solve, mm and mrad.
    pub residual_mm: f64,
    pub residual_mrad: f64,
    pub pairs: usize,
    pub inliers: usize,
    /// Mocap clock minus headset clock, seconds.
    pub clock_offset_s: f64,
    /// Head rotation spread about its principal axes, degrees.
    pub excitation_deg: [f64; 3],
    /// Simulation only: the registered hologram's error against the truth, mm and mrad.
    pub error_mm: Option<f64>,
    pub error_mrad: Option<f64>,
    /// The hologram error the last solve predicts over the working volume, and its 95 % bound:
    /// mm, mrad (while collecting with `calibration.stop_at_mm`, the bound of the pairs so far).
    pub predicted_mm: Option<f64>,
    pub bound_mm: Option<f64>,
    pub bound_mrad: Option<f64>,
    /// Trial time the registration in force was taken, seconds (`None` until solved).
    pub solved_at_s: Option<f64>,
}

/// A spatial anchor the headset keeps (WebXR `anchors`), as its page reports it about once a
/// second: its persistent id, its pose in the headset's frame now (`T_ha`), and whether it was
/// restored from an earlier session (or made in this one).
#[derive(Message, Debug, Clone, PartialEq)]
pub struct HeadsetAnchor {
    pub uuid: String,
    pub t_ha: Isometry3d,
    pub restored: bool,
}

/// The headset began a new immersive session: its frame is a new one, and a registration of
/// the last session's frame no longer holds.
#[derive(Message, Debug, Clone, Copy, Default)]
pub struct HeadsetSessionStarted;

/// What the calibration did that the operator should read (an anchor's registration kept,
/// restored or refused): `(trial time, line)`, oldest first.
#[derive(Resource, Debug, Clone, Default)]
pub struct CalibrationLog(pub Vec<(f64, String)>);

/// Ask the calibration to collect and solve again.
#[derive(Message, Debug, Clone, Copy, Default)]
pub struct Recalibrate;

/// What the person wearing the headset is asked to do now, in a short sentence shown in view
/// (the placement check's target; a study session's step). Set by whoever runs the step;
/// the headset links send it with their status.
#[derive(Resource, Debug, Clone, Default, PartialEq, Eq)]
pub struct HeadsetPrompt(pub Option<String>);
