//! Live lab hardware against real peers on this machine: a VRPN server that speaks VRPN's
//! bytes (written here by hand from VRPN's `vrpn_Connection.C`, not with holospray's encoder),
//! and the robot's firmware on a pseudo-terminal pair.

use holospray::components::*;
use holospray::config::{Config, RobotLinkConfig, VrpnConfig};
use holospray_app::{Mover, SimHeadset, TrialSetup, lab_links, load_scene};
use std::io::Write;
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::scripted_lab::Emulator;
use super::vrpn_server::{Poses, pos_quat, serve_vrpn, vrpn_message, vrpn_name};

fn lab_config(port: u16, max_backoff_s: f64) -> Config {
    let mut c = Config::default();
    c.sim.max_duration_s = 60.0;
    let body = crate::common::vrpn_body;
    c.lab.vrpn = Some(VrpnConfig {
        server: format!("127.0.0.1:{port}"),
        up: holospray::config::Up::Z,
        max_backoff_s,
        bodies: vec![body("robot", "Robot"), body("mannequin", "Bust"), body("headset", "Head")],
        ..Default::default()
    });
    c.validate().unwrap();
    c
}

/// The headless app on the lab links of `c` (its mocap, no robot).
fn live_app(c: &Config) -> bevy::app::App {
    let scene = load_scene(c).unwrap();
    TrialSetup::new(c, &scene, lab_links(c).source(Mover::default(), SimHeadset::None))
        .build_app()
        .unwrap()
}

/// Steps `app` at about real time for `seconds`.
fn run_for(app: &mut bevy::app::App, seconds: f64) {
    crate::scripted_lab::real_time(app, seconds, |_| false);
}

fn body_pose(app: &mut bevy::app::App, name: &str) -> (Pose, Tracking) {
    let world = app.world_mut();
    let mut q = world.query::<(&TrackedBody, &Pose, &Tracking)>();
    let (_, p, t) = q.iter(world).find(|(b, _, _)| b.name == name).unwrap();
    (*p, *t)
}

/// The robot the servers here report, Z-up (0.1, −0.2, 1.3) turned 90° about z, is tracked at
/// (0.1, 1.3, 0.2) turned 90° about y in the world frame.
fn assert_robot_as_served(app: &mut bevy::app::App) {
    let (robot, tracking) = body_pose(app, "robot");
    assert!(!tracking.stale, "the robot is tracked");
    let p = robot.0.translation;
    assert!(
        (p.x - 0.1).abs() < 1e-6 && (p.y - 1.3).abs() < 1e-6 && (p.z - 0.2).abs() < 1e-6,
        "{p:?}"
    );
    let (axis, angle) = robot.0.rotation.to_axis_angle();
    assert!((axis.y - 1.0).abs() < 1e-5 && (angle - std::f32::consts::FRAC_PI_2).abs() < 1e-5);
}

