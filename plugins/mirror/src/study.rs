//! Study mode: a study session with people (seed §V) run from the window, step by step —
//! the participant's details and consent, the headset's calibration walk (its pairs, its
//! refusals, shown to the wearer too), the placement check when offered, per mode an
//! instruction screen, a practice trial, the scored trials, the NASA-TLX (six 0–100 ratings,
//! then the 15 pairwise comparisons, scored as [`holospray::domain::tlx`] defines it) and a
//! break — with the researcher's controls on the way: pause, resume, abort, redo, a note,
//! recalibrate.
//!
//! The mirror does not know how a session's trials are built or where its files go: the app
//! crate gives a [`SessionBook`] (its `LabSession`), which saves the session after every step.
//! This module keeps only what the window is in the middle of (the forms being filled in,
//! what the researcher asked of the running trial), so closing the window loses nothing done:
//! a trial under way is closed with its recording and is marked interrupted when the session
//! is resumed.

use crate::runner::{TrialChoice, TrialRunner};
use bevy::app::App;
use bevy::prelude::World;
use holospray::components::{
    CalibrationStatus, HeadsetPrompt, Recalibrate, StopReason, TrialPhase, TrialState,
    WorldAlignment,
};
use holospray::domain::session::{ParticipantInfo, Session, Step};
use holospray::domain::tlx::{self, Subscale, TlxScore};

/// What runs a session's steps and keeps its files (the app crate's `LabSession`). Every
/// method that changes the session has saved it when it returns `Ok`.
pub trait SessionBook {
    /// The session: its plan, its steps, where it is.
    fn session(&self) -> &Session;
    /// Where the files go (shown in the panel).
    fn destination(&self) -> String;
    /// Whether the trials have a headset to calibrate.
    fn has_headset(&self) -> bool;
    /// The instruction screen's text at an instruction step.
    fn instruction(&self) -> Option<String>;
    /// An app that shows the scene and runs nothing scored (the window's picture between
    /// steps, before the first trial).
    fn idle_app(&mut self) -> Result<App, String>;
    /// The participant's details and consent, at their first step.
    fn participant(&mut self, info: ParticipantInfo) -> Result<(), String>;
    /// Goes on from a screen or the placement check (`skipped`: not done).
    fn next(&mut self, skipped: bool) -> Result<(), String>;
    /// A fresh calibration walk's app.
    fn calibration_app(&mut self) -> Result<App, String>;
    /// The calibration of `world` is accepted; its id.
    fn calibrated(&mut self, world: &World) -> Result<u32, String>;
    /// The placement check's app, from the registration in force.
    fn placement_app(&mut self) -> Result<App, String>;
    /// The placement check in `world` is over: its files written, the session moved on; the
    /// lines that say how it went.
    fn placement_done(&mut self, world: &mut World) -> Result<Vec<String>, String>;
    /// Begins a run of the current trial step: its app and its name.
    fn trial_app(&mut self) -> Result<(App, String), String>;
    /// The running trial has finished (`aborted`: stopped by the researcher).
    fn trial_ended(&mut self, world: &World, aborted: bool) -> Result<(), String>;
    /// The running trial (stopped, in `world`) or the last one run again; the old kept as
    /// superseded.
    fn redo(&mut self, world: Option<&World>) -> Result<(), String>;
    /// Pauses the running trial: the valve shuts, its scored time stops.
    fn pause(&mut self, world: &mut World) -> Result<(), String>;
    fn resume(&mut self, world: &mut World) -> Result<(), String>;
    /// Follows the running trial after its frame (a tracking-lost pause becomes the session's).
    fn follow(&mut self, world: &mut World) -> Result<(), String>;
    /// A note on the running trial, or the last one run.
    fn note(&mut self, text: &str) -> Result<(), String>;
    /// The NASA-TLX of the mode just done.
    fn tlx(&mut self, ratings: [f64; 6], choices: &[Subscale]) -> Result<TlxScore, String>;
}

/// The TLX form being filled in.
#[derive(Debug, Clone, PartialEq)]
pub struct TlxForm {
    /// Per subscale (in [`Subscale::ALL`] order), 0–100 in steps of 5 as on the paper form.
    pub ratings: [f64; 6],
    /// Per pair of [`tlx::pairs`], the subscale chosen.
    pub choices: [Option<Subscale>; 15],
}

impl Default for TlxForm {
    fn default() -> Self {
        Self { ratings: [50.0; 6], choices: [None; 15] }
    }
}

