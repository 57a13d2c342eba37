//! A study session with people, run step by step (seed §V): [`holospray::domain::session`]
//! says where the session is and what each step came to; [`LabSession`] builds each trial
//! step's app on the session's sources (the lab's, or the simulated ones), keeps each run's
//! results in the session, carries the headset's registration from trial to trial, and writes
//! the study folder after every step, so that a crash or a closed window loses nothing done.
//!
//! The folder: `session.json` (the plan, each step's state and times, every run of a trial,
//! the calibrations, the forms), `participants.csv`, and the files of `holospray study` with the
//! same columns — `trials.csv` (one row per run: practice and superseded runs marked, the
//! researcher's note, the calibration in force), `tlx.csv`, `summary.csv` (scored runs only) and
//! `trials/*.mcap`. Every file is written to a temporary name and renamed.
//!
//! The caller runs each trial's app (the mirror's window, or a test's loop) and tells the
//! session what happened: [`LabSession::trial_app`], then [`LabSession::trial_ended`].

use crate::study::{MODES, TlxAnswers, TrialRow, TrialSpec, plan, recording_name, trial_seed};
use crate::{LabLinks, Mover, Scene, SimHeadset, TrialSetup, load_scene};
use bevy::app::App;
use bevy::prelude::World;
use holospray::components::{TrialState, WorldAlignment};
use holospray::config::Config;
use holospray::domain::mask::PRACTICE_PATTERN;
use holospray::domain::session::{
    AttemptStatus, ParticipantInfo, PlannedTrial, Session, SessionOptions, Step, StudyId,
};
use holospray::domain::tlx::{self, Subscale};
use holospray_calibration::Registration;
use holospray_rerun::RerunSink;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where the session's trials get their inputs: the lab's links (none: the simulated motion
/// capture), the headset, and who moves the robot when the motion capture is simulated.
#[derive(Clone, Debug, Default)]
pub struct SessionSources {
    pub links: LabLinks,
    pub headset: SimHeadset,
    /// The robot moved from the mirror's desk instead of by the simulated participant.
    pub desk: bool,
}

/// How a session is opened.
#[derive(Clone, Debug)]
pub struct SessionConfig {
    pub base: Config,
    pub participants: u32,
    pub seed: u64,
    pub out: PathBuf,
    /// Record every trial to `out/trials/`.
    pub record: bool,
    pub rerun: Option<RerunSink>,
    pub sources: SessionSources,
    /// Offer the placement check after each calibration.
    pub placement: bool,
}

/// What a session's app is built for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// A calibration walk, from no registration.
    Walk,
    /// The placement check.
    Check,
    /// A run of a trial step.
    Trial,
}

/// A session being run: the session's state and what its trials are built from.
pub struct LabSession {
    pub session: Session,
    config: SessionConfig,
    specs: Vec<TrialSpec>,
    scenes: BTreeMap<String, Scene>,
    /// The registration the last trial left (a real headset's, carried to the next trial).
    registration: Option<Registration>,
}

/// Seconds since the Unix epoch: the session's times.
#[must_use]
pub fn now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// What a run's `Attempt::results` keeps: its metrics and the simulated participant's traits.
fn results_of(world: &World) -> Result<serde_json::Value, String> {
    let metrics = holospray::systems::trial_metrics(world);
    let traits = world.get_resource::<holospray_sim::SimParticipant>().map(|p| p.0.traits);
    serde_json::to_value((metrics, traits))
        .map_err(|e| format!("the trial's results cannot be kept: {e}"))
}

/// The study a session of `participants` with `seed` belongs to.
#[must_use]
pub fn study_id(participants: u32, seed: u64) -> StudyId {
    StudyId { seed, participants, modes: MODES.iter().map(|m| m.to_string()).collect() }
}