#[test]
fn vrpn_poses_arrive_in_the_world_frame_and_a_server_restart_is_survived() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let s = (0.5f64).sqrt();
    let poses: Poses = Arc::new(Mutex::new(vec![
        // Z-up: 1.3 m high, 0.2 m toward −y; turned 90° about the vertical.
        ("Robot".into(), [0.1, -0.2, 1.3], [0.0, 0.0, s, s]),
        ("Bust".into(), [0.0, 0.5, 1.0], [0.0, 0.0, 0.0, 1.0]),
        ("Head".into(), [-0.3, 1.0, 1.7], [0.0, 0.0, 0.0, 1.0]),
    ]));
    let stop = Arc::new(AtomicBool::new(false));
    let restart = Arc::new(AtomicBool::new(false));
    let (p2, s2, r2) = (poses.clone(), stop.clone(), restart.clone());
    let server = std::thread::spawn(move || {
        // The first session; then the server is down (its port closed) until it restarts.
        let (c, _) = listener.accept().unwrap();
        serve_vrpn(c, &p2, 360.0, &s2, 1_700_000_000.0, None);
        drop(listener);
        while !r2.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(5));
        }
        let listener = TcpListener::bind(("127.0.0.1", port)).unwrap();
        s2.store(false, Ordering::Relaxed);
        let (c, _) = listener.accept().unwrap();
        serve_vrpn(c, &p2, 360.0, &s2, 1_700_000_100.0, None);
    });
    let mut app = live_app(&lab_config(port, 0.5));
    run_for(&mut app, 1.0);
    assert_robot_as_served(&mut app);
    let (head, _) = body_pose(&mut app, "headset");
    assert!((head.0.translation.y - 1.7).abs() < 1e-6, "the headset marker: {head:?}");
    let state = app.world().resource::<holospray_lab::VrpnState>();
    assert!(state.samples_in > 3 * 300, "{} samples in a second", state.samples_in);
    // Every report the steps took is accounted for, and none is taken that was not kept.
    assert_eq!(state.samples_in + state.out_of_order + state.without_body, state.reports_taken);
    assert!(state.reports_taken <= state.link.stats().reports_kept);
    assert_eq!(state.without_body, 0, "all three trackers have their bodies");
    // The server goes away: the bodies go stale.
    stop.store(true, Ordering::Relaxed);
    run_for(&mut app, 0.3);
    let (_, tracking) = body_pose(&mut app, "robot");
    assert!(tracking.stale, "no reports: stale");
    // It comes back (a new session, a new clock, the robot elsewhere): tracked again.
    poses.lock().unwrap()[0].1 = [0.4, -0.2, 1.3];
    restart.store(true, Ordering::Relaxed);
    let t0 = Instant::now();
    let mut back = false;
    while t0.elapsed() < Duration::from_secs(5) && !back {
        run_for(&mut app, 0.1);
        let (robot, tracking) = body_pose(&mut app, "robot");
        back = !tracking.stale && (robot.0.translation.x - 0.4).abs() < 1e-6;
    }
    assert!(back, "tracked again after the server's restart");
    let stats = app.world().resource::<holospray_lab::VrpnState>().link.stats();
    assert_eq!(stats.connections, 2, "{:?}", stats.log);
    assert_eq!(stats.dropped_invalid + stats.dropped_jumps, 0);
    stop.store(true, Ordering::Relaxed);
    drop(app);
    server.join().unwrap();
}

#[test]
fn garbage_and_truncated_vrpn_streams_do_not_stop_the_run_and_jumps_are_dropped() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let poses: Poses =
        Arc::new(Mutex::new(vec![("Robot".into(), [0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0])]));
    let stop = Arc::new(AtomicBool::new(false));
    let (p2, s2) = (poses.clone(), stop.clone());
    let server = std::thread::spawn(move || {
        let cookie = |s: &mut TcpStream| {
            let mut c = [0u8; 24];
            c[..19].copy_from_slice(b"vrpn: ver. 07.38  0");
            let _ = s.write_all(&c);
        };
        // 1: not VRPN at all.
        let (mut c, _) = listener.accept().unwrap();
        let _ = c.write_all(b"HTTP/1.1 400 Bad Request\r\n\r\nnothing here for you, go away");
        drop(c);
        // 2: a cookie, then random bytes.
        let (mut c, _) = listener.accept().unwrap();
        cookie(&mut c);
        let mut x: u32 = 12345;
        let junk: Vec<u8> = (0..4000)
            .map(|_| {
                x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
                (x >> 16) as u8
            })
            .collect();
        let _ = c.write_all(&junk);
        drop(c);
        // 3: a cookie, descriptions, a truncated report, and the connection ends.
        let (mut c, _) = listener.accept().unwrap();
        cookie(&mut c);
        let mut b = vrpn_message(5.0, 0, -1, &vrpn_name("Robot"));
        b.extend(vrpn_message(5.0, 1, -2, &vrpn_name("vrpn_Tracker Pos_Quat")));
        let report = vrpn_message(5.0, 0, 1, &pos_quat(0, [0.0; 3], [0.0, 0.0, 0.0, 1.0]));
        b.extend_from_slice(&report[..40]);
        let _ = c.write_all(&b);
        drop(c);
        // 4: a good stream, with non-finite reports and one impossible jump among them.
        let (c, _) = listener.accept().unwrap();
        serve_vrpn(c, &p2, 200.0, &s2, 1000.0, None);
    });
    let mut app = live_app(&lab_config(port, 0.5));
    let t0 = Instant::now();
    let mut tracked = false;
    while t0.elapsed() < Duration::from_secs(10) && !tracked {
        run_for(&mut app, 0.1);
        tracked = !body_pose(&mut app, "robot").1.stale;
    }
    assert!(tracked, "{:?}", app.world().resource::<holospray_lab::VrpnState>().link.stats().log);
    // Now a NaN, then a jump of 3 m, then back where it was.
    poses.lock().unwrap()[0].1 = [f64::NAN, 0.0, 1.0];
    run_for(&mut app, 0.05);
    poses.lock().unwrap()[0].1 = [3.0, 0.0, 1.0];
    run_for(&mut app, 0.03);
    poses.lock().unwrap()[0].1 = [0.0, 0.0, 1.0];
    run_for(&mut app, 0.2);
    let (robot, tracking) = body_pose(&mut app, "robot");
    assert!(!tracking.stale && robot.0.translation.x.abs() < 1e-6, "{robot:?}");
    let stats = app.world().resource::<holospray_lab::VrpnState>().link.stats();
    let log: Vec<_> = stats.log.iter().map(|(_, l)| l.clone()).collect();
    println!("{log:#?}");
    assert_eq!(stats.connections, 4, "{log:?}");
    assert!(log.iter().any(|l| l.contains("not a VRPN 07 server")), "{log:?}");
    assert!(stats.dropped_invalid >= 5, "{}", stats.dropped_invalid);
    assert!(stats.dropped_jumps >= 3, "{}", stats.dropped_jumps);
    assert_eq!(app.world().resource::<TrialState>().phase, TrialPhase::Running);
    stop.store(true, Ordering::Relaxed);
    drop(app);
    server.join().unwrap();
}

