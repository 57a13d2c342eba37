//! A VRPN tracker server for the tests (and the latency benchmark, which includes this file),
//! written byte by byte from VRPN's `vrpn_Connection.C` and `vrpn_Tracker.C`, not with
//! holospray's decoder.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// One VRPN message as `vrpn_Endpoint::marshall_message` lays it out.
pub fn vrpn_message(t: f64, sender: i32, kind: i32, payload: &[u8]) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&(24 + payload.len() as u32).to_be_bytes());
    b.extend_from_slice(&(t.floor() as u32).to_be_bytes());
    b.extend_from_slice(&((t.fract() * 1e6) as u32).to_be_bytes());
    b.extend_from_slice(&sender.to_be_bytes());
    b.extend_from_slice(&kind.to_be_bytes());
    b.extend_from_slice(&0u32.to_be_bytes());
    b.extend_from_slice(payload);
    b.resize(b.len().div_ceil(8) * 8, 0);
    b
}

pub fn vrpn_name(name: &str) -> Vec<u8> {
    let mut p = ((name.len() + 1) as u32).to_be_bytes().to_vec();
    p.extend_from_slice(name.as_bytes());
    p.push(0);
    p
}

/// `vrpn_Tracker::encode_to`: sensor, sensor again, position, quaternion (x, y, z, w).
pub fn pos_quat(sensor: i32, p: [f64; 3], q: [f64; 4]) -> Vec<u8> {
    let mut b = sensor.to_be_bytes().to_vec();
    b.extend_from_slice(&sensor.to_be_bytes());
    for x in p.iter().chain(&q) {
        b.extend_from_slice(&x.to_be_bytes());
    }
    b
}

/// What the fake server streams: per device, a pose (Z-up, as Vicon's).
pub type Poses = Arc<Mutex<Vec<(String, [f64; 3], [f64; 4])>>>;

/// Serves one connection the way a VRPN tracker server does: its cookie, its UDP
/// description, its senders and types (ids of its own, not in the order the client knows),
/// then `Pos_Quat` reports at `hz` per device until `stop` or the client goes.
pub fn serve_vrpn(
    s: TcpStream,
    poses: &Poses,
    hz: f64,
    stop: &AtomicBool,
    clock: f64,
    sent: Option<&Mutex<Vec<(f64, Instant)>>>,
) {
    let devices: Vec<String> = poses.lock().unwrap().iter().map(|p| p.0.clone()).collect();
    let at = |_: f64| {
        let list = poses.lock().unwrap();
        devices
            .iter()
            .map(|d| list.iter().find(|p| &p.0 == d).map(|p| (p.1, p.2)))
            .collect::<Vec<_>>()
    };
    serve_vrpn_at(s, &devices, &at, hz, stop, clock, sent);
}

/// What a device reports at a time: its pose (Z-up), or nothing (out of view).
pub type PoseAt<'a> = dyn Fn(f64) -> Vec<Option<([f64; 3], [f64; 4])>> + 'a;

/// As [`serve_vrpn`], each report's poses from `at(t)`, `t` its time from the first report's
/// (seconds): a scripted motion, exact at the instant each report is stamped with.
pub fn serve_vrpn_at(
    mut s: TcpStream,
    devices: &[String],
    at: &PoseAt<'_>,
    hz: f64,
    stop: &AtomicBool,
    clock: f64,
    sent: Option<&Mutex<Vec<(f64, Instant)>>>,
) {
    let _ = s.set_nodelay(true);
    let mut cookie = [0u8; 24];
    cookie[..19].copy_from_slice(b"vrpn: ver. 07.35  0");
    if s.write_all(&cookie).is_err() {
        return;
    }
    let mut theirs = [0u8; 24];
    let _ = s.set_read_timeout(Some(Duration::from_secs(2)));
    if s.read_exact(&mut theirs).is_err() || !theirs.starts_with(b"vrpn: ver. 07.") {
        return;
    }
    let _ = s.set_nonblocking(true);
    let mut hello = vrpn_message(clock, 4000, -3, b"127.0.0.1\0");
    for (i, d) in devices.iter().enumerate() {
        hello.extend(vrpn_message(clock, 10 + i as i32, -1, &vrpn_name(d)));
    }
    hello.extend(vrpn_message(clock, 3, -2, &vrpn_name("vrpn_Tracker Velocity")));
    hello.extend(vrpn_message(clock, 7, -2, &vrpn_name("vrpn_Tracker Pos_Quat")));
    if s.write_all(&hello).is_err() {
        return;
    }
    let start = Instant::now();
    let mut k = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let t = clock + k as f64 / hz;
        let mut batch = Vec::new();
        for (i, pose) in at(k as f64 / hz).into_iter().enumerate() {
            let Some((p, q)) = pose else { continue };
            batch.extend(vrpn_message(t, 10 + i as i32, 7, &pos_quat(0, p, q)));
            // A velocity report too (a type the client skips).
            batch.extend(vrpn_message(t, 10 + i as i32, 3, &[0u8; 40]));
        }
        if s.write_all(&batch).is_err() {
            return;
        }
        if let Some(sent) = sent {
            sent.lock().unwrap().push((t, Instant::now()));
        }
        k += 1;
        let next = start + Duration::from_secs_f64(k as f64 / hz);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        let mut sink = [0u8; 256];
        if let Ok(0) = s.read(&mut sink) {
            return; // the client went
        }
    }
}
