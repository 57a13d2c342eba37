//! `holospray study`: the seed's protocol (§V). Each participant does each assistance mode once
//! on each of the three patterns — 9 trials; the seed's "rounds" are the patterns, in the order
//! area, strips, islands — with the modes in a counterbalanced order (a cyclic Latin square:
//! participant p takes row p mod 3, so each mode comes first, second and third equally often).
//! Trials run headless on every core; the results are gathered in a fixed order, so the same
//! seed gives the same files.

pub use crate::shard::Shard;
use crate::{Actuator, Mover, Scene, SimHeadset, Source, TrialSetup, run_to_end};
use holospray::components::{Metric, StopReason};
use holospray::config::Config;
use holospray::domain::figure::{BoxChart, Boxes, PALETTE};
use holospray::domain::mask::BUILTIN_PATTERNS;
use holospray::domain::tlx::{self, Subscale, TlxScore};
use holospray_rerun::RerunSink;
use holospray_sim::participant::Traits;
use std::sync::atomic::Ordering;

/// The modes compared, in the order of the square's first row.
pub const MODES: [&str; 3] = ["manual", "semi_auto", "auto"];

/// One trial of the study.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialSpec {
    pub participant: u32,
    pub mode: String,
    pub pattern: String,
    /// 1-based round (the pattern's place: area 1, strips 2, islands 3).
    pub round: u32,
    /// 1-based place of this mode in the participant's sequence.
    pub order: u32,
    /// 1-based place of the trial in the participant's session.
    pub trial: u32,
    /// Seed of this trial's randomness (mocap noise, spray, motion); the participant's traits
    /// come from the study's seed.
    pub seed: u64,
}

/// The mode sequence of participant `p`: row `p mod n` of the cyclic Latin square over `modes`.
pub fn mode_order(p: u32, modes: &[&str]) -> Vec<String> {
    let n = modes.len();
    (0..n).map(|i| modes[(p as usize + i) % n].to_string()).collect()
}

/// A trial's own seed from the study's: the top 53 bits of SplitMix64 of the study seed and the
/// trial's place, so that it stays below 2⁵³ ([`holospray::config::MAX_SEED`]) and spreadsheets
/// read it exact.
pub fn trial_seed(study: u64, participant: u32, mode: usize, round: u32) -> u64 {
    let mut z = study ^ ((participant as u64) << 24) ^ ((mode as u64) << 12) ^ round as u64;
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) >> 11
}

/// Every trial of a study of `participants`, in session order.
pub fn plan(participants: u32, seed: u64, modes: &[&str]) -> Vec<TrialSpec> {
    let mut out = Vec::new();
    for p in 0..participants {
        for (o, mode) in mode_order(p, modes).into_iter().enumerate() {
            let mi = modes.iter().position(|m| *m == mode).unwrap_or(0);
            for (r, pattern) in BUILTIN_PATTERNS.iter().enumerate() {
                out.push(TrialSpec {
                    participant: p,
                    mode: mode.clone(),
                    pattern: pattern.to_string(),
                    round: r as u32 + 1,
                    order: o as u32 + 1,
                    trial: (o * BUILTIN_PATTERNS.len() + r) as u32 + 1,
                    seed: trial_seed(seed, p, mi, r as u32 + 1),
                });
            }
        }
    }
    out
}

/// One trial's results.
#[derive(Debug, Clone)]
pub struct TrialRow {
    pub spec: TrialSpec,
    pub metrics: holospray::components::TrialMetrics,
    pub traits: Option<Traits>,
    /// Stopped by Ctrl-C: written to `trials.csv` as `interrupted`, left out of `summary.csv`
    /// and the figures, and run again by `study --resume`.
    pub interrupted: bool,
    /// An unscored practice trial of a session with people (its `round` and `trial` 0).
    pub practice: bool,
    /// Run again by the researcher (a redo): kept, and left out like a practice trial.
    pub superseded: bool,
    /// The researcher's note on the trial (one line).
    pub note: String,
    /// The calibration in force when the trial began (`session.json`'s calibrations; none for
    /// a simulated study's trials, which calibrate per trial or have no headset).
    pub calibration_id: Option<u32>,
}

