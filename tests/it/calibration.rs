//! Calibration on simulated walks: accuracy under noise, the clock offset, outliers, refusals.

use holospray::config::Config;
use holospray::domain::rng::{Stream, stream};
use holospray_calibration::calibrate::{CalibrateOptions, Report, calibrate};
use holospray_calibration::solve::CalibrationError;
use holospray_sim::headset::{Streams, Walk, hologram_error, simulate};

/// A walk long enough for 500 pairs, without relocalisation jumps.
fn walk(seed: u64, walk: Walk, tweak: impl Fn(&mut Config)) -> (Config, Streams) {
    let mut c = Config::default();
    c.headset.jumps_per_minute = 0.0;
    tweak(&mut c);
    let mut rng = stream(seed, Stream::Mocap(3));
    let s = simulate(&c, &mut rng, walk, 12.0, None);
    (c, s)
}

fn errors(s: &Streams, r: &Report) -> (f64, f64) {
    // Against the true headset frame at the end of the collection.
    let end = r.pairs.last().unwrap().t - (s.headset[0].t);
    hologram_error(&r.solution.t_ho, &s.truth.t_ho_at(end))
}

#[test]
fn with_mocap_grade_noise_500_pairs_register_the_hologram_to_millimetres() {
    // Mocap 0.5 mm / 1 mrad on the marker; headset 2 mm / 3 mrad (the defaults).
    let mut worst = (0.0f64, 0.0f64);
    for seed in 1..=5 {
        let (c, s) = walk(seed, Walk::Calibration, |_| {});
        let r = calibrate(&s.headset, &s.mocap, &CalibrateOptions::from_config(&c.calibration))
            .unwrap();
        assert_eq!(r.solution.pairs, 500);
        let (mm, mrad) = errors(&s, &r);
        let (tro_mm, tro_mrad) =
            holospray_calibration::se3::distance(&r.solution.t_ro, &s.truth.t_ro);
        eprintln!(
            "seed {seed}: hologram {mm:.2} mm {mrad:.2} mrad; T_ro {:.2} mm {:.2} mrad; residual \
             {:.2} mm {:.2} mrad; clock {:.4} s (true {:.4}); {:.1} s of walking",
            tro_mm * 1e3,
            tro_mrad * 1e3,
            r.solution.residual_mm,
            r.solution.residual_mrad,
            r.clock_offset_s,
            s.clock_offset_s,
            r.collection_s
        );
        worst = (worst.0.max(mm), worst.1.max(mrad));
    }
    assert!(worst.0 < 5.0 && worst.1 < 5.0, "worst hologram error {worst:?}");
}

#[test]
fn a_40_ms_clock_offset_is_found_and_pairing_with_it_beats_pairing_without() {
    let (c, s) = walk(11, Walk::Calibration, |_| {});
    assert!((s.clock_offset_s - 0.040).abs() < 1e-9);
    let with =
        calibrate(&s.headset, &s.mocap, &CalibrateOptions::from_config(&c.calibration)).unwrap();
    assert!((with.clock_offset_s - 0.040).abs() < 0.003, "found {:.4} s", with.clock_offset_s);
    let mut o = CalibrateOptions::from_config(&c.calibration);
    o.estimate_offset = false;
    let without = calibrate(&s.headset, &s.mocap, &o).unwrap();
    let (e_with, e_without) = (errors(&s, &with), errors(&s, &without));
    eprintln!(
        "clock offset found {:.4} s; with it: {:.2} mm {:.2} mrad, residual {:.2} mm; without: \
         {:.2} mm {:.2} mrad, residual {:.2} mm",
        with.clock_offset_s,
        e_with.0,
        e_with.1,
        with.solution.residual_mm,
        e_without.0,
        e_without.1,
        without.solution.residual_mm
    );
    assert!(e_with.0 < e_without.0 && with.solution.residual_mm < without.solution.residual_mm);
}

