//! `holospray calibrate`.

use super::*;

/// The options of `holospray calibrate`.
#[derive(clap::Args, Debug)]
pub struct CalibrateArgs {
    /// A recorded CSV of the two pose streams.
    #[arg(value_name = "POSES.csv", conflicts_with_all = ["simulate", "sweep", "walks"])]
    pub poses: Option<PathBuf>,
    /// Calibrate a simulated walk (simulated mocap and headset, with their noise, drift and
    /// clocks), and compare with the hidden truth.
    #[arg(long)]
    pub simulate: bool,
    /// Pairs used for the solve (default: calibration.pairs = 500; a CSV uses all its pairs
    /// unless this is given).
    #[arg(long)]
    pub pairs: Option<usize>,
    /// Seed of the simulated walk.
    #[arg(long, default_value_t = 1, value_parser = holospray::config::parse_seed)]
    pub seed: u64,
    /// Print JSON (t_ho and t_ro as 4×4 row-major arrays, clock_offset_s, pairs,
    /// residual_mm, residual_mrad, and in simulation error_mm, error_mrad).
    #[arg(long)]
    pub json: bool,
    /// Write the simulated walk's two streams as a poses CSV.
    #[arg(long, value_name = "FILE", requires = "simulate")]
    pub write_csv: Option<PathBuf>,
    /// After the batch, track S seconds of the simulated walk with its drift and jumps
    /// (headset.jumps_per_minute), and report the jumps, how many were detected, false
    /// detections, each recovery (until the hologram is back within 2 mm), the error 0.5 s
    /// after each jump beside the best the reports after it allow (their mean with the true
    /// T_ro and clock offset), and the error's median and 95th percentile.
    #[arg(long, value_name = "S", requires = "simulate")]
    pub track: Option<f64>,
    /// The seed's fig. 3: registration error against the number of pairs (50 to 2000, 10
    /// simulated walks each unless --repetitions), written as DIR/sweep.csv and DIR/sweep.png,
    /// with each walk's outcomes in DIR/sweep.json. Ctrl-C starts no new walk, keeps the
    /// finished ones and exits with code 130; --resume DIR then runs the rest.
    #[arg(long)]
    pub sweep: bool,
    /// Go on with the interrupted sweep in DIR (its seed and configuration from
    /// DIR/sweep.json): the folder then equals an uninterrupted sweep's.
    #[arg(long, value_name = "DIR", requires = "sweep", conflicts_with_all = ["out", "overwrite", "seed", "config"])]
    pub resume: Option<PathBuf>,
    /// With --sweep: simulated walks per pair count (the means' standard error falls as one
    /// over its square root).
    #[arg(long, value_name = "N", default_value_t = 10, requires = "sweep", conflicts_with = "resume", value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub repetitions: u64,
    /// Calibrate N walks of the second, independent walk generator for each of four clock
    /// offsets (in sync, +10, +37, −60 ms), written to DIR/walks.json with each walk's streams
    /// and its pairs at the true offset (for another tool, such as OpenCV's hand-eye
    /// calibration, to solve the same walks); prints each walk's error and 95 % bound, and
    /// how many walks lie under their bound.
    #[arg(long, value_name = "N", conflicts_with_all = ["simulate", "sweep"])]
    pub walks: Option<u64>,
    /// With --walks: the streams as a lab records them (the headset's pose wandering 1 mm and
    /// 1.5 mrad over 0.5 s on top of its noise, the marker occluded 6 times a minute for
    /// 0.1–0.6 s, mocap stamps up to 3 ms late, 3 % of the headset's reports lost).
    #[arg(long, requires = "walks")]
    pub lab: bool,
    /// Calibrate N simulated walks of calibration.pairs pairs and set each one's predicted
    /// hologram error and 95 % bound against its true error: DIR/coverage.csv (a row a walk;
    /// `creep` is 1 where the drift model took the frame to creep) and DIR/coverage.png (the
    /// bound against the true error), and how many walks lie under their bound.
    #[arg(long, value_name = "N", conflicts_with_all = ["simulate", "sweep", "walks"])]
    pub coverage: Option<u64>,
    /// Output directory of --sweep, --walks and --coverage.
    #[arg(long, value_name = "DIR", default_value = "out")]
    pub out: PathBuf,
    /// Replace the results an earlier run left in the output folder (only the files it
    /// wrote, as its manifest lists them); without it such a folder is refused.
    #[arg(long)]
    pub overwrite: bool,
    /// The marker's offset on the headset (T_ro) from an earlier calibration of the same
    /// headset and marker: the file `calibrate --json` wrote for it (its t_ro and
    /// t_ro_covariance). The walk then has only the headset's frame to find, and stops sooner
    /// with calibration.stop_at_mm; a walk that disagrees with it (a moved marker) does not use
    /// it and says so (marker_note).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["sweep", "walks", "track"])]
    pub marker: Option<PathBuf>,
    /// Configuration file (TOML).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Runs the command.
pub fn run(args: CalibrateArgs) -> CommandResult {
    let CalibrateArgs {
        poses,
        simulate,
        pairs,
        seed,
        json,
        write_csv,
        track,
        sweep,
        resume,
        repetitions,
        walks,
        lab,
        coverage,
        out,
        overwrite,
        marker,
        config,
    } = args;
    use crate::calibration as cal;
    let cfg = load_config(config.as_deref(), None, None, None)?;
    let marker = marker.as_deref().map(cal::read_marker).transpose()?;
    let out = resume.clone().unwrap_or(out);
    let _out = match &resume {
        Some(_) => {
            Some(crate::out_dir::claim(&out, "calibrate", crate::out_dir::Earlier::Continue, &[])?)
        }
        None => (sweep || walks.is_some() || coverage.is_some())
            .then(|| claim_out(&out, "calibrate", overwrite, &[]))
            .transpose()?,
    };
    if let Some(n) = walks {
        let rows = cal::independent_walks(&cfg, n, lab, &out)?;
        holospray::outln!(
            "walk         motion        Hz   offset ms  found ms  ± se    hologram mm  mrad   \
             bound mm  mrad"
        );
        for r in &rows {
            holospray::outln!(
                "{:<12} {:<12} {:>4.0}  {:>+8.1}  {:>+8.2}  {:>5.2}  {:>9.2}  {:>6.2}  {:>7.2}  \
                 {:>5.2}{}",
                r.name,
                r.motion,
                r.headset_hz,
                (r.true_offset_s + r.mocap_stamp_late_mean_s) * 1e3,
                r.clock_offset_s * 1e3,
                r.clock_offset_se_s.unwrap_or(f64::NAN) * 1e3,
                r.error_mm,
                r.error_mrad,
                r.bound_error_mm.unwrap_or(f64::NAN),
                r.bound_error_mrad.unwrap_or(f64::NAN),
                r.clock_note.as_ref().map_or(String::new(), |n| format!("  ({n})"))
            );
        }
        let under = |e: fn(&cal::WalkRow) -> (f64, Option<f64>)| {
            rows.iter().filter(|r| matches!(e(r), (x, Some(b)) if x <= b)).count()
        };
        holospray::outln!(
            "{} walks: the true error under the solve's 95 % bound in {} (mm) and {} (mrad)",
            rows.len(),
            under(|r| (r.error_mm, r.bound_error_mm)),
            under(|r| (r.error_mrad, r.bound_error_mrad))
        );
        holospray::outln!("wrote {}", out.join("walks.json").display());
        return Ok(());
    }
    if let Some(n) = coverage {
        eprintln!("calibrating {n} simulated walks of {} pairs …", cfg.calibration.pairs);
        let rows = cal::coverage(&cfg, n, marker);
        let (csv, png) = (out.join("coverage.csv"), out.join("coverage.png"));
        std::fs::write(&csv, cal::coverage_csv(&rows))
            .map_err(|e| format!("{}: {e}", csv.display()))?;
        std::fs::write(&png, cal::coverage_png(&rows)?)
            .map_err(|e| format!("{}: {e}", png.display()))?;
        let (mm, mrad) = cal::covered(&rows);
        let median = |f: fn(&cal::CoverageRow) -> f64| {
            let mut v: Vec<f64> = rows.iter().map(f).collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
        };
        holospray::outln!(
            "{} walks ({} refused): the true error under the 95 % bound in {mm} (mm) and {mrad} \
             (mrad); median predicted {:.2} mm, true {:.2} mm; median {:.0} pairs over {:.1} s \
             (longest {:.1} s)",
            rows.len(),
            n as usize - rows.len(),
            median(|r| r.predicted_mm),
            median(|r| r.error_mm),
            median(|r| r.pairs as f64),
            median(|r| r.collection_s),
            rows.iter().map(|r| r.collection_s).fold(0.0, f64::max)
        );
        holospray::outln!("wrote {} and {}", csv.display(), png.display());
        return Ok(());
    }
    if sweep {
        use crate::out_dir::write_file;
        let mut state = match &resume {
            Some(dir) => {
                let path = dir.join("sweep.json");
                let text = std::fs::read_to_string(&path).map_err(|e| {
                    format!(
                        "cannot read {} ({e}): --resume needs the folder of a sweep \
                         that was interrupted",
                        path.display()
                    )
                })?;
                serde_json::from_str::<cal::SweepState>(&text)
                    .map_err(|e| format!("{} is not a sweep's state: {e}", path.display()))?
            }
            None => cal::SweepState::new(
                &cfg,
                seed,
                &[50, 100, 200, 300, 400, 500, 750, 1000, 1500, 2000],
                repetitions as usize,
            ),
        };
        let reps = state.walks.len();
        let save = |s: &cal::SweepState| -> Result<(), String> {
            let json = serde_json::to_string_pretty(s).map_err(|e| e.to_string())?;
            write_file(&out, "sweep.json", json.as_bytes())
        };
        save(&state)?;
        eprintln!(
            "sweeping {} pair counts × {reps} simulated walks ({} to run) …",
            state.counts.len(),
            state.missing()
        );
        let mut failed = None;
        cal::run_sweep(&mut state, &crate::INTERRUPTED, |s| {
            if let Err(e) = save(s) {
                failed.get_or_insert(e);
            }
        });
        if let Some(e) = failed {
            return Err(e.into());
        }
        if state.missing() > 0 {
            return Err(CommandError::Interrupted(format!(
                "the sweep was interrupted: {} of {reps} walks finished, kept in {}; \
                 `holospray calibrate --sweep --resume {}` runs the rest",
                reps - state.missing(),
                out.join("sweep.json").display(),
                out.display()
            )));
        }
        let rows = cal::sweep_rows(&state);
        let (csv, png) = (out.join("sweep.csv"), out.join("sweep.png"));
        write_file(&out, "sweep.csv", cal::sweep_csv(&rows).as_bytes())?;
        write_file(&out, "sweep.png", &cal::sweep_png(&rows, reps)?)?;
        holospray::outln!(
            "pairs  walk s  hologram error mm (mean ± sd)  predicted mm  mrad (mean ± sd)  refused"
        );
        for r in &rows {
            holospray::outln!(
                "{:>5}  {:>6.1}  {:>8.2} ± {:<5.2}               {:>8.2}     {:>6.2} ± {:<5.2}     {}",
                r.pairs,
                r.collection_s_mean,
                r.error_mm_mean,
                r.error_mm_sd,
                r.predicted_mm_mean,
                r.error_mrad_mean,
                r.error_mrad_sd,
                r.refused
            );
        }
        holospray::outln!("wrote {} and {}", csv.display(), png.display());
        return Ok(());
    }
    let mut tracking = None;
    let (report, sim, source) = match (&poses, simulate) {
        (Some(path), _) => {
            (cal::calibrate_csv(&cfg, path, pairs, marker)?, None, path.display().to_string())
        }
        (None, true) if track.is_some() => {
            let n = pairs.unwrap_or(cfg.calibration.pairs);
            let secs = track.unwrap_or(0.0);
            if !(secs.is_finite() && secs > 0.0) {
                return Err(
                    format!("--track needs a positive number of seconds (it is {secs})").into()
                );
            }
            let (r, s, t) = cal::track_simulated(&cfg, seed, n, secs)?;
            tracking = Some(t);
            (r, Some(s), format!("simulated walk, seed {seed}, then {secs} s tracked"))
        }
        (None, true) => {
            let n = pairs.unwrap_or(cfg.calibration.pairs);
            let (r, s) = cal::calibrate_simulated(&cfg, seed, n, marker)?;
            if let Some(path) = &write_csv {
                let text = holospray_calibration::poses_csv::write(&s.headset, &s.mocap);
                std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))?;
                eprintln!(
                    "holospray calibrate: wrote the walk's two streams to {} ({} headset \
                     and {} mocap poses)",
                    path.display(),
                    s.headset.len(),
                    s.mocap.len()
                );
            }
            (r, Some(s), format!("simulated walk, seed {seed}"))
        }
        (None, false) => {
            return Err("give a POSES.csv to calibrate, or --simulate, or --sweep (see holospray calibrate --help)".into());
        }
    };
    let mut j = cal::to_json(&report, sim.as_ref());
    j.tracking = tracking;
    if json {
        holospray::outln!("{}", serde_json::to_string_pretty(&j).map_err(|e| e.to_string())?);
    } else {
        holospray::out!("{}", cal::to_text(&source, &j));
    }
    Ok(())
}
