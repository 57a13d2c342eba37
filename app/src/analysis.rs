//! `holospray analyse`: a study folder's `trials.csv` to the statistics a paper reports.
//!
//! Per metric, the modes are compared within participants: a participant's value for a mode is
//! the mean of that mode's defined, scored trials (practice, superseded and interrupted rows
//! left out, as `summary.csv` leaves them); a participant without a value for every mode is
//! excluded from the comparison and counted. On the participants left: the Friedman test and
//! Kendall's W, pairwise Wilcoxon signed-rank tests (each pair of modes, Holm-corrected
//! together) with the effect size `r`, and each mode's median; then the same per pattern, on
//! the one trial per participant and mode. The tests are `holospray::domain::stats`, computed
//! as SciPy computes them; `.ci/run` checks `stats.json` against SciPy on the same file.

use crate::study::{MODES, TlxAnswers, trials_csv};
use holospray::domain::stats::{self, Friedman};
use serde::Serialize;
use std::collections::BTreeMap;

/// The metrics compared: `trials.csv`'s columns.
pub const METRICS: [&str; 13] = [
    "mse_bbox",
    "time_10_90_final_score_s",
    "time_10_90_max_score_s",
    "time_10_90_final_coverage_s",
    "final_score",
    "coverage",
    "volume_emitted_ml",
    "volume_deposited_ml",
    "volume_on_target_ml",
    "duration_s",
    "spray_time_s",
    "tlx_weighted",
    "tlx_raw",
];

/// The metrics that belong to a mode, not to a trial (one form per participant and mode): no
/// comparison per pattern.
const PER_MODE: [&str; 2] = ["tlx_weighted", "tlx_raw"];

/// One scored trial of `trials.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    pub participant: String,
    pub mode: String,
    pub pattern: String,
    /// The trial's place in the participant's session (`trials.csv`'s `trial`: with the
    /// participant, mode and pattern, it names the trial's recording).
    pub trial: String,
    /// Per metric of [`METRICS`], its value (`None`: the cell is empty, the metric undefined).
    pub values: BTreeMap<&'static str, Option<f64>>,
    /// The NASA-TLX weights (comparisons won) per subscale, in `Subscale::ALL`'s order.
    pub tlx_weights: Vec<Option<f64>>,
}

impl Trial {
    /// The recording's file name, as the study and the session name it.
    #[must_use]
    pub fn recording_name(&self) -> Option<String> {
        let p: u32 = self.participant.parse().ok()?;
        Some(format!("p{p:02}-t{}-{}-{}.mcap", self.trial, self.mode, self.pattern))
    }
}

/// What the table held besides the scored trials.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Skipped {
    pub practice: usize,
    pub superseded: usize,
    pub interrupted: usize,
}

