//! Live lab hardware behind the same boundaries as the simulated sources.
//!
//! - [`vrpn`] — the VRPN protocol, client side (pure): cookie, framing, descriptions,
//!   tracker reports; frames converted at the boundary; jumps filtered; the source clock.
//! - [`robot`] — the robot link's frames (pure) and the firmware's logic (the emulator's).

#![allow(clippy::type_complexity, clippy::too_many_arguments)] // Bevy queries and systems

pub mod robot;
pub mod vrpn;
