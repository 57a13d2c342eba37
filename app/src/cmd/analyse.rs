//! `holospray analyse`.

use super::*;
use crate::analysis::{METRICS, modes, read_trials, study_stats};

/// The options of `holospray analyse`.
#[derive(clap::Args, Debug)]
pub struct AnalyseArgs {
    /// The study folder: `holospray study`'s, or a session's of the mirror's study mode; its
    /// `trials.csv` is read, and the analysis written to DIR/analysis/.
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
}

/// Runs the command.
pub fn run(args: AnalyseArgs) -> CommandResult {
    let AnalyseArgs { dir } = args;
    let path = dir.join("trials.csv");
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!(
            "cannot read {} ({e}): give the folder of a `holospray study` or of a session of \
             `holospray mirror --study`",
            path.display()
        )
    })?;
    let (trials, skipped) = read_trials(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    if trials.is_empty() {
        return Err(format!(
            "{} has no scored trial ({} practice, {} superseded, {} interrupted rows are left \
             out): nothing to analyse; run the study's trials first (`holospray study --resume \
             {}` goes on with an interrupted one)",
            path.display(),
            skipped.practice,
            skipped.superseded,
            skipped.interrupted,
            dir.display()
        )
        .into());
    }
    let modes = modes(&trials);
    let stats = study_stats(&trials);
    // Listed with the study's results first (refused while a run writes the folder), so that
    // the study's --overwrite removes the analysis with what it was made from.
    crate::out_dir::add_to_results(&dir, &["analysis/stats.json"])?;
    let out = dir.join("analysis");
    std::fs::create_dir_all(&out)
        .map_err(|e| format!("cannot create {} ({e}): is the folder writable?", out.display()))?;
    let json = serde_json::to_string_pretty(&stats).expect("the statistics serialise") + "\n";
    crate::out_dir::write_file(&out, "stats.json", json.as_bytes())?;
    let people: std::collections::BTreeSet<&str> =
        trials.iter().map(|t| t.participant.as_str()).collect();
    holospray::outln!(
        "holospray: {} scored trials of {} participant{}, modes {} ({} practice, {} superseded, \
         {} interrupted rows left out)",
        trials.len(),
        people.len(),
        if people.len() == 1 { "" } else { "s" },
        modes.join(", "),
        skipped.practice,
        skipped.superseded,
        skipped.interrupted
    );
    if modes.len() < 2 {
        holospray::outln!(
            "holospray: only one mode ({}): no comparison to test; the medians only",
            modes.join("")
        );
    } else if modes.len() < 3 {
        holospray::outln!(
            "holospray: two modes: the Wilcoxon signed-rank test only (Friedman's needs three)"
        );
    }
    if (2..6).contains(&people.len()) {
        holospray::outln!(
            "holospray: {} participants: no two-sided Wilcoxon p-value can be below {:.3} (the \
             exact test's smallest, 2 / 2^n); at least 6 are needed for p < 0.05",
            people.len(),
            2.0 / f64::from(1u32 << people.len())
        );
    } else if people.len() == 1 {
        holospray::outln!(
            "holospray: one participant: the tests below describe one person, not a population"
        );
    }
    for metric in METRICS {
        let all = &stats.metrics[metric].all;
        let test = match &all.friedman {
            Some(f) => format!(
                "Friedman χ²({}) = {:.2}, p = {:.3}, W = {:.2}, n = {}",
                f.df, f.statistic, f.p, f.kendall_w, f.n
            ),
            None if !trials.iter().any(|t| t.values[metric].is_some()) => {
                "no values (empty in every row: a simulated study fills in no NASA-TLX)".into()
            }
            None if all.median.is_empty() => "no participant with a value for every mode".into(),
            None if modes.len() == 1 => {
                format!("median {:.4} (one mode: nothing to compare)", all.median[&modes[0]])
            }
            None if modes.len() == 2 => {
                let w = &all.pairwise[0];
                format!(
                    "Wilcoxon {}–{}: W = {}, p = {:.3}, n = {}",
                    w.a, w.b, w.statistic, w.p, w.n
                )
            }
            None => "no Friedman test".into(),
        };
        let excluded = if all.excluded.is_empty() || all.median.is_empty() {
            String::new()
        } else {
            format!(" ({} excluded: no value for some mode)", all.excluded.len())
        };
        holospray::outln!("  {metric:<20} {test}{excluded}");
    }
    holospray::outln!("holospray: wrote {}", out.join("stats.json").display());
    Ok(())
}