#[test]
fn five_per_cent_outliers_move_the_answer_less_than_the_noise_does() {
    let (c, s) = walk(21, Walk::Calibration, |_| {});
    let o = CalibrateOptions::from_config(&c.calibration);
    let clean = calibrate(&s.headset, &s.mocap, &o).unwrap();
    let noise_error = errors(&s, &clean);
    // Tracking glitches: every 20th pair's marker pose is off by 3–10 cm and 2–6°.
    let mut pairs = clean.pairs.clone();
    let mut rng = stream(5, Stream::Mocap(9));
    use rand::Rng;
    for p in pairs.iter_mut().step_by(20) {
        let d = nalgebra::Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let off = d.normalize() * rng.random_range(0.03..0.10);
        let rot = nalgebra::UnitQuaternion::from_scaled_axis(
            d.normalize() * rng.random_range(0.035..0.1),
        );
        p.p_r = nalgebra::Isometry3::from_parts(
            (p.p_r.translation.vector + off).into(),
            rot * p.p_r.rotation,
        );
    }
    let dirty = holospray_calibration::solve::solve(&pairs, &o.solve).unwrap();
    let moved = hologram_error(&dirty.t_ho, &clean.solution.t_ho);
    let mut plain = o.solve;
    plain.robust = false;
    let naive = holospray_calibration::solve::solve(&pairs, &plain).unwrap();
    let naive_moved = hologram_error(&naive.t_ho, &clean.solution.t_ho);
    eprintln!(
        "noise alone: {:.2} mm {:.2} mrad; 5 % outliers moved the robust answer {:.2} mm {:.2} \
         mrad ({} of {} pairs kept), a plain least-squares answer {:.2} mm {:.2} mrad",
        noise_error.0,
        noise_error.1,
        moved.0,
        moved.1,
        dirty.inliers,
        dirty.pairs,
        naive_moved.0,
        naive_moved.1
    );
    assert!(moved.0 < noise_error.0.max(0.5) && moved.1 < noise_error.1.max(0.5));
    assert!(naive_moved.0 > moved.0, "robustness buys something");
    assert!(dirty.inliers <= 500 - 20 && dirty.inliers >= 500 - 30);
}

#[test]
fn degenerate_walks_are_refused_with_the_motion_that_is_missing() {
    let (c, s) = walk(31, Walk::PureTranslation, |_| {});
    let e = calibrate(&s.headset, &s.mocap, &CalibrateOptions::from_config(&c.calibration))
        .unwrap_err();
    assert!(matches!(e, CalibrationError::TooLittleRotation { .. }), "{e}");
    let (c, s) = walk(32, Walk::YawOnly, |_| {});
    let e = calibrate(&s.headset, &s.mocap, &CalibrateOptions::from_config(&c.calibration))
        .unwrap_err();
    assert!(e.to_string().contains("nod your head up-down as well"), "{e}");
}

/// The whole loop in the app: simulated mocap and headset, the calibration plugin.
fn calibration_app(config: &holospray::config::Config, jump_at: Option<f64>) -> bevy::prelude::App {
    let scene = holospray_app::load_scene(config).unwrap();
    let mut app = holospray_app::core_app(config, &scene);
    app.add_plugins((
        holospray_sim::SimMocapPlugin,
        holospray_sim::SimHeadsetPlugin { walk_s: 15.0, jump_at },
        holospray_calibration::CalibrationPlugin::default(),
    ));
    holospray_app::finish_headless(&mut app);
    app
}