impl TlxForm {
    /// Pairs still unanswered.
    pub fn missing(&self) -> usize {
        self.choices.iter().filter(|c| c.is_none()).count()
    }

    /// Scores the form (an unanswered pair or a rating out of range is refused).
    pub fn score(&self) -> Result<(TlxScore, Vec<Subscale>), String> {
        if self.missing() > 0 {
            return Err(format!(
                "{} of the 15 comparisons are not answered yet: pick one of each pair",
                self.missing()
            ));
        }
        let choices: Vec<Subscale> = self.choices.iter().flatten().copied().collect();
        let score = tlx::score(self.ratings, &choices).map_err(|e| e.to_string())?;
        Ok((score, choices))
    }
}

/// A NASA-TLX form the participant submitted: whose (from 0), after which mode, its weighted
/// score.
#[derive(Debug, Clone, PartialEq)]
pub struct SubmittedTlx {
    pub participant: u32,
    pub mode: String,
    pub weighted: f64,
}

/// The participant's details as typed in the form (the optional fields may stay empty).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PersonForm {
    pub id: String,
    pub age: String,
    pub gender: String,
    pub handedness: String,
    pub prior_ar_vr: String,
    /// Consent asked and answered (`None`: not yet).
    pub consent: Option<bool>,
}

impl PersonForm {
    /// The details, or what is missing or wrong.
    pub fn info(&self) -> Result<ParticipantInfo, String> {
        let text = |s: &str| Some(s.trim().to_string()).filter(|s| !s.is_empty());
        let age = match text(&self.age) {
            None => None,
            Some(a) => {
                Some(a.parse::<u32>().ok().filter(|a| (1..150).contains(a)).ok_or_else(|| {
                    format!(
                        "the age `{a}` is not a whole number of years: correct it or leave it empty"
                    )
                })?)
            }
        };
        let Some(consent) = self.consent else {
            return Err(
                "consent is not recorded: ask the participant, then choose yes or no".into()
            );
        };
        Ok(ParticipantInfo {
            id: self.id.trim().to_string(),
            age,
            gender: text(&self.gender),
            handedness: text(&self.handedness),
            prior_ar_vr: text(&self.prior_ar_vr),
            consent,
        })
    }
}

/// What the window shows in the runner.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Shown {
    /// The scene between steps (the idle app, or the last trial as it ended).
    Idle,
    /// The calibration walk of the calibration step.
    Walk,
    /// The placement check.
    Check,
    /// A run of a trial step, named as its files.
    Run(String),
}

/// What the researcher asked of the running trial, done when it has stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    Abort,
    Redo,
}

/// A recalibration asked during a trial: the registration dropped, then the new walk solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Recalibration {
    Asked,
    Walking,
}

/// A study session being run in the window.
pub struct StudySession {
    book: Box<dyn SessionBook>,
    pub shown: Shown,
    pub form: TlxForm,
    pub person: PersonForm,
    /// The note being typed for the running or last trial.
    pub note: String,
    /// Go on by itself wherever no one needs to answer: start each trial, accept a solved
    /// calibration, pass the instruction and break screens, skip the placement check. The
    /// participant's details and the TLX still wait for the form.
    pub auto_next: bool,
    /// The last problem (a trial that could not be built, a file that could not be saved).
    pub message: Option<String>,
    /// What just happened (a calibration accepted, a note saved).
    pub notice: Option<String>,
    /// TLX weighted scores submitted in this window.
    pub submitted: Vec<SubmittedTlx>,
    ending: Option<Ending>,
    recalibration: Option<Recalibration>,
    /// The step whose prompt the wearer was last shown.
    prompted: Option<(usize, String)>,
}

impl StudySession {
    /// A session on `book`, and the runner showing the book's idle app (it runs, so that the
    /// headset shows the step's line; its valve stays shut) until a step builds another.
    pub fn open(
        mut book: Box<dyn SessionBook>,
        auto_next: bool,
    ) -> Result<(Self, TrialRunner), String> {
        let app = book.idle_app()?;
        let s = Self {
            book,
            shown: Shown::Idle,
            form: TlxForm::default(),
            person: PersonForm::default(),
            note: String::new(),
            auto_next,
            message: None,
            notice: None,
            submitted: Vec::new(),
            ending: None,
            recalibration: None,
            prompted: None,
        };
        let choice = s.choice();
        Ok((s, TrialRunner::from_app(app, choice)))
    }

    pub fn session(&self) -> &Session {
        self.book.session()
    }

    pub fn destination(&self) -> String {
        self.book.destination()
    }

