//! The robot's firmware on a pseudo-terminal: what `holospray-robot-emu` runs, and the
//! tests in process (unix).

use crate::robot::{Firmware, FirmwareEvent, Frame, Reader};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;

/// Seconds on CLOCK_MONOTONIC (comparable between processes on one machine).
pub fn mono() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: a valid timespec to fill.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// A pseudo-terminal pair: the device side (`master`) and the port holospray opens (`name`).
pub struct Pty {
    pub master: i32,
    slave: i32,
    pub name: String,
}

impl Drop for Pty {
    fn drop(&mut self) {
        // SAFETY: our own descriptors, closed once.
        unsafe {
            libc::close(self.master);
            libc::close(self.slave);
        }
    }
}

/// Makes a raw pty pair (the slave stays open here too, so the master never hangs up
/// between holospray's runs).
pub fn open_pty() -> std::io::Result<Pty> {
    let (mut master, mut slave) = (0, 0);
    // SAFETY: openpty fills two descriptors; the name, termios and winsize are optional.
    let r = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    if r != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: slave is an open terminal; the termios is filled before use; ttyname's buffer
    // is read at once.
    let name = unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(slave, &mut t) == 0 {
            libc::cfmakeraw(&mut t);
            libc::tcsetattr(slave, libc::TCSANOW, &t);
        }
        let flags = libc::fcntl(master, libc::F_GETFL);
        libc::fcntl(master, libc::F_SETFL, flags | libc::O_NONBLOCK);
        let p = libc::ttyname(slave);
        if p.is_null() {
            let e = std::io::Error::last_os_error();
            libc::close(master);
            libc::close(slave);
            return Err(e);
        }
        std::ffi::CStr::from_ptr(p).to_string_lossy().into_owned()
    };
    Ok(Pty { master, slave, name })
}

/// Runs the firmware on `pty` until `stop` (or `quit` on `input`): commands in, the valve and
/// the gantry, the heartbeat, a state frame every 10 ms. `say` gets each event as JSON
/// (valve changes and refused frames with their CLOCK_MONOTONIC time `mono`).
/// `input`: `trigger 1`, `trigger 0`, `garbage` (a corrupted state frame, then a good one),
/// `quit`.
pub fn serve(
    pty: &Pty,
    half_travel_m: f32,
    speed_m_per_s: f32,
    input: &Receiver<String>,
    stop: &AtomicBool,
    say: &mut dyn FnMut(serde_json::Value),
) {
    let master = pty.master;
    let t0 = mono();
    let mut fw = Firmware::new(half_travel_m, speed_m_per_s, 0.0);
    let mut reader = Reader::new();
    let (mut seq, mut next_state, mut rejected, mut last_stats) = (0u8, 0.0, 0u64, 0.0);
    let mut first_command = true;
    let mut buf = [0u8; 512];
    while !stop.load(Ordering::Relaxed) {
        let now = mono() - t0;
        // Wake for the next state frame, the heartbeat deadline, or bytes.
        let until = fw.deadline().map_or(next_state, |d: f64| d.min(next_state));
        let wait_ms = ((until - now) * 1000.0).clamp(0.0, 10.0) as i32;
        let mut fds = libc::pollfd { fd: master, events: libc::POLLIN, revents: 0 };
        // SAFETY: one valid pollfd.
        unsafe { libc::poll(&mut fds, 1, wait_ms) };
        // SAFETY: reading into a buffer of its length from our descriptor.
        let n = unsafe { libc::read(master, buf.as_mut_ptr().cast(), buf.len()) };
        let t = mono() - t0;
        if n > 0 {
            reader.push(&buf[..n as usize]);
            while let Some(f) = reader.next_frame() {
                if let Frame::Command { seq: s, command } = f {
                    if first_command {
                        first_command = false;
                        say(serde_json::json!({"event": "first_command", "mono": t0 + t}));
                    }
                    if let Some(FirmwareEvent::Valve { open, heartbeat }) =
                        fw.command(t, s, command)
                    {
                        say(
                            serde_json::json!({"event": "valve", "open": open, "heartbeat": heartbeat, "mono": t0 + t, "t": t}),
                        );
                    }
                }
            }
            if reader.rejected > rejected {
                rejected = reader.rejected;
                say(serde_json::json!({"event": "rejected", "total": rejected, "mono": t0 + t}));
            }
        }
        if let Some(FirmwareEvent::Valve { open, heartbeat }) = fw.tick(t) {
            say(
                serde_json::json!({"event": "valve", "open": open, "heartbeat": heartbeat, "mono": t0 + t, "t": t}),
            );
        }
        let mut garbage = false;
        while let Ok(cmd) = input.try_recv() {
            match cmd.as_str() {
                "trigger 1" => fw.trigger = true,
                "trigger 0" => fw.trigger = false,
                "garbage" => garbage = true,
                "quit" => return,
                other => say(serde_json::json!({"event": "unknown_input", "input": other})),
            }
        }
        if t >= next_state || garbage {
            next_state = t + 0.010;
            seq = seq.wrapping_add(1);
            let mut bytes = Vec::new();
            if garbage {
                let mut bad = fw.state(t).encode(seq);
                bad[6] ^= 0x40;
                bytes.extend(b"\x00\xff");
                bytes.extend(bad);
            }
            bytes.extend(fw.state(t).encode(seq));
            // SAFETY: writing our buffer to our descriptor (non-blocking: a full pty drops it).
            unsafe { libc::write(master, bytes.as_ptr().cast(), bytes.len()) };
        }
        if t - last_stats >= 1.0 {
            last_stats = t;
            say(
                serde_json::json!({"event": "stats", "commands": fw.commands, "rejected": rejected, "valve": fw.valve, "gantry_m": fw.gantry_m, "mono": t0 + t}),
            );
        }
    }
}