/// The scored trials of a `trials.csv` (its text), and the rows left out. Refused, with what to
/// do, when the header is not this version's or a cell cannot be read.
pub fn read_trials(text: &str) -> Result<(Vec<Trial>, Skipped), String> {
    let expected = trials_csv(&[], &TlxAnswers::default());
    let expected: Vec<&str> = expected.trim_end().split(',').collect();
    let mut reader = csv::ReaderBuilder::new().has_headers(true).from_reader(text.as_bytes());
    let header: Vec<String> = reader
        .headers()
        .map_err(|e| format!("its header cannot be read ({e})"))?
        .iter()
        .map(str::to_string)
        .collect();
    if header != expected {
        let missing: Vec<&str> =
            expected.iter().copied().filter(|c| !header.iter().any(|h| h == c)).collect();
        let unknown: Vec<&str> =
            header.iter().map(String::as_str).filter(|h| !expected.contains(h)).collect();
        return Err(format!(
            "its columns are not those of this version of holospray (missing: {}; not known: \
             {}): analyse it with the version that wrote it, or run the study again with this \
             one",
            if missing.is_empty() { "none".into() } else { missing.join(", ") },
            if unknown.is_empty() { "none".into() } else { unknown.join(", ") },
        ));
    }
    let col = |name: &str| expected.iter().position(|c| *c == name).expect("a known column");
    let (participant, mode, pattern, stop) =
        (col("participant"), col("mode"), col("pattern"), col("stop_reason"));
    let (practice, superseded, trial) = (col("practice"), col("superseded"), col("trial"));
    let weight_cols: Vec<(String, usize)> = holospray::domain::tlx::Subscale::ALL
        .iter()
        .map(|s| {
            let name = format!("tlx_weight_{}", s.key());
            let c = col(&name);
            (name, c)
        })
        .collect();
    let metric_cols: Vec<(&'static str, usize)> = METRICS.iter().map(|m| (*m, col(m))).collect();
    let mut trials = Vec::new();
    let mut skipped = Skipped::default();
    for (i, record) in reader.records().enumerate() {
        // Line 1 is the header.
        let line = i + 2;
        let r = record.map_err(|e| format!("line {line} cannot be read ({e})"))?;
        let flag = |c: usize, name: &str| match r.get(c) {
            Some("true") => Ok(true),
            Some("false") => Ok(false),
            other => Err(format!(
                "line {line}: `{name}` is {:?}, not true or false",
                other.unwrap_or("")
            )),
        };
        if flag(practice, "practice")? {
            skipped.practice += 1;
            continue;
        }
        if flag(superseded, "superseded")? {
            skipped.superseded += 1;
            continue;
        }
        if r.get(stop) == Some("interrupted") {
            skipped.interrupted += 1;
            continue;
        }
        let number = |name: &str, c: usize| -> Result<Option<f64>, String> {
            let cell = r.get(c).unwrap_or("");
            if cell.is_empty() {
                return Ok(None);
            }
            let v: f64 = cell
                .parse()
                .map_err(|_| format!("line {line}: `{name}` is {cell:?}, not a number or empty"))?;
            Ok(Some(v).filter(|v| v.is_finite()))
        };
        let mut values = BTreeMap::new();
        for &(name, c) in &metric_cols {
            values.insert(name, number(name, c)?);
        }
        let tlx_weights =
            weight_cols.iter().map(|(name, c)| number(name, *c)).collect::<Result<_, _>>()?;
        let text = |c: usize| r.get(c).unwrap_or("").to_string();
        trials.push(Trial {
            participant: text(participant),
            mode: text(mode),
            pattern: text(pattern),
            trial: text(trial),
            values,
            tlx_weights,
        });
    }
    Ok((trials, skipped))
}

/// The modes of `trials`, in the study's order (manual, semi_auto, auto), then any other mode
/// (a plugin's) by name.
#[must_use]
pub fn modes(trials: &[Trial]) -> Vec<String> {
    in_order(trials.iter().map(|t| &t.mode), &MODES)
}

/// The distinct values of `found`, those of `known` first in its order, then the others by name.
pub(crate) fn in_order<'a>(found: impl Iterator<Item = &'a String>, known: &[&str]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for v in found {
        if !out.contains(v) {
            out.push(v.clone());
        }
    }
    let rank = |v: &String| known.iter().position(|x| x == v).unwrap_or(known.len());
    out.sort_by(|a, b| rank(a).cmp(&rank(b)).then_with(|| a.cmp(b)));
    out
}

/// One pair of modes compared.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pairwise {
    pub a: String,
    pub b: String,
    /// `min(W⁺, W⁻)` of `a − b`.
    pub statistic: f64,
    pub p: f64,
    /// Holm-corrected over the pairs of the same comparison.
    pub p_holm: f64,
    /// `z / √n`: positive when `a` tends higher.
    pub r: f64,
    /// Participants compared (zero differences included).
    pub n: usize,
}

