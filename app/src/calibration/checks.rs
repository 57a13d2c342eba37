//! The checks of the method on walks it was not tuned on: `--walks` (a second, independent
//! generator), `--track` (the filter through relocalisations) and `--coverage` (the predicted
//! bound against the truth).

use super::*;

/// One walk of `--walks`: the second generator's walk, holospray's answer, and the truth.
#[derive(Debug, Clone, Serialize)]
pub struct WalkRow {
    pub name: String,
    pub motion: String,
    pub headset_hz: f64,
    pub true_offset_s: f64,
    pub clock_offset_s: f64,
    pub clock_offset_se_s: Option<f64>,
    pub clock_note: Option<String>,
    pub pairs: usize,
    /// 4 × 4 row-major: holospray's `T_ho`, the true `T_ho` and `T_ro`.
    pub t_ho: [[f64; 4]; 4],
    pub true_t_ho: [[f64; 4]; 4],
    pub true_t_ro: [[f64; 4]; 4],
    /// Mean over the working box of [`holospray_calibration::walks::hologram_error`], mm, mrad.
    pub error_mm: f64,
    pub error_mrad: f64,
    /// The solve's own predicted error over the same box and its 95 % bound, mm, mrad.
    pub predicted_error_mm: Option<f64>,
    pub bound_error_mm: Option<f64>,
    pub predicted_error_mrad: Option<f64>,
    pub bound_error_mrad: Option<f64>,
    /// The creep the drift model found, m/s of its translation, when it took the frame to creep.
    pub creep_m_per_s: Option<f64>,
    /// The wander's time constant the drift model found, s, when it took the headset's pose to
    /// wander.
    pub wander_tau_s: Option<f64>,
    /// With `--lab`: the mean lateness of the mocap's stamps, s (the offset a method should find
    /// is `true_offset_s` plus it).
    pub mocap_stamp_late_mean_s: f64,
    /// The walk's pairs at the true clock offset (what a method with no offset estimate gets
    /// with the clocks in sync), relative to DIR.
    pub true_pairs_csv: String,
}

/// `--walks N`: N walks of the second, independent generator for each clock offset (in sync,
/// +10, +37 and −60 ms), each calibrated; writes DIR/walks.json and, per walk, its two streams
/// (`DIR/walks/NAME.csv`, the poses CSV) and its pairs at the true offset
/// (`DIR/walks/NAME-pairs.csv`: `t,hpx,hpy,hpz,hqx,hqy,hqz,hqw,rpx,…,rqw`, `P_h` then `P_r`).
/// With `lab`, the streams as a lab records them
/// ([`holospray_calibration::walks::LabStreams::TYPICAL`]), and the pairs at the true offset
/// plus the mocap stamps' mean lateness.
pub fn independent_walks(
    cfg: &Config,
    n: u64,
    lab: bool,
    out: &Path,
) -> Result<Vec<WalkRow>, String> {
    use holospray_calibration::pairing::pair_streams;
    use holospray_calibration::walks::LabStreams;
    use holospray_calibration::walks::{generate, hologram_error, suite};
    let dir = out.join("walks");
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let mut o = CalibrateOptions::from_config(&cfg.calibration);
    o.pairs = None;
    // The prediction over the box the walks' error is measured over.
    o.volume = holospray_calibration::walks::WALKS;
    let mut rows = Vec::new();
    let write = |file: String, text: String| {
        let path = dir.join(&file);
        std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))
    };
    for (k, mut spec) in suite(n) {
        if lab {
            spec.lab = LabStreams::TYPICAL;
        }
        let offset = spec.offset_s;
        let w = generate(&spec);
        let name = format!("{:+04.0}ms-{k:02}", offset * 1e3);
        let poses = holospray_calibration::poses_csv::write(&w.headset, &w.mocap);
        write(format!("{name}.csv"), poses)?;
        // With `lab`, at the offset the late stamps make (the clocks as well known as can be).
        let known = offset + spec.lab.mocap_stamp_late_s / 2.0;
        let truth_pairs = pair_streams(&w.headset, &w.mocap, known, o.hold_off_m, o.max_gap_s);
        let mut csv = String::from("t,hpx,hpy,hpz,hqx,hqy,hqz,hqw,rpx,rpy,rpz,rqx,rqy,rqz,rqw\n");
        for p in &truth_pairs {
            use std::fmt::Write as _;
            let (ht, hq) = parts(&p.p_h);
            let (rt, rq) = parts(&p.p_r);
            let _ = write!(csv, "{}", p.t);
            for v in ht.iter().chain(&hq).chain(&rt).chain(&rq) {
                let _ = write!(csv, ",{v}");
            }
            csv.push('\n');
        }
        let pairs_file = format!("{name}-pairs.csv");
        write(pairs_file.clone(), csv)?;
        let r = calibrate(&w.headset, &w.mocap, &o)
            .map_err(|e| format!("walk {name} ({:?}): {e}", spec.motion))?;
        let (mm, mrad) = hologram_error(&r.solution.t_ho, &w.t_ho);
        rows.push(WalkRow {
            name,
            motion: format!("{:?}", spec.motion),
            headset_hz: spec.headset_hz,
            true_offset_s: offset,
            clock_offset_s: r.clock_offset_s,
            clock_offset_se_s: r.clock_se_s,
            clock_note: r.clock_note.clone(),
            pairs: r.pairs.len(),
            t_ho: matrix(&r.solution.t_ho),
            true_t_ho: matrix(&w.t_ho),
            true_t_ro: matrix(&w.t_ro),
            error_mm: mm,
            error_mrad: mrad,
            predicted_error_mm: r.prediction.map(|p| p.error_mm),
            bound_error_mm: r.prediction.map(|p| p.bound_mm),
            predicted_error_mrad: r.prediction.map(|p| p.error_mrad),
            bound_error_mrad: r.prediction.map(|p| p.bound_mrad),
            creep_m_per_s: r
                .followed
                .as_ref()
                .and_then(|f| f.creep)
                .map(|c| c.fixed_rows::<3>(0).norm()),
            wander_tau_s: r.followed.as_ref().and_then(|f| f.wander).map(|w| w.tau_s),
            mocap_stamp_late_mean_s: spec.lab.mocap_stamp_late_s / 2.0,
            true_pairs_csv: format!("walks/{pairs_file}"),
        });
    }
    let path = out.join("walks.json");
    let text = serde_json::to_string_pretty(&rows).map_err(|e| e.to_string())?;
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(rows)
}

