//! `holospray modes`.

use super::*;
use crate::modes::{self, BenchPlan, BenchRow};
use holospray::components::{AssistModeInfo, Freedom};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The options of `holospray modes`.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct ModesArgs {
    #[command(subcommand)]
    pub merge: Option<ModesCommand>,
    /// Simulated participants per seed (the seed's study had 18), at least 1.
    #[arg(long, default_value_t = 18, value_parser = clap::value_parser!(u32).range(1..))]
    pub participants: u32,
    /// Study seeds, each its own sample of simulated people: `A..B` (both included) or one
    /// seed.
    #[arg(long, default_value = "1..5", value_name = "A..B", value_parser = parse_seeds)]
    pub seeds: Seeds,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "modes")]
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
    /// Run only shard K of N: the participants p (from 0) with p mod N = K − 1, of every
    /// seed. The folder then holds bench.json and that shard's modes.csv; `holospray modes
    /// merge` joins the N folders into the whole benchmark.
    #[arg(long, value_name = "K/N", value_parser = crate::shard::Shard::parse)]
    pub shard: Option<crate::shard::Shard>,
}

/// `holospray modes merge`.
#[derive(clap::Subcommand, Debug)]
pub enum ModesCommand {
    /// Join the folders of `modes --shard 1/N` … `--shard N/N` into one folder, the same
    /// files, byte for byte, as the benchmark run unsharded (the manifest aside).
    Merge(MergeArgs),
}

/// Study seeds, in order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Seeds(pub Vec<u64>);

/// Reads `A..B` or `A`.
///
/// ```
/// use holospray_app::cmd::modes::{Seeds, parse_seeds};
/// assert_eq!(parse_seeds("1..3"), Ok(Seeds(vec![1, 2, 3])));
/// assert_eq!(parse_seeds("7"), Ok(Seeds(vec![7])));
/// assert!(parse_seeds("3..1").is_err());
/// ```
pub fn parse_seeds(text: &str) -> Result<Seeds, String> {
    let one = |s: &str| {
        holospray::config::parse_seed(s.trim()).map_err(|e| format!("--seeds {text}: {e}"))
    };
    let (a, b) = match text.split_once("..") {
        Some((a, b)) => (one(a)?, one(b)?),
        None => (one(text)?, one(text)?),
    };
    if b < a {
        return Err(format!("--seeds {text}: the last seed is below the first (give A..B, A ≤ B)"));
    }
    if b - a >= 1000 {
        return Err(format!("--seeds {text}: at most 1000 seeds"));
    }
    Ok(Seeds((a..=b).collect()))
}

/// A mode as `bench.json` keeps it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModeEntry {
    pub name: String,
    pub description: String,
    pub causal: bool,
    /// It commands the gantry too.
    pub gantry: bool,
}

impl ModeEntry {
    fn of(m: &AssistModeInfo) -> Self {
        Self {
            name: m.name.clone(),
            description: m.description.clone(),
            causal: m.causal,
            gantry: m.freedom == Freedom::ValveAndGantry,
        }
    }

    fn info(&self) -> AssistModeInfo {
        let mut m = AssistModeInfo::new(&self.name, &self.description);
        if !self.gantry {
            m = m.valve_only();
        }
        if !self.causal {
            m = m.with_hindsight();
        }
        m
    }
}

/// `DIR/bench.json`: what ran, and its rows (a shard's, or the whole benchmark's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BenchState {
    pub holospray_version: String,
    pub plan: BenchPlan,
    pub config: Config,
    pub modes: Vec<ModeEntry>,
    /// Every item of the plan ran.
    pub complete: bool,
    pub rows: Vec<BenchRow>,
}

/// Runs the command.
pub fn run(args: ModesArgs) -> CommandResult {
    let ModesArgs { merge, participants, seeds, out, overwrite, threads, config, shard } = args;
    if let Some(ModesCommand::Merge(m)) = merge {
        return run_merge(m);
    }
    let _out = claim_out(&out, "modes", overwrite, &[])?;
    let cfg = load_config(config.as_deref(), None, None, None)?;
    let plan = BenchPlan { seeds: seeds.0, participants, shard };
    let threads =
        threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let started = std::time::Instant::now();
    let work = out.join(".work");
    let mut last_tenth = usize::MAX;
    let result = modes::run_bench(&cfg, &plan, threads, &work, &|g| g, |done, total| {
        if done * 10 / total.max(1) != last_tenth {
            last_tenth = done * 10 / total.max(1);
            eprintln!(
                "{done}/{total} manual motions, each under every mode, {:.0} s",
                started.elapsed().as_secs_f64()
            );
        }
    });
    let _ = std::fs::remove_dir_all(&work);
    let (infos, rows, complete) = result?;
    let state = BenchState {
        holospray_version: holospray::VERSION.into(),
        plan: plan.clone(),
        config: cfg,
        modes: infos.iter().map(ModeEntry::of).collect(),
        complete,
        rows,
    };
    let items = plan.items().len();
    if let Some(sh) = shard {
        write_state(&out, &state)?;
        holospray::outln!(
            "holospray modes: shard {sh}: {items} manual motions under {} modes in {:.1} s; wrote \
             {}/bench.json and modes.csv; `holospray modes merge` joins the {} shards",
            infos.len(),
            started.elapsed().as_secs_f64(),
            out.display(),
            sh.n
        );
    } else {
        write_bench(&out, &state)?;
        holospray::outln!(
            "holospray modes: {} seeds × {participants} participants × 3 patterns = {items} manual \
             motions, each under {} modes, in {:.1} s",
            plan.seeds.len(),
            infos.len(),
            started.elapsed().as_secs_f64()
        );
    }
    if !complete {
        return Err(CommandError::Interrupted(format!(
            "the benchmark was interrupted: {} was written with the motions that finished \
             (bench.json says complete: false); run it again for the whole",
            out.display()
        )));
    }
    Ok(())
}

