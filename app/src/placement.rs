//! The work of `holospray placement --simulate` ([`crate::cmd::placement`]): the seed's
//! hologram-placement check (§III-B, fig. 3) in simulation. For each length of calibration
//! walk and each repeat, a simulated walk of that many pairs is calibrated; then a simulated
//! person ([`holospray_placement::placer`]) puts a tracked box where its hologram appears at
//! each target. The hologram meant for mocap pose `X` is drawn at `T̂_ho⁻¹·X` in the headset's
//! frame, which is truly at `T_ho·T̂_ho⁻¹·X`: that is where the person sees it.
//!
//! The repeat is the person, the targets and the person's hand at each (the same draws for
//! every walk length): the walk length is the only thing that changes along the curve.

use holospray::config::Config;
use holospray::domain::figure::{LineChart, PALETTE, Point, Series};
use holospray::domain::rng::{Stream, stream};
use holospray_placement::error::{PlacementError, placement_error};
use holospray_placement::placer::{Placer, PlacerModel};
use holospray_placement::report::pose7;
use holospray_placement::summary::{Spread, Summary, Threshold};
use holospray_placement::symmetry::Shape;
use holospray_placement::targets::{TargetVolume, targets};
use rand::Rng;
use serde::Serialize;

/// One placement of the simulated check.
#[derive(Debug, Clone, Serialize)]
pub struct PlacementRow {
    /// Pairs the calibration used.
    pub count: usize,
    /// From 1: the person and the targets.
    pub repeat: usize,
    /// From 1.
    pub target: usize,
    /// Placed against intended: what the check measures.
    pub error: PlacementError,
    /// The hologram against intended: the calibration's part.
    pub calibration: PlacementError,
    /// Placed against the hologram: the person's part.
    pub placer: PlacementError,
    /// Mocap frame, `x, y, z, qx, qy, qz, qw`.
    pub intended: [f64; 7],
    pub placed: [f64; 7],
}

/// Runs the simulated check: every count × every repeat × `placement.targets` placements.
pub fn simulate(
    config: &Config,
    counts: &[usize],
    repeats: usize,
    seed: u64,
) -> Result<Vec<PlacementRow>, String> {
    let c = &config.placement;
    let symmetries = Shape::Box { size: c.object_size_m }.symmetries();
    let eye = nalgebra::Point3::from(c.eye_m);
    let mut rows = Vec::new();
    for repeat in 1..=repeats {
        // The person and the targets of this repeat, the same for every walk length.
        let mut draws = stream(seed, Stream::Placement(repeat as u32));
        let person = Placer::draw(PlacerModel::from_config(c), &mut draws);
        let goals = targets(&TargetVolume::from_config(c), c.targets, &mut draws);
        let walk_seed = draws.random::<u64>() & holospray::config::MAX_SEED;
        for &count in counts {
            let (report, streams) = crate::calibration::calibrate_simulated(
                config, walk_seed, count, None,
            )
            .map_err(|e| {
                format!("the walk of {count} pairs (repeat {repeat}) was not calibrated: {e}")
            })?;
            let end = report.pairs.last().map_or(0.0, |p| p.t) - streams.headset[0].t;
            let (estimate, truth) = (report.solution.t_ho, streams.truth.t_ho_at(end));
            let shown = truth * estimate.inverse();
            let mut hands = stream(seed, Stream::PlacementHand(repeat as u32));
            for (k, intended) in goals.iter().enumerate() {
                let apparent = shown * intended;
                let placed = person.place(&apparent, &eye, &mut hands);
                rows.push(PlacementRow {
                    count,
                    repeat,
                    target: k + 1,
                    error: placement_error(intended, &placed, &symmetries),
                    calibration: placement_error(intended, &apparent, &symmetries),
                    placer: placement_error(&apparent, &placed, &symmetries),
                    intended: pose7(intended),
                    placed: pose7(&placed),
                });
            }
        }
    }
    Ok(rows)
}

/// `placement.csv`: one row per placement, tidy.
#[must_use]
pub fn placement_csv(rows: &[PlacementRow]) -> String {
    let mut s = String::from(
        "count,repeat,target,pos_err_mm,ang_err_mrad,calib_error_mm,calib_error_mrad,\
         placer_pos_err_mm,placer_ang_err_mrad,intended_x,intended_y,intended_z,intended_qx,\
         intended_qy,intended_qz,intended_qw,placed_x,placed_y,placed_z,placed_qx,placed_qy,\
         placed_qz,placed_qw\n",
    );
    for r in rows {
        s += &format!(
            "{},{},{},{},{},{},{},{},{}",
            r.count,
            r.repeat,
            r.target,
            r.error.position_mm,
            r.error.angle_mrad,
            r.calibration.position_mm,
            r.calibration.angle_mrad,
            r.placer.position_mm,
            r.placer.angle_mrad
        );
        for v in r.intended.iter().chain(&r.placed) {
            s += &format!(",{v}");
        }
        s.push('\n');
    }
    s
}

/// The placements of one count summarised, and its calibration's mean error.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CountSummary {
    pub count: usize,
    pub summary: Summary,
    pub calib_mm: f64,
    pub calib_mrad: f64,
}

