//! The simulated headset as a client of the link (plain Rust, no Bevy types): its poses go in
//! through the core like a real headset's, and what the core sends it is encoded as for the
//! WebSocket and read back by the reference client ([`ClientView`]), so a test or a demo can
//! ask what the wearer would see.

use crate::protocol::{ClientView, WirePose};
use crate::transport::{Event, Outgoing, Transport};
use std::collections::VecDeque;
use std::sync::Mutex;

/// The simulated headset's client id on its link.
pub const SIM_CLIENT: u32 = 1;

/// An in-process headset: one client, connected from the start, never behind.
#[derive(Debug, Default)]
pub struct SimClient {
    inner: Mutex<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    pending: VecDeque<Event>,
    view: ClientView,
    seq: u32,
    bytes: u64,
    /// Messages the reference client could not read (a bug in the server side: counted and
    /// kept, for the test to show).
    unreadable: Vec<String>,
}

impl SimClient {
    pub fn new() -> Self {
        Self::default()
    }

    /// The headset reports its pose (`t` on its own clock, s).
    pub fn report(&self, t: f64, pose: WirePose) {
        if let Ok(mut i) = self.inner.lock() {
            i.pending.push_back(Event::Pose {
                client: SIM_CLIENT,
                t,
                pose,
                arrived: std::time::Instant::now(),
            });
        }
    }

    /// What the headset has of the scene now.
    pub fn view(&self) -> ClientView {
        self.inner.lock().map(|i| i.view.clone()).unwrap_or_default()
    }

    /// Messages its reference client could not read (none, unless the server side is wrong).
    pub fn unreadable(&self) -> Vec<String> {
        self.inner.lock().map(|i| i.unreadable.clone()).unwrap_or_default()
    }
}

impl Transport for SimClient {
    fn remote(&self) -> bool {
        false
    }

    fn events(&self) -> Vec<Event> {
        self.inner.lock().map(|mut i| i.pending.drain(..).collect()).unwrap_or_default()
    }

    fn clients(&self) -> Vec<u32> {
        vec![SIM_CLIENT]
    }

    fn send(&self, msg: &Outgoing, only: Option<u32>) {
        if only.is_some_and(|c| c != SIM_CLIENT) {
            return;
        }
        let Ok(mut i) = self.inner.lock() else { return };
        let i = &mut *i;
        let read = match msg {
            Outgoing::Text(t) => {
                i.bytes += t.len() as u64;
                i.view.text(t).map(|()| false)
            }
            Outgoing::Binary(b) => {
                i.bytes += b.len() as u64;
                i.view.binary(b)
            }
            Outgoing::Texels(r) => {
                i.seq += 1;
                let mut b = r.encode();
                b[1..5].copy_from_slice(&i.seq.to_le_bytes());
                i.bytes += b.len() as u64;
                i.view.binary(&b)
            }
        };
        match read {
            Ok(true) => i.pending.push_back(Event::Refresh { client: SIM_CLIENT }),
            Ok(false) => {}
            Err(e) => i.unreadable.push(e),
        }
    }

    fn bytes_sent(&self) -> u64 {
        self.inner.lock().map(|i| i.bytes).unwrap_or(0)
    }

    fn url(&self, _token: &str) -> Option<String> {
        None
    }

    fn describe(&self) -> String {
        "simulated headset, in process".into()
    }
}
