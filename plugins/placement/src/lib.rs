#![doc = include_str!("../README.md")]

pub mod error;
pub mod hold;
pub mod placer;
pub mod plugin;
pub mod report;
pub mod routine;
pub mod summary;
pub mod symmetry;
pub mod targets;

pub use plugin::{PlacementCheck, PlacementPlugin};

/// A rigid transform, f64 (a pose in the mocap frame unless said otherwise).
pub type Pose = nalgebra::Isometry3<f64>;