impl TrialRow {
    /// A trial's results as they came, nothing of a session's said of them.
    #[must_use]
    pub fn new(
        spec: TrialSpec,
        metrics: holospray::components::TrialMetrics,
        traits: Option<Traits>,
    ) -> Self {
        Self {
            spec,
            metrics,
            traits,
            interrupted: false,
            practice: false,
            superseded: false,
            note: String::new(),
            calibration_id: None,
        }
    }

    /// Whether the trial counts in the summaries and figures: scored, run to its end or
    /// stopped by the researcher, not run again.
    #[must_use]
    pub fn counts(&self) -> bool {
        !(self.interrupted || self.practice || self.superseded)
    }
}

/// The file a trial is recorded to, in a study's `trials/` directory.
pub fn recording_name(spec: &TrialSpec) -> String {
    format!("p{:02}-t{}-{}-{}.mcap", spec.participant + 1, spec.trial, spec.mode, spec.pattern)
}

/// Runs one trial of the study, recorded into `record_dir` if given, logged to Rerun if
/// `rerun` is given (a saved file gets the trial's name, see [`RerunSink::for_trial`]).
pub fn run_trial(
    base: &Config,
    scene: &Scene,
    spec: &TrialSpec,
    study_seed: u64,
    record_dir: Option<&std::path::Path>,
    rerun: Option<&RerunSink>,
) -> Result<TrialRow, String> {
    let mut app = trial_app(base, scene, spec, study_seed, record_dir, rerun, false)?;
    run_to_end(&mut app);
    for e in [crate::recording_error(&app), crate::rerun_error(&app)].into_iter().flatten() {
        eprintln!("holospray: warning: trial {}: {e} (the trial went on)", recording_name(spec));
    }
    let mut row = trial_row(spec, app.world());
    row.interrupted = crate::INTERRUPTED.load(Ordering::SeqCst)
        && row.metrics.stop_reason == Some(StopReason::Operator);
    Ok(row)
}

/// The app of one trial of the study (not run yet); `desk`: the robot driven from the desk
/// instead of by the simulated participant (a person doing the study at the mirror).
pub fn trial_app(
    base: &Config,
    scene: &Scene,
    spec: &TrialSpec,
    study_seed: u64,
    record_dir: Option<&std::path::Path>,
    rerun: Option<&RerunSink>,
    desk: bool,
) -> Result<bevy::app::App, String> {
    let mut c = base.clone();
    c.sim.seed = spec.seed;
    c.assist.mode = spec.mode.clone();
    c.target.pattern = spec.pattern.clone();
    let mover = if desk {
        Mover::Desk { index: spec.participant }
    } else {
        Mover::Participant { index: spec.participant, traits_seed: Some(study_seed) }
    };
    let source = Source::Simulated { mover, headset: SimHeadset::None, robot: Actuator::Model };
    let sink = rerun.map(|s| s.for_trial(recording_name(spec).trim_end_matches(".mcap")));
    TrialSetup::new(&c, scene, source)
        .recorded(record_dir.map(|d| d.join(recording_name(spec))))
        .with_rerun(sink.as_ref())
        .and_then(TrialSetup::build_app)
        .map_err(|e| e.to_string())
}

/// The results of a finished trial of the study.
pub fn trial_row(spec: &TrialSpec, world: &bevy::prelude::World) -> TrialRow {
    TrialRow::new(
        spec.clone(),
        holospray::systems::trial_metrics(world),
        world.get_resource::<holospray_sim::SimParticipant>().map(|p| p.0.traits),
    )
}

/// The NASA-TLX forms of a study: per (participant, mode), the scored form and the 15 choices.
pub type TlxAnswers = std::collections::BTreeMap<(u32, String), (TlxScore, Vec<Subscale>)>;

/// `tlx.csv`: the pairwise choices of every form, one row per pair (long format).
pub fn tlx_csv(answers: &TlxAnswers) -> String {
    let mut s = String::from("participant,mode,pair,a,b,chosen\n");
    for ((p, mode), (_, choices)) in answers {
        for (i, ((a, b), c)) in tlx::pairs().iter().zip(choices).enumerate() {
            s += &format!("{},{mode},{},{},{},{}\n", p + 1, i + 1, a.key(), b.key(), c.key());
        }
    }
    s
}

