//! The Rerun logger: a trial on Rerun's timeline.
//!
//! [`sink`] and [`texture`] are plain Rust (the `--rerun` argument, the dose-colour texture);
//! [`plugin`] is the Bevy adapter that logs each step from one exclusive system in
//! `FrameSystems::Present`.

pub mod columns;
pub mod plugin;
pub mod sink;
pub mod texture;

pub use plugin::{RerunPlugin, RerunState, open_stream};
pub use sink::RerunSink;
