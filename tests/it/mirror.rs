//! The mirror's trial, driven headless through its runner (what the panels call): it is
//! `simulate`'s trial, and a mode switched mid-trial acts at the next step.

use holospray::components::*;
use holospray::config::Config;
use holospray_app::mirror_cmd::{MirrorOptions, first_setup, trial_factory};
use holospray_app::{Source, TrialSetup, load_scene, output, run_to_end};
use holospray_mirror::TrialRunner;

fn config() -> Config {
    let mut c = Config::default();
    c.sim.max_duration_s = 8.0;
    c
}

/// The mirror's options for a headless test: no headset, no link.
fn mirror_options(record_dir: Option<std::path::PathBuf>) -> MirrorOptions {
    MirrorOptions {
        placement: None,
        record_dir,
        rerun: None,
        headset: holospray_app::SimHeadset::None,
        lab: Default::default(),
    }
}

fn runner(c: &Config) -> TrialRunner {
    let options = mirror_options(None);
    TrialRunner::new(trial_factory(c.clone(), options), first_setup(c, 0)).unwrap()
}

fn gantry(r: &mut TrialRunner) -> (f32, bool) {
    let world = r.app.world_mut();
    let (s, t) = world.query::<(&GantrySetpoint, &Valve)>().single(world).unwrap();
    (s.0, t.0)
}

#[test]
fn the_mirrors_trial_is_simulates_trial() {
    let c = config();
    let mut r = runner(&c);
    // Paced as the window paces it: uneven frames of real time.
    let frames = [1.0 / 60.0, 1.0 / 30.0, 0.004, 1.0 / 60.0];
    let mut k = 0;
    while r.phase() != TrialPhase::Finished {
        r.advance(frames[k % frames.len()]);
        k += 1;
        assert!(k < 100_000);
    }
    let scene = load_scene(&c).unwrap();
    let mut plain = TrialSetup::new(&c, &scene, Source::default()).build_app().unwrap();
    run_to_end(&mut plain);
    let json =
        |w: &bevy::prelude::World| serde_json::to_string(&output::metrics_file(w, 0)).unwrap();
    assert_eq!(json(r.world()), json(plain.world()));
}

#[test]
fn a_mode_switched_mid_trial_acts_at_the_next_step() {
    let c = config();
    let mut switched = runner(&c);
    let mut kept = runner(&c);
    // Into the trial, where the participant sprays (manual keeps the gantry at centre).
    for _ in 0..(4.0 / switched.dt()) as u32 {
        switched.step();
        kept.step();
    }
    assert_eq!(gantry(&mut switched), gantry(&mut kept));
    assert_eq!(gantry(&mut switched).0, 0.0, "manual moved the gantry");
    switched.set_mode("auto").unwrap();
    assert_eq!(switched.mode(), "auto");
    // One step: the auto mode decided it (its plan moves the gantry off centre here).
    let step = switched.world().resource::<TrialClock>().step;
    switched.step();
    kept.step();
    assert_eq!(switched.world().resource::<TrialClock>().step, step + 1);
    let (setpoint, _) = gantry(&mut switched);
    assert_ne!(setpoint, 0.0, "the auto mode did not act in the step after the switch");
    assert_eq!(gantry(&mut kept).0, 0.0);
    // An unknown mode changes nothing and says what there is.
    let e = switched.set_mode("telepathy").unwrap_err();
    assert!(e.contains("telepathy") && e.contains("semi_auto"), "{e}");
    assert_eq!(switched.mode(), "auto");
}

#[test]
fn a_new_trial_from_the_panel_replaces_the_old_one() {
    let c = config();
    let mut r = runner(&c);
    for _ in 0..100 {
        r.step();
    }
    let mut setup = r.setup.clone();
    setup.pattern = "islands".into();
    r.restart(setup).unwrap();
    // A new trial has run its start-up (the scene the view shows exists), and no step yet.
    assert_eq!(r.world().resource::<TrialClock>().step, 0);
    assert!(!r.world().resource::<TexelIndex>().entities.is_empty());
    assert_eq!(r.world().resource::<TargetPattern>().name, "islands");
    assert_eq!(r.setup.number, 1);
    // A pattern that cannot be loaded keeps the old trial and says why.
    let mut bad = r.setup.clone();
    bad.pattern = "no-such-mask.png".into();
    assert!(r.restart(bad).is_err());
    assert_eq!(r.world().resource::<TargetPattern>().name, "islands");
    assert!(r.message.is_some());
}

