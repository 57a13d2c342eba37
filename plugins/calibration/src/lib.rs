//! Calibration: registers the headset's drifting world frame to the motion capture (seed §III,
//! DESIGN §4 "Calibration").
//!
//! Pure parts (no Bevy types): [`se3`] (transforms and the loop residual), [`pairing`] (matching
//! the two streams, clock offset, hold-off), [`solve`] (the batch solve and its refusals),
//! [`filter`] (the online drift filter).

pub mod calibrate;
pub mod filter;
pub mod pairing;
pub mod se3;
pub mod solve;