/// A comparison of the modes on one metric (all patterns, or one).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Comparison {
    /// None with fewer than 3 modes, or no participant with every mode.
    pub friedman: Option<Friedman>,
    pub pairwise: Vec<Pairwise>,
    /// Per mode, the median over the participants compared.
    pub median: BTreeMap<String, f64>,
    /// Participants left out for want of a value for some mode (not in `stats.json`).
    #[serde(skip)]
    pub excluded: Vec<String>,
}

/// One metric: over all patterns, and per pattern.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MetricStats {
    pub all: Comparison,
    pub by_pattern: BTreeMap<String, Comparison>,
}

/// `stats.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StudyStats {
    pub metrics: BTreeMap<String, MetricStats>,
}

/// Per participant (in the order first seen), per mode, the mean of the defined values of
/// `value` over `trials`: summed in the table's order, then divided by their count.
pub fn participant_means(
    trials: &[&Trial],
    modes: &[String],
    value: impl Fn(&Trial) -> Option<f64>,
) -> Vec<(String, Vec<Option<f64>>)> {
    let mut out: Vec<(String, Vec<(f64, usize)>)> = Vec::new();
    for t in trials {
        let Some(m) = modes.iter().position(|m| *m == t.mode) else { continue };
        let i = match out.iter().position(|(p, _)| *p == t.participant) {
            Some(i) => i,
            None => {
                out.push((t.participant.clone(), vec![(0.0, 0); modes.len()]));
                out.len() - 1
            }
        };
        if let Some(v) = value(t) {
            let cell = &mut out[i].1[m];
            cell.0 += v;
            cell.1 += 1;
        }
    }
    out.into_iter()
        .map(|(p, sums)| {
            let means = sums.into_iter().map(|(s, n)| (n > 0).then(|| s / n as f64)).collect();
            (p, means)
        })
        .collect()
}

/// The comparison of `modes` on `metric` over `trials`.
#[must_use]
pub fn compare(trials: &[&Trial], metric: &str, modes: &[String]) -> Comparison {
    let means = participant_means(trials, modes, |t| t.values.get(metric).copied().flatten());
    let mut complete: Vec<Vec<f64>> = Vec::new();
    let mut excluded = Vec::new();
    for (p, m) in means {
        match m.iter().copied().collect::<Option<Vec<f64>>>() {
            Some(v) => complete.push(v),
            None => excluded.push(p),
        }
    }
    let friedman = if modes.len() >= 3 { stats::friedman(&complete).ok() } else { None };
    let mut pairwise = Vec::new();
    for i in 0..modes.len() {
        for j in i + 1..modes.len() {
            let x: Vec<f64> = complete.iter().map(|v| v[i]).collect();
            let y: Vec<f64> = complete.iter().map(|v| v[j]).collect();
            if let Ok(w) = stats::wilcoxon(&x, &y) {
                pairwise.push(Pairwise {
                    a: modes[i].clone(),
                    b: modes[j].clone(),
                    statistic: w.statistic,
                    p: w.p,
                    p_holm: f64::NAN,
                    r: w.r,
                    n: x.len(),
                });
            }
        }
    }
    let holm = stats::holm(&pairwise.iter().map(|w| w.p).collect::<Vec<_>>());
    for (w, p) in pairwise.iter_mut().zip(holm) {
        w.p_holm = p;
    }
    let median = if complete.is_empty() {
        BTreeMap::new()
    } else {
        modes
            .iter()
            .enumerate()
            .map(|(i, m)| {
                (m.clone(), stats::median(&complete.iter().map(|v| v[i]).collect::<Vec<_>>()))
            })
            .collect()
    };
    Comparison { friedman, pairwise, median, excluded }
}

