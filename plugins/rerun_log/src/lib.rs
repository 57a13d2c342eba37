//! The Rerun logger: a trial on Rerun's timeline.
//!
//! [`sink`] and [`texture`] are plain Rust (the `--rerun` argument, the dose-colour texture);
//! [`columns`] gathers time series to send as columns; [`plugin`] is the Bevy adapter: one
//! exclusive system in `FrameSystems::Present` gathers each step, a thread logs.

pub mod columns;
pub mod plugin;
pub mod sink;
pub mod texture;

pub use plugin::{RerunPlugin, RerunState, open_stream};
pub use sink::RerunSink;
