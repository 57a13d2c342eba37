//! `holospray study`.

use super::*;
use holospray::components::Metric;
use std::path::Path;

/// The options of `holospray study`.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct StudyArgs {
    #[command(subcommand)]
    pub merge: Option<StudyCommand>,
    /// Number of simulated participants (the seed had 18), at least 1.
    #[arg(long, default_value_t = 18, value_parser = clap::value_parser!(u32).range(1..))]
    pub participants: u32,
    /// Seed of the study (participants' traits, and each trial's randomness).
    #[arg(long, default_value_t = 1, value_parser = holospray::config::parse_seed)]
    pub seed: u64,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "study")]
    pub out: PathBuf,
    /// Replace the results an earlier run left in the output folder (only the files it
    /// wrote, as its manifest lists them); without it such a folder is refused.
    #[arg(long)]
    pub overwrite: bool,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Configuration file (TOML).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Do not record the trials (by default each is recorded to DIR/trials/*.mcap).
    #[arg(long)]
    pub no_record: bool,
    /// Log every trial to Rerun: `save FILE.rrd` (one file per trial, named after it:
    /// FILE-p01-t1-manual-area.rrd, …), `spawn` or `connect [URL]` (each trial its own
    /// recording in the viewer).
    #[arg(long, num_args = 1..=2, value_names = ["HOW", "WHERE"])]
    pub rerun: Option<Vec<String>>,
    /// Go on with the interrupted study in DIR (its participants, seed, configuration and
    /// recording as it was started), running the trials it lacks.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["participants", "seed", "out", "overwrite", "config", "no_record", "shard"])]
    pub resume: Option<PathBuf>,
    /// Run only shard K of N: the participants p (from 0) with p mod N = K − 1. The folder
    /// then holds study.json and that shard's trials.csv (and recordings); `holospray study
    /// merge` joins the N folders into the whole study.
    #[arg(long, value_name = "K/N", value_parser = crate::shard::Shard::parse)]
    pub shard: Option<crate::shard::Shard>,
}

/// `holospray study merge`.
#[derive(clap::Subcommand, Debug)]
pub enum StudyCommand {
    /// Join the folders of `study --shard 1/N` … `--shard N/N` into one study folder, the same
    /// files, byte for byte, as the study run unsharded (the manifest aside, which names the
    /// command that wrote the folder).
    Merge(MergeArgs),
}

/// Runs the command.
pub fn run(args: StudyArgs) -> CommandResult {
    let StudyArgs {
        merge,
        participants,
        seed,
        out,
        overwrite,
        threads,
        config,
        no_record,
        rerun,
        resume,
        shard,
    } = args;
    if let Some(StudyCommand::Merge(m)) = merge {
        return run_merge(m);
    }
    let out = resume.clone().unwrap_or(out);
    let _out = match resume {
        Some(_) => crate::out_dir::claim(&out, "study", crate::out_dir::Earlier::Continue, &[])?,
        None => claim_out(&out, "study", overwrite, &[])?,
    };
    let rerun = rerun_sink(rerun)?;
    use crate::study;
    use std::io::IsTerminal;
    let (cfg, participants, seed, record, done, shard) = match &resume {
        Some(dir) => {
            let path = dir.join("study.json");
            let text = std::fs::read_to_string(&path).map_err(|e| {
                format!(
                    "cannot resume from {}: {e} (holospray study writes it into its --out)",
                    path.display()
                )
            })?;
            let state: study::StudyState = serde_json::from_str(&text)
                .map_err(|e| format!("{}: not a study's state: {e}", path.display()))?;
            let done = state.rows();
            (state.config, state.participants, state.seed, state.record, done, state.shard)
        }
        None => {
            let cfg = load_config(config.as_deref(), None, None, None)?;
            let n = study::plan(participants, seed, &study::MODES).len();
            (cfg, participants, seed, !no_record, vec![None; n], shard)
        }
    };
    let threads =
        threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let started = std::time::Instant::now();
    let tty = std::io::stderr().is_terminal();
    let mut last_tenth = usize::MAX;
    let record_dir = record.then(|| out.join("trials"));
    let planned = study::resume_study(
        &cfg,
        participants,
        seed,
        threads,
        record_dir.as_deref(),
        rerun.as_ref(),
        done,
        shard,
        |done, total| {
            let elapsed = started.elapsed().as_secs_f64();
            if tty {
                let width = 30;
                let filled = done * width / total.max(1);
                eprint!(
                    "\r[{}{}] {done}/{total} trials, {elapsed:.0} s",
                    "#".repeat(filled),
                    ".".repeat(width - filled)
                );
            } else if done * 10 / total.max(1) != last_tenth {
                last_tenth = done * 10 / total.max(1);
                eprintln!("{done}/{total} trials, {elapsed:.0} s");
            }
        },
    )?;
    let state = study::StudyState {
        shard,
        ..study::StudyState::of(participants, seed, record, &cfg, &planned)
    };
    let specs = study::plan(participants, seed, &study::MODES);
    let share: Vec<bool> =
        specs.iter().map(|s| shard.is_none_or(|sh| sh.owns(s.participant))).collect();
    let missing = state.trials.iter().zip(&share).filter(|(t, mine)| **mine && t.is_none()).count();
    let total = share.iter().filter(|m| **m).count();
    let rows: Vec<study::TrialRow> = planned.into_iter().flatten().collect();
    if tty {
        eprintln!();
    }
    if let Some(sh) = shard {
        write_state(&out, &state, &rows)?;
        holospray::outln!(
            "holospray study: shard {sh} of {}: {} trials, {} finished in {:.1} s",
            participants_text(participants),
            total,
            total - missing,
            started.elapsed().as_secs_f64()
        );
        holospray::outln!(
            "  wrote {}/trials.csv (this shard's trials), study.json; `holospray study merge` \
             joins the {} shards",
            out.display(),
            sh.n
        );
    } else {
        write_study(&out, &state, &rows, started)?;
    }
    if missing > 0 {
        let stopped = rows.iter().filter(|r| r.interrupted).count();
        return Err(CommandError::Interrupted(format!(
            "the study was interrupted: {} of {total} trials finished ({stopped} stopped, \
             marked `interrupted` in trials.csv and left out of summary.csv and the \
             figures); `holospray study --resume {}` runs the {missing} missing",
            total - missing,
            out.display()
        )));
    }
    Ok(())
}

/// `study.json` and `trials.csv` into the claimed folder `out` (each file written whole or not
/// at all).
fn write_state(
    out: &Path,
    state: &crate::study::StudyState,
    rows: &[crate::study::TrialRow],
) -> Result<(), CommandError> {
    let write = |name: &str, bytes: &[u8]| crate::out_dir::write_file(out, name, bytes);
    let json = serde_json::to_string_pretty(state).map_err(|e| e.to_string())?;
    write("study.json", json.as_bytes())?;
    write("trials.csv", crate::study::trials_csv(rows, &Default::default()).as_bytes())?;
    Ok(())
}

/// Every file of a whole study into the claimed folder `out`, and the summary on stdout.
fn write_study(
    out: &Path,
    state: &crate::study::StudyState,
    rows: &[crate::study::TrialRow],
    started: std::time::Instant,
) -> Result<(), CommandError> {
    use crate::study;
    let participants = state.participants;
    let missing = state.trials.iter().filter(|t| t.is_none()).count();
    write_state(out, state, rows)?;
    let write = |name: &str, bytes: &[u8]| crate::out_dir::write_file(out, name, bytes);
    write("summary.csv", study::summary_csv(rows).as_bytes())?;
    write(
        "time_10_90.png",
        &study::figure(
            rows,
            Metric::Time10To90FinalCoverage,
            "Time from 10 % to 90 % of the final coverage",
            "time (s)",
        )?,
    )?;
    write(
        "mse_bbox.png",
        &study::figure(
            rows,
            Metric::MseBbox,
            "MSE per texel in the target's bounding box",
            "MSE ((d − t)/T)², no unit",
        )?,
    )?;
    holospray::outln!(
        "holospray study: {} × 3 modes × 3 patterns = {} trials, {} finished in {:.1} s",
        participants_text(participants),
        state.trials.len(),
        state.trials.len() - missing,
        started.elapsed().as_secs_f64()
    );
    holospray::outln!(
        "  mode        MSE bbox median (mean ± SEM)    10→90 % s median     final score median"
    );
    let manual = study::summarise(rows, "manual", None, Metric::MseBbox).mean;
    for mode in study::MODES {
        let m = study::summarise(rows, mode, None, Metric::MseBbox);
        let t = study::summarise(rows, mode, None, Metric::Time10To90FinalCoverage);
        let s = study::summarise(rows, mode, None, Metric::Score);
        holospray::outln!(
            "  {mode:<10}  {:.4} ({:.4} ± {}) {:>+5.0} %   {:>6}               {:.3}",
            m.median,
            m.mean,
            shown(m.sem, 4),
            100.0 * (m.mean / manual - 1.0),
            shown(t.median, 1),
            s.median
        );
    }
    holospray::outln!(
        "  wrote {}/trials.csv, summary.csv, time_10_90.png, mse_bbox.png, study.json",
        out.display()
    );
    Ok(())
}

/// `holospray study merge`.
fn run_merge(args: MergeArgs) -> CommandResult {
    let MergeArgs { shards, out, overwrite } = args;
    let started = std::time::Instant::now();
    let read: Vec<crate::shard::ShardDir> =
        shards.iter().map(|d| crate::shard::read_shard(d)).collect::<Result<_, _>>()?;
    let state = crate::shard::merge(&read)?;
    let mut recordings = Vec::new();
    for s in &read {
        recordings.extend(crate::shard::recordings(s)?);
    }
    let _out = claim_out(&out, "study merge", overwrite, &[])?;
    let trials = out.join("trials");
    if !recordings.is_empty() {
        std::fs::create_dir_all(&trials)
            .map_err(|e| format!("cannot make {}: {e}", trials.display()))?;
    }
    for (name, path) in &recordings {
        let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        crate::out_dir::write_file(&trials, name, &bytes)?;
    }
    let rows: Vec<crate::study::TrialRow> = state.rows().into_iter().flatten().collect();
    holospray::outln!(
        "holospray study merge: {} shards, {} recordings",
        read.len(),
        recordings.len()
    );
    write_study(&out, &state, &rows, started)
}