/// Runs the whole study on `threads` threads, each trial recorded into `record_dir` and logged
/// to `rerun` if given;
/// `progress(done, total)` is called from the calling thread as trials finish.
pub fn run_study(
    base: &Config,
    participants: u32,
    seed: u64,
    threads: usize,
    record_dir: Option<&std::path::Path>,
    rerun: Option<&RerunSink>,
    progress: impl FnMut(usize, usize),
) -> Result<Vec<TrialRow>, String> {
    let n = plan(participants, seed, &MODES).len();
    let rows = resume_study(
        base,
        participants,
        seed,
        threads,
        record_dir,
        rerun,
        vec![None; n],
        None,
        progress,
    )?;
    Ok(rows.into_iter().flatten().collect())
}

/// [`run_study`] with the trials of `done` (one entry per trial of the plan, in plan order)
/// already run: only the others are run. After Ctrl-C ([`crate::INTERRUPTED`]) no new trial
/// starts and the running ones stop as the operator would, marked
/// [`TrialRow::interrupted`]; the trials never started are `None`. With a `share`, only the
/// trials of the participants it owns are run (a shard of the study, see [`Shard`]).
pub fn resume_study(
    base: &Config,
    participants: u32,
    seed: u64,
    threads: usize,
    record_dir: Option<&std::path::Path>,
    rerun: Option<&RerunSink>,
    done: Vec<Option<TrialRow>>,
    share: Option<Shard>,
    mut progress: impl FnMut(usize, usize),
) -> Result<Vec<Option<TrialRow>>, String> {
    let specs = plan(participants, seed, &MODES);
    if done.len() != specs.len() {
        return Err(format!(
            "the study's state has {} trials, its plan {}: it is not this study's",
            done.len(),
            specs.len()
        ));
    }
    let scenes = crate::pool::pattern_scenes(base)?;
    let mine = |i: usize| share.is_none_or(|s| s.owns(specs[i].participant));
    let todo: Vec<usize> = (0..specs.len()).filter(|&i| done[i].is_none() && mine(i)).collect();
    let total = (0..specs.len()).filter(|&i| mine(i)).count();
    let already = total - todo.len();
    let ran = crate::pool::run_jobs(
        todo.len(),
        threads,
        |k| {
            let spec = &specs[todo[k]];
            run_trial(base, &scenes[spec.round as usize - 1], spec, seed, record_dir, rerun)
        },
        |d| progress(already + d, total),
    );
    let mut results: Vec<Option<Result<TrialRow, String>>> =
        done.into_iter().map(|d| d.map(Ok)).collect();
    for (&i, r) in todo.iter().zip(ran) {
        if r.is_some() {
            results[i] = r;
        }
    }
    results.into_iter().map(|r| r.transpose()).collect()
}

/// What `study` keeps in `DIR/study.json`: the study's parameters and configuration, and every
/// finished trial's results, so that `study --resume DIR` runs exactly the trials missing.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct StudyState {
    pub participants: u32,
    pub seed: u64,
    pub record: bool,
    /// The share of the plan this folder runs (`study --shard K/N`); absent for a whole study
    /// (a merged one included), so the file is the same as an unsharded run's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
    pub config: Config,
    /// Per trial of the plan, in plan order: its metrics and the participant's traits, or
    /// `null` when it has not finished.
    pub trials: Vec<Option<(holospray::components::TrialMetrics, Option<Traits>)>>,
}

impl StudyState {
    /// The state of `rows` (per trial of the plan), interrupted ones as not finished.
    #[must_use]
    pub fn of(
        participants: u32,
        seed: u64,
        record: bool,
        config: &Config,
        rows: &[Option<TrialRow>],
    ) -> Self {
        Self {
            participants,
            seed,
            record,
            shard: None,
            config: config.clone(),
            trials: rows
                .iter()
                .map(|r| {
                    r.as_ref().filter(|r| !r.interrupted).map(|r| (r.metrics.clone(), r.traits))
                })
                .collect(),
        }
    }

