//! What the transport-neutral core needs of a transport (plain Rust, no Bevy types): the
//! events of its clients in (joins, poses, refresh requests, leaves), the scene's messages out.
//! The WebXR server ([`crate::server::Server`]) and the simulated headset
//! ([`crate::sim_client::SimClient`]) are the two implementations; hl2ss speaks another
//! protocol and takes the core's scene through [`crate::Outbound`] instead.

use crate::protocol;
use std::sync::Arc;

/// A message for clients.
#[derive(Debug, Clone)]
pub enum Outgoing {
    Text(Arc<str>),
    Binary(Arc<[u8]>),
    /// A texel rectangle; the transport stamps each client's own `seq` into it.
    Texels(Arc<protocol::TexelRect>),
}

/// What happened on the link, for the frame loop.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A client said a good hello (send it the mesh and the whole texture). `peer`: where it
    /// is, for the log.
    Joined { client: u32, peer: String },
    Pose {
        client: u32,
        t: f64,
        pose: protocol::WirePose,
        /// When it was read off the connection (a device's clock is put onto the trial's by
        /// its arrivals).
        arrived: std::time::Instant,
    },
    /// The client asks for the whole texture (it saw a gap).
    Refresh { client: u32 },
    /// The client's spatial anchor (its pose in the headset's frame).
    Anchor { client: u32, uuid: String, pose: protocol::WirePose, restored: bool },
    /// The client says what session it entered, or why it cannot.
    Session { client: u32, report: protocol::SessionReport },
    /// A connection ended (`reason`: why, for the log).
    Left { client: u32, reason: String },
}

/// A transport of the headset link.
pub trait Transport: Send + Sync {
    /// Events since the last call.
    fn events(&self) -> Vec<Event>;
    /// Clients connected now (past their hello).
    fn clients(&self) -> Vec<u32>;
    /// Whether any client is connected (the core does no work for nobody).
    fn has_clients(&self) -> bool {
        !self.clients().is_empty()
    }
    /// Hands `msg` to every client (or to `only`); never blocks the frame loop.
    fn send(&self, msg: &Outgoing, only: Option<u32>);
    /// Clients that missed a message and are owed a full refresh (cleared: the caller sends
    /// it).
    fn take_behind(&self) -> Vec<u32> {
        Vec::new()
    }
    /// Bytes handed to clients so far.
    fn bytes_sent(&self) -> u64;
    /// The URL a headset opens (with the pairing token), if it is reached over a network.
    fn url(&self, token: &str) -> Option<String>;
    /// What it is, for the log and the panel.
    fn describe(&self) -> String;
    /// Whether its clients are devices with clocks of their own (a browser on a headset):
    /// their poses' times are then moved onto the trial's clock by their arrivals, as the
    /// motion capture's are, so that the calibration pairs streams on one clock. An
    /// in-process headset reports on a clock of the simulation's own.
    fn remote(&self) -> bool {
        true
    }
    /// The primary client's clock on the process's wall clock, by its poses' arrivals (a
    /// remote transport's): kept by the transport, so that every trial on it maps the clock
    /// the same way. The offset after observing `poses` (`(t_client, arrived)`); an
    /// in-process transport, whose clients report on the simulation's clock, has none (0).
    fn map_clock(&self, _poses: &mut dyn Iterator<Item = (f64, std::time::Instant)>) -> f64 {
        0.0
    }
}