#[test]
fn in_the_app_calibration_collects_solves_tracks_and_recovers_from_a_jump() {
    use holospray::components::*;
    let mut c = holospray::config::Config::default();
    c.headset.jumps_per_minute = 0.0;
    c.headset.jump_rad = 0.0; // a pure 5 cm jump
    c.headset.drift_position_m = 0.0;
    c.headset.drift_rotation_rad = 0.0;
    let jump_at = 20.0;
    let mut app = calibration_app(&c, Some(jump_at));
    let mut solved_at = None;
    let mut seen_collecting = false;
    let mut before_jump = 0.0;
    let mut back_at = None;
    let mut detected_at = None;
    for _ in 0..(35.0 * 120.0) as usize {
        app.update();
        let t = app.world().resource::<TrialClock>().t();
        let state = app.world().resource::<holospray_calibration::plugin::CalibrationState>();
        if !state.jumps().is_empty() {
            detected_at.get_or_insert(t);
        }
        let a = app.world().resource::<WorldAlignment>().clone();
        match &a.status {
            CalibrationStatus::Collecting { pairs, target } => {
                seen_collecting |= *pairs > 0 && *target == 500;
            }
            CalibrationStatus::Tracking { .. } => {
                solved_at.get_or_insert(t);
            }
            CalibrationStatus::Idle if t == 0.0 => {}
            other => panic!("unexpected status {other:?} at {t:.2} s"),
        }
        let Some(t_ho) = a.t_ho else { continue };
        let truth = app.world().resource::<holospray_sim::SimHeadset>().model.t_ho;
        let est = holospray::convert::iso_to_na(&t_ho);
        let err_mm = 1000.0 * (est.translation.vector - truth.translation.vector).norm();
        if t < jump_at {
            before_jump = err_mm;
        } else if back_at.is_none() && t > jump_at + 0.1 && err_mm < 2.0 {
            back_at = Some(t - jump_at);
        }
    }
    assert!(seen_collecting);
    let solved_at = solved_at.expect("solved");
    let q = app.world().resource::<WorldAlignment>().quality;
    eprintln!(
        "solved at {solved_at:.2} s: {} pairs ({} kept), residual {:.2} mm {:.2} mrad, clock \
         {:.4} s; T_ho error before the jump {before_jump:.2} mm; the jump detected at {:?} s; back \
         within 2 mm {:?} s after it; hologram now {:?} mm",
        q.pairs,
        q.inliers,
        q.residual_mm,
        q.residual_mrad,
        q.clock_offset_s,
        detected_at,
        back_at,
        q.error_mm
    );
    assert!(solved_at < 10.0, "500 pairs at 60 Hz take about 8.3 s of walking");
    assert!((q.clock_offset_s - 0.040).abs() < 0.003);
    assert!(before_jump < 2.0);
    // The jump is detected once, right after it, and the filter re-seeded there: without that,
    // f = 0.01 a sample at 60 Hz would shrink 5 cm to 2 mm only after ln(0.04)/ln(0.99) = 320
    // samples (5.3 s).
    let jumps = app.world().resource::<holospray_calibration::plugin::CalibrationState>().jumps();
    assert_eq!(jumps.len(), 1, "{jumps:?}");
    let detected = detected_at.unwrap() - jump_at;
    assert!((0.0..0.5).contains(&detected), "detected {detected:.3} s after the jump");
    let back = back_at.expect("recovers from the jump");
    assert!(back < 1.0, "back after {back:.2} s");
}

/// With `calibration.stop_at_mm`, the plugin solves the pairs so far every half second and stops
/// collecting once the predicted bound is under it, showing the bound meanwhile.
#[test]
fn in_the_app_collection_stops_when_the_bound_is_good_enough() {
    use holospray::components::*;
    let mut c = holospray::config::Config::default();
    c.headset.rate_hz = 30.0;
    c.headset.jumps_per_minute = 0.0;
    c.calibration.stop_at_mm = 2.0;
    let mut app = calibration_app(&c, None);
    let (mut bounds, mut solved_at) = (Vec::new(), None);
    for _ in 0..(15.0 * 120.0) as usize {
        app.update();
        let t = app.world().resource::<TrialClock>().t();
        let a = app.world().resource::<WorldAlignment>();
        match a.status {
            CalibrationStatus::Collecting { .. } => {
                if let Some(b) = a.quality.bound_mm
                    && bounds.last() != Some(&b)
                {
                    bounds.push(b);
                }
            }
            CalibrationStatus::Tracking { .. } => {
                solved_at = Some(t);
                break;
            }
            _ => {}
        }
    }
    let q = app.world().resource::<WorldAlignment>().quality;
    eprintln!("bounds while collecting {bounds:.2?} mm; solved at {solved_at:?} s: {q:?}");
    let solved_at = solved_at.expect("the bound fell under 2 mm within the walk");
    assert!(q.pairs < 500, "stopped before calibration.pairs: {q:?}");
    assert!(q.bound_mm.unwrap() <= 2.0, "{q:?}");
    assert!(bounds.len() >= 2 && bounds.iter().all(|b| *b > 2.0), "{bounds:?}");
    // 500 pairs at 30 Hz would be 16.7 s of walking.
    assert!(solved_at < 15.0);
}