    /// The finished trials as rows (per trial of the plan).
    #[must_use]
    pub fn rows(&self) -> Vec<Option<TrialRow>> {
        plan(self.participants, self.seed, &MODES)
            .into_iter()
            .zip(&self.trials)
            .map(|(spec, t)| {
                t.as_ref().map(|(metrics, traits)| TrialRow::new(spec, metrics.clone(), *traits))
            })
            .collect()
    }
}

/// A CSV cell: an undefined value (no 10→90 % time, the SEM of one value) is left empty, as
/// spreadsheets, pandas and R read a missing value.
fn opt(v: Option<f64>) -> String {
    v.map_or(String::new(), |x| format!("{x}"))
}

fn cell(v: f64) -> String {
    opt(Some(v).filter(|x| x.is_finite()))
}

/// The metrics of `trials.csv` before its `stop_reason` column, and the counts after it.
const TRIAL_METRICS: [Metric; 11] = [
    Metric::MseBbox,
    Metric::Time10To90FinalScore,
    Metric::Time10To90MaxScore,
    Metric::Time10To90FinalCoverage,
    Metric::Score,
    Metric::Coverage,
    Metric::VolumeEmitted,
    Metric::VolumeDeposited,
    Metric::VolumeOnTarget,
    Metric::Duration,
    Metric::SprayTime,
];
const TRIAL_COUNTS: [Metric; 2] = [Metric::OverdosedTarget, Metric::OverdosedNontarget];

/// `trials.csv`: one row per trial, tidy. The NASA-TLX columns hold the form the participant
/// filled in after the trial's mode (the same on the mode's three trials; empty without one):
/// the six ratings, their weights (comparisons won), the weighted and the raw score. Then what a
/// session with people says of the trial: `practice` and `superseded` (`true`/`false`: either
/// leaves the row out of `summary.csv`; a practice row has no TLX), the researcher's `note` and
/// the `calibration_id` in force (`session.json`).
pub fn trials_csv(rows: &[TrialRow], tlx: &TlxAnswers) -> String {
    let columns =
        |metrics: &[Metric]| metrics.iter().map(|m| format!(",{}", m.column())).collect::<String>();
    let mut s = format!(
        "participant,mode,pattern,round,order,trial,seed{},stop_reason{},speed_m_per_s,standoff_m,\
         reaction_time_s,done_fraction",
        columns(&TRIAL_METRICS),
        columns(&TRIAL_COUNTS),
    );
    for sub in Subscale::ALL {
        s += &format!(",tlx_{}", sub.key());
    }
    for sub in Subscale::ALL {
        s += &format!(",tlx_weight_{}", sub.key());
    }
    s += ",tlx_weighted,tlx_raw,practice,superseded,note,calibration_id\n";
    for r in rows {
        let (sp, m) = (&r.spec, &r.metrics);
        let stop = match m.stop_reason {
            _ if r.interrupted => "interrupted",
            Some(r) => r.key(),
            None => "",
        };
        let t = r.traits;
        let values = |metrics: &[Metric]| {
            metrics.iter().map(|metric| format!(",{}", opt(metric.of(m)))).collect::<String>()
        };
        s += &format!(
            "{},{},{},{},{},{},{}{},{stop}{},{},{},{},{}\n",
            sp.participant + 1,
            sp.mode,
            sp.pattern,
            sp.round,
            sp.order,
            sp.trial,
            sp.seed,
            values(&TRIAL_METRICS),
            values(&TRIAL_COUNTS),
            opt(t.map(|t| t.speed_m_per_s as f64)),
            opt(t.map(|t| t.standoff_m as f64)),
            opt(t.map(|t| t.reaction_time_s as f64)),
            opt(t.map(|t| t.done_fraction as f64)),
        );
        s.pop(); // the newline: the TLX columns follow
        match tlx.get(&(sp.participant, sp.mode.clone())).filter(|_| !r.practice) {
            Some((score, _)) => {
                for v in score.ratings {
                    s += &format!(",{v}");
                }
                for w in score.weights {
                    s += &format!(",{w}");
                }
                s += &format!(",{},{}", score.weighted, score.raw);
            }
            None => s += &",".repeat(14),
        }
        s += &format!(
            ",{},{},{},{}\n",
            r.practice,
            r.superseded,
            holospray::domain::session::csv_field(&r.note),
            r.calibration_id.map_or(String::new(), |c| c.to_string())
        );
    }
    s
}

