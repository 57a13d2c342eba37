//! A study session with people, driven through the session's API (`holospray_app::session`):
//! every step of two participants, the researcher's controls on the way, the files it leaves,
//! and a session resumed after it was left in the middle of a trial.

use holospray::components::{
    HeadsetPrompt, Recalibrate, StopReason, TrialPhase, TrialState, WorldAlignment,
};
use holospray::domain::session::{AttemptStatus, ParticipantInfo, Step};
use holospray::domain::tlx;
use holospray_app::session::{LabSession, SessionConfig, SessionSources};
use holospray_app::{SimHeadset, run_to_end};

/// A light configuration: a coarse atlas, a tenth of the particles, 4 s trials, a short walk.
fn light() -> holospray::config::Config {
    let mut c = holospray::config::Config::default();
    c.sim.max_duration_s = 4.0;
    c.mannequin.atlas_size = 64;
    c.nozzle.particle_rate_hz = 2000.0;
    c.calibration.pairs = 60;
    c
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("holospray-it-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Steps `app` until its calibration has solved (a fresh walk after a Recalibrate).
fn walk(app: &mut bevy::app::App) {
    for _ in 0..20_000 {
        app.update();
        if app.world().resource::<WorldAlignment>().t_ho.is_some() {
            return;
        }
    }
    panic!("the walk never solved: {:?}", app.world().resource::<WorldAlignment>().status);
}

/// The participant's form: every pair answered with its first subscale; ratings 10, 20, … 60.
fn submit_form(s: &mut LabSession) {
    let choices: Vec<tlx::Subscale> = tlx::pairs().iter().map(|p| p.0).collect();
    s.tlx([10.0, 20.0, 30.0, 40.0, 50.0, 60.0], &choices).unwrap();
}

/// The type of a CSV cell, for comparing rows: empty, a number, or text.
fn kind(cell: &str) -> &'static str {
    if cell.is_empty() {
        "empty"
    } else if cell.parse::<f64>().is_ok() {
        "number"
    } else {
        "text"
    }
}

/// `out/trials.csv` has `holospray study`'s columns, and a scored row (one with no note) the
/// simulated study's cell types column by column, the TLX and the calibration filled, no TLX
/// on practice rows; `out/summary.csv` counts each mode's `scored_per_mode` scored runs only
/// (practice, superseded and cut-off runs left out).
fn the_files_are_the_studys(out: &std::path::Path, scored_per_mode: usize) {
    let trials = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    let mut lines = trials.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let study = holospray_app::study::run_study(&light(), 1, 5, 2, None, None, |_, _| {}).unwrap();
    let study_csv = holospray_app::study::trials_csv(&study, &Default::default());
    let study_header: Vec<&str> = study_csv.lines().next().unwrap().split(',').collect();
    assert_eq!(header, study_header, "the same columns as `holospray study`");
    let flag = |r: &Vec<&str>, c: &str| r[col(c)] == "true";
    let first_study: Vec<&str> = study_csv.lines().nth(1).unwrap().split(',').collect();
    let scored_row = rows.iter().find(|r| !flag(r, "practice") && r[col("note")].is_empty());
    let scored_row = scored_row.unwrap();
    for (k, h) in header.iter().enumerate() {
        let (a, b) = (kind(scored_row[k]), kind(first_study[k]));
        let filled_here = h.starts_with("tlx_") || *h == "calibration_id";
        if !filled_here && a != "empty" && b != "empty" {
            assert_eq!(a, b, "column {h}: {} against {}", scored_row[k], first_study[k]);
        }
    }
    assert_eq!(kind(scored_row[col("tlx_weighted")]), "number");
    assert_eq!(kind(scored_row[col("calibration_id")]), "number");
    assert!(rows.iter().filter(|r| flag(r, "practice")).all(|r| r[col("tlx_weighted")].is_empty()));
    let summary = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    for mode in ["manual", "semi_auto", "auto"] {
        let line = summary
            .lines()
            .find(|l| l.starts_with(&format!("{mode},all,duration_s,")))
            .unwrap_or_else(|| panic!("{summary}"));
        assert_eq!(line.split(',').nth(3), Some(scored_per_mode.to_string().as_str()), "{line}");
    }
}

#[test]
fn a_whole_session_of_two_participants_keeps_every_step_and_resumes_where_it_was_left() {
    let out = tmp("session");
    let config = SessionConfig {
        base: light(),
        participants: 2,
        seed: 5,
        out: out.clone(),
        record: true,
        rerun: None,
        sources: SessionSources { headset: SimHeadset::Simulated, ..Default::default() },
        placement: false,
    };
    let (mut s, interrupted) = LabSession::open(config.clone(), false).unwrap();
    assert!(interrupted.is_empty());
    // A second session in the same folder is refused; resuming it is what to do.
    let e = LabSession::open(config.clone(), false).err().unwrap();
    assert!(e.contains("--resume"), "{e}");

    let (mut scored, mut left_midway) = (0, false);
    while let Some(step) = s.current() {
        match step {
            Step::Participant { participant } => {
                let info = ParticipantInfo {
                    id: format!("LAB-{}", participant + 1),
                    age: Some(30 + participant),
                    handedness: Some("right".into()),
                    consent: true,
                    ..Default::default()
                };
                s.participant(info).unwrap();
            }
            Step::Calibration { .. } => {
                let mut app = s.calibration_app().unwrap();
                // Not yet: refused, and the session stays at the calibration.
                app.update();
                assert!(s.calibrated(app.world()).unwrap_err().contains("not solved"));
                walk(&mut app);
                s.calibrated(app.world()).unwrap();
            }
            Step::Instruction { .. } => {
                let text = s.instruction().unwrap();
                assert!(text.contains("90 % of the target area"), "{text}");
                s.next(false).unwrap();
            }
            Step::Break { .. } => s.next(false).unwrap(),
            Step::Placement { .. } => s.next(true).unwrap(),
            Step::Tlx { .. } => submit_form(&mut s),
            Step::Practice { .. } | Step::Trial { .. } => {
                let is_scored = matches!(step, Step::Trial { .. });
                let (mut app, name) = s.trial_app().unwrap();
                let redo = is_scored && scored == 2 && !name.ends_with("run2");
                // The wearer is told which trial this is, in the headset's view.
                let prompt = app.world().resource::<HeadsetPrompt>().0.clone().unwrap();
                if is_scored {
                    assert!(prompt.starts_with("Trial ") && prompt.contains(" of 9, "), "{prompt}");
                } else {
                    assert!(prompt.starts_with("Practice, "), "{prompt}");
                }
                if is_scored && scored == 1 {
                    // A pause of 0.5 s a second into the trial: the valve shuts, the trial's
                    // time stops.
                    for _ in 0..240 {
                        app.update();
                    }
                    s.pause(app.world_mut()).unwrap();
                    for _ in 0..120 {
                        app.update();
                    }
                    s.resume(app.world_mut()).unwrap();
                    s.note("paused: the participant asked about the trigger").unwrap();
                }
                if is_scored && scored == 3 {
                    // The researcher asks for a new walk during the trial, and accepts it.
                    app.world_mut().write_message(Recalibrate);
                    app.update();
                    walk(&mut app);
                    s.calibrated(app.world()).unwrap();
                }
                if is_scored && scored == 5 && !left_midway {
                    // The window goes (a crash) half-way through: nothing more is said.
                    for _ in 0..300 {
                        app.update();
                    }
                    drop(app);
                    left_midway = true;
                    let (again, interrupted) = LabSession::open(config.clone(), true).unwrap();
                    assert_eq!(interrupted, vec![name.clone()]);
                    s = again;
                    continue;
                }
                if redo || (is_scored && scored == 4) {
                    // Stopped half-way by the researcher: a redo, then an abort.
                    for _ in 0..300 {
                        app.update();
                    }
                    app.world_mut().resource_mut::<TrialState>().stop_request =
                        Some(StopReason::Operator);
                }
                run_to_end(&mut app);
                assert_eq!(app.world().resource::<TrialState>().phase, TrialPhase::Finished);
                if redo {
                    s.redo(Some(app.world())).unwrap();
                } else {
                    s.trial_ended(app.world(), is_scored && scored == 4).unwrap();
                    scored += usize::from(is_scored);
                }
            }
        }
    }
    let session = &s.session;
    assert!(session.is_done());
    assert_eq!(scored, 18);
    assert_eq!(session.forms.len(), 6);
    assert_eq!(session.calibrations.len(), 3, "one per participant and the recalibration");
    let status = |st: AttemptStatus| session.attempts.iter().filter(|a| a.status == st).count();
    assert_eq!(status(AttemptStatus::Superseded), 1);
    assert_eq!(status(AttemptStatus::Aborted), 1);
    assert_eq!(status(AttemptStatus::Interrupted), 1);
    assert_eq!(status(AttemptStatus::Finished), 6 + 17, "all but the aborted one");
    let paused = session.attempts.iter().find(|a| a.pauses == 1).expect("the paused trial");
    assert!(paused.paused_s > 0.0 && paused.note.contains("trigger"), "{paused:?}");

    // trials.csv: the simulated study's columns, a row for every run with results.
    the_files_are_the_studys(&out, 6);
    let trials = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    let mut lines = trials.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    assert_eq!(rows.len(), 6 + 18 + 2, "practice, scored, the superseded and the cut-off run");
    let stop = |r: &Vec<&str>| r[col("stop_reason")] == "interrupted";
    let cut = rows.iter().find(|r| stop(r)).expect("the interrupted run's row");
    // Replayed as far as it went: the 300 steps it ran.
    let duration: f64 = cut[col("duration_s")].parse().unwrap();
    let dt = light().dt();
    assert!((duration - 300.0 * dt).abs() <= dt, "{duration} s: {cut:?}");
    let flag = |r: &Vec<&str>, c: &str| r[col(c)] == "true";
    assert_eq!(rows.iter().filter(|r| flag(r, "practice")).count(), 6);
    assert_eq!(rows.iter().filter(|r| flag(r, "superseded")).count(), 1);
    // The trial recalibrated in began under the first calibration; the next ones ran under
    // the new one (2), the second participant's under theirs (3).
    let ids: Vec<&str> = rows.iter().map(|r| r[col("calibration_id")]).collect();
    let first_2 = ids.iter().position(|c| *c == "2").expect("the recalibration in force");
    assert!(ids[..first_2].iter().all(|c| *c == "1") && ids.contains(&"3"), "{ids:?}");
    let participants = std::fs::read_to_string(out.join("participants.csv")).unwrap();
    assert_eq!(participants.lines().count(), 3, "{participants}");
    assert!(participants.contains("2,LAB-2,31,,right,,yes,"), "{participants}");

    // Every run's recording replays to the metrics it has in the session.
    for a in &session.attempts {
        let path = out.join("trials").join(format!("{}.mcap", a.name));
        let rec = holospray_record::Recording::open(&path).unwrap();
        let mut app = holospray_app::TrialSetup::replay(std::sync::Arc::new(rec), None)
            .and_then(holospray_app::TrialSetup::build_app)
            .unwrap();
        run_to_end(&mut app);
        let replayed = holospray::systems::trial_metrics(app.world());
        match &a.results {
            Some(kept) => {
                let (metrics, _): (holospray::components::TrialMetrics, serde_json::Value) =
                    serde_json::from_value(kept.clone()).unwrap();
                assert_eq!(replayed, metrics, "{}", a.name);
            }
            None => panic!("{} has no results", a.name),
        }
    }

    // Resumed when done: nothing to do, and every file as it was.
    let before: Vec<_> = ["trials.csv", "tlx.csv", "summary.csv", "participants.csv"]
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap())
        .collect();
    let (again, interrupted) = LabSession::open(config.clone(), true).unwrap();
    assert!(interrupted.is_empty() && again.session.is_done());
    for (f, b) in ["trials.csv", "tlx.csv", "summary.csv", "participants.csv"].iter().zip(&before) {
        assert_eq!(&std::fs::read(out.join(f)).unwrap(), b, "{f} rewritten differently");
    }
    // Another study's folder is refused with what to do.
    let other = SessionConfig { seed: 6, ..config };
    let e = LabSession::open(other, true).err().unwrap();
    assert!(e.contains("another study") && e.contains("--out"), "{e}");
    let _ = std::fs::remove_dir_all(&out);
}