/// A relocalisation during the walk splits it: solved on the reports after the jump, or refused
/// when too few came after it; a walk without one is not split.
#[test]
fn a_jump_of_the_frame_during_the_walk_is_found_and_solved_around() {
    let mut c = Config::default();
    c.headset.jumps_per_minute = 0.0;
    let o = CalibrateOptions::from_config(&c.calibration);
    let s = simulate(&c, &mut stream(5, Stream::Mocap(3)), Walk::Calibration, 16.0, Some(4.0));
    let r = calibrate(&s.headset, &s.mocap, &o).unwrap();
    let (mm, mrad) = errors(&s, &r);
    eprintln!("jump at 4 s: split at {:?} s; hologram {mm:.2} mm {mrad:.2} mrad", r.frame_jump_s);
    let at = r.frame_jump_s.expect("the jump is found");
    assert!((3.99..4.2).contains(&at), "split at {at} s");
    assert!(mm < 3.0 && mrad < 2.0, "{mm} {mrad}");
    // A jump 0.7 s before the end of a walk leaves too few pairs after it (40 of 50).
    let s = simulate(&c, &mut stream(5, Stream::Mocap(3)), Walk::Calibration, 8.0, Some(7.3));
    match calibrate(&s.headset, &s.mocap, &o) {
        Err(CalibrationError::FrameJumped { after_s }) => {
            assert!((7.29..7.5).contains(&after_s), "{after_s}")
        }
        other => panic!("{:?}", other.map(|r| (r.frame_jump_s, r.pairs.len()))),
    }
    let (_, s) = walk(5, Walk::Calibration, |_| {});
    assert_eq!(calibrate(&s.headset, &s.mocap, &o).unwrap().frame_jump_s, None);
}

