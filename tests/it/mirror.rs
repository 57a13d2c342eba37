//! The mirror's trial, driven headless through its runner (what the panels call): it is
//! `simulate`'s trial, and a mode switched mid-trial acts at the next step.

use holospray::components::*;
use holospray::config::Config;
use holospray_app::mirror_cmd::{MirrorOptions, first_setup, trial_factory};
use holospray_app::{RunOptions, headless_app, load_scene, output, run_to_end};
use holospray_mirror::TrialRunner;

fn config() -> Config {
    let mut c = Config::default();
    c.sim.max_duration_s = 8.0;
    c
}

fn runner(c: &Config) -> TrialRunner {
    let options = MirrorOptions { record_dir: None, rerun: None, headset: false };
    TrialRunner::new(trial_factory(c.clone(), options), first_setup(c, 0)).unwrap()
}

fn gantry(r: &mut TrialRunner) -> (f32, bool) {
    let world = r.app.world_mut();
    let (s, t) = world.query::<(&GantrySetpoint, &Trigger)>().single(world).unwrap();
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
    let mut plain = headless_app(&c, &scene, RunOptions::default()).unwrap();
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
    let options = RunOptions { record: Some(path.clone()), ..Default::default() };
    let mut recorded = headless_app(&c, &scene, options).unwrap();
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
    let mut cli = holospray_app::replay_app(rec.clone(), Some("auto".into()), None).unwrap();
    run_to_end(&mut cli);
    let cli = serde_json::to_value(&output::metrics_file(cli.world(), 0).metrics).unwrap();
    assert_eq!(other, cli);
    let _ = std::fs::remove_dir_all(&dir);
}
