#![doc = include_str!("../README.md")]

pub mod anchors;
pub mod calibrate;
pub mod drift;
pub mod filter;
pub mod jump;
pub mod pairing;
pub mod predict;
pub mod se3;
pub mod solve;
pub mod walks;

pub mod plugin;
pub mod poses_csv;

pub use plugin::{CalibrationPlugin, Registration};