    pub fn has_headset(&self) -> bool {
        self.book.has_headset()
    }

    /// The step the session is at (`None`: the end).
    pub fn current(&self) -> Option<Step> {
        self.session().current().cloned()
    }

    /// The instruction screen's text, at an instruction step.
    pub fn instruction(&self) -> Option<String> {
        self.book.instruction()
    }

    /// Whether a trial run is under way in the window.
    pub fn running(&self) -> bool {
        matches!(self.shown, Shown::Run(_))
    }

    /// The setup the runner's panel shows for the current step.
    fn choice(&self) -> TrialChoice {
        let s = self.session();
        let number = s.attempts.len() as u32;
        let mut c = TrialChoice {
            participant: 0,
            pattern: s.options.practice_pattern.clone(),
            mode: "manual".into(),
            seed: s.study.seed,
            number,
            driver: Default::default(),
        };
        match s.current() {
            Some(Step::Trial { participant, plan }) => {
                c.participant = *participant;
                if let Some(t) = s.plan.get(*plan) {
                    c.mode = t.mode.clone();
                    c.pattern = t.pattern.clone();
                    c.seed = t.seed;
                }
            }
            Some(Step::Practice { participant, mode, pattern }) => {
                c.participant = *participant;
                c.mode = mode.clone();
                c.pattern = pattern.clone();
            }
            Some(other) => c.participant = other.participant(),
            None => {}
        }
        c
    }

    /// Keeps a failure's message (the panel shows it; a success clears both lines), and
    /// returns the result.
    fn said<T>(&mut self, result: Result<T, String>) -> Result<T, String> {
        match &result {
            Err(e) => self.message = Some(e.clone()),
            Ok(_) => (self.message, self.notice) = (None, None),
        }
        result
    }

    /// Called each frame after the trial's steps: the running trial followed (and saved when
    /// it ends), the calibration walk built and its refusals told to the wearer, and, with
    /// [`Self::auto_next`], the session moved on where no one needs to answer.
    pub fn update(&mut self, runner: &mut TrialRunner) {
        if self.running() {
            let followed = self.book.follow(runner.app.world_mut());
            if let Err(e) = followed {
                self.message = Some(e);
            }
            self.follow_recalibration(runner);
            if runner.phase() == TrialPhase::Finished {
                self.ended(runner);
            }
            return;
        }
        let Some(step) = self.current() else { return };
        match &step {
            // No headset: nothing to walk for; the researcher goes on (or it goes by itself).
            Step::Calibration { .. } if !self.has_headset() && self.auto_next => {
                let _ = self.go_on(true);
            }
            Step::Calibration { .. } if !self.has_headset() => {}
            Step::Calibration { .. } => {
                if self.shown != Shown::Walk {
                    let built = self.book.calibration_app();
                    match self.said(built) {
                        Ok(app) => {
                            let choice = self.choice();
                            runner.show(app, choice);
                            runner.paused = false;
                            self.shown = Shown::Walk;
                            self.prompted = None;
                        }
                        Err(_) => return,
                    }
                }
                self.tell_refusal(runner);
                if self.auto_next && self.solved(runner) {
                    let _ = self.accept(runner);
                }
            }
            Step::Placement { .. } if self.auto_next && self.shown != Shown::Check => {
                let _ = self.go_on(true);
            }
            Step::Instruction { .. } | Step::Break { .. } if self.auto_next => {
                let _ = self.go_on(false);
            }
            s if s.is_trial() && self.auto_next => self.begin(runner),
            _ => {}
        }
        self.prompt(runner);
    }

    /// The wearer's line for the current step, set in the shown app when the step changes
    /// (a trial's app is built with its own).
    fn prompt(&mut self, runner: &mut TrialRunner) {
        let s = self.session();
        let Some(step) = s.current() else { return };
        let text = holospray::domain::session::prompt(step, &s.plan);
        let key = (s.cursor, text);
        if self.prompted.as_ref() != Some(&key) && !self.running() {
            runner.app.world_mut().insert_resource(HeadsetPrompt(Some(key.1.clone())));
            self.prompted = Some(key);
        }
    }

