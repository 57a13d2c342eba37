//! Calibration: registers the headset's drifting world frame to the motion capture (seed §III,
//! DESIGN §4 "Calibration").
//!
//! Pure parts (no Bevy types): [`se3`] (transforms and the loop residual), [`pairing`] (matching
//! the two streams, the first guess of the clock offset, the marker's velocity, hold-off),
//! [`solve`] (the batch solve, with the clock offset as a 13th unknown, and its refusals),
//! [`calibrate`] (the two recorded streams end to end), [`filter`] (the online drift filter), and
//! [`walks`], a second walk generator written apart from the simulated headset, to test all of
//! it on motion it was not tuned on.
//!
//! The Bevy side is [`plugin::CalibrationPlugin`], in the `Calibrate` set.
//!
//! Departures from DESIGN.md §"Calibration", each measured in the README: the clock offset is
//! found with the transforms (a 13th unknown of the solve), not only by pairing; the batch's
//! `T_ho` is followed to the walk's end when the walk shows drift, so the registration is the
//! frame at the end of the walk rather than one frame for all of it; and the online filter is
//! re-seeded at a detected jump of the headset's frame instead of sliding there at `f`.

#![allow(clippy::type_complexity, clippy::too_many_arguments)] // Bevy queries and systems

pub mod calibrate;
pub mod drift;
pub mod filter;
pub mod pairing;
pub mod predict;
pub mod se3;
pub mod solve;
pub mod walks;

pub mod plugin;
pub mod poses_csv;

pub use plugin::CalibrationPlugin;
