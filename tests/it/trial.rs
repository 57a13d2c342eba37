//! Whole simulated trials: determinism, conservation, the metrics.

use crate::common::*;
use holospray::components::*;
use holospray::config::Config;
use holospray::domain::metrics::summarise;
use holospray_app::{Source, TrialSetup, load_scene, output, run_to_end};

fn short(pattern: &str, seed: u64, max_s: f64) -> Config {
    let mut c = Config::default();
    c.target.pattern = pattern.into();
    c.sim.seed = seed;
    c.sim.max_duration_s = max_s;
    c
}

/// `metrics.json` and `dose.png` of one trial, as the CLI writes them.
fn outputs(config: &Config) -> (String, Vec<u8>) {
    let scene = load_scene(config).unwrap();
    let mut app = TrialSetup::new(config, &scene, Source::default()).build_app().unwrap();
    run_to_end(&mut app);
    let m = output::metrics_file(app.world(), 0);
    (serde_json::to_string_pretty(&m).unwrap(), output::dose_png(app.world(), 0))
}

#[test]
fn same_seed_same_bytes_other_seed_differs() {
    let (a_json, a_png) = outputs(&short("area", 7, 6.0));
    let (b_json, b_png) = outputs(&short("area", 7, 6.0));
    assert_eq!(a_json, b_json, "metrics.json differs between two runs of the same seed");
    assert_eq!(a_png, b_png, "dose.png differs between two runs of the same seed");
    let (c_json, c_png) = outputs(&short("area", 8, 6.0));
    assert_ne!(a_json, c_json);
    assert_ne!(a_png, c_png);
    // The file holds what the issue asks for.
    let v: serde_json::Value = serde_json::from_str(&a_json).unwrap();
    for key in [
        "score",
        "mse_bbox",
        "time_10_90_final_score_s",
        "time_10_90_max_score_s",
        "time_10_90_final_coverage_s",
        "coverage",
        "volume_emitted_ml",
        "volume_deposited_ml",
        "volume_missed_ml",
        "duration_s",
        "config",
        "seed",
        "holospray_version",
    ] {
        assert!(v.get(key).is_some(), "metrics.json lacks `{key}`");
    }
    assert_eq!(v["seed"], 7);
    assert!(v["volume_emitted_ml"].as_f64().unwrap() > 0.1, "the participant sprayed");
}

#[test]
fn a_whole_trial_conserves_volume_and_its_running_score_matches_a_recount() {
    let config = short("strips", 3, 12.0);
    let scene = load_scene(&config).unwrap();
    let mut app = TrialSetup::new(&config, &scene, Source::default()).build_app().unwrap();
    let mut steps = 0;
    while app.world().resource::<TrialState>().phase != TrialPhase::Finished && steps < 2000 {
        app.update();
        steps += 1;
        if steps % 50 == 0 {
            assert_conserved(&mut app);
        }
    }
    assert_eq!(app.world().resource::<TrialState>().phase, TrialPhase::Finished);
    assert_conserved(&mut app);
    let ledger = *app.world().resource::<VolumeLedger>();
    assert!(ledger.emitted > 0.05, "{ledger:?}");
    assert!(ledger.airborne.abs() < 1e-12, "particles left in flight: {ledger:?}");
    assert_eq!(ledger.particles_unmapped, 0);
    assert_eq!(ledger.particles_landed + ledger.particles_missed, ledger.particles_emitted);
    // The score kept by difference each step equals the score recounted from the texels.
    let doses = doses(&mut app);
    let w = app.world();
    let (score, pattern) = (w.resource::<TaskScore>(), w.resource::<TargetPattern>());
    let surface = w.resource::<MannequinSurface>().0.clone();
    let s = summarise(&surface.atlas, &pattern.is_target, &doses, pattern.dose, score.bbox);
    let last = score.series.last().unwrap();
    assert!((last.score - s.score).abs() < 1e-6, "{} vs {}", last.score, s.score);
    assert!((last.mse_bbox - s.mse_bbox).abs() < 1e-6);
    assert!((last.coverage - s.coverage).abs() < 1e-12);
    let m = holospray::systems::trial_metrics(w);
    assert_eq!(m.score, s.score);
    assert_eq!(m.volume_emitted_ml, ledger.emitted);
}

#[test]
fn the_participant_sprays_the_pattern_not_the_rest() {
    // Manual mode, area pattern: most liquid lands on target texels, and the score is positive.
    let config = short("area", 1, 60.0);
    let scene = load_scene(&config).unwrap();
    let mut app = TrialSetup::new(&config, &scene, Source::default()).build_app().unwrap();
    run_to_end(&mut app);
    let m = holospray::systems::trial_metrics(app.world());
    assert_eq!(m.stop_reason, Some(StopReason::ParticipantDone), "{m:?}");
    assert!(m.volume_on_target_ml > 0.7 * m.volume_deposited_ml, "{m:?}");
    assert!(m.score > 0.3 && m.coverage > 0.4, "{m:?}");
    for t in [m.time_10_90_final_score_s, m.time_10_90_max_score_s, m.time_10_90_final_coverage_s] {
        assert!(t.is_some_and(|t| t > 1.0 && t < m.duration_s), "{t:?}");
    }
}

#[test]
fn the_longest_trial_stops_the_participant() {
    let config = short("area", 1, 3.0);
    let scene = load_scene(&config).unwrap();
    let mut app = TrialSetup::new(&config, &scene, Source::default()).build_app().unwrap();
    run_to_end(&mut app);
    let m = holospray::systems::trial_metrics(app.world());
    assert_eq!(m.stop_reason, Some(StopReason::MaxDuration));
    assert!((m.duration_s - 3.0).abs() < 0.01, "{}", m.duration_s);
    assert_eq!(m.volume_airborne_ml, 0.0);
}