/// The same session on the lab's sources, in real time: the tests' VRPN server moving the
/// robot across the chest and the headset's marker along a walk of the tests' own, the robot's
/// firmware on a pty holding the trigger, and the headset's browser over WebXR on its own clock.
/// Calibrated from the walk (and again between trials), a practice trial per mode and 9 scored
/// each, 6 forms, a pause, a redo; every recording replays to its metrics.
#[test]
fn live_a_whole_session_on_the_lab_sources_calibrates_sprays_and_keeps_every_step() {
    use crate::scripted_lab::{Emulator, head, real_time, truth, webxr_headset, z_up};
    use crate::vrpn_server::serve_vrpn_at;
    use holospray_app::RealHeadset;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Mutex};
    const TOKEN: &str = "session-live";
    let (t_ho, t_ro) = truth();
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    let stop = Arc::new(AtomicBool::new(false));
    let t0 = std::time::Instant::now();
    let s2 = stop.clone();
    // While set, the motion capture loses the robot.
    let hidden = Arc::new(AtomicBool::new(false));
    let h2 = hidden.clone();
    let server = std::thread::spawn(move || {
        let (c, _) = listener.accept().unwrap();
        let names: Vec<String> = ["Robot", "Head"].map(String::from).to_vec();
        let since = t0.elapsed().as_secs_f64();
        let at = |t: f64| {
            let t = since + t;
            // 30 cm in front of the chest (Z-up: y toward the back), sweeping across it.
            let robot = [0.08 * (2.0 * t).sin(), -0.3, 1.2 + 0.06 * (1.3 * t).sin()];
            let robot = (!h2.load(Ordering::Relaxed)).then_some((robot, [0.0, 0.0, 0.0, 1.0]));
            vec![robot, Some(z_up(&(head(t) * t_ro.inverse())))]
        };
        serve_vrpn_at(c, &names, &at, 240.0, &s2, 1_700_000_000.0, None);
    });
    let emu = Emulator::start();
    let mut c = light();
    c.sim.max_duration_s = 1.5;
    c.calibration.pairs = 200;
    c.mocap.stale_pause_s = 0.3;
    crate::placement::with_lab(
        &mut c,
        format!("127.0.0.1:{port}"),
        &[("robot", "Robot"), ("headset", "Head")],
    );
    c.lab.robot =
        Some(holospray::config::RobotLinkConfig { port: emu.port.clone(), baud: 115_200 });
    c.validate().unwrap();
    let link =
        holospray_headset::start_server("127.0.0.1:0".parse().unwrap(), TOKEN, 8, None).unwrap();
    let url = holospray_headset::transport::Transport::url(&*link, TOKEN).unwrap();
    let addr = url.split("://").nth(1).unwrap().split('/').next().unwrap().to_string();
    let last_poses = Arc::new(Mutex::new(None));
    let client = webxr_headset(addr, TOKEN, t0, stop.clone(), last_poses.clone());
    emu.input.send("trigger 1".into()).unwrap();

    let out = tmp("session-live");
    let sources = SessionSources {
        links: holospray_app::lab_links(&c),
        headset: SimHeadset::Real(RealHeadset::WebXr { server: link, token: TOKEN.into() }),
        desk: false,
    };
    let config = SessionConfig {
        base: c,
        participants: 2,
        seed: 5,
        out: out.clone(),
        record: true,
        rerun: None,
        sources,
        placement: false,
    };
    let (mut s, _) = LabSession::open(config, false).unwrap();
    let solved = |app: &bevy::app::App| app.world().resource::<WorldAlignment>().t_ho.is_some();
    let (mut scored, mut walks, mut qualities, mut offsets) =
        (0, Vec::new(), Vec::new(), Vec::new());
    while let Some(step) = s.current() {
        match step {
            Step::Participant { participant } => {
                let id = format!("LAB-{}", participant + 1);
                s.participant(ParticipantInfo { id, consent: true, ..Default::default() }).unwrap();
            }
            Step::Calibration { .. } => {
                let mut app = s.calibration_app().unwrap();
                let started = std::time::Instant::now();
                real_time(&mut app, 30.0, solved);
                walks.push(started.elapsed().as_secs_f64());
                let q = app.world().resource::<WorldAlignment>().quality;
                s.calibrated(app.world()).unwrap();
                qualities.push(q);
            }
            Step::Instruction { .. } | Step::Break { .. } | Step::Placement { .. } => {
                if scored == 3 && matches!(step, Step::Break { .. }) {
                    // The researcher asks for a new walk between two modes.
                    let mut app = s.calibration_app().unwrap();
                    let started = std::time::Instant::now();
                    real_time(&mut app, 30.0, solved);
                    walks.push(started.elapsed().as_secs_f64());
                    assert_eq!(s.calibrated(app.world()).unwrap(), 2);
                    qualities.push(app.world().resource::<WorldAlignment>().quality);
                }
                s.next(matches!(step, Step::Placement { .. })).unwrap();
            }
            Step::Tlx { .. } => submit_form(&mut s),
            Step::Practice { .. } | Step::Trial { .. } => {
                let is_scored = matches!(step, Step::Trial { .. });
                let (mut app, name) = s.trial_app().unwrap();
                // Tracking from the first step on the carried registration: no walk.
                app.update();
                assert!(solved(&app), "{name} starts unregistered");
                let a = app.world().resource::<WorldAlignment>();
                let est = holospray::convert::iso_to_na(&a.t_ho.unwrap());
                let off = (est.translation.vector - t_ho.translation.vector).norm() * 1e3;
                offsets.push(off);
                let redo = is_scored && scored == 2 && !name.ends_with("run2");
                if is_scored && scored == 1 {
                    real_time(&mut app, 0.5, |_| false);
                    s.pause(app.world_mut()).unwrap();
                    real_time(&mut app, 0.3, |_| false);
                    s.resume(app.world_mut()).unwrap();
                }
                if is_scored && scored == 7 {
                    // The motion capture loses the robot for 0.8 s: the trial pauses itself
                    // after 0.3 s, the session notes it, the wearer is told; the researcher
                    // resumes once the robot is back.
                    real_time(&mut app, 0.3, |_| false);
                    hidden.store(true, Ordering::Relaxed);
                    real_time(&mut app, 0.8, |a| a.world().resource::<TrialState>().paused);
                    s.follow(app.world_mut()).unwrap();
                    assert!(s.session.paused(), "not paused by the lost robot");
                    let prompt = app.world().resource::<HeadsetPrompt>().0.clone().unwrap();
                    assert!(prompt.starts_with("Tracking lost"), "{prompt}");
                    real_time(&mut app, 0.5, |_| false);
                    hidden.store(false, Ordering::Relaxed);
                    real_time(&mut app, 0.3, |_| false);
                    s.resume(app.world_mut()).unwrap();
                }
                if redo {
                    real_time(&mut app, 0.5, |_| false);
                    app.world_mut().resource_mut::<TrialState>().stop_request =
                        Some(StopReason::Operator);
                }
                holospray_app::run_in_real_time(&mut app);
                if redo {
                    s.redo(Some(app.world())).unwrap();
                } else {
                    s.trial_ended(app.world(), false).unwrap();
                    scored += usize::from(is_scored);
                }
            }
        }
    }
    stop.store(true, Ordering::Relaxed);
    let session = &s.session;
    assert_eq!((scored, session.forms.len(), session.calibrations.len()), (18, 6, 3));
    eprintln!("walks: {walks:.1?} s");
    // Each walk from nothing: 200 pairs at the headset's 60 Hz take over 3 s.
    assert!(walks.len() == 3 && walks.iter().all(|w| *w > 3.0), "{walks:?}");
    // Each calibration as its walk solved it.
    for (k, q) in session.calibrations.iter().zip(&qualities) {
        assert_eq!(
            (k.pairs, k.residual_mm, k.residual_mrad),
            (q.pairs, q.residual_mm, q.residual_mrad)
        );
    }
    // How far each trial's registration was from the truth when it began: printed, not held to
    // a bound here. A walk's clock offset trades with T_ro, and a registration carried over
    // trials can drift from there (measured up to 2.0 mm; the app crate's docs).
    let worst = offsets.iter().copied().fold(0f64, f64::max);
    eprintln!(
        "registration at each trial's start: first {:.3} mm, last {:.3} mm, worst {worst:.3} mm; \
         walks' residuals {:?} mm; every trial's {:.2?} mm",
        offsets[0],
        offsets[offsets.len() - 1],
        qualities.iter().map(|q| (q.residual_mm * 1e3).round() / 1e3).collect::<Vec<_>>(),
        offsets
    );
    let paused: Vec<_> = session.attempts.iter().filter(|a| a.pauses == 1).collect();
    assert_eq!(paused.len(), 2, "the researcher's pause and tracking lost");
    assert!(paused[0].paused_s > 0.25 && paused[0].note.is_empty(), "{:?}", paused[0]);
    assert!(
        paused[1].paused_s > 0.5 && paused[1].note == "paused: tracking lost",
        "{:?}",
        paused[1]
    );
    // The files: 6 practice, 18 scored and the superseded run. The robot sweeps the chest:
    // manual sprays wherever the trigger is held, the assisted modes on the chest's area.
    let trials = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    let mut lines = trials.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 25);
    for r in rows.iter().filter(|r| r[col("mode")] == "manual" || r[col("pattern")] == "area") {
        let emitted: f64 = r[col("volume_emitted_ml")].parse().unwrap();
        assert!(emitted > 0.0, "nothing sprayed: {r:?}");
    }
    let ids: Vec<&str> = rows.iter().map(|r| r[col("calibration_id")]).collect();
    assert!(ids.contains(&"1") && ids.contains(&"2") && ids.contains(&"3"), "{ids:?}");
    assert_eq!(rows.iter().filter(|r| r[col("superseded")] == "true").count(), 1);
    the_files_are_the_studys(&out, 6);
    // Every run's recording replays to its metrics: what came from the hardware is in it.
    for a in &session.attempts {
        let rec =
            holospray_record::Recording::open(&out.join("trials").join(format!("{}.mcap", a.name)));
        let mut app = holospray_app::TrialSetup::replay(std::sync::Arc::new(rec.unwrap()), None)
            .and_then(holospray_app::TrialSetup::build_app)
            .unwrap();
        run_to_end(&mut app);
        let (kept, _): (holospray::components::TrialMetrics, serde_json::Value) =
            serde_json::from_value(a.results.clone().unwrap()).unwrap();
        assert_eq!(holospray::systems::trial_metrics(app.world()), kept, "{}", a.name);
    }
    client.join().unwrap();
    server.join().unwrap();
    let _ = std::fs::remove_dir_all(&out);
}