impl LabSession {
    /// A new session in `config.out` (refused if the folder holds one: `resume` it), or with
    /// `resume` the one there, its interrupted runs marked (their names returned) and their
    /// steps next.
    pub fn open(config: SessionConfig, resume: bool) -> Result<(Self, Vec<String>), String> {
        let path = config.out.join("session.json");
        let study = study_id(config.participants, config.seed);
        let specs = plan(config.participants, config.seed, &MODES);
        let (session, interrupted) = match std::fs::read_to_string(&path) {
            Ok(text) if resume => {
                let mut s = Session::from_json(&text, &study).map_err(|e| e.to_string())?;
                let names = s.recover(now());
                (s, names)
            }
            Ok(_) => {
                return Err(format!(
                    "{} holds a session already: continue it with --resume, or choose another \
                     --out",
                    config.out.display()
                ));
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound && resume => {
                return Err(format!(
                    "there is no session to resume in {} (no session.json): start the study \
                     without --resume",
                    config.out.display()
                ));
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let planned = specs
                    .iter()
                    .map(|s| PlannedTrial {
                        participant: s.participant,
                        mode: s.mode.clone(),
                        pattern: s.pattern.clone(),
                        round: s.round,
                        seed: s.seed,
                    })
                    .collect();
                let options = SessionOptions {
                    practice_pattern: PRACTICE_PATTERN.into(),
                    placement: config.placement,
                    done_coverage: holospray::domain::session::DONE_COVERAGE,
                };
                (Session::new(study, planned, options), Vec::new())
            }
            Err(e) => return Err(format!("cannot read {}: {e}", path.display())),
        };
        let mut scenes = BTreeMap::new();
        for pattern in holospray::domain::mask::SHIPPED_PATTERNS {
            let mut c = config.base.clone();
            c.target.pattern = pattern.into();
            scenes.insert(pattern.to_string(), load_scene(&c).map_err(|e| e.to_string())?);
        }
        std::fs::create_dir_all(config.out.join("trials"))
            .map_err(|e| format!("cannot create {}: {e}", config.out.display()))?;
        let mut s = Self { session, config, specs, scenes, registration: None };
        s.replay_interrupted();
        s.save()?;
        Ok((s, interrupted))
    }

    /// The runs a crash or a closed window cut off, their results taken from their recordings
    /// replayed as far as they went (so `trials.csv` has their rows, marked `interrupted`). A
    /// recording that cannot be read leaves its run without a row, said on the terminal.
    fn replay_interrupted(&mut self) {
        let cut: Vec<usize> = (0..self.session.attempts.len())
            .filter(|&i| {
                let a = &self.session.attempts[i];
                a.status == AttemptStatus::Interrupted && a.results.is_none()
            })
            .collect();
        for i in cut {
            let name = self.session.attempts[i].name.clone();
            let path = self.config.out.join("trials").join(format!("{name}.mcap"));
            let replayed = holospray_record::Recording::open(&path)
                .map_err(|e| e.to_string())
                .and_then(|rec| {
                    let mut app = TrialSetup::replay(std::sync::Arc::new(rec), None)
                        .and_then(TrialSetup::build_app)
                        .map_err(|e| e.to_string())?;
                    crate::run_to_end(&mut app);
                    results_of(app.world())
                });
            match replayed {
                Ok(value) => {
                    let _ = self.session.set_results(i, value);
                }
                Err(e) => eprintln!(
                    "holospray: the interrupted run {name} has no row in trials.csv: its \
                     recording {} could not be replayed ({e})",
                    path.display()
                ),
            }
        }
    }

    /// The step the session is at (`None`: the end).
    #[must_use]
    pub fn current(&self) -> Option<Step> {
        self.session.current().cloned()
    }

    /// The folder the session writes.
    #[must_use]
    pub fn out(&self) -> &Path {
        &self.config.out
    }

    /// The participant's details (see [`Session::participant`]).
    pub fn participant(&mut self, info: ParticipantInfo) -> Result<(), String> {
        self.session.participant(info, now()).map_err(|e| e.to_string())?;
        self.save()
    }

    /// Goes on from a screen or the placement check (`skipped`: the check, or a calibration
    /// with no headset, not done).
    pub fn next(&mut self, skipped: bool) -> Result<(), String> {
        self.session.next(skipped, now()).map_err(|e| e.to_string())?;
        self.save()
    }

    /// Whether the session's trials have a headset to calibrate.
    #[must_use]
    pub fn has_headset(&self) -> bool {
        !matches!(self.config.sources.headset, SimHeadset::None)
    }

    /// The app of a calibration walk (not recorded): the practice pattern under manual,
    /// whose calibration the caller runs until [`Self::calibrated`] accepts it, from no
    /// registration (a fresh walk). At the calibration step it is the step's; between trials, a recalibration.
    pub fn calibration_app(&mut self) -> Result<App, String> {
        if let Some(r) = self.session.running() {
            return Err(format!(
                "{} is running: recalibrate within it (send Recalibrate to its app), or end it \
                 first",
                self.session.attempts[r].name
            ));
        }
        let Some(step) = self.current() else { return Err("the session is over".into()) };
        let participant = step.participant();
        let spec = self.practice_spec(participant, "manual");
        let mut app = self.build(&spec, None, Kind::Walk)?;
        self.show_prompt(&mut app, &Step::Calibration { participant });
        Ok(app)
    }

    /// The calibration of `world` is accepted: in force for the trials that follow (and
    /// carried to them, for a real headset). At the calibration step it moves the session on;
    /// during a trial (a recalibration) it only becomes the one in force. Refused while the
    /// walk has not solved.
    pub fn calibrated(&mut self, world: &World) -> Result<u32, String> {
        let a = world.resource::<WorldAlignment>();
        if a.t_ho.is_none() {
            return Err(format!(
                "the calibration has not solved yet ({:?}): go on walking and turning the head",
                a.status
            ));
        }
        let q = a.quality;
        let id = self.session.calibrated(q.pairs, q.residual_mm, q.residual_mrad, now());
        self.registration = Registration::of(world);
        self.save()?;
        Ok(id)
    }

    /// Begins a run of the current trial step: its app (not started) and its name (its
    /// recording's stem). The session is saved with the run under way.
    pub fn trial_app(&mut self) -> Result<(App, String), String> {
        let Some(step) = self.current() else { return Err("the session is over".into()) };
        let spec = match &step {
            Step::Practice { participant, mode, .. } => self.practice_spec(*participant, mode),
            Step::Trial { plan, .. } => self.specs[*plan].clone(),
            other => {
                return Err(format!(
                    "the session is at {}, not at a trial",
                    holospray::domain::session::describe(other)
                ));
            }
        };
        let cursor = self.session.cursor;
        let runs = self.session.attempts.iter().filter(|a| a.step == cursor).count();
        let stem = recording_name(&spec).trim_end_matches(".mcap").to_string();
        let name = if runs == 0 { stem } else { format!("{stem}-run{}", runs + 1) };
        let mut app = self.build(&spec, Some(&name), Kind::Trial)?;
        self.show_prompt(&mut app, &step);
        self.session.begin_trial(&name, now()).map_err(|e| e.to_string())?;
        self.save()?;
        Ok((app, name))
    }

    /// What the wearer is asked to do at `step`, in the headset's view.
    fn show_prompt(&self, app: &mut App, step: &Step) {
        let text = holospray::domain::session::prompt(step, &self.session.plan);
        app.insert_resource(holospray::components::HeadsetPrompt(Some(text)));
        let place = holospray::domain::session::trial_position(step, &self.session.plan);
        app.insert_resource(holospray::components::SessionTrial(place));
    }

    /// The instruction screen of the current step's mode (`None` off an instruction step).
    #[must_use]
    pub fn instruction(&self) -> Option<String> {
        match self.current()? {
            Step::Instruction { mode, .. } => Some(holospray::domain::session::instruction(
                &mode,
                self.session.options.done_coverage,
            )),
            _ => None,
        }
    }

    fn practice_spec(&self, participant: u32, mode: &str) -> TrialSpec {
        let order = crate::study::mode_order(participant, &MODES);
        let place = order.iter().position(|m| m == mode).unwrap_or(0);
        let mi = MODES.iter().position(|m| *m == mode).unwrap_or(0);
        TrialSpec {
            participant,
            mode: mode.to_string(),
            pattern: PRACTICE_PATTERN.into(),
            round: 0,
            order: place as u32 + 1,
            trial: 0,
            seed: trial_seed(self.config.seed, participant, mi, 0),
        }
    }

    /// A trial's app of `kind`; the walk's and the check's last as long as they take (an hour
    /// at most), held paused: the valve stays shut.
    fn build(&self, spec: &TrialSpec, name: Option<&str>, kind: Kind) -> Result<App, String> {
        let c = &self.config;
        let mut base = c.base.clone();
        if kind != Kind::Trial {
            base.sim.max_duration_s = 3600.0;
        }
        base.sim.seed = spec.seed;
        base.assist.mode = spec.mode.clone();
        base.target.pattern = spec.pattern.clone();
        let scene = self
            .scenes
            .get(&spec.pattern)
            .ok_or_else(|| format!("no scene for the pattern {}", spec.pattern))?;
        let mover = if c.sources.desk {
            Mover::Desk { index: spec.participant }
        } else {
            Mover::Participant { index: spec.participant, traits_seed: Some(c.seed) }
        };
        let source = c.sources.links.source(mover, c.sources.headset.clone());
        let record =
            name.filter(|_| c.record).map(|n| c.out.join("trials").join(format!("{n}.mcap")));
        let sink = name.and_then(|n| c.rerun.as_ref().map(|s| s.for_trial(n)));
        // A walk starts afresh; a trial and the check from the registration in force.
        let carried = if kind == Kind::Walk { None } else { self.registration.clone() };
        let mut setup = TrialSetup::new(&base, scene, source)
            .with_registration(carried)
            .recorded(record)
            .with_rerun(sink.as_ref());
        if kind == Kind::Check {
            use holospray_placement::plugin::Start;
            setup = setup.and_then(|s| s.with_placement(Start::Registered));
        }
        let mut app = setup.and_then(TrialSetup::build_app).map_err(|e| e.to_string())?;
        if kind != Kind::Trial {
            // Nothing is sprayed outside a trial: held paused (the valve shut), while the
            // sources, the calibration and the headset's link run.
            app.world_mut().resource_mut::<TrialState>().paused = true;
        }
        Ok(app)
    }

    /// An app that shows the scene and scores nothing: the practice pattern under manual for
    /// the current participant (the first once the session is over), not recorded, held
    /// paused (the valve shut), its walk accepted by no one. What a window runs between steps,
    /// so that the headset shows the step's line.
    pub fn idle_app(&mut self) -> Result<App, String> {
        let participant = self.current().map_or(0, |s| s.participant());
        let spec = self.practice_spec(participant, "manual");
        let mut app = self.build(&spec, None, Kind::Walk)?;
        if let Some(step) = self.current() {
            self.show_prompt(&mut app, &step);
        }
        Ok(app)
    }

    /// The placement check's app (seed §III-B) at the placement step: the practice pattern
    /// under manual, from the registration in force, not recorded; the check's object must be
    /// tracked by the lab's motion capture.
    pub fn placement_app(&mut self) -> Result<App, String> {
        let Some(step @ Step::Placement { participant }) = self.current() else {
            return Err("the session is not at a placement check".into());
        };
        let spec = self.practice_spec(participant, "manual");
        let mut app = self.build(&spec, None, Kind::Check)?;
        self.show_prompt(&mut app, &step);
        Ok(app)
    }

    /// The placement check in `world` is over: its files in `out/placement/` (named by the
    /// participant and the calibration in force), the session moved on. The lines that say
    /// how it went.
    pub fn placement_done(&mut self, world: &World) -> Result<Vec<String>, String> {
        let Some(Step::Placement { participant }) = self.current() else {
            return Err("the session is not at a placement check".into());
        };
        let calibration = self.session.calibration().map_or(0, |c| c.id);
        let prefix = format!("p{:02}-cal{calibration}-", participant + 1);
        let dir = self.config.out.join("placement");
        std::fs::create_dir_all(&dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
        let lines = crate::placement::write_check(world, &dir, &prefix)?;
        self.next(false)?;
        Ok(lines)
    }

    /// The running trial's app `world` has finished (run to its end, or stopped as the
    /// operator: `aborted`): its results kept, the registration it left carried on, the
    /// session moved on and saved.
    pub fn trial_ended(&mut self, world: &World, aborted: bool) -> Result<(), String> {
        self.keep_results(world)?;
        let t = now();
        if aborted { self.session.abort(t) } else { self.session.trial_finished(t) }
            .map_err(|e| e.to_string())?;
        self.save()
    }

    fn keep_results(&mut self, world: &World) -> Result<(), String> {
        let Some(r) = self.session.running() else { return Err("no trial is running".into()) };
        let value = results_of(world)?;
        self.session.set_results(r, value).map_err(|e| e.to_string())?;
        if let Some(reg) = Registration::of(world) {
            self.registration = Some(reg);
        }
        Ok(())
    }

    /// Runs the running trial (stopped by the caller, its app in `world`) or the last one run
    /// again: the old run kept as superseded, its step next.
    pub fn redo(&mut self, world: Option<&World>) -> Result<(), String> {
        if let Some(w) = world.filter(|_| self.session.running().is_some()) {
            self.keep_results(w)?;
        }
        self.session.redo(now()).map_err(|e| e.to_string())?;
        self.save()
    }

    /// Pauses the running trial in `world`: the valve shuts and its scored time stops; the
    /// recording goes on and marks it.
    pub fn pause(&mut self, world: &mut World) -> Result<(), String> {
        self.session.pause(now()).map_err(|e| e.to_string())?;
        world.resource_mut::<TrialState>().paused = true;
        self.save()
    }

    /// Resumes the paused trial in `world` (and the wearer's prompt is the trial's again).
    pub fn resume(&mut self, world: &mut World) -> Result<(), String> {
        self.session.resume(now()).map_err(|e| e.to_string())?;
        world.resource_mut::<TrialState>().paused = false;
        if let Some(step) = self.current() {
            let text = holospray::domain::session::prompt(&step, &self.session.plan);
            world.insert_resource(holospray::components::HeadsetPrompt(Some(text)));
        }
        self.save()
    }

    /// Follows the running trial's app after its frame: a pause it made itself (tracking
    /// lost, `mocap.stale_pause_s`) becomes the session's, with a note, and the wearer is told.
    pub fn follow(&mut self, world: &mut World) -> Result<(), String> {
        let lost = world.get_resource::<holospray::components::TrackingWatch>();
        if !lost.is_some_and(|w| w.paused_trial) || self.session.paused() {
            return Ok(());
        }
        if self.session.running().is_none() {
            return Ok(());
        }
        self.session.pause(now()).map_err(|e| e.to_string())?;
        self.session.note("paused: tracking lost").map_err(|e| e.to_string())?;
        let text = "Tracking lost: the trial is paused. Stay where you are.".to_string();
        world.insert_resource(holospray::components::HeadsetPrompt(Some(text)));
        self.save()
    }

    /// A note on the running trial, or the last one run.
    pub fn note(&mut self, text: &str) -> Result<(), String> {
        self.session.note(text).map_err(|e| e.to_string())?;
        self.save()
    }

    /// The NASA-TLX of the mode just done, as the participant filled it in: scored, kept.
    pub fn tlx(
        &mut self,
        ratings: [f64; 6],
        choices: &[Subscale],
    ) -> Result<tlx::TlxScore, String> {
        let score = tlx::score(ratings, choices).map_err(|e| e.to_string())?;
        let keys = choices.iter().map(|c| c.key().to_string()).collect();
        self.session.tlx_submitted(ratings, keys, now()).map_err(|e| e.to_string())?;
        self.save()?;
        Ok(score)
    }

    /// The rows of `trials.csv`: every run with results, in session order.
    #[must_use]
    pub fn rows(&self) -> Vec<TrialRow> {
        let s = &self.session;
        s.attempts
            .iter()
            .filter_map(|a| {
                type Kept = (
                    holospray::components::TrialMetrics,
                    Option<holospray_sim::participant::Traits>,
                );
                let (metrics, traits): Kept = serde_json::from_value(a.results.clone()?).ok()?;
                let spec = match &s.steps[a.step] {
                    Step::Trial { plan, .. } => self.specs[*plan].clone(),
                    Step::Practice { participant, mode, .. } => {
                        self.practice_spec(*participant, mode)
                    }
                    _ => return None,
                };
                let mut row = TrialRow::new(spec, metrics, traits);
                row.practice = matches!(s.steps[a.step], Step::Practice { .. });
                row.superseded = a.status == AttemptStatus::Superseded;
                row.interrupted = a.status == AttemptStatus::Interrupted;
                row.note = a.note.clone();
                row.calibration_id = a.calibration;
                Some(row)
            })
            .collect()
    }

    /// The forms submitted, scored.
    #[must_use]
    pub fn forms(&self) -> TlxAnswers {
        let mut out = TlxAnswers::new();
        for f in &self.session.forms {
            let choices: Vec<Subscale> = f
                .choices
                .iter()
                .filter_map(|k| Subscale::ALL.into_iter().find(|s| s.key() == k))
                .collect();
            if let Ok(score) = tlx::score(f.ratings, &choices) {
                out.insert((f.participant, f.mode.clone()), (score, choices));
            }
        }
        out
    }

    /// Writes the folder's files (each atomically).
    pub fn save(&self) -> Result<(), String> {
        let rows = self.rows();
        let forms = self.forms();
        let out = &self.config.out;
        for (name, text) in [
            ("session.json", self.session.to_json()),
            ("participants.csv", self.session.participants_csv()),
            ("trials.csv", crate::study::trials_csv(&rows, &forms)),
            ("tlx.csv", crate::study::tlx_csv(&forms)),
            ("summary.csv", crate::study::summary_csv(&rows)),
        ] {
            crate::out_dir::write_file(out, name, text.as_bytes())?;
        }
        Ok(())
    }
}