fn write_state(out: &Path, state: &BenchState) -> Result<(), CommandError> {
    let write = |name: &str, bytes: &[u8]| crate::out_dir::write_file(out, name, bytes);
    let json = serde_json::to_string_pretty(state).map_err(|e| e.to_string())?;
    write("bench.json", json.as_bytes())?;
    write("modes.csv", modes::rows_csv(&state.rows).as_bytes())?;
    Ok(())
}

/// Every file of a whole benchmark, and the table on stdout.
fn write_bench(out: &Path, state: &BenchState) -> Result<(), CommandError> {
    write_state(out, state)?;
    let infos: Vec<AssistModeInfo> = state.modes.iter().map(ModeEntry::info).collect();
    let summary = modes::summarise(&infos, &state.rows);
    let write = |name: &str, bytes: &[u8]| crate::out_dir::write_file(out, name, bytes);
    write("summary.csv", modes::summary_csv(&summary).as_bytes())?;
    let table = modes::summary_table(&summary);
    write("summary.md", table.as_bytes())?;
    write("modes.png", &modes::figure(&infos, &state.rows)?)?;
    holospray::outln!("{table}");
    holospray::outln!(
        "  (mean over seeds ± the 95 % confidence interval's half-width; efficiency = \
         (MSE_manual − MSE_mode) / (MSE_manual − MSE_ceiling), the ceiling of the mode's freedom)"
    );
    holospray::outln!(
        "  wrote {}/modes.csv, summary.csv, summary.md, modes.png, bench.json",
        out.display()
    );
    Ok(())
}

fn read_state(dir: &Path) -> Result<BenchState, String> {
    let path = dir.join("bench.json");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!(
            "{}: {e} (a shard's folder is the --out of `holospray modes --shard K/N`)",
            path.display()
        )
    })?;
    serde_json::from_str(&text)
        .map_err(|e| format!("{}: not a benchmark's state: {e}", path.display()))
}

/// `holospray modes merge`.
fn run_merge(args: MergeArgs) -> CommandResult {
    let MergeArgs { shards, out, overwrite } = args;
    let read: Vec<(PathBuf, BenchState)> =
        shards.iter().map(|d| read_state(d).map(|s| (d.clone(), s))).collect::<Result<_, _>>()?;
    let first = &read[0].1;
    let Some(n) = first.plan.shard.map(|s| s.n) else {
        return Err(format!(
            "{} is a whole benchmark, not a shard: merge the folders of `holospray modes --shard K/N`",
            read[0].0.display()
        )
        .into());
    };
    let mut cover = crate::shard::Cover::new(n, "bench.json", "holospray modes");
    for (dir, s) in &read {
        let same = s.plan.seeds == first.plan.seeds
            && s.plan.participants == first.plan.participants
            && s.config == first.config
            && s.modes == first.modes
            && s.holospray_version == first.holospray_version;
        let Some(sh) = s.plan.shard.filter(|sh| sh.n == n && same) else {
            return Err(format!(
                "{} is not a shard of the same benchmark as {} (seeds, participants, \
                 configuration, modes, version and shard count must agree)",
                dir.display(),
                read[0].0.display()
            )
            .into());
        };
        cover.add(dir, sh)?;
        if !s.complete {
            return Err(format!(
                "{} is an interrupted shard (bench.json: complete false): run it again first",
                dir.display()
            )
            .into());
        }
    }
    cover.finish()?;
    let plan = BenchPlan { shard: None, ..first.plan.clone() };
    // Rows in the unsharded run's order: by item (seed, participant, pattern), then by mode.
    let items = plan.items();
    let place = |r: &BenchRow| {
        let item = items.iter().position(|i| {
            i.seed == r.seed
                && i.participant + 1 == r.participant
                && holospray::domain::mask::BUILTIN_PATTERNS[i.pattern] == r.pattern
        });
        (item, first.modes.iter().position(|m| m.name == r.mode))
    };
    let mut rows: Vec<BenchRow> = read.iter().flat_map(|(_, s)| s.rows.clone()).collect();
    rows.sort_by_key(place);
    let _out = claim_out(&out, "modes merge", overwrite, &[])?;
    let state = BenchState { plan, complete: true, rows, ..first.clone() };
    holospray::outln!("holospray modes merge: {} shards", read.len());
    write_bench(&out, &state)
}
