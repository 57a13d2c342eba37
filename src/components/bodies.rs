//! Tracked bodies and the robot's tool.

use bevy::math::Isometry3d;
use bevy::prelude::*;
use std::collections::VecDeque;

/// A body the motion capture tracks (mannequin, robot, headset marker).
#[derive(Component, Debug, Clone)]
pub struct TrackedBody {
    /// The source's id of the body (mocap rigid-body id).
    pub id: u32,
    /// Its name, as in the mocap configuration and the logs.
    pub name: String,
}

/// The tracked object of the placement check (`[placement] object`; seed §III-B): a rigid body
/// of the lab's, beside the robot, the mannequin and the headset marker.
#[derive(Component, Debug, Clone, Copy, Default)]
pub struct ValidationObject;

/// A body's pose in the world (mocap) frame at the current step: `world_T_body`.
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct Pose(pub Isometry3d);

/// The last poses of a body at step times, newest last, for velocity and interpolation.
#[derive(Component, Debug, Clone, Default)]
pub struct PoseHistory {
    /// `(simulation time, pose)`.
    pub poses: VecDeque<(f64, Isometry3d)>,
}

impl PoseHistory {
    /// How many step poses are kept.
    pub const CAPACITY: usize = 32;
}

/// One pose sample as a source delivered it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    /// Time of the sample on the source's own clock, seconds.
    pub t_source: f64,
    /// `world_T_body`, already converted to the world frame at the source's boundary.
    pub pose: Isometry3d,
}

/// The inbox of a tracked body: sources push samples (time-ordered), `Ingest` interpolates them
/// to the step time and drops the ones it no longer needs.
#[derive(Component, Debug, Clone, Default)]
pub struct PoseSamples {
    pub samples: VecDeque<PoseSample>,
    /// The source's clock minus simulation time, seconds: `t_sim = t_source − clock_offset`.
    pub clock_offset: f64,
}

/// What arrived for a body in this step (its mocap samples, and for the headset its own
/// reports), noted in `Ingest` before the samples are consumed: what a recorder writes and a
/// replay feeds back at the same step.
#[derive(Component, Debug, Clone, Default)]
pub struct Arrivals {
    pub samples: Vec<PoseSample>,
    pub headset: Vec<crate::components::HeadsetSample>,
    /// Source time of the newest sample and report noted so far.
    pub last_sample_t: Option<f64>,
    pub last_headset_t: Option<f64>,
}

/// Source clock time in seconds from integer nanoseconds. Sources stamp on a nanosecond grid, so
/// that a recording (which stores nanoseconds) gives back exactly the same `f64`.
#[inline]
pub fn seconds_from_ns(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

/// Whether a body's pose is current.
#[derive(Component, Debug, Clone, Copy, Default, PartialEq)]
pub struct Tracking {
    /// Simulation time of the newest sample used, if any.
    pub last_sample_t: Option<f64>,
    /// Simulation time the body's [`Pose`] is from: the step's when it was interpolated
    /// between samples around it, the newest sample's when that is held (a live source's usual
    /// case); none before the first sample.
    pub pose_t: Option<f64>,
    /// No sample for longer than the configured gap: the pose is held, and the valve of a stale
    /// robot stays shut.
    pub stale: bool,
    /// Samples consumed so far.
    pub samples_used: u64,
    /// Times the body went stale after it had been tracked (a body no source has sampled yet
    /// is stale, but not dropped out).
    pub dropouts: u32,
}

/// Marks the mannequin's tracked body (the sprayed surface moves with it).
#[derive(Component, Debug, Clone, Copy, Default)]
pub struct Mannequin;

/// Marks the handheld robot's tracked body.
#[derive(Component, Debug, Clone, Copy, Default)]
pub struct Robot;

/// The robot's nozzle on its 1-DOF gantry; a child of the robot body.
///
/// Robot body frame: −Z is the spray direction, +Y the gantry axis. The nozzle sits at
/// `mount + gantry_offset · Y` in that frame.
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct Nozzle {
    /// Current gantry position from centre, metres (within ±travel/2).
    pub gantry_offset: f32,
    /// Full gantry stroke, metres.
    pub travel: f32,
    /// Fastest gantry motion, m/s.
    pub max_speed: f32,
    /// Cone half-angle α, radians.
    pub cone_half_angle: f32,
    /// Flow Q while the valve is open, mL/s.
    pub flow_rate: f32,
    /// Nozzle position at gantry centre in the robot's body frame, metres.
    pub mount: Vec3,
}

/// The valve: open while true. Written by the active assistance mode.
#[derive(Component, Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Valve(pub bool);

/// The person's trigger button on the robot handle (read in `Ingest`).
#[derive(Component, Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UserTrigger(pub bool);

/// Where the active assistance mode wants the gantry, metres from centre. The core moves the
/// nozzle toward it within the gantry's travel and speed.
#[derive(Component, Debug, Clone, Copy, Default, PartialEq)]
pub struct GantrySetpoint(pub f32);

/// The nozzle's world pose at this step and the previous one (`world_T_nozzle`, −Z forward).
/// Particles emitted during a step leave from poses interpolated between the two.
#[derive(Component, Debug, Clone, Copy, PartialEq)]
pub struct NozzlePose {
    pub current: Isometry3d,
    /// Equal to `current` when the robot was not tracked at the previous step (nothing to
    /// interpolate from).
    pub previous: Isometry3d,
    /// Whether `current` comes from a tracked (not stale) robot.
    pub tracked: bool,
}

/// The hologram the placement check shows (seed §III-B): the validation object's box at the
/// target's intended pose, in the mocap frame. The headset links draw it through `T_ho⁻¹`
/// like the other bodies, so a registration that is off shows it off by as much; the mirror
/// draws it where it is meant to be.
#[derive(Resource, Debug, Clone, Copy, Default, PartialEq)]
pub struct PlacementHologram {
    /// The target shown now, if any.
    pub shown: Option<ShownTarget>,
    /// The object's box, edge lengths in metres (`placement.object_size_m`).
    pub size: Vec3,
}

/// A target of the placement check on show.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShownTarget {
    /// From 1.
    pub number: usize,
    /// Targets in the check.
    pub of: usize,
    /// `world_T_object` intended, mocap frame.
    pub pose: Isometry3d,
}

/// The person confirms the current placement (a key or button in the mirror; the robot's
/// trigger is read from [`UserTrigger`]).
#[derive(Message, Debug, Clone, Copy, Default)]
pub struct ConfirmPlacement;
