#![doc = include_str!("../README.md")]
//!
//! ## The crate
//!
//! The Rerun logger: a trial on Rerun's timeline.
//!
//! [`sink`] is plain Rust (the `--rerun` argument); [`texture`] is the core's dose-colour texture;
//! [`columns`] gathers time series to send as columns; [`plugin`] is the Bevy adapter: one
//! exclusive system in `FrameSystems::Present` gathers each step, a thread logs.

pub mod columns;
pub mod plugin;
pub mod sink;
/// The texture is the core's (the mirror paints the same one).
pub use holospray::domain::dose_texture as texture;

pub use plugin::{RerunPlugin, RerunState, open_stream};
pub use sink::RerunSink;