    /// A walk's refusal (which motion is missing) shown to the wearer too, in place of the
    /// calibration's line; the line again once the walk collects.
    fn tell_refusal(&mut self, runner: &mut TrialRunner) {
        let world = runner.app.world_mut();
        let Some(a) = world.get_resource::<WorldAlignment>() else { return };
        let refusal = match &a.status {
            CalibrationStatus::Refused { message, .. } => Some(message.clone()),
            _ => None,
        };
        let shown = world.get_resource::<HeadsetPrompt>().and_then(|p| p.0.clone());
        match refusal {
            Some(m) if shown.as_deref() != Some(m.as_str()) => {
                world.insert_resource(HeadsetPrompt(Some(m)));
            }
            // Collecting again: the step's own line (set anew by `prompt`).
            None if self.prompted.is_some()
                && shown.as_deref() != self.prompted.as_ref().map(|p| p.1.as_str()) =>
            {
                self.prompted = None;
            }
            _ => {}
        }
    }

    /// Whether the shown app's calibration has solved.
    pub fn solved(&self, runner: &TrialRunner) -> bool {
        runner.world().get_resource::<WorldAlignment>().is_some_and(|a| a.t_ho.is_some())
    }

    /// Accepts the shown walk's calibration (at the calibration step, the session goes on).
    pub fn accept(&mut self, runner: &TrialRunner) -> Result<u32, String> {
        let id = self.book.calibrated(runner.world());
        let id = self.said(id)?;
        self.notice = Some(format!("calibration {id} accepted"));
        Ok(id)
    }

    /// The researcher asks for a new walk: the registration in force is dropped at once. In
    /// a trial, the new one is accepted as soon as it solves, and the trials after it record
    /// it.
    pub fn recalibrate(&mut self, runner: &mut TrialRunner) {
        runner.app.world_mut().write_message(Recalibrate);
        if self.running() {
            self.recalibration = Some(Recalibration::Asked);
        }
    }

    fn follow_recalibration(&mut self, runner: &TrialRunner) {
        let solved = self.solved(runner);
        self.recalibration = match self.recalibration {
            Some(Recalibration::Asked) if !solved => Some(Recalibration::Walking),
            Some(Recalibration::Walking) if solved => {
                let _ = self.accept(runner);
                None
            }
            r => r,
        };
    }

    /// Whether a recalibration asked during the trial is still walking.
    pub fn recalibrating(&self) -> bool {
        self.recalibration.is_some()
    }

    /// Runs the placement check (at its step).
    pub fn check(&mut self, runner: &mut TrialRunner) {
        let built = self.book.placement_app();
        if let Ok(app) = self.said(built) {
            let choice = self.choice();
            runner.show(app, choice);
            runner.paused = false;
            self.shown = Shown::Check;
            self.prompted = None;
        }
    }

    /// The placement check is over: its files, then the next step.
    pub fn check_done(&mut self, runner: &mut TrialRunner) -> Result<(), String> {
        let done = self.book.placement_done(runner.app.world_mut());
        let lines = self.said(done)?;
        self.notice = Some(lines.join("; "));
        self.shown = Shown::Idle;
        Ok(())
    }

    /// Goes on from the screen shown (instruction, break, placement; `skipped`: the placement
    /// check or a calibration with no headset, not done).
    pub fn go_on(&mut self, skipped: bool) -> Result<(), String> {
        let r = self.book.next(skipped);
        self.said(r)
    }

    /// The participant's form: saved, and the session goes on.
    pub fn submit_person(&mut self) -> Result<(), String> {
        let info = self.person.info();
        let info = self.said(info)?;
        let r = self.book.participant(info);
        self.said(r)?;
        self.person = PersonForm::default();
        Ok(())
    }

    /// Starts a run of the current trial step.
    pub fn begin(&mut self, runner: &mut TrialRunner) {
        if self.running() || !self.current().is_some_and(|s| s.is_trial()) {
            return;
        }
        let built = self.book.trial_app();
        if let Ok((app, name)) = self.said(built) {
            let choice = self.choice();
            runner.show(app, choice);
            runner.paused = false;
            self.shown = Shown::Run(name);
            self.ending = None;
            self.recalibration = None;
            self.note.clear();
        }
    }

    /// Pauses the running trial, or resumes it.
    pub fn pause_or_resume(&mut self, runner: &mut TrialRunner) {
        if !self.running() {
            return;
        }
        let world = runner.app.world_mut();
        let r =
            if self.session().paused() { self.book.resume(world) } else { self.book.pause(world) };
        let _ = self.said(r);
    }

    /// Stops the running trial; once stopped it is kept as aborted.
    pub fn abort(&mut self, runner: &mut TrialRunner) {
        if self.running() {
            self.ending = Some(Ending::Abort);
            runner.stop();
        }
    }

