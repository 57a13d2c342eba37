//! `holospray simulate`.

use super::*;

/// The options of `holospray simulate`.
#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// Target pattern: area, strips, islands (the seed's fig. 9), practice, or a PNG mask over the
    /// mannequin's atlas (white = target). Default from the configuration: area.
    #[arg(long)]
    pub pattern: Option<String>,
    /// Seed of every random draw (participant, mocap noise, spray). Default from the
    /// configuration: 1.
    #[arg(long, value_parser = holospray::config::parse_seed)]
    pub seed: Option<u64>,
    /// Longest trial in seconds (the participant usually stops earlier).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Output directory (created if missing).
    #[arg(long, value_name = "DIR", default_value = "out")]
    pub out: PathBuf,
    /// Replace the results an earlier run left in the output folder (only the files it
    /// wrote, as its manifest lists them); without it such a folder is refused.
    #[arg(long)]
    pub overwrite: bool,
    /// Assistance mode (default from the configuration: manual).
    #[arg(long)]
    pub mode: Option<String>,
    /// The simulated participant, numbered from 1 as in a study's trials.csv and file names;
    /// each has its own traits.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub participant: u32,
    /// Draw the participant's traits from this study seed, as `holospray study --seed S`
    /// does (otherwise from --seed): with a trials.csv row's seed, mode, pattern and
    /// participant, this re-runs that row exactly.
    #[arg(long, value_name = "S", value_parser = holospray::config::parse_seed)]
    pub study_seed: Option<u64>,
    /// Configuration file (TOML); missing fields keep the defaults of
    /// assets/holospray.toml.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Do not record the trial (by default it is recorded to DIR/trial.mcap).
    #[arg(long)]
    pub no_record: bool,
    /// Add the simulated headset and its calibration (the wearer does the calibration walk,
    /// then steps up to the mannequin and watches its chest); it changes nothing of the spray or the metrics.
    #[arg(long)]
    pub headset: bool,
    /// Log the run to Rerun: `save FILE.rrd`, `spawn` (a viewer from `rerun` on the PATH)
    /// or `connect [URL]` (a running viewer; default rerun+http://127.0.0.1:9876/proxy).
    #[arg(long, num_args = 1..=2, value_names = ["HOW", "WHERE"])]
    pub rerun: Option<Vec<String>>,
}

/// Runs the command.
pub fn run(args: SimulateArgs) -> CommandResult {
    let SimulateArgs {
        pattern,
        seed,
        duration,
        out,
        overwrite,
        mode,
        participant,
        study_seed,
        config,
        no_record,
        headset,
        rerun,
    } = args;
    let _out = claim_out(&out, "simulate", overwrite, &[])?;
    // The flag counts from 1, the code from 0.
    let participant = participant - 1;
    let rerun = rerun_sink(rerun)?;
    let mut cfg = load_config(config.as_deref(), pattern, seed, mode)?;
    if let Some(d) = duration {
        cfg.sim.max_duration_s = d;
    }
    let started = std::time::Instant::now();
    let scene = load_scene(&cfg).map_err(|e| e.to_string())?;
    let record = (!no_record).then(|| out.join("trial.mcap"));
    let source = Source::Simulated {
        mover: Mover::Participant { index: participant, traits_seed: study_seed },
        headset: if headset { SimHeadset::Simulated } else { SimHeadset::None },
        robot: Actuator::Model,
    };
    let mut app = TrialSetup::new(&cfg, &scene, source)
        .recorded(record.clone())
        .with_rerun(rerun.as_ref())
        .and_then(TrialSetup::build_app)
        .map_err(|e| e.to_string())?;
    let metrics = run_and_write(&mut app, &out, participant)?;
    let wall = started.elapsed().as_secs_f64();
    print_summary("simulate", &metrics, &out, wall);
    if let Some(r) = record {
        holospray::outln!("  recorded {}", r.display());
    }
    if let Some(holospray_rerun::RerunSink::Save(p)) = &rerun {
        holospray::outln!("  Rerun log {} (open it with `rerun {}`)", p.display(), p.display());
    }
    Ok(())
}