/// Median, mean and standard error of the mean.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stats {
    pub n: usize,
    pub median: f64,
    pub mean: f64,
    pub sem: f64,
}

pub fn stats(values: &[f64]) -> Stats {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    let n = v.len();
    if n == 0 {
        return Stats { n, median: f64::NAN, mean: f64::NAN, sem: f64::NAN };
    }
    // Sorted: the mean is summed in ascending order, as it always was.
    v.sort_by(f64::total_cmp);
    let median = holospray::domain::stats::median(&v);
    let mean = v.iter().sum::<f64>() / n as f64;
    // One value has no spread to speak of: its SEM is undefined, not 0.
    let sd = if n > 1 {
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
    } else {
        f64::NAN
    };
    Stats { n, median, mean, sem: sd / (n as f64).sqrt() }
}

/// The metrics summarised.
pub const METRICS: [Metric; 8] = [
    Metric::MseBbox,
    Metric::Time10To90FinalScore,
    Metric::Time10To90MaxScore,
    Metric::Time10To90FinalCoverage,
    Metric::Score,
    Metric::Coverage,
    Metric::Duration,
    Metric::VolumeEmitted,
];

/// Stats of `metric` over the rows of `mode` (and `pattern`, if given).
pub fn summarise(rows: &[TrialRow], mode: &str, pattern: Option<&str>, metric: Metric) -> Stats {
    let v: Vec<f64> = rows
        .iter()
        .filter(|r| r.counts())
        .filter(|r| r.spec.mode == mode && pattern.is_none_or(|p| r.spec.pattern == p))
        .filter_map(|r| metric.of(&r.metrics))
        .collect();
    stats(&v)
}

/// `summary.csv`: per mode × pattern (and `all` patterns), per metric: n, median, mean, SEM.
pub fn summary_csv(rows: &[TrialRow]) -> String {
    let mut s = String::from("mode,pattern,metric,n,median,mean,sem\n");
    for mode in MODES {
        for pattern in BUILTIN_PATTERNS.iter().map(|p| Some(*p)).chain([None]) {
            for metric in METRICS {
                let st = summarise(rows, mode, pattern, metric);
                let name = metric.column();
                s += &format!(
                    "{mode},{},{name},{},{},{},{}\n",
                    pattern.unwrap_or("all"),
                    st.n,
                    cell(st.median),
                    cell(st.mean),
                    cell(st.sem)
                );
            }
        }
    }
    s
}

/// Box plots of `metric` by round and mode with every counted trial a dot on top, in the style
/// of the seed's figs. 6–7.
pub fn figure(
    rows: &[TrialRow],
    metric: Metric,
    title: &str,
    y_label: &str,
) -> Result<Vec<u8>, String> {
    BoxChart {
        title: title.into(),
        y_label: y_label.into(),
        groups: BUILTIN_PATTERNS
            .iter()
            .enumerate()
            .map(|(i, p)| format!("round {} ({p})", i + 1))
            .collect(),
        series: MODES
            .iter()
            .enumerate()
            .map(|(i, mode)| {
                let values = BUILTIN_PATTERNS
                    .iter()
                    .map(|p| {
                        rows.iter()
                            .filter(|r| r.counts() && r.spec.mode == *mode && r.spec.pattern == *p)
                            .filter_map(|r| metric.of(&r.metrics))
                            .collect()
                    })
                    .collect();
                Boxes { name: mode.to_string(), colour: PALETTE[i], values }
            })
            .collect(),
        y_range: None,
        width: 900,
        height: 520,
    }
    .render()
    .map(|img| img.to_png())
    .map_err(String::from)
}
