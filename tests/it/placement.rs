//! The simulated placement check (`holospray placement --simulate`): the calibration's part of
//! the error falls with the walk's length, the person's part does not, and the same seed gives
//! the same files.

use holospray::config::Config;
use holospray_app::placement::{placement_csv, simulate, summarise, summary_csv};
use holospray_placement::summary::Threshold;

#[test]
fn the_calibrations_part_falls_with_the_walk_and_the_persons_part_stays() {
    let c = Config::default();
    let counts = [50, 500];
    let rows = simulate(&c, &counts, 3, 7).unwrap();
    assert_eq!(rows.len(), 2 * 3 * c.placement.targets);
    let s = summarise(&rows, &counts, Threshold::from_config(&c.placement));
    let mean = |count: usize, f: fn(&holospray_app::placement::PlacementRow) -> f64| {
        let v: Vec<f64> = rows.iter().filter(|r| r.count == count).map(f).collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    // The calibration's own error: several mm at 50 pairs, about a millimetre at 500.
    assert!(s[0].calib_mm > 2.0 * s[1].calib_mm, "{} then {}", s[0].calib_mm, s[1].calib_mm);
    assert!(s[1].calib_mm < 2.0, "{}", s[1].calib_mm);
    assert!(s[0].summary.position_mm.mean > s[1].summary.position_mm.mean);
    // The person's part: the same draws at both lengths, so the same size.
    let (p50, p500) = (mean(50, |r| r.placer.position_mm), mean(500, |r| r.placer.position_mm));
    assert!((p50 - p500).abs() < 0.3, "{p50} against {p500}");
    // It is the placer model's: depth bias in 0–10 mm, SDs of 3 and 1.5 mm.
    assert!((3.0..12.0).contains(&p500), "{p500}");
    // Same seed, same files; another seed, others.
    let again = simulate(&c, &counts, 3, 7).unwrap();
    assert_eq!(placement_csv(&rows), placement_csv(&again));
    assert_eq!(
        summary_csv(&s),
        summary_csv(&summarise(&again, &counts, Threshold::from_config(&c.placement)))
    );
    assert_ne!(placement_csv(&rows), placement_csv(&simulate(&c, &counts, 3, 8).unwrap()));
    let csv = summary_csv(&s);
    assert!(csv.starts_with("count,n,pos_mean_mm,pos_sd_mm,"), "{csv}");
    assert_eq!(csv.lines().count(), 3);
}

#[test]
fn the_command_refuses_what_it_cannot_run_and_says_what_to_give() {
    use clap::Parser;
    use holospray_app::cli::{Cli, Command};
    let run = |args: &[&str]| {
        let dir = std::env::temp_dir().join(format!("holospray-it-pl-{}", std::process::id()));
        let mut argv = vec!["holospray", "placement", "--out", dir.to_str().unwrap()];
        argv.extend_from_slice(args);
        let Command::Placement(a) = Cli::try_parse_from(argv).unwrap().command else {
            panic!("placement parses as placement")
        };
        let r = holospray_app::cmd::placement::run(a).map_err(|e| e.to_string());
        (r, dir)
    };
    let (r, dir) = run(&[]);
    assert!(r.unwrap_err().contains("--simulate"));
    assert!(!dir.exists(), "refused before the folder is claimed");
    let (r, dir) = run(&["--simulate", "--counts", "10,500"]);
    let e = r.unwrap_err();
    assert!(e.contains("10 pairs") && e.contains("min_pairs"), "{e}");
    assert!(!dir.exists());
}

/// The check on the live sources, without hardware: the tests' VRPN server plays the person,
/// putting the tracked cube 7 mm off each target and turned 15 mrad (at target 4 a quarter turn
/// more, which a cube does not show), while an emulated HoloLens 2 shows the target's box. Held still, each placement is recorded with exactly that
/// error; the headset had the box at each target; a cube that goes stale mid-placement makes a
/// confirmation be refused and nothing recorded, and the check goes on; after the last target
/// the trial stops and the box is gone from the headset.
#[test]
fn live_the_check_reports_the_offset_the_object_was_placed_at_and_the_headset_shows_each_box() {
    use crate::vrpn_server::Poses;
    use holospray::components::*;
    use holospray_app::{Mover, RealHeadset, SimHeadset, TrialSetup, lab_links, load_scene};
    use holospray_headset::hl2ss::emulator::{EmuOptions, Hl2ssEmu};
    use holospray_headset::hl2ss::link::{DEFAULT_TEXTURE_BUDGET, Hl2ssLink};
    use holospray_placement::plugin::Start;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Mutex};
    use std::time::{Duration, Instant};

    // World (y up) to the server's z up, written here rather than taken from holospray:
    // (x, y, z) → (x, −z, y), and the quaternion's vector part the same way.
    let to_z_up = |p: [f64; 3], q: [f64; 4]| ([p[0], -p[2], p[1]], [q[0], -q[2], q[1], q[3]]);
    let poses: Poses = Arc::new(Mutex::new(vec![
        ("Robot".into(), [0.1, -0.2, 1.3], [0.0, 0.0, 0.0, 1.0]),
        ("Bust".into(), [0.0, 0.5, 1.0], [0.0, 0.0, 0.0, 1.0]),
        ("Cube".into(), [0.9, 0.3, 0.775], [0.0, 0.0, 0.0, 1.0]),
    ]));
    let stop = Arc::new(AtomicBool::new(false));
    let (port, server) = vrpn_server(&poses, &stop);
    let mut c = Config::default();
    c.sim.max_duration_s = 60.0;
    c.placement.targets = 5;
    with_lab(
        &mut c,
        format!("127.0.0.1:{port}"),
        &[("robot", "Robot"), ("mannequin", "Bust"), ("cube", "Cube")],
    );
    let emu = Hl2ssEmu::start(EmuOptions::default()).unwrap();
    let link = Arc::new(Hl2ssLink::start(emu.config(DEFAULT_TEXTURE_BUDGET)));
    let scene = load_scene(&c).unwrap();
    let source = lab_links(&c).source(Mover::default(), SimHeadset::Real(RealHeadset::Hl2ss(link)));
    let mut app = TrialSetup::new(&c, &scene, source)
        .with_placement(Start::AtOnce)
        .unwrap()
        .build_app()
        .unwrap();

    let (offset_m, turn_rad) = (0.007, 0.015);
    let dir = nalgebra::Vector3::new(0.6, 0.0, -0.8);
    let axis = nalgebra::Unit::new_normalize(nalgebra::Vector3::new(1.0, 2.0, 2.0));
    let set_cube = |pose: Option<([f64; 3], [f64; 4])>| {
        let mut list = poses.lock().unwrap();
        list.retain(|(name, _, _)| name != "Cube");
        if let Some((p, q)) = pose {
            list.push(("Cube".into(), p, q));
        }
    };
    let dt = app.world().resource::<TrialClock>().dt;
    let start = Instant::now();
    let mut steps = 0u64;
    let mut shown_at: Vec<(usize, nalgebra::Isometry3<f64>)> = Vec::new();
    let mut boxes_seen = std::collections::BTreeSet::new();
    let mut placed_at: Option<([f64; 3], [f64; 4])> = None;
    let mut lost: Option<f64> = None;
    let mut confirmed_while_lost = false;
    while app.world().resource::<TrialState>().phase == TrialPhase::Running {
        assert!(start.elapsed() < Duration::from_secs(40), "the check did not end");
        if steps as f64 * dt > start.elapsed().as_secs_f64() {
            std::thread::sleep(Duration::from_micros(300));
            continue;
        }
        app.update();
        steps += 1;
        let t = app.world().resource::<TrialClock>().t();
        let hologram = *app.world().resource::<PlacementHologram>();
        let Some(target) = hologram.shown else { continue };
        if shown_at.last().map(|s| s.0) != Some(target.number) {
            // A new target: the person puts the cube 7 mm off and turned 15 mrad.
            let x = holospray::convert::iso_to_na(&target.pose);
            shown_at.push((target.number, x));
            let p = x.translation.vector + dir.normalize() * offset_m;
            let mut q = nalgebra::UnitQuaternion::from_axis_angle(&axis, turn_rad) * x.rotation;
            if target.number == 4 {
                // A quarter turn about the vertical (a face normal of the standing cube) more:
                // the same cube, so still 15 mrad.
                let quarter = std::f64::consts::FRAC_PI_2;
                q = nalgebra::UnitQuaternion::from_axis_angle(
                    &nalgebra::Vector3::y_axis(),
                    quarter,
                ) * q;
            }
            let c = q.coords;
            placed_at = Some(to_z_up([p.x, p.y, p.z], [c.x, c.y, c.z, c.w]));
            set_cube(placed_at);
            if target.number == 3 {
                // Out of the cameras' view at once: stale until it comes back a second later.
                set_cube(None);
                lost = Some(t);
            }
        }
        if let Some(since) = lost {
            let stale = {
                let world = app.world_mut();
                let mut q =
                    world.query_filtered::<&Tracking, bevy::prelude::With<ValidationObject>>();
                q.single(world).unwrap().stale
            };
            if stale && !confirmed_while_lost {
                app.world_mut().write_message(ConfirmPlacement);
                confirmed_while_lost = true;
            }
            if t - since > 1.0 {
                set_cube(placed_at);
                lost = None;
            }
        }
        // The headset's box: a cube of the object's size at the target, in Unity's frame.
        let want = holospray::convert::iso_parts(&target.pose).0;
        let size = c.placement.object_size_m.map(|x| x as f32);
        if emu.visible().values().any(|o| {
            o.kind == 3
                && (0..3).all(|i| (o.scale[i] - size[i]).abs() < 1e-6)
                && (o.position[0] - want[0]).abs() < 1e-4
                && (o.position[1] - want[1]).abs() < 1e-4
                && (o.position[2] + want[2]).abs() < 1e-4
        }) {
            boxes_seen.insert(target.number);
        }
    }
    let check = app.world().resource::<holospray_placement::PlacementCheck>().clone();
    for (t, line) in &check.log {
        eprintln!("{t:6.2} s  {line}");
    }
    assert_eq!(app.world().resource::<TrialState>().stop_reason, Some(StopReason::PlacementDone));
    let placements = &check.routine.placements;
    assert_eq!(placements.len(), 5, "{:?}", check.log);
    for (p, (number, intended)) in placements.iter().zip(&shown_at) {
        assert_eq!(p.target, *number);
        assert!(
            (p.error.position_mm - 7.0).abs() < 0.1 && (p.error.angle_mrad - 15.0).abs() < 0.1,
            "target {}: {:.4} mm, {:.4} mrad",
            p.target,
            p.error.position_mm,
            p.error.angle_mrad
        );
        assert_eq!(p.confirmed_by, holospray_placement::routine::Confirmation::Hold);
        assert!(p.calibration.is_none(), "no registration: no calibration in force");
        assert!((p.intended.translation.vector - intended.translation.vector).norm() < 1e-6);
        assert!(p.seconds >= c.placement.hold_s, "{}", p.seconds);
    }
    // The stale cube: the confirmation refused, nothing recorded for it, target 3 placed after.
    assert!(confirmed_while_lost);
    assert_eq!(check.refused.len(), 1, "{:?}", check.refused);
    assert!(check.refused[0].1.contains("not tracked"), "{}", check.refused[0].1);
    assert!(placements[2].seconds > 1.0 + c.placement.hold_s, "{}", placements[2].seconds);
    assert_eq!(boxes_seen.into_iter().collect::<Vec<_>>(), vec![1, 2, 3, 4, 5]);
    // The check is over: a few frames later the headset shows no box.
    let size = c.placement.object_size_m.map(|x| x as f32);
    let deadline = Instant::now() + Duration::from_secs(2);
    let boxed =
        || emu.visible().values().any(|o| o.kind == 3 && (o.scale[1] - size[1]).abs() < 1e-6);
    while boxed() && Instant::now() < deadline {
        app.update();
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(!boxed(), "the box is hidden once the check is done");
    stop.store(true, Ordering::Relaxed);
    holospray_app::finish_headless(&mut app);
    drop(app);
    server.join().unwrap();
}

/// `--placement` with an object no motion capture tracks is refused before anything runs, with
/// what to do: simulated sources have no such object; a lab's must name it among its bodies.
#[test]
fn a_check_whose_object_has_no_mocap_body_is_refused_with_what_to_do() {
    use holospray_app::trial::check_placement_object;
    let mut c = Config::default();
    let e = check_placement_object(&c, false).unwrap_err().to_string();
    assert!(e.contains("`cube`") && e.contains("placement --simulate"), "{e}");
    with_lab(&mut c, "127.0.0.1:3883".to_string(), &[("robot", "Robot"), ("mannequin", "Bust")]);
    let body = crate::common::vrpn_body;
    let e = check_placement_object(&c, true).unwrap_err().to_string();
    assert!(e.contains("lab.vrpn.bodies") && e.contains("body = \"cube\""), "{e}");
    c.lab.vrpn.as_mut().unwrap().bodies.push(body("cube", "Cube"));
    c.validate().unwrap();
    check_placement_object(&c, true).unwrap();
    // Another object name: the check follows placement.object.
    c.placement.object = "wand".into();
    assert!(check_placement_object(&c, true).unwrap_err().to_string().contains("`wand`"));
}

/// The mirror's live trials run the check: a confirmation from the panel records the
/// placement at once (by button), the simulated source the window switches to has no check,
/// and closing the trial writes its files, in the CSV the live command writes.
#[test]
fn the_mirror_runs_the_check_on_its_live_trials_and_a_button_confirms() {
    use crate::vrpn_server::Poses;
    use holospray::components::*;
    use holospray_app::mirror_cmd::{MirrorOptions, first_setup, source_switch};
    use holospray_mirror::runner::{TrialRunner, TrialSource};
    use holospray_placement::plugin::Start;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Mutex};
    use std::time::{Duration, Instant};

    let poses: Poses = Arc::new(Mutex::new(vec![
        ("Robot".into(), [0.1, -0.2, 1.3], [0.0, 0.0, 0.0, 1.0]),
        ("Cube".into(), [0.9, 0.3, 0.775], [0.0, 0.0, 0.0, 1.0]),
    ]));
    let stop = Arc::new(AtomicBool::new(false));
    let (port, server) = vrpn_server(&poses, &stop);
    let mut c = Config::default();
    c.placement.targets = 2;
    with_lab(&mut c, format!("127.0.0.1:{port}"), &[("robot", "Robot"), ("cube", "Cube")]);
    let dir = std::env::temp_dir().join(format!("holospray-it-mirror-pl-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let options = MirrorOptions {
        placement: Some((Start::Registered, dir.clone())),
        record_dir: None,
        rerun: None,
        headset: holospray_app::SimHeadset::None,
        lab: Default::default(),
    };
    let mut r = TrialRunner::from_source(
        source_switch(c.clone(), options),
        TrialSource::Simulated,
        first_setup(&c, 0),
    )
    .unwrap();
    assert!(
        !r.world().contains_resource::<holospray_placement::PlacementCheck>(),
        "no check on the simulated source"
    );
    r.set_source(TrialSource::Live).unwrap();
    let run = |r: &mut TrialRunner, seconds: f64| {
        let (start, mut last) = (Instant::now(), Instant::now());
        while start.elapsed().as_secs_f64() < seconds {
            std::thread::sleep(Duration::from_millis(16));
            r.advance(last.elapsed().as_secs_f64());
            last = Instant::now();
        }
    };
    let mut names = Vec::new();
    for number in 1..=2 {
        run(&mut r, 0.3);
        let shown = r.world().resource::<PlacementHologram>().shown.expect("a target shown");
        assert_eq!(shown.number, number, "no headset: the check starts at once");
        // The cube put 4 mm above the target (z up on the server), then the panel's button.
        let x = holospray::convert::iso_to_na(&shown.pose);
        let t = x.translation.vector;
        let q = x.rotation.quaternion().coords;
        poses.lock().unwrap()[1] = ("Cube".into(), [t.x, -t.z, t.y + 0.004], [q.x, -q.z, q.y, q.w]);
        run(&mut r, 0.3);
        r.app.world_mut().write_message(ConfirmPlacement);
        run(&mut r, 0.1);
        names.push(holospray_app::mirror_cmd::trial_file_name(&r.setup));
    }
    let check = r.world().resource::<holospray_placement::PlacementCheck>().clone();
    assert_eq!(check.routine.placements.len(), 2, "{:?}", check.log);
    for p in &check.routine.placements {
        assert_eq!(p.confirmed_by, holospray_placement::routine::Confirmation::Button);
        assert!((p.error.position_mm - 4.0).abs() < 0.1 && p.error.angle_mrad < 0.1, "{p:?}");
        assert!(p.seconds < c.placement.hold_s, "confirmed before any hold: {}", p.seconds);
    }
    // Back to the simulated source: the live trial is closed and its files written.
    r.set_source(TrialSource::Simulated).unwrap();
    let csv = std::fs::read_to_string(dir.join(format!("{}-placement.csv", names[1]))).unwrap();
    assert!(csv.starts_with(holospray_placement::report::PLACEMENTS_HEADER), "{csv}");
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(dir.join(format!("{}-placement_summary.csv", names[1])).exists());
    stop.store(true, Ordering::Relaxed);
    drop(r);
    server.join().unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

/// A confirmation before the check has shown anything (the headset not yet registered) is
/// refused with why, nothing is recorded, and no hologram is shown.
#[test]
fn a_confirmation_before_the_registration_is_refused_and_nothing_recorded() {
    use holospray::components::*;
    use holospray_app::{Mover, RealHeadset, SimHeadset, TrialSetup, lab_links, load_scene};
    use holospray_headset::hl2ss::emulator::{EmuOptions, Hl2ssEmu};
    use holospray_headset::hl2ss::link::{DEFAULT_TEXTURE_BUDGET, Hl2ssLink};
    use holospray_placement::plugin::Start;
    let mut c = Config::default();
    // No server at this address: the bodies stay unseen, which is all this needs.
    with_lab(&mut c, "127.0.0.1:9".to_string(), &[("robot", "Robot"), ("cube", "Cube")]);
    let emu = Hl2ssEmu::start(EmuOptions::default()).unwrap();
    let link = std::sync::Arc::new(Hl2ssLink::start(emu.config(DEFAULT_TEXTURE_BUDGET)));
    let scene = load_scene(&c).unwrap();
    let source = lab_links(&c).source(Mover::default(), SimHeadset::Real(RealHeadset::Hl2ss(link)));
    let mut app = TrialSetup::new(&c, &scene, source)
        .with_placement(Start::Registered)
        .unwrap()
        .build_app()
        .unwrap();
    for _ in 0..30 {
        app.update();
    }
    app.world_mut().write_message(ConfirmPlacement);
    for _ in 0..5 {
        app.update();
    }
    let check = app.world().resource::<holospray_placement::PlacementCheck>();
    assert!(!check.started() && check.routine.placements.is_empty());
    assert_eq!(check.refused.len(), 1, "{:?}", check.refused);
    assert!(check.refused[0].1.contains("once the headset is registered"), "{:?}", check.refused);
    assert!(app.world().resource::<PlacementHologram>().shown.is_none());
    holospray_app::finish_headless(&mut app);
}

/// The whole chain with a person's headset, without hardware: the tests' VRPN server moves the
/// headset's marker along a scripted head motion (its own generator, not holospray's), a
/// WebSocket client of the WebXR link reports the same head in the headset's own frame and on
/// its own clock, the live trial calibrates the headset against its marker, and the placement
/// check starts once registered. The client shows each target where the registration puts it;
/// the "person" places the cube where that hologram truly is (through the true `T_ho`), so each
/// recorded error is the calibration's alone, and each placement records the calibration in
/// force. The next trial on the same headset starts from that registration.
#[test]
fn live_a_webxr_headset_is_calibrated_against_its_marker_and_the_check_runs_registered() {
    use crate::vrpn_server::serve_vrpn_at;
    use holospray::components::*;
    use holospray_app::{Mover, RealHeadset, SimHeadset, TrialSetup, lab_links, load_scene};
    use holospray_placement::plugin::Start;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Mutex};
    use std::time::{Duration, Instant};
    type Iso = Isometry3<f64>;

    const TOKEN: &str = "placement-calibration";
    use crate::scripted_lab::{head, truth, webxr_headset, z_up};
    let (t_ho, t_ro) = truth();
    let cube: Arc<Mutex<Option<Iso>>> = Arc::new(Mutex::new(None));

    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let stop = Arc::new(AtomicBool::new(false));
    let (s2, c2) = (stop.clone(), cube.clone());
    let t0 = Instant::now();
    let server = std::thread::spawn(move || {
        let (c, _) = listener.accept().unwrap();
        let names: Vec<String> = ["Robot", "Bust", "Head", "Cube"].map(String::from).to_vec();
        let since = t0.elapsed().as_secs_f64();
        let at = |t: f64| {
            let marker = head(since + t) * t_ro.inverse();
            vec![
                Some(([0.1, -0.2, 1.3], [0.0, 0.0, 0.0, 1.0])),
                Some(([0.0, 0.5, 1.0], [0.0, 0.0, 0.0, 1.0])),
                Some(z_up(&marker)),
                c2.lock().unwrap().as_ref().map(z_up),
            ]
        };
        serve_vrpn_at(c, &names, &at, 240.0, &s2, 1_700_000_000.0, None);
    });
    let mut c = Config::default();
    c.sim.max_duration_s = 90.0;
    c.calibration.pairs = 200;
    c.placement.targets = 3;
    with_lab(
        &mut c,
        format!("127.0.0.1:{port}"),
        &[("robot", "Robot"), ("mannequin", "Bust"), ("headset", "Head"), ("cube", "Cube")],
    );
    let server_link =
        holospray_headset::start_server("127.0.0.1:0".parse().unwrap(), TOKEN, 8, None).unwrap();
    let url = holospray_headset::transport::Transport::url(&*server_link, TOKEN).unwrap();
    let addr = url.split("://").nth(1).unwrap().split('/').next().unwrap().to_string();
    // The headset: its poses in its own frame on its own clock; the last `poses` message it
    // was sent kept.
    let last_poses: Arc<Mutex<Option<serde_json::Value>>> = Arc::new(Mutex::new(None));
    let client = webxr_headset(addr, TOKEN, t0, stop.clone(), last_poses.clone());

    let scene = load_scene(&c).unwrap();
    let headset = SimHeadset::Real(RealHeadset::WebXr { server: server_link, token: TOKEN.into() });
    let links = lab_links(&c);
    let source = links.source(Mover::default(), headset.clone());
    let mut app = TrialSetup::new(&c, &scene, source)
        .with_placement(Start::Registered)
        .unwrap()
        .build_app()
        .unwrap();
    let dt = app.world().resource::<TrialClock>().dt;
    let start = Instant::now();
    let mut steps = 0u64;
    let mut shown = 0;
    let mut registered_at = None;
    while app.world().resource::<TrialState>().phase == TrialPhase::Running {
        assert!(start.elapsed() < Duration::from_secs(60), "the check did not end");
        if steps as f64 * dt > start.elapsed().as_secs_f64() {
            std::thread::sleep(Duration::from_micros(300));
            continue;
        }
        app.update();
        steps += 1;
        let a = app.world().resource::<WorldAlignment>().clone();
        if steps.is_multiple_of(240) {
            eprintln!("{:.1} s: {:?}", start.elapsed().as_secs_f64(), a.status);
        }
        if registered_at.is_none() && a.t_ho.is_some() {
            registered_at = Some(start.elapsed().as_secs_f64());
        }
        // The person sees the target where the headset draws it, and puts the cube there.
        let Some(msg) = last_poses.lock().unwrap().clone() else { continue };
        let Some(target) = msg.get("target").filter(|v| !v.is_null()) else { continue };
        let number = target["number"].as_u64().unwrap() as usize;
        if number != shown {
            assert_eq!(msg["registered"], true, "a target only once registered");
            let f = |v: &serde_json::Value, i: usize| v[i].as_f64().unwrap();
            let (p, q) = (&target["p"], &target["q"]);
            let in_headset = Iso::from_parts(
                Translation3::new(f(p, 0), f(p, 1), f(p, 2)),
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    f(q, 3),
                    f(q, 0),
                    f(q, 1),
                    f(q, 2),
                )),
            );
            *cube.lock().unwrap() = Some(t_ho * in_headset);
            shown = number;
        }
    }
    let check = app.world().resource::<holospray_placement::PlacementCheck>().clone();
    let a = app.world().resource::<WorldAlignment>().clone();
    for (t, line) in &check.log {
        eprintln!("{t:6.2} s  {line}");
    }
    // Registered within the walk's time, to within a few millimetres of the truth.
    let registered_at = registered_at.expect("the headset was never registered");
    assert!(registered_at < 15.0, "registered after {registered_at:.1} s");
    let est = holospray::convert::iso_to_na(&a.t_ho.unwrap());
    let off_mm = (est.translation.vector - t_ho.translation.vector).norm() * 1e3;
    let off_mrad = est.rotation.angle_to(&t_ho.rotation) * 1e3;
    eprintln!("T_ho off by {off_mm:.2} mm, {off_mrad:.2} mrad; {:?}", a.quality);
    assert!(off_mm < 3.0 && off_mrad < 3.0, "{off_mm} mm, {off_mrad} mrad");
    assert_eq!(check.routine.placements.len(), 3, "{:?}", check.log);
    assert!(check.log[0].1.contains("the headset is registered"), "{:?}", check.log[0]);
    for p in &check.routine.placements {
        // The error is the calibration's alone: the cube was put exactly where it was shown.
        assert!(p.error.position_mm < 3.0 && p.error.angle_mrad < 3.0, "{p:?}");
        let k = p.calibration.expect("the calibration in force recorded");
        // The registration in force is the one recorded (its pairs are those the solve kept
        // after pairing with the clock offset it found, about the configured 200).
        assert!(k.pairs == a.quality.pairs && k.pairs >= c.calibration.min_pairs, "{k:?}");
        assert!(k.residual_mm < 1.0 && k.age_s > 0.0, "{k:?}");
    }

    // The next trial on the same headset starts from this registration: tracking from its
    // first step, no walk; the clocks, mapped afresh by this trial, found again on its first
    // second of reports; the filter goes on with the new trial's pairs; a Recalibrate asks for
    // a walk again.
    let carried = holospray_calibration::Registration::of(app.world()).expect("tracking");
    drop(app);
    let source = links.source(Mover::default(), headset);
    let mut app =
        TrialSetup::new(&c, &scene, source).with_registration(Some(carried)).build_app().unwrap();
    app.update();
    let a = app.world().resource::<WorldAlignment>().clone();
    let CalibrationStatus::Tracking { samples: before } = a.status else {
        panic!("not tracking from the start: {:?}", a.status)
    };
    assert!(a.t_ho.is_some() && a.quality.solved_at_s.is_some_and(|t| t < 0.0), "{a:?}");
    crate::scripted_lab::real_time(&mut app, 3.0, |_| false);
    let a = app.world().resource::<WorldAlignment>().clone();
    let CalibrationStatus::Tracking { samples: after } = a.status else { panic!("{:?}", a.status) };
    let est = holospray::convert::iso_to_na(&a.t_ho.unwrap());
    let off_mm = (est.translation.vector - t_ho.translation.vector).norm() * 1e3;
    eprintln!(
        "the carried registration: {before} → {after} pairs in 3 s, {off_mm:.3} mm off, clocks \
         {:.2} ms apart",
        a.quality.clock_offset_s * 1e3
    );
    // Within the bound the first trial's registration is held to: both mappings take the
    // arrivals on the wall clock, however late a loaded machine runs the step that reads them
    // (measured 0.01–0.14 mm alone or beside busy processes; beside the whole suite up to
    // 1.6 mm, where the walk's clock offset traded with T_ro: the live_ tests run alone).
    assert!(after > before + 60 && off_mm < 3.0, "{before} → {after}, {off_mm} mm");
    app.world_mut().write_message(Recalibrate);
    app.update();
    let status = app.world().resource::<WorldAlignment>().status.clone();
    assert!(matches!(status, CalibrationStatus::Collecting { .. }), "{status:?}");
    stop.store(true, Ordering::Relaxed);
    holospray_app::finish_headless(&mut app);
    drop(app);
    client.join().unwrap();
    server.join().unwrap();
}

/// The tests' VRPN server on a free port of loopback, serving `poses` (Z up) at 240 Hz to one
/// client until `stop`.
pub(crate) fn vrpn_server(
    poses: &crate::vrpn_server::Poses,
    stop: &std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> (u16, std::thread::JoinHandle<()>) {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let (poses, stop) = (poses.clone(), stop.clone());
    let server = std::thread::spawn(move || {
        let (c, _) = listener.accept().unwrap();
        crate::vrpn_server::serve_vrpn(c, &poses, 240.0, &stop, 1_700_000_000.0, None);
    });
    (port, server)
}

/// `c` on the lab's motion capture at `server` (Z up), tracking `bodies` (body, tracker).
pub(crate) fn with_lab(c: &mut Config, server: String, bodies: &[(&str, &str)]) {
    c.lab.vrpn = Some(holospray::config::VrpnConfig {
        server,
        up: holospray::config::Up::Z,
        bodies: bodies.iter().map(|(b, t)| crate::common::vrpn_body(b, t)).collect(),
        ..Default::default()
    });
    c.validate().unwrap();
}