#[test]
fn an_absent_display_is_refused_with_what_to_do() {
    use holospray_app::mirror_cmd::check_display;
    for d in [":9876", "unix:9876.0", "garbage", ":x"] {
        let e = check_display(d).unwrap_err();
        assert!(e.contains(d) && e.contains("xvfb-run"), "{e}");
    }
    // A port nothing listens on (bound, then released) as host:N.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    if port > 6000 {
        let e = check_display(&format!("127.0.0.1:{}", port - 6000)).unwrap_err();
        assert!(e.contains("xvfb-run"), "{e}");
    }
}

#[test]
fn a_replay_in_the_mirror_is_the_recorded_trial_and_another_mode_is_the_counterfactual() {
    use holospray_app::mirror_cmd::{replay_factory, replay_setup};
    let c = config();
    let dir = std::env::temp_dir().join(format!("holospray-it-mirror-{}", std::process::id()));
    let path = dir.join("trial.mcap");
    let scene = load_scene(&c).unwrap();
    let setup = TrialSetup::new(&c, &scene, Source::default()).recorded(Some(path.clone()));
    let mut recorded = setup.build_app().unwrap();
    run_to_end(&mut recorded);
    let rec = std::sync::Arc::new(holospray_record::Recording::open(&path).unwrap());
    let recorded_json = rec.metrics.clone().expect("final metrics recorded");

    let replay = |mode: Option<&str>| {
        let mut setup = replay_setup(&rec);
        if let Some(m) = mode {
            setup.mode = m.into();
        }
        let mut r = TrialRunner::new(replay_factory(rec.clone(), None), setup).unwrap();
        while r.phase() != TrialPhase::Finished {
            r.advance(1.0 / 60.0);
        }
        serde_json::to_value(&output::metrics_file(r.world(), 0).metrics).unwrap()
    };
    assert_eq!(replay(None), recorded_json, "the mirror's replay is not the recorded trial");
    // (auto: on the area pattern the first 8 s of semi_auto open the valve exactly as the
    // person did, so its metrics are the recorded ones; auto moves the gantry.)
    let other = replay(Some("auto"));
    assert_ne!(other, recorded_json);
    // As `holospray replay --mode auto` gives it.
    let mut cli =
        TrialSetup::replay(rec.clone(), Some("auto".into())).unwrap().build_app().unwrap();
    run_to_end(&mut cli);
    let cli = serde_json::to_value(&output::metrics_file(cli.world(), 0).metrics).unwrap();
    assert_eq!(other, cli);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A trial driven from the desk: the robot goes where the desk points, at the stand-off along
/// the normal, sprays while the trigger is held (and only then), and its recording replays to
/// the same metrics (the desk's motion is recorded like a participant's).
#[test]
fn the_desk_drives_the_robot_and_its_trial_replays() {
    use bevy::prelude::With;
    use holospray_sim::desk::aim_at;
    use holospray_sim::{DeskInput, GroundTruth};
    let c = config();
    let dir = std::env::temp_dir().join(format!("holospray-it-desk-{}", std::process::id()));
    let options = mirror_options(Some(dir.clone()));
    let mut setup = first_setup(&c, 0);
    setup.driver = holospray_mirror::Driver::Desk;
    let desk = |trigger: bool, number: u32| {
        let setup = holospray_mirror::TrialChoice { number, ..setup.clone() };
        let mut r = TrialRunner::new(trial_factory(c.clone(), options.clone()), setup).unwrap();
        assert!(r.is_desk_trial());
        // Point at the chest from 1 m in front (the mannequin's frame), 12 cm stand-off.
        let surface = r.world().resource::<MannequinSurface>().0.clone();
        let from = holospray::convert::to_parry(bevy::prelude::Vec3::new(0.013, 0.3, 1.0));
        let aim = aim_at(&surface, from, -parry3d::math::Vector::Z).expect("the chest");
        let texel = surface.cast(from, -parry3d::math::Vector::Z, 10.0).unwrap().texel.unwrap();
        let command = holospray_sim::desk::DeskCommand {
            aim: Some(aim),
            standoff_m: 0.12,
            tilt: [0.0, 0.0],
            trigger,
        };
        r.app.world_mut().resource_mut::<DeskInput>().0 = command;
        for _ in 0..(3.0 / r.dt()) as u32 {
            r.step();
        }
        // Where the robot truly holds the nozzle (at gantry centre, before any gantry move).
        let world = r.app.world_mut();
        let m = world.query_filtered::<&GroundTruth, With<Mannequin>>().single(world).unwrap();
        let m = m.history.back().unwrap().1;
        let (truth, nozzle) = {
            let n = *world.query::<&Nozzle>().single(world).unwrap();
            let robot = world.query_filtered::<&GroundTruth, With<Robot>>().single(world).unwrap();
            (robot.history.back().unwrap().1, n)
        };
        let at = m.inverse() * (truth * nozzle.mount);
        let (goal, _) = command.goal(&aim);
        let goal = holospray::convert::from_parry(goal);
        assert!((at - goal).length() < 1e-3, "nozzle at {at:?}, asked for {goal:?}");
        let emitted = r.world().resource::<VolumeLedger>().emitted;
        let dose = {
            let world = r.app.world_mut();
            let e = world.resource::<TexelIndex>().entities[texel as usize];
            world.get::<Dose>(e).unwrap().0
        };
        r.stop();
        while r.phase() != TrialPhase::Finished {
            r.step();
        }
        let metrics = serde_json::to_value(&output::metrics_file(r.world(), 0).metrics).unwrap();
        drop(r);
        (emitted, dose, metrics)
    };
    let (emitted, dose, metrics) = desk(true, 0);
    assert!(emitted > 0.0 && dose > 0.0, "the trigger sprayed nothing: {emitted} mL, {dose}");
    let (idle_emitted, idle_dose, _) = desk(false, 1);
    assert_eq!((idle_emitted, idle_dose), (0.0, 0.0), "sprayed without the trigger");

    // The first desk trial's recording replays to its metrics.
    let name = holospray_app::mirror_cmd::trial_file_name(&setup);
    assert!(name.contains("desk"), "{name}");
    let rec = holospray_record::Recording::open(&dir.join(format!("{name}.mcap"))).unwrap();
    assert_eq!(rec.metrics.clone().unwrap(), metrics);
    let traits = rec.run.participant_traits.clone().unwrap();
    assert_eq!(traits["driver"], "desk");
    let mut replay =
        TrialSetup::replay(std::sync::Arc::new(rec), None).unwrap().build_app().unwrap();
    run_to_end(&mut replay);
    let replayed = serde_json::to_value(&output::metrics_file(replay.world(), 0).metrics).unwrap();
    assert_eq!(replayed, metrics, "the desk trial's replay differs");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The window's source choice: a recording opens as a replay (its setup), a file that is not
/// one is refused with the reader's reason and the trial shown stays, and back to simulated.
#[test]
fn the_source_is_chosen_in_the_window() {
    use holospray_app::mirror_cmd::source_switch;
    use holospray_mirror::runner::TrialSource;
    let mut c = config();
    c.sim.max_duration_s = 2.0;
    let dir = std::env::temp_dir().join(format!("holospray-it-source-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("trial.mcap");
    let mut recorded_config = c.clone();
    recorded_config.target.pattern = "strips".into();
    recorded_config.sim.seed = 7;
    let scene = load_scene(&recorded_config).unwrap();
    let setup =
        TrialSetup::new(&recorded_config, &scene, Source::default()).recorded(Some(path.clone()));
    let mut recorded = setup.build_app().unwrap();
    run_to_end(&mut recorded);
    drop(recorded);

    let options = mirror_options(None);
    let switch = source_switch(c.clone(), options);
    let mut r =
        TrialRunner::from_source(switch, TrialSource::Simulated, first_setup(&c, 0)).unwrap();
    assert_eq!(r.source, TrialSource::Simulated);
    r.step();
    let t = r.t();
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"not a recording at all").unwrap();
    let e = r.set_source(TrialSource::Replay(junk.clone())).unwrap_err();
    assert!(e.contains("junk.mcap"), "{e}");
    assert_eq!(r.message.as_deref(), Some(e.as_str()));
    assert_eq!((r.source.clone(), r.t()), (TrialSource::Simulated, t), "the trial shown changed");

    r.set_source(TrialSource::Replay(path.clone())).unwrap();
    assert_eq!(r.source, TrialSource::Replay(path.clone()));
    assert_eq!((r.setup.pattern.as_str(), r.setup.seed), ("strips", 7));
    assert_eq!(r.setup.number, 1);
    while r.phase() != TrialPhase::Finished {
        r.advance(1.0 / 30.0);
    }
    let rec = holospray_record::Recording::open(&path).unwrap();
    let shown = serde_json::to_value(&output::metrics_file(r.world(), 0).metrics).unwrap();
    assert_eq!(shown, rec.metrics.unwrap());
    r.set_source(TrialSource::Simulated).unwrap();
    assert_eq!(r.source, TrialSource::Simulated);
    assert_eq!(r.phase(), TrialPhase::Running);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A light study configuration: a coarse atlas, a tenth of the particles, 2 s trials, a
/// short walk.
fn study_config() -> Config {
    let mut c = Config::default();
    c.sim.max_duration_s = 2.0;
    c.mannequin.atlas_size = 64;
    c.nozzle.particle_rate_hz = 2000.0;
    c.calibration.pairs = 60;
    c
}

fn study_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("holospray-it-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A study session of one participant in the mirror, on the simulated sources and headset.
fn study_session(
    out: &std::path::Path,
    resume: bool,
    auto: bool,
) -> (holospray_mirror::study::StudySession, TrialRunner) {
    use holospray_app::session::{LabSession, SessionConfig, SessionSources};
    let config = SessionConfig {
        base: study_config(),
        participants: 1,
        seed: 5,
        out: out.to_path_buf(),
        record: true,
        rerun: None,
        sources: SessionSources {
            headset: holospray_app::SimHeadset::Simulated,
            ..Default::default()
        },
        placement: false,
    };
    let (lab, _) = LabSession::open(config, resume).unwrap();
    holospray_mirror::study::StudySession::open(Box::new(lab), auto).unwrap()
}

/// `n` frames of the window: the trial stepped by a 15th of a second, then the session.
fn frames(s: &mut holospray_mirror::study::StudySession, r: &mut TrialRunner, n: usize) {
    for _ in 0..n {
        r.advance(1.0 / 15.0);
        s.update(r);
    }
}

/// Study mode runs the session as the panel's buttons do: the participant's form (refused
/// without consent, with a bad age), the walk accepted once solved, per mode the instruction,
/// the practice and three scored trials, the TLX (refused with a pair unanswered), the break;
/// on the way a pause, a redo, an abort, a note and a recalibration. The files are the
/// session's: rows for every run, marked, the forms' scores on the scored rows.
#[test]
fn a_study_session_in_the_mirror_runs_every_step_with_the_researchers_controls() {
    use holospray::domain::session::{AttemptStatus, Step};
    use holospray::domain::tlx::{Subscale, pairs};
    use holospray_mirror::study::Shown;
    let out = study_dir("mstudy");
    let (mut s, mut r) = study_session(&out, false, false);
    // Between steps the scene runs (the headset's line reaches it), its valve shut.
    frames(&mut s, &mut r, 2);
    assert!(!r.paused && r.world().resource::<TrialState>().paused);
    assert!(r.world().resource::<HeadsetPrompt>().0.as_deref().unwrap().starts_with("Welcome"));
    let rank = |x: Subscale| Subscale::ALL.iter().position(|y| *y == x).unwrap();
    let (mut scored, mut forms) = (0, 0);
    let mut guard = 0;
    while let Some(step) = s.current() {
        guard += 1;
        assert!(guard < 5_000, "the session did not move on at {step:?}: {:?}", s.message);
        match step {
            Step::Participant { .. } => {
                s.person.id = "LAB-7".into();
                s.person.age = "thirty".into();
                assert!(s.submit_person().unwrap_err().contains("thirty"));
                s.person.age = "30".into();
                assert!(s.submit_person().unwrap_err().contains("consent"));
                s.person.consent = Some(true);
                s.person.handedness = "left".into();
                s.submit_person().unwrap();
            }
            Step::Calibration { .. } => {
                frames(&mut s, &mut r, 1);
                assert_eq!(s.shown, Shown::Walk);
                // The wearer is asked to walk.
                let prompt = r.world().resource::<HeadsetPrompt>().0.clone().unwrap();
                assert!(prompt.starts_with("Calibrating"), "{prompt}");
                while !s.solved(&r) {
                    frames(&mut s, &mut r, 1);
                }
                s.accept(&r).unwrap();
            }
            Step::Instruction { .. } => {
                assert!(s.instruction().unwrap().contains("90 % of the target area"));
                frames(&mut s, &mut r, 1);
                let prompt = r.world().resource::<HeadsetPrompt>().0.clone().unwrap();
                assert!(prompt.starts_with("Next: "), "{prompt}");
                s.go_on(false).unwrap();
            }
            Step::Break { .. } => s.go_on(false).unwrap(),
            Step::Placement { .. } => unreachable!("not offered"),
            Step::Tlx { .. } => {
                s.form.ratings = [70.0, 20.0, 55.0, 30.0, 65.0, 40.0];
                let order = [5, 0, 3, 1, 4, 2];
                let pick = |(a, b): (Subscale, Subscale)| {
                    if order[rank(a)] > order[rank(b)] { a } else { b }
                };
                for (k, p) in pairs().iter().enumerate().take(14) {
                    s.form.choices[k] = Some(pick(*p));
                }
                assert!(s.submit().unwrap_err().contains("1 of the 15"));
                assert!(matches!(s.current(), Some(Step::Tlx { .. })));
                s.form.choices[14] = Some(pick(pairs()[14]));
                // The worked example of holospray::domain::tlx.
                assert!((s.submit().unwrap().weighted - 59.0).abs() < 1e-12);
                forms += 1;
            }
            Step::Practice { .. } | Step::Trial { .. } => {
                let is_scored = matches!(step, Step::Trial { .. });
                s.begin(&mut r);
                let Shown::Run(name) = s.shown.clone() else { panic!("{:?}", s.message) };
                frames(&mut s, &mut r, 6);
                // The second scored trial is stopped and run again once.
                let redone = is_scored && scored == 1 && !name.ends_with("-run2");
                match (is_scored, scored) {
                    (true, 0) => {
                        s.pause_or_resume(&mut r);
                        assert!(r.world().resource::<TrialState>().paused);
                        frames(&mut s, &mut r, 3);
                        s.pause_or_resume(&mut r);
                        assert!(!r.world().resource::<TrialState>().paused);
                        s.note = "asked about the trigger".into();
                        s.save_note().unwrap();
                    }
                    (true, 1) if redone => s.redo(&mut r),
                    (true, 2) => s.abort(&mut r),
                    (true, 3) => {
                        s.recalibrate(&mut r);
                        frames(&mut s, &mut r, 1);
                        assert!(s.recalibrating());
                        while s.recalibrating() && s.running() {
                            frames(&mut s, &mut r, 1);
                        }
                    }
                    _ => {}
                }
                while s.running() {
                    frames(&mut s, &mut r, 1);
                }
                if is_scored && !redone {
                    scored += 1;
                }
            }
        }
    }
    assert_eq!((scored, forms), (9, 3));
    let session = s.session();
    assert_eq!(session.calibrations.len(), 2, "the walk and the recalibration");
    let status = |st: AttemptStatus| session.attempts.iter().filter(|a| a.status == st).count();
    assert_eq!(status(AttemptStatus::Superseded), 1);
    assert_eq!(status(AttemptStatus::Aborted), 1);
    assert_eq!(status(AttemptStatus::Finished), 3 + 8);
    let paused = session.attempts.iter().find(|a| a.pauses == 1).expect("the paused trial");
    assert!(paused.note.contains("trigger"), "{paused:?}");

    let trials = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    let mut lines = trials.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    assert_eq!(rows.len(), 3 + 9 + 1, "practice, scored and the superseded run");
    let flag = |r: &Vec<&str>, c: &str| r[col(c)] == "true";
    assert_eq!(rows.iter().filter(|r| flag(r, "practice")).count(), 3);
    assert_eq!(rows.iter().filter(|r| flag(r, "superseded")).count(), 1);
    assert_eq!(rows.iter().filter(|r| r[col("stop_reason")] == "operator").count(), 2);
    // The forms' score on each mode's scored rows, none on practice.
    let scored_rows = rows.iter().filter(|r| !flag(r, "practice"));
    assert!(scored_rows.clone().all(|r| r[col("tlx_weighted")] == "59"), "{trials}");
    assert!(rows.iter().filter(|r| flag(r, "practice")).all(|r| r[col("tlx_weighted")].is_empty()));
    let ids: Vec<&str> = rows.iter().map(|r| r[col("calibration_id")]).collect();
    assert!(ids.contains(&"1") && ids.contains(&"2"), "{ids:?}");
    let tlx = std::fs::read_to_string(out.join("tlx.csv")).unwrap();
    assert_eq!(tlx.lines().count(), 1 + 3 * 15);
    let people = std::fs::read_to_string(out.join("participants.csv")).unwrap();
    assert!(people.contains("1,LAB-7,30,,left,,yes,"), "{people}");
    assert_eq!(std::fs::read_dir(out.join("trials")).unwrap().count(), 13, "one recording a run");
    let _ = std::fs::remove_dir_all(&out);
}

/// Closing the window in the middle of a trial loses nothing: the session as saved says the
/// run was under way; resumed, it is kept as interrupted (its row replayed from its
/// recording, as far as it went) and its step runs again.
#[test]
fn closing_the_window_mid_trial_then_resuming_keeps_the_cut_run_as_interrupted() {
    use holospray::domain::session::{AttemptStatus, Step};
    let out = study_dir("mclose");
    let (mut s, mut r) = study_session(&out, false, true);
    s.person.id = "LAB-1".into();
    s.person.consent = Some(true);
    s.submit_person().unwrap();
    // By itself: the walk accepted, the instruction passed, the practice run, a scored trial
    // begun.
    let mut guard = 0;
    while !matches!(s.current(), Some(Step::Trial { .. })) || !s.running() {
        frames(&mut s, &mut r, 1);
        guard += 1;
        assert!(guard < 3_000, "{:?}: {:?}", s.current(), s.message);
    }
    frames(&mut s, &mut r, 8);
    holospray_mirror::runner::close(&mut r.app);
    let line = s.closing().expect("the trial under way is named");
    assert!(line.contains("--resume"), "{line}");
    drop((s, r));
    let saved = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    assert_eq!(saved.lines().count(), 2, "only the practice has a row: {saved}");

    let (s, _r) = study_session(&out, true, false);
    let session = s.session();
    let cut = session.attempts.iter().find(|a| a.status == AttemptStatus::Interrupted).unwrap();
    assert!(cut.results.is_some(), "replayed from its recording");
    assert!(matches!(s.current(), Some(Step::Trial { .. })), "its step is next");
    let csv = std::fs::read_to_string(out.join("trials.csv")).unwrap();
    let lines: Vec<_> = csv.lines().collect();
    assert!(lines[0].starts_with(&saved.lines().next().unwrap()[..40]));
    assert_eq!(lines[1], saved.lines().nth(1).unwrap(), "the practice's row is untouched");
    assert!(lines[2].contains(",interrupted,"), "{}", lines[2]);
    let _ = std::fs::remove_dir_all(&out);
}