fn wait_for(what: &str, mut done: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !done() {
        assert!(t0.elapsed() < Duration::from_secs(5), "never: {what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn robot_commands_round_trip_over_a_pty_the_heartbeat_shuts_the_valve_and_bad_frames_are_refused() {
    use holospray_lab::robot::Command;
    let emu = Emulator::start();
    let link = holospray_lab::robot_link::RobotLink::start(&emu.port, 115_200);
    // Open the valve, the gantry to +1 cm; keep commanding (as the frame loop does).
    let open = Command { valve: true, gantry_m: 0.01 };
    wait_for("the device's valve open", || {
        link.send(open);
        link.latest().is_some_and(|(s, _)| s.valve)
    });
    wait_for("the gantry at 1 cm", || {
        link.send(open);
        link.latest().is_some_and(|(s, _)| (s.gantry_m - 0.01).abs() < 1e-4)
    });
    emu.input.send("trigger 1".into()).unwrap();
    wait_for("the trigger pressed", || {
        link.send(open);
        link.latest().is_some_and(|(s, _)| s.trigger)
    });
    // A corrupted state frame from the device: refused by its CRC, the next one taken.
    let before = link.stats().states_in;
    emu.input.send("garbage".into()).unwrap();
    wait_for("the corrupted frame refused", || {
        link.send(open);
        link.stats().rejected >= 1 && link.stats().states_in > before + 2
    });
    // A corrupted command to the device: refused there.
    let mut bad = open.encode(9);
    bad[7] ^= 0x01;
    std::fs::OpenOptions::new().write(true).open(&emu.port).unwrap().write_all(&bad).unwrap();
    wait_for("the device refusing the corrupted command", || !emu.events("rejected").is_empty());
    // Commands stop (a stalled frame loop): the heartbeat shuts the valve after 90 ms.
    let last = Instant::now();
    let stopped = holospray_lab::emulator::mono();
    wait_for("the heartbeat", || {
        link.latest().is_some_and(|(s, _)| !s.valve && s.heartbeat_tripped)
    });
    let shut = emu
        .events("valve")
        .into_iter()
        .find(|v| v["open"] == false && v["heartbeat"] == true)
        .expect("a heartbeat shut in the device's log");
    let after = shut["mono"].as_f64().unwrap() - stopped;
    println!("valve shut by the heartbeat {:.1} ms after the last command", after * 1000.0);
    // 90 ms by the firmware; the margin above is this machine's thread scheduling.
    let heartbeat = holospray_lab::robot::HEARTBEAT_S;
    assert!((heartbeat - 0.010..=heartbeat + 0.010).contains(&after), "{after}");
    assert!(last.elapsed() < Duration::from_secs(1));
}

#[test]
fn live_lab_the_handles_trigger_opens_the_valve_and_a_stale_robot_shuts_it() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let poses: Poses = Arc::new(Mutex::new(vec![
        // 30 cm in front of the bust's chest (Z-up: y is toward the back), pointing at it.
        ("Robot".into(), [0.0, -0.3, 1.2], [0.0, 0.0, 0.0, 1.0]),
    ]));
    let stop = Arc::new(AtomicBool::new(false));
    let (p2, s2) = (poses.clone(), stop.clone());
    let server = std::thread::spawn(move || {
        let (c, _) = listener.accept().unwrap();
        serve_vrpn(c, &p2, 360.0, &s2, 50.0, None);
    });
    let emu = Emulator::start();
    let mut c = lab_config(port, 0.5);
    if let Some(v) = c.lab.vrpn.as_mut() {
        v.bodies.truncate(1);
    }
    c.lab.robot = Some(RobotLinkConfig { port: emu.port.clone(), baud: 115_200 });
    let scene = load_scene(&c).unwrap();
    let dir = std::env::temp_dir().join(format!("holospray-it-lab-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("live.mcap");
    let options =
        TrialSetup::new(&c, &scene, lab_links(&c).source(Mover::default(), SimHeadset::None))
            .recorded(Some(path.clone()));
    let mut app = options.build_app().unwrap();
    run_for(&mut app, 0.5);
    assert!(emu.events("valve").is_empty(), "no trigger, no spray");
    emu.input.send("trigger 1".into()).unwrap();
    run_for(&mut app, 0.5);
    let opened = emu.events("valve");
    assert!(opened.first().is_some_and(|v| v["open"] == true), "{opened:?}");
    // The mocap loses the robot: stale, the valve shut by command (not by the heartbeat).
    stop.store(true, Ordering::Relaxed);
    run_for(&mut app, 0.4);
    let (_, tracking) = body_pose(&mut app, "robot");
    assert!(tracking.stale);
    let v = emu.events("valve");
    let last = v.last().unwrap();
    assert!(last["open"] == false && last["heartbeat"] == false, "{v:?}");
    let world = app.world_mut();
    let trigger = world.query::<&Valve>().iter(world).next().unwrap().0;
    assert!(!trigger);
    let stats = app.world().resource::<holospray_lab::RobotLinkState>().link.stats();
    // One command per step is left for the link's thread; it writes the newest it finds.
    assert!(stats.commands_sent > 100 && stats.states_in > 50, "{stats:?}");
    // The live trial, recorded, replays to the same metrics (what came from the hardware is
    // in the recording as it was used).
    app.world_mut().resource_mut::<TrialState>().stop_request = Some(StopReason::Operator);
    holospray_app::run_to_end(&mut app);
    assert_eq!(holospray_app::recording_error(&app), None);
    let live = serde_json::to_string(&holospray_app::output::metrics_file(app.world(), 0)).unwrap();
    drop(app);
    server.join().unwrap();
    let rec = holospray_record::Recording::open(&path).unwrap();
    let mut replay = TrialSetup::replay(Arc::new(rec), None).unwrap().build_app().unwrap();
    holospray_app::run_to_end(&mut replay);
    let again =
        serde_json::to_string(&holospray_app::output::metrics_file(replay.world(), 0)).unwrap();
    assert_eq!(live, again, "the live trial's replay differs");
    let m: serde_json::Value = serde_json::from_str(&live).unwrap();
    assert!(m["volume_deposited_ml"].as_f64().unwrap_or(0.0) > 0.01, "{live:.300}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The mirror's "live" source: refused without a `[lab]`; with one, the window's trial takes
/// the robot from the VRPN server; back to simulated after.
#[test]
fn the_mirror_shows_a_live_trial_from_the_lab_config() {
    use holospray_app::mirror_cmd::{MirrorOptions, first_setup, source_switch};
    use holospray_mirror::runner::{TrialRunner, TrialSource};
    let options = MirrorOptions {
        placement: None,
        record_dir: None,
        rerun: None,
        headset: holospray_app::SimHeadset::None,
        lab: Default::default(),
    };
    let plain = Config::default();
    let mut r = TrialRunner::from_source(
        source_switch(plain.clone(), options.clone()),
        TrialSource::Simulated,
        first_setup(&plain, 0),
    )
    .unwrap();
    let e = r.set_source(TrialSource::Live).unwrap_err();
    assert!(e.contains("no [lab]") && e.contains("--config lab.toml"), "{e}");
    assert_eq!(r.source, TrialSource::Simulated);

    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let poses: Poses =
        Arc::new(Mutex::new(vec![("Robot".into(), [0.25, -0.1, 1.2], [0.0, 0.0, 0.0, 1.0])]));
    let stop = Arc::new(AtomicBool::new(false));
    let (p2, s2) = (poses.clone(), stop.clone());
    let server = std::thread::spawn(move || {
        let (c, _) = listener.accept().unwrap();
        serve_vrpn(c, &p2, 360.0, &s2, 10.0, None);
    });
    let mut c = lab_config(port, 0.5);
    if let Some(v) = c.lab.vrpn.as_mut() {
        v.bodies.truncate(1);
    }
    let mut r = TrialRunner::from_source(
        source_switch(c.clone(), options),
        TrialSource::Simulated,
        first_setup(&c, 0),
    )
    .unwrap();
    r.set_source(TrialSource::Live).unwrap();
    assert_eq!(r.source, TrialSource::Live);
    let start = Instant::now();
    let mut last = Instant::now();
    while start.elapsed() < Duration::from_secs(1) {
        std::thread::sleep(Duration::from_millis(16));
        r.advance(last.elapsed().as_secs_f64());
        last = Instant::now();
    }
    let world = r.app.world_mut();
    let mut q = world.query::<(&TrackedBody, &Pose, &Tracking)>();
    let (_, pose, tracking) = q.iter(world).find(|(b, _, _)| b.name == "robot").unwrap();
    assert!(!tracking.stale);
    let p = pose.0.translation;
    assert!(
        (p.x - 0.25).abs() < 1e-6 && (p.y - 1.2).abs() < 1e-6 && (p.z - 0.1).abs() < 1e-6,
        "{p:?}"
    );
    r.set_source(TrialSource::Simulated).unwrap();
    stop.store(true, Ordering::Relaxed);
    drop(r);
    server.join().unwrap();
}

/// Against VRPN's own server code (`tests/vrpn/holo_server.C` built in a VRPN checkout, as its
/// header says; its path in `HOLOSPRAY_VRPN_SERVER`): the poses arrive with their values in
/// the world frame; the server hanging makes the bodies stale and the link drop it after 5 s
/// of silence; the server killed and started again on the same port is tracked again.
#[test]
#[ignore = "needs VRPN's server built from VRPN's sources (see tests/vrpn/holo_server.C)"]
fn vrpns_own_server() {
    let server = std::env::var("HOLOSPRAY_VRPN_SERVER")
        .expect("HOLOSPRAY_VRPN_SERVER: the path of tests/vrpn/holo_server.C built");
    let port = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let start = || {
        let mut child = std::process::Command::new(&server)
            .arg(port.to_string())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
        std::io::BufRead::read_line(&mut out, &mut line).unwrap();
        assert!(line.starts_with("ready"), "{line}");
        child
    };
    let mut vrpn = start();
    let mut app = live_app(&lab_config(port, 0.5));
    run_for(&mut app, 1.5);
    let check = |app: &mut bevy::app::App| {
        assert_robot_as_served(app);
        let (bust, _) = body_pose(app, "mannequin");
        assert!(
            (bust.0.translation.y - 1.0).abs() < 1e-6 && (bust.0.translation.z + 0.5).abs() < 1e-6
        );
        let (head, _) = body_pose(app, "headset");
        assert!((head.0.translation.y - 1.7).abs() < 1e-6);
    };
    check(&mut app);
    let s = app.world().resource::<holospray_lab::VrpnState>();
    println!(
        "VRPN's server: {} samples to the bodies in 1.5 s, {:?}",
        s.samples_in,
        s.link.stats()
    );
    assert!(s.samples_in > 3 * 200, "{} samples", s.samples_in);
    // The server hangs (stopped): stale at once, and after 5 s of silence the link lets the
    // connection go (closing first, so the port is free for the restart: VRPN's server does
    // not set SO_REUSEADDR). Then it is killed and started again on the same port.
    // SAFETY: a signal to our own child.
    unsafe { libc::kill(vrpn.id() as i32, libc::SIGSTOP) };
    run_for(&mut app, 0.5);
    assert!(body_pose(&mut app, "robot").1.stale, "the server silent: stale");
    let t0 = Instant::now();
    let silent = |app: &bevy::app::App| {
        let log = app.world().resource::<holospray_lab::VrpnState>().link.stats().log;
        log.iter().any(|(_, l)| l.contains("nothing from the server for 5 s"))
    };
    while t0.elapsed() < Duration::from_secs(10) && !silent(&app) {
        run_for(&mut app, 0.1);
    }
    assert!(silent(&app), "the link gave up a silent server");
    vrpn.kill().unwrap();
    vrpn.wait().unwrap();
    let mut vrpn = start();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(10) && body_pose(&mut app, "robot").1.stale {
        run_for(&mut app, 0.1);
    }
    run_for(&mut app, 0.2);
    check(&mut app);
    let stats = app.world().resource::<holospray_lab::VrpnState>().link.stats();
    assert_eq!(stats.connections, 2, "{:?}", stats.log);
    assert_eq!(stats.dropped_jumps + stats.dropped_invalid, 0);
    vrpn.kill().unwrap();
    let _ = vrpn.wait();
}

/// The placement check's object is a tracked body like the others: named in the lab's VRPN
/// bodies as `placement.object`, it is spawned, tracked in the world frame and recorded, and a
/// replay of the recording brings it back. An unknown body name is refused with the names
/// there are.
#[test]
fn the_placement_object_is_tracked_recorded_and_replayed_like_the_other_bodies() {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let poses: Poses = Arc::new(Mutex::new(vec![
        ("Robot".into(), [0.1, -0.2, 1.3], [0.0, 0.0, 0.0, 1.0]),
        ("Bust".into(), [0.0, 0.5, 1.0], [0.0, 0.0, 0.0, 1.0]),
        // Z-up: on the table, 0.775 m high, 0.5 m along x, 0.1 m toward −y.
        ("Cube".into(), [0.5, -0.1, 0.775], [0.0, 0.0, 0.0, 1.0]),
    ]));
    let stop = Arc::new(AtomicBool::new(false));
    let (p2, s2) = (poses.clone(), stop.clone());
    let server = std::thread::spawn(move || {
        let (c, _) = listener.accept().unwrap();
        serve_vrpn(c, &p2, 200.0, &s2, 1_700_000_000.0, None);
    });
    let mut c = lab_config(port, 0.5);
    let body = crate::common::vrpn_body;
    c.lab.vrpn.as_mut().unwrap().bodies =
        vec![body("robot", "Robot"), body("mannequin", "Bust"), body("cube", "Cube")];
    c.validate().unwrap();
    let dir = std::env::temp_dir().join(format!("holospray-it-cube-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("trial.mcap");
    let scene = load_scene(&c).unwrap();
    let setup =
        TrialSetup::new(&c, &scene, lab_links(&c).source(Mover::default(), SimHeadset::None))
            .recorded(Some(file.clone()));
    let mut app = setup.build_app().unwrap();
    run_for(&mut app, 0.8);
    let (cube, tracking) = body_pose(&mut app, "cube");
    assert!(!tracking.stale, "the cube is tracked");
    let p = cube.0.translation;
    assert!(
        (p.x - 0.5).abs() < 1e-6 && (p.y - 0.775).abs() < 1e-6 && (p.z - 0.1).abs() < 1e-6,
        "{p:?}"
    );
    let world = app.world_mut();
    let n = world.query_filtered::<(), bevy::prelude::With<ValidationObject>>().iter(world).count();
    assert_eq!(n, 1, "one placement object");
    assert_eq!(app.world().resource::<holospray_lab::VrpnState>().without_body, 0);
    stop.store(true, Ordering::Relaxed);
    holospray_app::finish_headless(&mut app);
    drop(app);
    server.join().unwrap();
    // Recorded: its topic is there, and a replay spawns it and moves it to the same place.
    let rec = holospray_record::Recording::open(&file).unwrap();
    assert!(rec.run.bodies.iter().any(|b| b.name == "cube"), "{:?}", rec.run.bodies);
    let mut replay =
        TrialSetup::replay(std::sync::Arc::new(rec), None).unwrap().build_app().unwrap();
    for _ in 0..60 {
        replay.update();
    }
    let (cube, _) = body_pose(&mut replay, "cube");
    assert!((cube.0.translation.x - 0.5).abs() < 1e-6, "{cube:?}");
    // A body the configuration does not know is refused, with the names it knows.
    c.lab.vrpn.as_mut().unwrap().bodies[2] = body("wand", "Wand");
    let e = c.validate().unwrap_err().0;
    assert!(e.contains("\"wand\"") && e.contains("placement.object"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