/// Per count, in the order of `counts`.
#[must_use]
pub fn summarise(
    rows: &[PlacementRow],
    counts: &[usize],
    threshold: Threshold,
) -> Vec<CountSummary> {
    counts
        .iter()
        .map(|&count| {
            let of: Vec<&PlacementRow> = rows.iter().filter(|r| r.count == count).collect();
            let errors: Vec<PlacementError> = of.iter().map(|r| r.error).collect();
            let mean = |f: fn(&PlacementRow) -> f64| {
                of.iter().map(|r| f(r)).sum::<f64>() / of.len() as f64
            };
            CountSummary {
                count,
                summary: Summary::of(&errors, threshold),
                calib_mm: mean(|r| r.calibration.position_mm),
                calib_mrad: mean(|r| r.calibration.angle_mrad),
            }
        })
        .collect()
}

/// `summary.csv`: per count, the placement errors' mean, SD and 95 % interval, the
/// calibration's own mean error, and the verdict.
#[must_use]
pub fn summary_csv(summaries: &[CountSummary]) -> String {
    let cell = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x}"));
    let ci = |s: &Spread, i: usize| cell(s.ci95.map(|c| c[i]));
    let mut s = String::from(
        "count,n,pos_mean_mm,pos_sd_mm,pos_ci95_low_mm,pos_ci95_high_mm,ang_mean_mrad,ang_sd_mrad,\
         ang_ci95_low_mrad,ang_ci95_high_mrad,calib_mean_mm,calib_mean_mrad,threshold_mm,\
         threshold_mrad,meets\n",
    );
    for c in summaries {
        let (p, a) = (&c.summary.position_mm, &c.summary.angle_mrad);
        s += &format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            c.count,
            p.n,
            p.mean,
            cell(p.sd),
            ci(p, 0),
            ci(p, 1),
            a.mean,
            cell(a.sd),
            ci(a, 0),
            ci(a, 1),
            c.calib_mm,
            c.calib_mrad,
            c.summary.threshold.mm,
            c.summary.threshold.mrad,
            c.summary.meets
        );
    }
    s
}

/// `placement.png`: the seed's fig. 3, position (top) and angle (bottom) against the walk's
/// length, the placement error's mean ± SD beside the calibration's own mean error.
pub fn placement_png(summaries: &[CountSummary]) -> Result<Vec<u8>, String> {
    let chart = |title: &str,
                 y: &str,
                 placed: fn(&CountSummary) -> (f64, f64),
                 calib: fn(&CountSummary) -> f64| {
        LineChart {
            title: title.into(),
            x_label: "pairs in the calibration walk".into(),
            y_label: y.into(),
            series: vec![
                Series {
                    name: "placement (mean ± SD)".into(),
                    colour: PALETTE[0],
                    points: summaries
                        .iter()
                        .map(|c| {
                            let (y, e) = placed(c);
                            Point { x: c.count as f64, y, err: if e.is_finite() { e } else { 0.0 } }
                        })
                        .collect(),
                    joined: true,
                },
                Series {
                    name: "calibration alone (mean)".into(),
                    colour: PALETTE[1],
                    points: summaries
                        .iter()
                        .map(|c| Point { x: c.count as f64, y: calib(c), err: 0.0 })
                        .collect(),
                    joined: true,
                },
            ],
            width: 900,
            height: 420,
        }
        .render()
    };
    let top = chart(
        "Placement error, position",
        "error (mm)",
        |c| (c.summary.position_mm.mean, c.summary.position_mm.sd.unwrap_or(f64::NAN)),
        |c| c.calib_mm,
    )?;
    let bottom = chart(
        "Placement error, angle",
        "error (mrad)",
        |c| (c.summary.angle_mrad.mean, c.summary.angle_mrad.sd.unwrap_or(f64::NAN)),
        |c| c.calib_mrad,
    )?;
    let mut both = top;
    both.height += bottom.height;
    both.pixels.extend_from_slice(&bottom.pixels);
    Ok(both.to_png())
}

/// After a trial with the placement check (`live --placement`, the mirror's): writes
/// `PREFIXplacement.csv` and `PREFIXplacement_summary.csv` in `dir` and returns what to tell the
/// terminal (its log, its verdict). Nothing when the trial had no check.
pub fn write_check(
    world: &bevy::ecs::world::World,
    dir: &std::path::Path,
    prefix: &str,
) -> Result<Vec<String>, String> {
    use holospray_placement::report::{placements_csv, summary_csv};
    let Some(check) = world.get_resource::<holospray_placement::PlacementCheck>() else {
        return Ok(Vec::new());
    };
    let mut lines: Vec<String> =
        check.log.iter().map(|(t, line)| format!("  {t:7.2} s  {line}")).collect();
    let summary = check.summary();
    let (csv, summary_name) =
        (format!("{prefix}placement.csv"), format!("{prefix}placement_summary.csv"));
    let write = |name: &str, bytes: &[u8]| crate::out_dir::write_file(dir, name, bytes);
    write(&csv, placements_csv(&check.routine.placements).as_bytes())?;
    write(&summary_name, summary_csv(summary.as_ref()).as_bytes())?;
    let (placed, of) = (check.routine.placements.len(), check.routine.len());
    lines.push(match summary {
        Some(s) => format!("holospray: placement check: {}", s.verdict()),
        None if check.started() => format!("holospray: placement check: no target of {of} placed"),
        None => "holospray: placement check: not started (it starts once the headset is \
                 registered)"
            .to_string(),
    });
    if placed < of && placed > 0 {
        lines.push(format!("holospray: placement check: {placed} of {of} targets placed"));
    }
    lines.push(format!(
        "holospray: placement check: wrote {}, {summary_name}",
        dir.join(&csv).display()
    ));
    Ok(lines)
}