/// What `--track S` measured: the drift filter after the batch, over S seconds of a simulated
/// walk with the configured drift and jumps.
#[derive(Debug, Clone, Serialize)]
pub struct TrackingReport {
    pub seconds: f64,
    /// Jumps of the headset's true frame after the batch (a step of more than 1 cm or 5 mrad
    /// between two headset samples).
    pub jumps: usize,
    /// Jumps detected within 0.5 s.
    pub detected: usize,
    /// Detections with no jump in the 0.5 s before them.
    pub false_detections: usize,
    /// Per jump: seconds until the hologram was back within 2 mm (`None`: never).
    pub recovery_s: Vec<Option<f64>>,
    /// Per jump: the hologram's error 0.5 s after it, mm.
    pub error_mm_at_0_5_s: Vec<Option<f64>>,
    /// Per jump: the same for the best the reports after the jump allow, the mean of their
    /// one-pair estimates `P_r · T_ro · P_h⁻¹` with the true `T_ro` and clock offset (what no
    /// filter of this data can beat by much: the limit of 0.5 s of reports).
    pub oracle_error_mm_at_0_5_s: Vec<Option<f64>>,
    /// The registered hologram's error over the tracked samples, mm.
    pub error_mm_p50: f64,
    pub error_mm_p95: f64,
    /// For comparison, `error_mm_p50` of the same filter handed the true `T_ro` (held as it
    /// is) and clock offset: what a perfect calibration of the marker would give.
    pub known_t_ro_error_mm_p50: f64,
    /// The same filter's `recovery_s`.
    pub known_t_ro_recovery_s: Vec<Option<f64>>,
}

