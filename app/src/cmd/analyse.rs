//! `holospray analyse`.

use super::*;
use crate::analysis::{METRICS, modes, read_trials, study_stats};
use holospray::domain::metrics::TimeBasis;

/// The options of `holospray analyse`.
#[derive(clap::Args, Debug)]
pub struct AnalyseArgs {
    /// The study folder: `holospray study`'s, or a session's of the mirror's study mode; its
    /// `trials.csv` is read, and the analysis written to DIR/analysis/.
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// What the 10 to 90 % time of fig. 6 is a fraction of: final-coverage (the seed's text),
    /// max-score (its fig. 6 caption) or final-score. All three are in trials.csv and the
    /// statistics; the report shows the chosen one first and the three side by side.
    #[arg(long, value_name = "BASIS", default_value = "final-coverage", value_parser = TimeBasis::parse)]
    pub time_basis: TimeBasis,
}

/// Runs the command.
pub fn run(args: AnalyseArgs) -> CommandResult {
    let AnalyseArgs { dir, time_basis } = args;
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
    let people: std::collections::BTreeSet<&str> =
        trials.iter().map(|t| t.participant.as_str()).collect();
    let mut notes = Vec::new();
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
        notes.push(format!(
            "only one mode ({}): no comparison to test; the medians only",
            modes.join("")
        ));
    } else if modes.len() < 3 {
        notes.push(
            "two modes: the Wilcoxon signed-rank test only (Friedman's needs three)".to_string(),
        );
    }
    if (2..6).contains(&people.len()) {
        notes.push(format!(
            "{} participants: no two-sided Wilcoxon p-value can be below {:.3} (the exact \
             test's smallest, 2 / 2^n); at least 6 are needed for p < 0.05",
            people.len(),
            2.0 / f64::from(1u32 << people.len())
        ));
    } else if people.len() == 1 {
        notes.push("one participant: the tests describe one person, not a population".to_string());
    }
    for n in &notes {
        holospray::outln!("holospray: {n}");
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
        holospray::outln!("  {metric:<28} {test}{excluded}");
    }
    let command = std::iter::once("holospray".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ");
    let input = crate::report::Input {
        dir: &dir,
        trials: &trials,
        skipped: &skipped,
        stats: &stats,
        modes: &modes,
        basis: time_basis,
        command,
        notes: &notes,
    };
    let (figures, missing) = crate::report::figures(&input)?;
    for m in &missing {
        holospray::outln!("holospray: not drawn: {m}");
    }
    let page = crate::report::html(&input, &figures, &missing);
    let mut names: Vec<String> = vec!["analysis/stats.json".into(), "analysis/report.html".into()];
    names.extend(figures.iter().map(|f| format!("analysis/{}", f.file)));
    // Listed with the study's results first (refused while a run writes the folder), so that
    // the study's --overwrite removes the analysis with what it was made from.
    crate::out_dir::add_to_results(&dir, &names.iter().map(String::as_str).collect::<Vec<_>>())?;
    let out = dir.join("analysis");
    std::fs::create_dir_all(&out)
        .map_err(|e| format!("cannot create {} ({e}): is the folder writable?", out.display()))?;
    let json = serde_json::to_string_pretty(&stats).expect("the statistics serialise") + "\n";
    crate::out_dir::write_file(&out, "stats.json", json.as_bytes())?;
    for f in &figures {
        crate::out_dir::write_file(&out, &f.file, &f.png)?;
    }
    crate::out_dir::write_file(&out, "report.html", page.as_bytes())?;
    holospray::outln!(
        "holospray: wrote {} (stats.json, report.html, {} figures; the 10 to 90 % time on {})",
        out.display(),
        figures.len(),
        time_basis.name()
    );
    Ok(())
}