#[test]
fn a_recorded_csv_calibrates_like_the_streams_it_was_written_from() {
    use holospray_app::calibration::{calibrate_csv, calibrate_simulated};
    let c = holospray::config::Config::default();
    let (direct, streams) = calibrate_simulated(&c, 7, 500, None).unwrap();
    let dir = std::env::temp_dir().join(format!("holospray-it-cal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("poses.csv");
    std::fs::write(
        &path,
        holospray_calibration::poses_csv::write(&streams.headset, &streams.mocap),
    )
    .unwrap();
    let from_file = calibrate_csv(&c, &path, Some(500), None).unwrap();
    assert_eq!(from_file.solution.pairs, 500);
    // The same to rounding (the file's quaternions are normalised again when read).
    assert!((from_file.clock_offset_s - direct.clock_offset_s).abs() < 1e-9);
    let (dt, dr) =
        holospray_calibration::se3::distance(&from_file.solution.t_ho, &direct.solution.t_ho);
    assert!(dt < 1e-9 && dr < 1e-9, "{dt} {dr}");
    // A broken file says where.
    std::fs::write(
        &path,
        "t,source,px,py,pz,qx,qy,qz,qw\n0.1,mocap,1,2,3,0,0,0,1\n0.2,mocap,1,2\n",
    )
    .unwrap();
    let e = calibrate_csv(&c, &path, None, None).err().unwrap();
    assert!(e.contains("line 3") && e.contains("fields"), "{e}");
}

/// The seed's fig. 3 with the drift followed: at 500 pairs the frame at the walk's end within
/// 1 mm and 1 mrad (mean of 10 walks), and the error and its prediction both lower than at 50.
#[test]
fn the_sweep_falls_with_pairs() {
    let c = holospray::config::Config::default();
    let rows = holospray_app::calibration::sweep(&c, 1, &[50, 500], 10);
    eprintln!("{rows:?}");
    assert_eq!(rows.len(), 2);
    assert!(rows.iter().all(|r| r.repetitions == 10 && r.refused == 0));
    assert!(rows[1].error_mm_mean < rows[0].error_mm_mean, "{rows:?}");
    assert!(rows[1].error_mrad_mean < rows[0].error_mrad_mean, "{rows:?}");
    assert!(rows[1].predicted_mm_mean < rows[0].predicted_mm_mean, "{rows:?}");
    assert!(rows[1].error_mm_mean <= 1.0 && rows[1].error_mrad_mean <= 1.0, "{:?}", rows[1]);
    let csv = holospray_app::calibration::sweep_csv(&rows);
    assert!(csv.starts_with("pairs,repetitions,error_mm_mean"));
    assert!(holospray_app::calibration::sweep_png(&rows, 10).unwrap().starts_with(b"\x89PNG"));
}

/// A sweep stopped after its first walk keeps that walk, and resumed from its saved state (as
/// JSON, as `--resume` reads it) gives the uninterrupted sweep's rows.
#[test]
fn a_stopped_sweep_resumed_from_its_state_equals_an_uninterrupted_one() {
    use holospray_app::calibration::{SweepState, run_sweep, sweep, sweep_csv, sweep_rows};
    use std::sync::atomic::{AtomicBool, Ordering};
    let c = holospray::config::Config::default();
    let counts = [50, 120];
    let whole = sweep(&c, 2, &counts, 4);
    let mut state = SweepState::new(&c, 2, &counts, 4);
    let stop = AtomicBool::new(false);
    let mut saved = Vec::new();
    run_sweep(&mut state, &stop, |s| {
        stop.store(true, Ordering::SeqCst);
        saved.push(serde_json::to_string(s).unwrap());
    });
    assert!((1..4).contains(&(4 - state.missing())), "stopped part-way: {}", state.missing());
    let mut back: SweepState = serde_json::from_str(saved.last().unwrap()).unwrap();
    assert_eq!(back, state);
    run_sweep(&mut back, &AtomicBool::new(false), |_| {});
    assert_eq!(back.missing(), 0);
    assert_eq!(sweep_csv(&sweep_rows(&back)), sweep_csv(&whole));
}

/// Ten simulated minutes of tracking after the batch, with the simulated headset's jumps (0.5 a
/// minute) and drift: every jump detected within 0.5 s, no false detection, each recovery
/// measured, the error while tracking within 10 % of the same filter's handed the true `T_ro`
/// (the filter refines `T_ro` with every pair; held at the batch's, it was 13–47 % above on these
/// seeds); with the jumps off, no detection in ten minutes.
#[test]
fn ten_minutes_of_tracking_detect_every_jump_and_nothing_else() {
    use holospray_app::calibration::track_simulated;
    let mut c = holospray::config::Config::default();
    let mut recoveries = Vec::new();
    let mut jumps = 0;
    let (mut half, mut oracle) = (Vec::new(), Vec::new());
    for seed in 1..=3 {
        let (_, _, t) = track_simulated(&c, seed, 500, 600.0).unwrap();
        eprintln!("seed {seed}: {t:?}");
        assert_eq!((t.detected, t.false_detections), (t.jumps, 0), "seed {seed}: {t:?}");
        assert!(t.error_mm_p50 < 1.1 * t.known_t_ro_error_mm_p50, "seed {seed}: {t:?}");
        jumps += t.jumps;
        half.extend(t.error_mm_at_0_5_s.iter().map(|e| e.expect("tracked 0.5 s after")));
        oracle.extend(t.oracle_error_mm_at_0_5_s.iter().map(|e| e.expect("reports after")));
        for r in &t.recovery_s {
            recoveries
                .push(r.unwrap_or_else(|| panic!("seed {seed}: a jump never recovered: {t:?}")));
        }
    }
    assert!(jumps >= 10, "{jumps} jumps in 30 minutes");
    recoveries.sort_by(f64::total_cmp);
    eprintln!("{jumps} jumps, back within 2 mm after {recoveries:.2?} s");
    assert!(*recoveries.last().unwrap() < 0.6, "{recoveries:?}");
    // Half a second after a jump the filter is about as good as the reports after the jump can
    // make any estimate: their plain mean with the true T_ro and clock offset.
    let (m, om) =
        (holospray::domain::stats::median(&half), holospray::domain::stats::median(&oracle));
    eprintln!("0.5 s after a jump: median {m:.2} mm, the reports' own limit {om:.2} mm");
    assert!(m < 1.25 * om, "{half:.2?} against {oracle:.2?}");
    c.headset.jumps_per_minute = 0.0;
    let (_, _, t) = track_simulated(&c, 1, 500, 600.0).unwrap();
    assert_eq!((t.jumps, t.detected, t.false_detections), (0, 0, 0), "{t:?}");
}

/// The predicted error and its 95 % bound over 100 simulated walks: the prediction's median
/// against the true error's, and how often the true error lies under the bound.
#[test]
fn the_predicted_bound_covers_most_walks() {
    use holospray_app::calibration::{calibrate_simulated, to_json};
    let c = holospray::config::Config::default();
    let (mut under_mm, mut under_mrad) = (0, 0);
    let (mut pred, mut truth) = (Vec::new(), Vec::new());
    for seed in 1..=100 {
        let (r, s) = calibrate_simulated(&c, seed, 500, None).unwrap();
        let j = to_json(&r, Some(&s));
        let (e, b) = (j.error_mm.unwrap(), j.bound_error_mm.unwrap());
        under_mm += (e <= b) as u32;
        under_mrad += (j.error_mrad.unwrap() <= j.bound_error_mrad.unwrap()) as u32;
        assert!(j.predicted_error_mm.unwrap() < b);
        pred.push(j.predicted_error_mm.unwrap());
        truth.push(e);
    }
    pred.sort_by(f64::total_cmp);
    truth.sort_by(f64::total_cmp);
    eprintln!(
        "100 walks: under the bound {under_mm} (mm), {under_mrad} (mrad); predicted median \
         {:.2} mm, true median {:.2} mm",
        pred[50], truth[50]
    );
    // The prediction is about right on the median, and the bound is not always far above.
    assert!((pred[50] / truth[50] - 1.0).abs() < 0.25, "{} vs {}", pred[50], truth[50]);
    assert!(
        (90..=99).contains(&under_mm) && (90..=99).contains(&under_mrad),
        "{under_mm} {under_mrad}"
    );
}

/// The marker's offset measured once, on a long walk (2 000 pairs at 60 Hz, `calibrate --json`),
/// as the prior of later walks at 30 Hz with `stop_at_mm = 2`: each stops within 6 s of walking,
/// and at least 18 of 20 are within 2 mm. A marker moved by 5 mm or turned by 2° since is not
/// used, and the walk says so and goes on to its own answer.
#[test]
fn a_marker_known_from_an_earlier_walk_shortens_the_walk_and_a_moved_one_is_not_used() {
    use holospray_app::calibration::{calibrate_simulated, read_marker, to_json};
    use holospray_calibration::se3::Pose;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};
    let c = Config::default();
    let (long, s) = calibrate_simulated(&c, 99, 2000, None).unwrap();
    // Through the file, as a lab would keep it.
    let dir = std::env::temp_dir().join(format!("holospray-it-marker-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("marker.json");
    std::fs::write(&path, serde_json::to_string(&to_json(&long, Some(&s))).unwrap()).unwrap();
    let marker = read_marker(&path).unwrap();
    let (dt, dr) = holospray_calibration::se3::distance(&marker.t_ro, &long.solution.t_ro);
    assert!(dt < 1e-9 && dr < 1e-9, "{dt} {dr}");
    let mut c30 = c.clone();
    c30.headset.rate_hz = 30.0;
    c30.calibration.stop_at_mm = 2.0;
    let (mut within, mut longest) = (0, 0.0f64);
    for seed in 1..=20 {
        let (r, s) = calibrate_simulated(&c30, seed, 500, Some(marker)).unwrap();
        let j = to_json(&r, Some(&s));
        assert!(j.marker_used, "seed {seed}: {:?}", j.marker_note);
        longest = longest.max(j.collection_s);
        within += (j.error_mm.unwrap() <= 2.0) as u32;
    }
    eprintln!("with the marker known: the longest walk {longest:.1} s, {within} of 20 within 2 mm");
    assert!(longest <= 6.0 && within >= 18, "{longest} s, {within} of 20");
    let moved = [
        Pose::from_parts(Translation3::new(0.005, 0.0, 0.0), UnitQuaternion::identity()),
        Pose::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_scaled_axis(Vector3::z() * 2f64.to_radians()),
        ),
    ];
    for (k, m) in moved.iter().enumerate() {
        let wrong = holospray_calibration::drift::MarkerPrior { t_ro: marker.t_ro * m, ..marker };
        for seed in 1..=3 {
            let (r, s) = calibrate_simulated(&c30, seed, 500, Some(wrong)).unwrap();
            let j = to_json(&r, Some(&s));
            let note = j.marker_note.unwrap_or_default();
            assert!(!j.marker_used && note.contains("moved"), "move {k}, seed {seed}: {note}");
            assert!(!note.contains("  "), "{note}");
            assert!(j.error_mm.unwrap() < 2.5, "move {k}, seed {seed}: {:?}", j.error_mm);
        }
    }
    // A file that is not a calibration's JSON says what it should be.
    std::fs::write(&path, r#"{"t_ro": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#).unwrap();
    let e = read_marker(&path).unwrap_err();
    assert!(e.contains("no t_ro_covariance") && e.contains("--json") && !e.contains("  "), "{e}");
}

/// Why a 30 Hz walk needs 8 s for a 2 mm bound without a known marker: after 6 s (180 pairs) the
/// solve's bound is what the same filter gives when it is handed the true `T_ro`, `T_ho` and
/// clock offset to linearise about (the data's own limit, not the solve's), and knowing `T_ro`
/// outright is what lowers it.
#[test]
fn at_30_hz_the_bound_after_6_s_is_the_data_s_own_limit() {
    use holospray_app::calibration::simulated_walk;
    use holospray_calibration::drift::{DriftRate, follow};
    use holospray_calibration::filter::{DriftFilter, Gain};
    use holospray_calibration::pairing::pair_streams;
    use holospray_calibration::predict::{Volume, predict};
    let mut c = Config::default();
    c.headset.rate_hz = 30.0;
    let h = &c.headset;
    let rate = DriftRate { translation_m: h.drift_position_m, rotation_rad: h.drift_rotation_rad };
    let (mut solved, mut oracle, mut known) = (Vec::new(), Vec::new(), Vec::new());
    for seed in 1..=10 {
        let s = simulated_walk(&c, seed, 180);
        let mut o = CalibrateOptions::from_config(&c.calibration);
        o.pairs = Some(180);
        let r = calibrate(&s.headset, &s.mocap, &o).unwrap();
        solved.push(r.prediction.unwrap().bound_mm);
        let pairs: Vec<_> = pair_streams(&s.headset, &s.mocap, s.clock_offset_s, 0.005, 0.02)
            .into_iter()
            .take(r.pairs.len())
            .collect();
        let t0 = s.truth.t_ho[0].1;
        let f = follow(&pairs, &t0, &s.truth.t_ro, rate, None).unwrap();
        oracle.push(predict(&Volume::ROOM, &f.t_ho, &f.covariance, 400).bound_mm);
        // T_ro known exactly: the frame alone, pair by pair, from a wide start (the tracking
        // filter with the drift's model).
        let gain = Gain::Kalman { rate, noise: f.noise };
        let mut tracked = DriftFilter::new(s.truth.t_ro, Some(t0), gain);
        for pair in &pairs {
            tracked.update(pair);
        }
        let (t, p) = (tracked.t_ho.unwrap(), tracked.frame_covariance().unwrap());
        known.push(predict(&Volume::ROOM, &t, &p, 400).bound_mm);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (a, b, k) = (median(&mut solved), median(&mut oracle), median(&mut known));
    eprintln!("bound after 6 s at 30 Hz: solved {a:.2} mm, oracle {b:.2} mm, T_ro known {k:.2} mm");
    assert!((a / b - 1.0).abs() < 0.05, "solved {a} against the oracle's {b}");
    assert!(a > 2.0 && k < 0.8 * a, "solved {a}, T_ro known {k}");
}