/// `--track S`: the batch of `pairs` pairs, then `seconds` of tracking with jump detection.
pub fn track_simulated(
    config: &Config,
    seed: u64,
    pairs: usize,
    seconds: f64,
) -> Result<(Report, Streams, TrackingReport), String> {
    use holospray_calibration::filter::DriftFilter;
    use holospray_calibration::pairing::{Pair, sample_at};
    use holospray_calibration::se3::{Pose, interpolate};
    let duration = pairs as f64 / config.headset.rate_hz * 1.3 + 3.0 + seconds;
    let s = simulate(config, &mut stream(seed, Stream::Headset), Walk::Calibration, duration, None);
    let mut o = CalibrateOptions::from_config(&config.calibration);
    o.pairs = Some(pairs);
    let r = calibrate(&s.headset, &s.mocap, &o).map_err(|e| e.to_string())?;
    let c = &config.calibration;
    let mut filter = DriftFilter::after(&r, c);
    // The same filter handed the true T_ro (held) and clock offset: what it would do with a
    // perfect marker calibration.
    let mut known = DriftFilter::after(&r, c).with_t_ro_held();
    known.t_ro = s.truth.t_ro;
    let mut known_errors = Vec::new();
    let after = r.pairs.last().map_or(f64::NEG_INFINITY, |p| p.t);
    let end = after + seconds;
    let mut errors: Vec<(f64, f64)> = Vec::new();
    let mut jumps = Vec::new();
    for (i, h) in s.headset.iter().enumerate() {
        if h.t <= after || h.t > end {
            continue;
        }
        let (d_t, d_r) = distance(&s.truth.t_ho[i].1, &s.truth.t_ho[i - 1].1);
        if d_t > 0.01 || d_r > 0.005 {
            jumps.push(h.t);
        }
        // The report paired at `offset`, folded into `f`: the hologram's error then.
        let step = |f: &mut DriftFilter, offset: f64| {
            let p_r = sample_at(&s.mocap, h.t + offset, c.max_gap_s)?;
            let est = f.update(&Pair { t: h.t, p_h: h.pose, p_r })?;
            Some((h.t, hologram_error(&est, &s.truth.t_ho[i].1).0))
        };
        known_errors.extend(step(&mut known, s.clock_offset_s));
        errors.extend(step(&mut filter, r.clock_offset_s));
    }
    let detected =
        jumps.iter().filter(|&&j| filter.jumps.iter().any(|&d| d >= j && d <= j + 0.5)).count();
    let false_detections =
        filter.jumps.iter().filter(|&&d| !jumps.iter().any(|&j| d >= j && d <= j + 0.5)).count();
    let recovery = |errors: &[(f64, f64)]| -> Vec<Option<f64>> {
        jumps
            .iter()
            .map(|&j| errors.iter().find(|(t, e)| *t > j && *e < 2.0).map(|(t, _)| t - j))
            .collect()
    };
    let (recovery_s, known_t_ro_recovery_s) = (recovery(&errors), recovery(&known_errors));
    let half_a_second = |e: &[(f64, f64)], j: f64| {
        e.iter().find(|(t, _)| *t >= j + 0.5 - 1e-9).filter(|(t, _)| *t < j + 0.6).map(|x| x.1)
    };
    let error_mm_at_0_5_s = jumps.iter().map(|&j| half_a_second(&errors, j)).collect();
    let oracle_error_mm_at_0_5_s = jumps
        .iter()
        .map(|&j| {
            // Incremental mean on SE(3) of the one-pair estimates from the jump on.
            let mut mean: Option<(Pose, f64)> = None;
            let mut out = Vec::new();
            for (i, h) in s.headset.iter().enumerate() {
                if h.t <= j || h.t > j + 0.6 {
                    continue;
                }
                let Some(p_r) = sample_at(&s.mocap, h.t + s.clock_offset_s, c.max_gap_s) else {
                    continue;
                };
                let one = p_r * s.truth.t_ro * h.pose.inverse();
                let (m, n) = match mean {
                    None => (one, 1.0),
                    Some((m, n)) => (interpolate(&m, &one, 1.0 / (n + 1.0)), n + 1.0),
                };
                mean = Some((m, n));
                out.push((h.t, hologram_error(&m, &s.truth.t_ho[i].1).0));
            }
            half_a_second(&out, j)
        })
        .collect();
    let mut e: Vec<f64> = errors.iter().map(|x| x.1).collect();
    e.sort_by(f64::total_cmp);
    let mut known_e: Vec<f64> = known_errors.iter().map(|x| x.1).collect();
    known_e.sort_by(f64::total_cmp);
    let pct_of = |e: &[f64], q: f64| {
        e.get(((e.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(f64::NAN)
    };
    let pct = |q: f64| pct_of(&e, q);
    let tracking = TrackingReport {
        seconds,
        jumps: jumps.len(),
        detected,
        false_detections,
        recovery_s,
        error_mm_at_0_5_s,
        oracle_error_mm_at_0_5_s,
        error_mm_p50: pct(0.5),
        error_mm_p95: pct(0.95),
        known_t_ro_error_mm_p50: pct_of(&known_e, 0.5),
        known_t_ro_recovery_s,
    };
    Ok((r, s, tracking))
}

/// One walk of `--coverage`: the true hologram error against the predicted error and its 95 %
/// bound.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CoverageRow {
    pub seed: u64,
    /// Pairs solved on, and the headset time they span (less than `calibration.pairs` when
    /// `calibration.stop_at_mm` stopped the walk), seconds.
    pub pairs: usize,
    pub collection_s: f64,
    pub error_mm: f64,
    pub predicted_mm: f64,
    pub bound_mm: f64,
    pub error_mrad: f64,
    pub predicted_mrad: f64,
    pub bound_mrad: f64,
    /// Whether the drift model took the frame to creep ([`CalibrationJson::drift_creep_m_per_s`]).
    pub creep: bool,
}

/// `--coverage N`: N simulated walks (seeds 1…N) of `calibration.pairs` pairs, each calibrated,
/// its predicted error and bound set against the truth. Walks that are refused are left out.
pub fn coverage(
    config: &Config,
    n: u64,
    marker: Option<holospray_calibration::drift::MarkerPrior>,
) -> Vec<CoverageRow> {
    let run = |seed: u64| -> Option<CoverageRow> {
        let (r, s) = calibrate_simulated(config, seed, config.calibration.pairs, marker).ok()?;
        let j = to_json(&r, Some(&s));
        Some(CoverageRow {
            seed,
            pairs: j.pairs,
            collection_s: j.collection_s,
            error_mm: j.error_mm?,
            predicted_mm: j.predicted_error_mm?,
            bound_mm: j.bound_error_mm?,
            error_mrad: j.error_mrad?,
            predicted_mrad: j.predicted_error_mrad?,
            bound_mrad: j.bound_error_mrad?,
            creep: j.drift_creep_m_per_s.is_some(),
        })
    };
    // Both cores: odd and even seeds.
    let mut rows: Vec<CoverageRow> = std::thread::scope(|s| {
        let h: Vec<_> = (0..2u64)
            .map(|k| {
                s.spawn(move || (1..=n).filter(|i| i % 2 == k).filter_map(run).collect::<Vec<_>>())
            })
            .collect();
        h.into_iter().flat_map(|h| h.join().expect("coverage worker")).collect()
    });
    rows.sort_by_key(|r| r.seed);
    rows
}

/// How many of `rows` lie under their bound: (mm, mrad).
#[must_use]
pub fn covered(rows: &[CoverageRow]) -> (usize, usize) {
    (
        rows.iter().filter(|r| r.error_mm <= r.bound_mm).count(),
        rows.iter().filter(|r| r.error_mrad <= r.bound_mrad).count(),
    )
}

/// The coverage as CSV.
pub fn coverage_csv(rows: &[CoverageRow]) -> String {
    let mut s = String::from(
        "seed,pairs,collection_s,error_mm,predicted_mm,bound_mm,error_mrad,predicted_mrad,bound_mrad,\
         creep\n",
    );
    for r in rows {
        s.push_str(&format!(
            "{},{},{:.3},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{}\n",
            r.seed,
            r.pairs,
            r.collection_s,
            r.error_mm,
            r.predicted_mm,
            r.bound_mm,
            r.error_mrad,
            r.predicted_mrad,
            r.bound_mrad,
            u8::from(r.creep)
        ));
    }
    s
}

/// The coverage as a scatter: the 95 % bound (y) against the true error (x), one point a walk,
/// for mm and mrad, and the line y = x (a walk below it lies outside its bound).
pub fn coverage_png(rows: &[CoverageRow]) -> Result<Vec<u8>, String> {
    let (mm, mrad) = covered(rows);
    let top = rows.iter().fold(0.0f64, |a, r| a.max(r.error_mm).max(r.error_mrad)).max(0.1);
    let dots = |name: String, colour, f: fn(&CoverageRow) -> (f64, f64)| Series {
        name,
        colour,
        points: rows.iter().map(|r| Point { x: f(r).0, y: f(r).1, err: 0.0 }).collect(),
        joined: false,
    };
    LineChart {
        title: format!("Predicted 95 % bound against true error ({} walks)", rows.len()),
        x_label: "true hologram error (mm, mrad)".into(),
        y_label: "95 % bound (mm, mrad)".into(),
        series: vec![
            dots(format!("position, mm ({mm} under the bound)"), PALETTE[0], |r| {
                (r.error_mm, r.bound_mm)
            }),
            dots(format!("angle, mrad ({mrad} under the bound)"), PALETTE[1], |r| {
                (r.error_mrad, r.bound_mrad)
            }),
            Series {
                name: "bound = true error".into(),
                colour: [120, 120, 120],
                points: vec![
                    Point { x: 0.0, y: 0.0, err: 0.0 },
                    Point { x: top, y: top, err: 0.0 },
                ],
                joined: true,
            },
        ],
        width: 900,
        height: 640,
    }
    .render()
    .map(|img| img.to_png())
    .map_err(String::from)
}