/// The placement check offered after a calibration: on the simulated sources, which track no
/// object, building it is refused with what to do instead, and the step is skipped.
#[test]
fn the_placement_check_is_offered_after_the_calibration_and_can_be_skipped() {
    let out = tmp("session-placement");
    let config = SessionConfig {
        base: light(),
        participants: 1,
        seed: 5,
        out: out.clone(),
        record: false,
        rerun: None,
        sources: SessionSources { headset: SimHeadset::Simulated, ..Default::default() },
        placement: true,
    };
    let (mut s, _) = LabSession::open(config, false).unwrap();
    let info = ParticipantInfo { id: "LAB-9".into(), consent: true, ..Default::default() };
    s.participant(info).unwrap();
    let e = s.placement_app().err().unwrap();
    assert!(e.contains("not at a placement check"), "{e}");
    let mut app = s.calibration_app().unwrap();
    walk(&mut app);
    s.calibrated(app.world()).unwrap();
    assert!(matches!(s.current(), Some(Step::Placement { .. })), "{:?}", s.current());
    let e = s.placement_app().err().unwrap();
    assert!(e.contains("holospray placement --simulate"), "{e}");
    s.next(true).unwrap();
    assert!(matches!(s.current(), Some(Step::Instruction { .. })), "{:?}", s.current());
    let _ = std::fs::remove_dir_all(&out);
}
