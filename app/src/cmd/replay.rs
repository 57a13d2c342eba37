//! `holospray replay`.

use super::*;
use holospray::components::Metric;

/// The options of `holospray replay`.
#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// The recording (trial.mcap, as `simulate` or `study` write it).
    pub recording: PathBuf,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "replay")]
    pub out: PathBuf,
    /// Replace the results an earlier run left in the output folder (only the files it
    /// wrote, as its manifest lists them); without it such a folder is refused.
    #[arg(long)]
    pub overwrite: bool,
    /// Replay under this assistance mode instead of the recorded one(s). `hindsight-valve` is
    /// not a causal mode: the valve schedule with the least final MSE in the target box on
    /// this very motion, found from a first replay (the ceiling of a valve-only mode);
    /// `hindsight-gantry` the same for the valve and the gantry (the best of the gantry at
    /// centre, auto's own schedule and the gantry search).
    #[arg(long)]
    pub mode: Option<String>,
    /// Log the run to Rerun: `save FILE.rrd`, `spawn` (a viewer from `rerun` on the PATH)
    /// or `connect [URL]` (a running viewer; default rerun+http://127.0.0.1:9876/proxy).
    #[arg(long, num_args = 1..=2, value_names = ["HOW", "WHERE"])]
    pub rerun: Option<Vec<String>>,
}

/// Runs the command.
pub fn run(args: ReplayArgs) -> CommandResult {
    let ReplayArgs { recording, out, overwrite, mode, rerun } = args;
    let _out = claim_out(&out, "replay", overwrite, &[&recording])?;
    let rerun = rerun_sink(rerun)?;
    let rec = holospray_record::Recording::open(&recording)
        .map_err(|e| format!("{}: {e}", recording.display()))?;
    let dt = rec.run.dt;
    if let Some(why) = &rec.cut_short {
        eprintln!(
            "holospray: {}: the recording was cut short ({why}); it holds the trial up to step {} ({:.2} s): replaying that far",
            recording.display(),
            rec.last_step,
            rec.last_step as f64 * dt
        );
    } else if rec.metrics.is_none() {
        eprintln!(
            "holospray: {}: the recording ends before the trial's end (no final metrics): replaying as far as it goes",
            recording.display()
        );
    }
    let recorded = rec.metrics.clone();
    let recorded_mode = rec.run.config.assist.mode.clone();
    let rec = std::sync::Arc::new(rec);
    let participant = rec.run.participant;
    use holospray_assist::hindsight_mode::{HindsightGantryPlugin, HindsightValvePlugin};
    let hindsight = mode.as_deref() == Some(HindsightValvePlugin::NAME);
    let gantry = mode.as_deref() == Some(HindsightGantryPlugin::NAME);
    let schedule = if gantry {
        let c = crate::hindsight::gantry_schedule(&rec)?;
        let tried: Vec<String> = c.candidates.iter().map(|(w, m)| format!("{w} {m:.4}")).collect();
        holospray::outln!(
            "hindsight-gantry: the gantry search's plan predicts MSE {:.4} in its own problem (a \
             5 mm grid, the valve per block, the planner's model), where no plan is below {:.4} \
             ({:.1} % above that bound); {:.4} with the valve searched again per step",
            c.found.objective,
            c.found.bound,
            100.0 * (c.found.objective - c.found.bound).max(0.0) / c.found.objective.max(1e-300),
            c.found.exact
        );
        holospray::outln!(
            "hindsight-gantry: the valve scheduled open on {} steps; the schedule is {} (replayed \
             MSE {:.4}; of {})",
            c.schedule.open.len(),
            c.from,
            c.mse,
            tried.join(", ")
        );
        Some(c.schedule)
    } else if hindsight {
        let (schedule, s) = crate::hindsight::valve_schedule(&rec)?;
        holospray::outln!(
            "hindsight-valve: the valve could open on {} steps and is scheduled open on {}; \
             predicted MSE {:.4} (manual's {:.4}); no schedule below {:.4} ({:.1} % above that \
             bound)",
            s.steps,
            schedule.open.len(),
            s.objective,
            s.manual,
            s.bound,
            100.0 * s.gap
        );
        Some(schedule)
    } else {
        None
    };
    let mut app = TrialSetup::replay(rec, mode.clone())
        .and_then(|t| t.with_rerun(rerun.as_ref()))
        .and_then(|t| {
            t.build_app_with(|g| match (hindsight, gantry) {
                (true, _) => g.add(HindsightValvePlugin),
                (_, true) => g.add(HindsightGantryPlugin),
                _ => g,
            })
        })
        .map_err(|e| e.to_string())?;
    if let Some(s) = schedule {
        app.insert_resource(s);
    }
    let metrics = run_and_write(&mut app, &out, participant)?;
    let replayed = serde_json::to_value(&metrics.metrics).map_err(|e| e.to_string())?;
    holospray::outln!(
        "holospray replay: {} ({:.1} s of trial), mode {}",
        recording.display(),
        metrics.metrics.duration_s,
        metrics.mode
    );
    match (&mode, &recorded) {
        (None, Some(rm)) => {
            let diffs = crate::output::differences(rm, &replayed);
            if diffs.is_empty() {
                holospray::outln!("  metrics identical to the recording's, to the bit");
            } else {
                holospray::outln!("  metrics DIFFER from the recording's:");
                for d in diffs {
                    holospray::outln!("    {d}");
                }
            }
        }
        (Some(m), Some(rm)) => {
            holospray::outln!(
                "  {:<28} {:>17} {:>20}",
                "metric",
                format!("recorded ({recorded_mode})"),
                format!("replayed ({m})")
            );
            for key in Metric::ALL.map(Metric::key) {
                let show = |v: Option<&serde_json::Value>| match v {
                    Some(serde_json::Value::Number(n)) if n.is_u64() || n.is_i64() => n.to_string(),
                    Some(serde_json::Value::Number(n)) => {
                        format!("{:.4}", n.as_f64().unwrap_or(f64::NAN))
                    }
                    Some(serde_json::Value::Null) | None => NOT_DEFINED.into(),
                    Some(other) => other.to_string(),
                };
                holospray::outln!(
                    "  {key:<28} {:>17} {:>20}",
                    show(rm.get(key)),
                    show(replayed.get(key))
                );
            }
        }
        (_, None) => {
            holospray::outln!("  (the recording has no final metrics to compare with)")
        }
    }
    holospray::outln!(
        "  wrote {} and {}",
        out.join("metrics.json").display(),
        out.join("dose.png").display()
    );
    Ok(())
}
