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

/// Study mode: the study runner's trials for one participant, in its order, the TLX form after
/// each mode's last trial (a form with a pair unanswered is refused), every result saved as it
/// comes in the study's tidy CSV, with the trials equal to `holospray study`'s and an earlier
/// session's rows kept.
#[test]
fn a_study_in_the_mirror_runs_the_order_and_saves_the_tlx_with_the_trials() {
    use holospray::domain::tlx::{Subscale, pairs};
    use holospray_app::mirror_cmd::MirrorStudy;
    use holospray_app::study;
    use holospray_mirror::study::{StudySession, StudyStep};
    let mut c = holospray::config::Config::default();
    c.sim.max_duration_s = 3.0;
    c.mannequin.atlas_size = 64;
    c.nozzle.particle_rate_hz = 2000.0;
    let dir = std::env::temp_dir().join(format!("holospray-it-mstudy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // An earlier session did participant 1 (one row kept as it was).
    let header = study::trials_csv(&[], &Default::default());
    let earlier = format!("1,manual,area,1,1,1,99{}", ",0".repeat(35));
    std::fs::write(dir.join("trials.csv"), format!("{header}{earlier}\n")).unwrap();

    let options = mirror_options(Some(dir.clone()));
    let book = MirrorStudy::new(&c, 2, 1, 5, dir.clone(), &options, false).unwrap();
    let (mut s, mut r) = StudySession::open(Box::new(book), false).unwrap();
    assert_eq!(s.trials().len(), 9, "participant 2's nine trials");
    assert_eq!(s.step, StudyStep::Ready(0));
    // Participant 2 (index 1) takes row 1 of the square: semi_auto, auto, manual.
    let modes: Vec<_> = s.trials().iter().map(|t| t.mode.as_str()).collect();
    assert_eq!(modes[0], "semi_auto");
    assert_eq!(modes[3], "auto");
    assert_eq!(modes[6], "manual");
    let rank = |x: Subscale| Subscale::ALL.iter().position(|y| *y == x).unwrap();
    let mut forms = 0;
    while s.step != StudyStep::Done {
        match s.step {
            StudyStep::Ready(_) => s.begin(&mut r),
            StudyStep::Running(_) => {
                r.advance(1.0 / 15.0);
                s.update(&mut r);
            }
            StudyStep::Questionnaire(i) => {
                assert_eq!(i % 3, 2, "the form comes after a mode's third trial");
                // The worked example of holospray::domain::tlx: weighted 59.0.
                s.form.ratings = [70.0, 20.0, 55.0, 30.0, 65.0, 40.0];
                let order = [5, 0, 3, 1, 4, 2];
                for (k, (a, b)) in pairs().iter().enumerate().take(14) {
                    s.form.choices[k] =
                        Some(if order[rank(*a)] > order[rank(*b)] { *a } else { *b });
                }
                let e = s.submit(&mut r).unwrap_err();
                assert!(e.contains("1 of the 15"), "{e}");
                assert_eq!(s.step, StudyStep::Questionnaire(i));
                let (a, b) = pairs()[14];
                s.form.choices[14] = Some(if order[rank(a)] > order[rank(b)] { a } else { b });
                let score = s.submit(&mut r).unwrap();
                assert!((score.weighted - 59.0).abs() < 1e-12);
                forms += 1;
                // Saved at once: the mode's three rows carry it.
                let csv = std::fs::read_to_string(dir.join("trials.csv")).unwrap();
                let filled = csv
                    .lines()
                    .filter(|l| l.ends_with(",59,46.666666666666664,false,false,,"))
                    .count();
                assert_eq!(filled, 3 * forms);
            }
            StudyStep::Done => {}
        }
    }
    assert_eq!(forms, 3);
    let csv = std::fs::read_to_string(dir.join("trials.csv")).unwrap();
    let lines: Vec<_> = csv.lines().collect();
    assert_eq!(lines.len(), 1 + 1 + 9, "header, the earlier row, nine trials");
    assert_eq!(lines[1], earlier);
    // The trials are `holospray study`'s trials (the columns before the TLX ones).
    let specs: Vec<_> =
        study::plan(2, 5, &study::MODES).into_iter().filter(|s| s.participant == 1).collect();
    let scenes: Vec<_> = holospray::domain::mask::BUILTIN_PATTERNS
        .iter()
        .map(|p| {
            let mut c = c.clone();
            c.target.pattern = p.to_string();
            load_scene(&c).unwrap()
        })
        .collect();
    let rows: Vec<_> = specs
        .iter()
        .map(|sp| study::run_trial(&c, &scenes[sp.round as usize - 1], sp, 5, None, None).unwrap())
        .collect();
    let headless = study::trials_csv(&rows, &Default::default());
    // Without the TLX and the session's columns (14 and 4).
    let cut = |l: &str| l.rsplitn(19, ',').last().unwrap().to_string();
    let mirrored: Vec<_> = lines[2..].iter().map(|l| cut(l)).collect();
    let expected: Vec<_> = headless.lines().skip(1).map(cut).collect();
    assert_eq!(mirrored, expected);
    let tlx = std::fs::read_to_string(dir.join("tlx.csv")).unwrap();
    assert_eq!(tlx.lines().count(), 1 + 3 * 15);
    assert!(tlx.lines().nth(1).unwrap().starts_with("2,auto,1,mental_demand,physical_demand,"));
    for name in ["p02-t1-semi_auto-area.mcap", "p02-t9-manual-islands.mcap"] {
        assert!(dir.join("trials").join(name).exists(), "{name} not recorded");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Closing the window in the middle of a study's trial saves that trial as it stands (stopped
/// by the operator): nothing already done is lost.
#[test]
fn closing_the_window_mid_study_saves_the_running_trial() {
    use holospray_app::mirror_cmd::MirrorStudy;
    use holospray_mirror::study::{StudySession, StudyStep};
    let mut c = holospray::config::Config::default();
    c.mannequin.atlas_size = 64;
    c.nozzle.particle_rate_hz = 2000.0;
    let dir = std::env::temp_dir().join(format!("holospray-it-mclose-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let options = mirror_options(None);
    let book = MirrorStudy::new(&c, 1, 0, 3, dir.clone(), &options, true).unwrap();
    let (mut s, mut r) = StudySession::open(Box::new(book), false).unwrap();
    assert!(r.is_desk_trial(), "the study's trials are driven from the desk");
    s.begin(&mut r);
    assert_eq!(s.step, StudyStep::Running(0));
    for _ in 0..50 {
        r.advance(1.0 / 60.0);
        s.update(&mut r);
    }
    assert!(!dir.join("trials.csv").exists(), "nothing finished yet");
    holospray_mirror::runner::close(&mut r.app);
    s.closing(&r).unwrap();
    let csv = std::fs::read_to_string(dir.join("trials.csv")).unwrap();
    let lines: Vec<_> = csv.lines().collect();
    assert_eq!(lines.len(), 2, "{csv}");
    assert!(lines[1].starts_with("1,manual,area,1,1,1,"), "{}", lines[1]);
    assert!(lines[1].contains(",operator,"), "{}", lines[1]);
    assert_eq!(s.step, StudyStep::Done);
    let _ = std::fs::remove_dir_all(&dir);
}