    /// Stops the running trial and runs it again (the old kept as superseded), or, between
    /// trials, runs the last one again.
    pub fn redo(&mut self, runner: &mut TrialRunner) {
        if self.running() {
            self.ending = Some(Ending::Redo);
            runner.stop();
        } else {
            let r = self.book.redo(None);
            if self.said(r).is_ok() {
                self.notice = Some("the last trial will be run again".into());
            }
        }
    }

    /// What was asked of the running trial, until it has stopped.
    pub fn ending(&self) -> Option<Ending> {
        self.ending
    }

    /// Saves the note being typed on the running or last trial.
    pub fn save_note(&mut self) -> Result<(), String> {
        let text = self.note.trim().to_string();
        if text.is_empty() {
            return self.said(Err("the note is empty".into()));
        }
        let r = self.book.note(&text);
        self.said(r)?;
        self.note.clear();
        self.notice = Some(format!("note saved: {text}"));
        Ok(())
    }

    /// The running trial has stopped: kept as finished, aborted or superseded.
    fn ended(&mut self, runner: &mut TrialRunner) {
        let world = runner.world();
        // Stopped as the operator some other way (the window's stop): an abort.
        let by_operator = world.resource::<TrialState>().stop_reason == Some(StopReason::Operator);
        let r = match self.ending.take() {
            Some(Ending::Redo) => self.book.redo(Some(world)),
            Some(Ending::Abort) => self.book.trial_ended(world, true),
            None => self.book.trial_ended(world, by_operator),
        };
        if let Err(e) = r {
            self.message = Some(format!("the trial's results were not saved: {e}"));
        }
        self.shown = Shown::Idle;
        self.recalibration = None;
        self.prompted = None;
    }

    /// Submits the form: scored, saved, and the session goes on. A form not filled in is
    /// refused with what is missing, and stays.
    pub fn submit(&mut self) -> Result<TlxScore, String> {
        let Some(Step::Tlx { participant, mode }) = self.current() else {
            return self.said(Err("there is no questionnaire to submit now".into()));
        };
        let scored = self.form.score();
        let (_, choices) = self.said(scored)?;
        let r = self.book.tlx(self.form.ratings, &choices);
        let score = self.said(r)?;
        self.submitted.push(SubmittedTlx { participant, mode, weighted: score.weighted });
        self.form = TlxForm::default();
        Ok(score)
    }

    /// The window is closing and the runner has closed the shown app (a trial stopped as the
    /// operator, its recording closed). A trial under way is left as the session saved it,
    /// running: resuming the session marks it interrupted, replays its recording for its row,
    /// and runs it again. What to tell the researcher, if anything.
    pub fn closing(&self) -> Option<String> {
        match &self.shown {
            Shown::Run(name) => Some(format!(
                "the trial {name} was under way: resume the session (--resume) to keep it as \
                 interrupted and run it again"
            )),
            _ => None,
        }
    }
}

/// The window's system: moves the session on after the frame's steps.
pub(crate) fn update(
    session: Option<bevy::prelude::NonSendMut<StudySession>>,
    mut runner: bevy::prelude::NonSendMut<TrialRunner>,
) {
    if let Some(mut s) = session {
        s.update(&mut runner);
    }
}

/// The study session's systems: the session moved on as its trials go.
pub(crate) fn plugin(app: &mut bevy::app::App) {
    use bevy::prelude::*;
    app.add_systems(Update, update.in_set(crate::shared::MirrorSystems::Session));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_form_scores_only_when_every_pair_is_answered() {
        let mut form = TlxForm::default();
        assert_eq!(form.missing(), 15);
        let e = form.score().unwrap_err();
        assert!(e.contains("15 of the 15"), "{e}");
        // Everyone picks the pair's second subscale: frustration wins all its five pairs.
        for (k, (_, b)) in tlx::pairs().iter().enumerate() {
            form.choices[k] = Some(*b);
        }
        form.ratings = [10.0, 20.0, 30.0, 40.0, 50.0, 60.0];
        let (score, choices) = form.score().unwrap();
        assert_eq!(choices.len(), 15);
        // Weights: the j-th subscale is second in j pairs → 0, 1, 2, 3, 4, 5.
        assert_eq!(score.weights, [0, 1, 2, 3, 4, 5]);
        let expected = (20.0 + 2.0 * 30.0 + 3.0 * 40.0 + 4.0 * 50.0 + 5.0 * 60.0) / 15.0;
        assert!((score.weighted - expected).abs() < 1e-12);
        form.ratings[0] = 120.0;
        assert!(form.score().unwrap_err().contains("mental_demand"));
    }
}