/// Every metric of [`METRICS`] compared across the modes of `trials`.
#[must_use]
pub fn study_stats(trials: &[Trial]) -> StudyStats {
    let modes = modes(trials);
    let mut patterns: Vec<&str> = trials.iter().map(|t| t.pattern.as_str()).collect();
    patterns.sort_unstable();
    patterns.dedup();
    let all: Vec<&Trial> = trials.iter().collect();
    let mut metrics = BTreeMap::new();
    for metric in METRICS {
        let by_pattern = if PER_MODE.contains(&metric) {
            BTreeMap::new()
        } else {
            patterns
                .iter()
                .map(|p| {
                    let of: Vec<&Trial> = trials.iter().filter(|t| t.pattern == *p).collect();
                    ((*p).to_string(), compare(&of, metric, &modes))
                })
                .collect()
        };
        metrics.insert(
            metric.to_string(),
            MetricStats { all: compare(&all, metric, &modes), by_pattern },
        );
    }
    StudyStats { metrics }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(rows: &[(&str, &str, &str, &str, &str)]) -> String {
        // participant, mode, pattern, practice, mse_bbox
        let header = trials_csv(&[], &TlxAnswers::default());
        let columns: Vec<&str> = header.trim_end().split(',').collect();
        let mut s = header.clone();
        for (p, m, pat, practice, mse) in rows {
            let cells: Vec<String> = columns
                .iter()
                .map(|c| {
                    match *c {
                        "participant" => p,
                        "mode" => m,
                        "pattern" => pat,
                        "practice" => practice,
                        "superseded" => "false",
                        "stop_reason" => "participant_done",
                        "mse_bbox" => mse,
                        _ => "",
                    }
                    .to_string()
                })
                .collect();
            s += &cells.join(",");
            s.push('\n');
        }
        s
    }

    #[test]
    fn a_participant_without_every_mode_is_left_out_and_counted() {
        let mut rows = Vec::new();
        for (p, v) in [("1", [0.9, 0.5, 0.4]), ("2", [0.8, 0.6, 0.3]), ("3", [0.7, 0.4, 0.2])] {
            for (m, x) in MODES.iter().zip(v) {
                rows.push((p, *m, "area", "false", x.to_string()));
            }
        }
        // Participant 4 did manual only; participant 1 also did a practice trial.
        rows.push(("4", "manual", "area", "false", "0.5".into()));
        rows.push(("1", "auto", "practice", "true", "0.1".into()));
        let rows: Vec<_> =
            rows.iter().map(|(a, b, c, d, e)| (*a, *b, *c, *d, e.as_str())).collect();
        let (trials, skipped) = read_trials(&table(&rows)).unwrap();
        assert_eq!(skipped.practice, 1);
        let s = study_stats(&trials);
        let mse = &s.metrics["mse_bbox"].all;
        assert_eq!(mse.excluded, vec!["4".to_string()]);
        let f = mse.friedman.unwrap();
        // Every participant orders manual > semi_auto > auto: W = 1.
        assert_eq!(f.n, 3);
        assert!((f.kendall_w - 1.0).abs() < 1e-12);
        assert_eq!(mse.pairwise.len(), 3);
        assert_eq!(
            (mse.pairwise[0].a.as_str(), mse.pairwise[0].b.as_str()),
            ("manual", "semi_auto")
        );
        assert!(mse.pairwise.iter().all(|w| w.p_holm >= w.p));
        assert_eq!(mse.median["manual"], 0.8);
        // An undefined metric everywhere: no comparison, nobody with a value.
        assert!(s.metrics["time_10_90_final_score_s"].all.friedman.is_none());
        assert!(s.metrics["tlx_weighted"].by_pattern.is_empty());
    }

    #[test]
    fn another_versions_table_and_bad_cells_are_refused_with_the_line() {
        let e = read_trials("participant,mode,pattern,mse\n1,manual,area,0.5\n").unwrap_err();
        assert!(e.contains("not those of this version") && e.contains("missing: round"), "{e}");
        let bad = table(&[("1", "manual", "area", "false", "lots")]);
        let e = read_trials(&bad).unwrap_err();
        assert!(e.contains("line 2") && e.contains("mse_bbox"), "{e}");
        let bad = table(&[("1", "manual", "area", "maybe", "0.5")]);
        assert!(read_trials(&bad).unwrap_err().contains("`practice` is \"maybe\""));
    }
}
