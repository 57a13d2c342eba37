#![doc = include_str!("../README.md")]
//!
//! ## The crate
//!
//! Recording: every trial to an MCAP file the field's tools open, read back, and replayed.
//!
//! - [`format`](mod@format): the channels and their schemas (Foxglove's where they fit, holospray's own for
//!   the rest);
//! - [`writer`]: the MCAP writer (zstd chunks);
//! - [`plugin::RecordPlugin`]: records a trial, in `Present`;
//! - [`reader::Recording`]: reads a recording back (up to its last whole chunk when cut short);
//! - [`replay::ReplayPlugin`]: feeds a recording's inputs back at the steps they drove, for an
//!   exact replay or one under another assistance mode.

pub mod format;
pub mod plugin;
pub mod reader;
pub mod replay;
pub mod writer;

pub use plugin::{RecordPlugin, RecordState};
pub use reader::{MAX_RECORD_BYTES, ReadError, Recording};
pub use replay::ReplayPlugin;
