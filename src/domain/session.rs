//! A study session with people, step by step (seed §V), as pure logic: the steps a plan of
//! trials makes, where the session is, what each step and each run of a trial came to, and the
//! session as `session.json`, so that a crashed or closed session resumes at its next unfinished
//! step. No Bevy types, no files: the caller runs the trials, shows the screens, writes the
//! files (atomically) and gives the times.
//!
//! Per participant the steps are: the participant's details and consent; the headset's fitting
//! and calibration; the placement check (offered: it may be skipped); then per mode, in the
//! plan's order, an instruction screen, an unscored practice trial, the mode's scored trials,
//! the NASA-TLX and a break; then the next participant, or the end. A participant who does not
//! consent has the rest of their steps skipped.
//!
//! Each run of a trial step is an [`Attempt`], kept whatever became of it: finished, aborted
//! (with its stop reason), superseded by a redo, or interrupted (the session ended while it
//! ran, and it runs again on resume). Each attempt says which calibration was in force when it
//! began ([`Calibration::id`]).

use serde::{Deserialize, Serialize};

/// The format of `session.json` this code reads and writes.
pub const SESSION_VERSION: u32 = 1;

/// One scored trial of the plan (`holospray study`'s plan).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedTrial {
    /// From 0.
    pub participant: u32,
    pub mode: String,
    pub pattern: String,
    /// From 1: the pattern's place in the mode's block.
    pub round: u32,
    pub seed: u64,
}

/// Which study a session belongs to: a folder of another is refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyId {
    pub seed: u64,
    pub participants: u32,
    /// The modes, in the plan's first participant's order.
    pub modes: Vec<String>,
}

/// One step of the session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Step {
    /// The participant's id, optional demographics and consent.
    Participant { participant: u32 },
    /// Fitting the headset and the calibration walk.
    Calibration { participant: u32 },
    /// The placement check of the calibration: offered, may be skipped.
    Placement { participant: u32 },
    /// What the mode does and how much coverage counts as done.
    Instruction { participant: u32, mode: String },
    /// An unscored trial of the mode on the practice pattern.
    Practice { participant: u32, mode: String, pattern: String },
    /// A scored trial: `plan` indexes [`Session::plan`].
    Trial { participant: u32, plan: usize },
    /// The NASA-TLX for the mode just done.
    Tlx { participant: u32, mode: String },
    /// A rest before the next mode or participant.
    Break { participant: u32 },
}

impl Step {
    /// Whose step it is (from 0).
    #[must_use]
    pub fn participant(&self) -> u32 {
        match self {
            Step::Participant { participant }
            | Step::Calibration { participant }
            | Step::Placement { participant }
            | Step::Instruction { participant, .. }
            | Step::Practice { participant, .. }
            | Step::Trial { participant, .. }
            | Step::Tlx { participant, .. }
            | Step::Break { participant } => *participant,
        }
    }

    /// Whether the step runs a trial.
    #[must_use]
    pub fn is_trial(&self) -> bool {
        matches!(self, Step::Practice { .. } | Step::Trial { .. })
    }
}

/// Where a step stands; times are the caller's clock (seconds, wall time).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum StepState {
    Pending,
    Active { since: f64 },
    Done { started: f64, ended: f64 },
    Skipped { at: f64 },
}

/// What became of a run of a trial step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AttemptStatus {
    /// Under way.
    Running,
    /// Ran to its end.
    Finished,
    /// Stopped by the researcher; kept with its stop reason.
    Aborted,
    /// Replaced by a redo.
    Superseded,
    /// The session ended while it ran (a crash, a closed window): run again on resume.
    Interrupted,
}

/// One run of a trial step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attempt {
    /// Index into [`Session::steps`].
    pub step: usize,
    /// From 1: the runs of this step so far.
    pub number: u32,
    /// The caller's name for its files (the recording's stem).
    pub name: String,
    pub status: AttemptStatus,
    /// The calibration in force when it began (its [`Calibration::id`]).
    pub calibration: Option<u32>,
    pub note: String,
    pub started: f64,
    pub ended: Option<f64>,
    /// Seconds spent paused.
    pub paused_s: f64,
    /// Paused since (while paused).
    pub paused_since: Option<f64>,
    /// Times paused.
    pub pauses: u32,
    /// What the caller keeps of the run's results (holospray: its metrics and the simulated
    /// participant's traits), kept as given so that a resumed session writes them unchanged.
    #[serde(default)]
    pub results: Option<serde_json::Value>,
}

/// A NASA-TLX form as submitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Form {
    pub participant: u32,
    pub mode: String,
    /// Per subscale, in [`crate::domain::tlx::Subscale::ALL`] order, 0–100.
    pub ratings: [f64; 6],
    /// The subscale chosen of each of the 15 pairs, by key, in [`crate::domain::tlx::pairs`]
    /// order.
    pub choices: Vec<String>,
    pub at: f64,
}

/// A calibration accepted during the session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// From 1, in the order accepted.
    pub id: u32,
    pub participant: u32,
    pub at: f64,
    pub pairs: usize,
    pub residual_mm: f64,
    pub residual_mrad: f64,
}

/// A participant's details, as entered.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ParticipantInfo {
    /// The lab's id for the person (not their name).
    pub id: String,
    pub age: Option<u32>,
    pub gender: Option<String>,
    pub handedness: Option<String>,
    /// Prior use of AR or VR, as the person put it.
    pub prior_ar_vr: Option<String>,
    pub consent: bool,
}

/// A participant's details and when consent was recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParticipantRecord {
    pub participant: u32,
    pub info: ParticipantInfo,
    pub consent_at: f64,
}

/// How the steps are made from the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionOptions {
    /// The practice trials' pattern.
    pub practice_pattern: String,
    /// Offer the placement check after each calibration.
    pub placement: bool,
    /// The share of the target area the instruction says counts as done (the seed's §V-B
    /// puts both the nervous manual users and the perfectionist assisted ones down to
    /// nobody saying it).
    #[serde(default = "default_done_coverage")]
    pub done_coverage: f64,
}

fn default_done_coverage() -> f64 {
    DONE_COVERAGE
}

/// The share of the target area a trial is done at, as the instruction says by default.
pub const DONE_COVERAGE: f64 = 0.9;

/// The instruction screen of `mode`: what it does, and when a trial counts as done.
#[must_use]
pub fn instruction(mode: &str, done_coverage: f64) -> String {
    let what = match mode {
        "manual" => {
            "Manual: the valve opens while you hold the trigger, and only then. Where the \
             liquid goes, and how much, is up to you."
        }
        "semi_auto" => {
            "Semi-automatic: hold the trigger while you sweep. The robot opens the valve only \
             where the spray would land on a target that still needs liquid, and shuts it \
             elsewhere."
        }
        "auto" => {
            "Automatic: hold the trigger and bring the robot near the targets. The robot opens \
             the valve and moves the nozzle along its rail toward the targets that still need \
             liquid."
        }
        _ => "Hold the trigger while you spray; this mode decides with you when the valve opens.",
    };
    format!(
        "{what}\n\nThe targets turn from blue to green as they fill, and red when they get too \
         much. A trial is done when about {:.0} % of the target area is green: there is no need \
         to make every spot perfect, and more liquid on green does not help. Say \"done\" when \
         you get there. The first trial of each mode is practice and is not scored.",
        done_coverage * 100.0
    )
}

/// What the person wearing the headset is asked to do at `step`, in a line.
#[must_use]
pub fn prompt(step: &Step, plan: &[PlannedTrial]) -> String {
    let mode = mode_name;
    match step {
        Step::Participant { .. } => "Welcome: the researcher is setting up.".into(),
        Step::Calibration { .. } => {
            "Calibrating: walk about and turn your head slowly, up, down and sideways.".into()
        }
        Step::Placement { .. } => {
            "Place the cube where its hologram is, then hold it still.".into()
        }
        Step::Instruction { mode: m, .. } => {
            format!("Next: {}. Listen to the researcher.", mode(m))
        }
        Step::Practice { mode: m, .. } => format!("Practice, {}: not scored.", mode(m)),
        Step::Trial { plan: k, .. } => {
            let (n, of) = trial_position(step, plan).unwrap_or((0, 0));
            let m = plan.get(*k).map_or(String::new(), |t| mode(&t.mode));
            format!("Trial {n} of {of}, {m}.")
        }
        Step::Tlx { .. } => "Answer the questions about the mode you just used.".into(),
        Step::Break { .. } => "Break: rest for a moment.".into(),
    }
}

/// A mode's name for the person: `semi_auto` is "semi-automatic", `auto` "automatic"; a mode
/// of a third party's by its own name.
#[must_use]
pub fn mode_name(mode: &str) -> String {
    match mode {
        "manual" => "manual".into(),
        "semi_auto" => "semi-automatic".into(),
        "auto" => "automatic".into(),
        other => other.into(),
    }
}

/// A scored trial's place among its participant's: `(number from 1, of)`; `None` off a trial.
#[must_use]
pub fn trial_position(step: &Step, plan: &[PlannedTrial]) -> Option<(usize, usize)> {
    let Step::Trial { participant, plan: k } = step else { return None };
    let mine: Vec<usize> =
        (0..plan.len()).filter(|&i| plan[i].participant == *participant).collect();
    let n = mine.iter().position(|&i| i == *k)? + 1;
    Some((n, mine.len()))
}

/// Where the headset's calibration stands, for the status line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Calibrating {
    /// Not calibrating: no walk under way (registered, or no headset to register).
    No,
    /// Collecting pairs for the solve.
    Collecting { pairs: usize, target: usize },
    /// The last walk was refused; collecting again.
    Refused,
    /// A registration restored from the headset's anchor is being checked.
    Checking,
}

/// What the status line is made of.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusFacts<'a> {
    /// The assistance mode's name (`manual`, `semi_auto`, `auto`, a third party's).
    pub mode: &'a str,
    /// The trial's place in its session ([`trial_position`]), when it is a session's.
    pub trial: Option<(usize, usize)>,
    pub calibrating: Calibrating,
    pub paused: bool,
    /// The robot or the mannequin is not tracked now.
    pub tracking_lost: bool,
    /// Spraying has stopped.
    pub over: bool,
}

/// The short status line the headset shows in view, the most pressing first: tracking lost,
/// paused, over, calibrating, else the trial and its mode.
///
/// ```
/// use holospray::domain::session::{status_line, Calibrating, StatusFacts};
/// let mut f = StatusFacts { mode: "semi_auto", trial: Some((3, 9)), calibrating: Calibrating::No,
///                           paused: false, tracking_lost: false, over: false };
/// assert_eq!(status_line(&f), "trial 3 of 9, semi-automatic");
/// f.calibrating = Calibrating::Collecting { pairs: 120, target: 500 };
/// assert_eq!(status_line(&f), "calibrating: walk and turn your head (120 of 500)");
/// f.paused = true;
/// assert_eq!(status_line(&f), "paused");
/// f.tracking_lost = true;
/// assert_eq!(status_line(&f), "tracking lost: hold still");
/// ```
#[must_use]
pub fn status_line(f: &StatusFacts) -> String {
    if f.tracking_lost {
        return "tracking lost: hold still".into();
    }
    if f.paused {
        return "paused".into();
    }
    if f.over {
        return "trial over".into();
    }
    match f.calibrating {
        Calibrating::Collecting { pairs, target } => {
            return format!("calibrating: walk and turn your head ({pairs} of {target})");
        }
        Calibrating::Refused => {
            return "calibrating: walk and turn your head more".into();
        }
        Calibrating::Checking => {
            return "calibrating: checking the last registration, look about".into();
        }
        Calibrating::No => {}
    }
    match f.trial {
        Some((n, of)) => format!("trial {n} of {of}, {}", mode_name(f.mode)),
        None => mode_name(f.mode),
    }
}

/// What went wrong: a step that is not the current one, a bad file.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionError(pub String);

impl std::fmt::Display for SessionError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for SessionError {}

fn err<T>(s: impl Into<String>) -> Result<T, SessionError> {
    Err(SessionError(s.into()))
}

/// The session: its plan, its steps and where it is, and what each came to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Session {
    pub version: u32,
    pub study: StudyId,
    pub options: SessionOptions,
    pub plan: Vec<PlannedTrial>,
    pub steps: Vec<Step>,
    pub states: Vec<StepState>,
    /// The first step not done or skipped (`steps.len()`: the end).
    pub cursor: usize,
    pub attempts: Vec<Attempt>,
    pub participants: Vec<ParticipantRecord>,
    pub calibrations: Vec<Calibration>,
    /// The NASA-TLX forms submitted, in order.
    #[serde(default)]
    pub forms: Vec<Form>,
}

/// The steps of `plan`: per participant, their details, calibration, the placement check when
/// offered, then per mode (in the plan's order) instruction, practice, the scored trials, the
/// TLX and a break.
#[must_use]
pub fn steps_of(plan: &[PlannedTrial], options: &SessionOptions) -> Vec<Step> {
    let mut steps = Vec::new();
    let mut k = 0;
    while k < plan.len() {
        let participant = plan[k].participant;
        steps.push(Step::Participant { participant });
        steps.push(Step::Calibration { participant });
        if options.placement {
            steps.push(Step::Placement { participant });
        }
        while k < plan.len() && plan[k].participant == participant {
            let mode = plan[k].mode.clone();
            steps.push(Step::Instruction { participant, mode: mode.clone() });
            steps.push(Step::Practice {
                participant,
                mode: mode.clone(),
                pattern: options.practice_pattern.clone(),
            });
            while k < plan.len() && plan[k].participant == participant && plan[k].mode == mode {
                steps.push(Step::Trial { participant, plan: k });
                k += 1;
            }
            steps.push(Step::Tlx { participant, mode });
            steps.push(Step::Break { participant });
        }
    }
    steps
}

impl Session {
    /// A new session of `plan`, nothing done.
    #[must_use]
    pub fn new(study: StudyId, plan: Vec<PlannedTrial>, options: SessionOptions) -> Self {
        let steps = steps_of(&plan, &options);
        let states = vec![StepState::Pending; steps.len()];
        Self {
            version: SESSION_VERSION,
            study,
            options,
            plan,
            steps,
            states,
            cursor: 0,
            attempts: Vec::new(),
            participants: Vec::new(),
            calibrations: Vec::new(),
            forms: Vec::new(),
        }
    }

    /// The step the session is at (`None`: the end).
    #[must_use]
    pub fn current(&self) -> Option<&Step> {
        self.steps.get(self.cursor)
    }

    /// Whether every step is done or skipped.
    #[must_use]
    pub fn is_done(&self) -> bool {
        self.cursor >= self.steps.len()
    }

    /// The attempt under way, if any (index into [`Self::attempts`]).
    #[must_use]
    pub fn running(&self) -> Option<usize> {
        self.attempts.iter().rposition(|a| a.status == AttemptStatus::Running)
    }

    /// The calibration in force (the last accepted).
    #[must_use]
    pub fn calibration(&self) -> Option<&Calibration> {
        self.calibrations.last()
    }

    fn current_is(&self, what: &str, ok: impl Fn(&Step) -> bool) -> Result<usize, SessionError> {
        match self.current() {
            Some(s) if ok(s) => Ok(self.cursor),
            Some(s) => err(format!("the session is at {}, not at {what}", describe(s))),
            None => err(format!("the session is over: there is no {what} to do")),
        }
    }

    /// Marks the current step begun at `now` (a step already begun keeps its time).
    pub fn enter(&mut self, now: f64) {
        if let Some(s) = self.states.get_mut(self.cursor)
            && *s == StepState::Pending
        {
            *s = StepState::Active { since: now };
        }
    }

    fn finish_step(&mut self, now: f64) {
        let i = self.cursor;
        let started = match self.states[i] {
            StepState::Active { since } => since,
            _ => now,
        };
        self.states[i] = StepState::Done { started, ended: now };
        self.cursor += 1;
        self.enter(now);
    }

    /// The participant's details at their first step. Without consent the rest of their steps
    /// are skipped and the session goes on to the next participant.
    pub fn participant(&mut self, info: ParticipantInfo, now: f64) -> Result<(), SessionError> {
        let i =
            self.current_is("a participant's details", |s| matches!(s, Step::Participant { .. }))?;
        let participant = self.steps[i].participant();
        if info.id.trim().is_empty() {
            return err("the participant's id is empty: give the lab's id for this person");
        }
        if let Some(other) =
            self.participants.iter().find(|p| p.info.id == info.id && p.participant != participant)
        {
            return err(format!(
                "the id {} is already participant {}'s: give this person their own id",
                info.id,
                other.participant + 1
            ));
        }
        let consent = info.consent;
        self.participants.retain(|p| p.participant != participant);
        self.participants.push(ParticipantRecord { participant, info, consent_at: now });
        self.finish_step(now);
        if !consent {
            while self.current().is_some_and(|s| s.participant() == participant) {
                self.states[self.cursor] = StepState::Skipped { at: now };
                self.cursor += 1;
            }
            self.enter(now);
        }
        Ok(())
    }

    /// A calibration accepted: at the calibration step it moves the session on; at any other
    /// time (a recalibration) it only becomes the one in force. Returns its id.
    pub fn calibrated(
        &mut self,
        pairs: usize,
        residual_mm: f64,
        residual_mrad: f64,
        now: f64,
    ) -> u32 {
        let id = self.calibrations.len() as u32 + 1;
        let participant = self.current().map_or(0, Step::participant);
        self.calibrations.push(Calibration {
            id,
            participant,
            at: now,
            pairs,
            residual_mm,
            residual_mrad,
        });
        if matches!(self.current(), Some(Step::Calibration { .. })) {
            self.finish_step(now);
        }
        id
    }

    /// Goes on from a screen (instruction, break) or the placement check (done or skipped),
    /// or skips the calibration (a session with no headset to calibrate).
    pub fn next(&mut self, skipped: bool, now: f64) -> Result<(), SessionError> {
        self.current_is("a screen to go on from", |s| {
            matches!(s, Step::Instruction { .. } | Step::Break { .. } | Step::Placement { .. })
                || (skipped && matches!(s, Step::Calibration { .. }))
        })?;
        if skipped {
            self.states[self.cursor] = StepState::Skipped { at: now };
            self.cursor += 1;
            self.enter(now);
        } else {
            self.finish_step(now);
        }
        Ok(())
    }

    /// Begins a run of the current trial step, named `name` (its files). Returns the
    /// attempt's index.
    pub fn begin_trial(&mut self, name: &str, now: f64) -> Result<usize, SessionError> {
        let i = self.current_is("a trial", Step::is_trial)?;
        if let Some(r) = self.running() {
            return err(format!(
                "{} is still running: finish, abort or redo it first",
                self.attempts[r].name
            ));
        }
        self.enter(now);
        let number = self.attempts.iter().filter(|a| a.step == i).count() as u32 + 1;
        self.attempts.push(Attempt {
            step: i,
            number,
            name: name.to_string(),
            status: AttemptStatus::Running,
            calibration: self.calibration().map(|c| c.id),
            note: String::new(),
            started: now,
            ended: None,
            paused_s: 0.0,
            paused_since: None,
            pauses: 0,
            results: None,
        });
        Ok(self.attempts.len() - 1)
    }

    fn end_running(&mut self, status: AttemptStatus, now: f64) -> Result<usize, SessionError> {
        let Some(r) = self.running() else { return err("no trial is running") };
        let a = &mut self.attempts[r];
        if let Some(since) = a.paused_since.take() {
            a.paused_s += now - since;
        }
        a.status = status;
        a.ended = Some(now);
        Ok(r)
    }

    /// The running trial reached its end: its step is done.
    pub fn trial_finished(&mut self, now: f64) -> Result<(), SessionError> {
        self.end_running(AttemptStatus::Finished, now)?;
        self.finish_step(now);
        Ok(())
    }

    /// The researcher stopped the running trial: kept as aborted, its step done.
    pub fn abort(&mut self, now: f64) -> Result<(), SessionError> {
        self.end_running(AttemptStatus::Aborted, now)?;
        self.finish_step(now);
        Ok(())
    }

    /// Runs a trial again: the running one, or the last one run (while nothing after it has
    /// begun), is kept as superseded and its step is the current one again. Returns the step.
    pub fn redo(&mut self, now: f64) -> Result<usize, SessionError> {
        if self.running().is_some() {
            let r = self.end_running(AttemptStatus::Superseded, now)?;
            return Ok(self.attempts[r].step);
        }
        let Some(last) = self.attempts.iter().rposition(|a| a.status != AttemptStatus::Superseded)
        else {
            return err("no trial has been run yet: there is nothing to redo");
        };
        let step = self.attempts[last].step;
        // Only the steps between it and the cursor may be screens not yet begun.
        let later_done = (step + 1..self.cursor.min(self.steps.len())).any(|k| {
            matches!(self.states[k], StepState::Done { .. })
                && !matches!(self.steps[k], Step::Break { .. } | Step::Instruction { .. })
        });
        if later_done {
            return err(format!(
                "{} can no longer be redone: the session has gone on past it",
                self.attempts[last].name
            ));
        }
        self.attempts[last].status = AttemptStatus::Superseded;
        self.attempts[last].ended.get_or_insert(now);
        for k in step..self.cursor.min(self.steps.len()) {
            self.states[k] = StepState::Pending;
        }
        self.cursor = step;
        self.enter(now);
        Ok(step)
    }

    /// Pauses the running trial (the caller shuts the valve and stops the trial clock).
    pub fn pause(&mut self, now: f64) -> Result<(), SessionError> {
        let Some(r) = self.running() else { return err("no trial is running to pause") };
        let a = &mut self.attempts[r];
        if a.paused_since.is_some() {
            return err(format!("{} is already paused", a.name));
        }
        a.paused_since = Some(now);
        a.pauses += 1;
        Ok(())
    }

    /// Resumes the paused trial.
    pub fn resume(&mut self, now: f64) -> Result<(), SessionError> {
        let Some(r) = self.running() else { return err("no trial is running to resume") };
        let a = &mut self.attempts[r];
        let Some(since) = a.paused_since.take() else {
            return err(format!("{} is not paused", a.name));
        };
        a.paused_s += now - since;
        Ok(())
    }

    /// Whether the running trial is paused.
    #[must_use]
    pub fn paused(&self) -> bool {
        self.running().is_some_and(|r| self.attempts[r].paused_since.is_some())
    }

    /// A note on the running trial, or the last one run (appended, one line each).
    pub fn note(&mut self, text: &str) -> Result<(), SessionError> {
        let Some(a) = self.attempts.last_mut() else {
            return err("no trial has been run yet: there is nothing to note on");
        };
        let text = text.trim().replace(['\n', '\r'], " ");
        if !a.note.is_empty() {
            a.note.push_str("; ");
        }
        a.note.push_str(&text);
        Ok(())
    }

    /// The TLX for the mode just done was submitted (`ratings` and `choices` as [`Form`] has
    /// them; the caller has scored them).
    pub fn tlx_submitted(
        &mut self,
        ratings: [f64; 6],
        choices: Vec<String>,
        now: f64,
    ) -> Result<(), SessionError> {
        let i = self.current_is("the NASA-TLX", |s| matches!(s, Step::Tlx { .. }))?;
        let Step::Tlx { participant, mode } = self.steps[i].clone() else {
            return err("the session is not at a NASA-TLX");
        };
        self.forms.retain(|f| !(f.participant == participant && f.mode == mode));
        self.forms.push(Form { participant, mode, ratings, choices, at: now });
        self.finish_step(now);
        Ok(())
    }

    /// Keeps `results` with attempt `attempt` (see [`Attempt::results`]).
    pub fn set_results(
        &mut self,
        attempt: usize,
        results: serde_json::Value,
    ) -> Result<(), SessionError> {
        let Some(a) = self.attempts.get_mut(attempt) else {
            return err(format!("there is no attempt {attempt}"));
        };
        a.results = Some(results);
        Ok(())
    }

    /// After a crash or a closed window: a trial that was running is marked interrupted (its
    /// step runs again), a paused one too. Returns the names of the interrupted attempts.
    pub fn recover(&mut self, now: f64) -> Vec<String> {
        let mut names = Vec::new();
        while let Some(r) = self.running() {
            let a = &mut self.attempts[r];
            a.status = AttemptStatus::Interrupted;
            a.ended.get_or_insert(now);
            if let Some(since) = a.paused_since.take() {
                a.paused_s += now - since;
            }
            names.push(a.name.clone());
        }
        names
    }

    /// The attempts that count, with their steps: finished or aborted scored trials (not
    /// practice, not superseded, not interrupted), in session order.
    pub fn scored(&self) -> impl Iterator<Item = (&Attempt, usize)> {
        self.attempts.iter().filter_map(|a| match self.steps[a.step] {
            Step::Trial { plan, .. }
                if matches!(a.status, AttemptStatus::Finished | AttemptStatus::Aborted) =>
            {
                Some((a, plan))
            }
            _ => None,
        })
    }

    /// The session as `session.json`.
    #[must_use]
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// A session read back from `session.json`, checked to be of `study` and of this format.
    pub fn from_json(text: &str, study: &StudyId) -> Result<Self, SessionError> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| {
            SessionError(format!(
                "session.json is not a holospray session ({e}): is this the right folder?"
            ))
        })?;
        let version = value.get("version").and_then(serde_json::Value::as_u64);
        if version != Some(SESSION_VERSION as u64) {
            return err(format!(
                "session.json is of session format {}, and this holospray reads format \
                 {SESSION_VERSION}: continue it with the holospray that started it, or start \
                 the study in a new folder",
                version.map_or("unknown".to_string(), |v| v.to_string())
            ));
        }
        let s: Session = serde_json::from_value(value)
            .map_err(|e| SessionError(format!("session.json is damaged: {e}")))?;
        if s.study != *study {
            return err(format!(
                "this folder holds another study's session (seed {}, {} participants, modes \
                 {}): give the same --seed and participant count to continue it, or another \
                 --out for this one",
                s.study.seed,
                s.study.participants,
                s.study.modes.join(", ")
            ));
        }
        if s.states.len() != s.steps.len() || s.cursor > s.steps.len() {
            return err("session.json is damaged: its steps and their states do not match");
        }
        Ok(s)
    }

    /// `participants.csv`: one row per participant entered.
    #[must_use]
    pub fn participants_csv(&self) -> String {
        let mut s =
            String::from("participant,id,age,gender,handedness,prior_ar_vr,consent,consent_time\n");
        let mut rows: Vec<&ParticipantRecord> = self.participants.iter().collect();
        rows.sort_by_key(|p| p.participant);
        for p in rows {
            let i = &p.info;
            let text = |v: &Option<String>| csv_field(v.as_deref().unwrap_or(""));
            s += &format!(
                "{},{},{},{},{},{},{},{}\n",
                p.participant + 1,
                csv_field(&i.id),
                i.age.map_or(String::new(), |a| a.to_string()),
                text(&i.gender),
                text(&i.handedness),
                text(&i.prior_ar_vr),
                if i.consent { "yes" } else { "no" },
                p.consent_at
            );
        }
        s
    }
}

/// A CSV field: quoted when it holds a comma, a quote or a line break.
#[must_use]
pub fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// A step in words, for messages and the screens.
#[must_use]
pub fn describe(step: &Step) -> String {
    match step {
        Step::Participant { participant } => format!("participant {}'s details", participant + 1),
        Step::Calibration { participant } => {
            format!("participant {}'s calibration", participant + 1)
        }
        Step::Placement { participant } => {
            format!("participant {}'s placement check", participant + 1)
        }
        Step::Instruction { participant, mode } => {
            format!("participant {}'s instructions for {mode}", participant + 1)
        }
        Step::Practice { participant, mode, .. } => {
            format!("participant {}'s practice trial in {mode}", participant + 1)
        }
        Step::Trial { participant, plan } => {
            format!("participant {}'s scored trial {}", participant + 1, plan + 1)
        }
        Step::Tlx { participant, mode } => {
            format!("participant {}'s NASA-TLX for {mode}", participant + 1)
        }
        Step::Break { participant } => format!("participant {}'s break", participant + 1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(participants: u32) -> Vec<PlannedTrial> {
        let mut v = Vec::new();
        for p in 0..participants {
            let modes = ["manual", "semi_auto", "auto"];
            for k in 0..3 {
                let mode = modes[(p as usize + k) % 3];
                for (r, pattern) in ["area", "strips", "islands"].iter().enumerate() {
                    v.push(PlannedTrial {
                        participant: p,
                        mode: mode.into(),
                        pattern: pattern.to_string(),
                        round: r as u32 + 1,
                        seed: 100 + v.len() as u64,
                    });
                }
            }
        }
        v
    }

    fn study(participants: u32) -> StudyId {
        StudyId {
            seed: 7,
            participants,
            modes: vec!["manual".into(), "semi_auto".into(), "auto".into()],
        }
    }

    fn session(participants: u32) -> Session {
        let options = SessionOptions {
            practice_pattern: "practice".into(),
            placement: true,
            done_coverage: DONE_COVERAGE,
        };
        Session::new(study(participants), plan(participants), options)
    }

    fn who(id: &str, consent: bool) -> ParticipantInfo {
        ParticipantInfo { id: id.into(), consent, ..Default::default() }
    }

    /// Runs the current trial step to its end.
    fn run_trial(s: &mut Session, now: &mut f64) {
        let name = format!("t{}", s.attempts.len() + 1);
        s.begin_trial(&name, *now).unwrap();
        *now += 60.0;
        s.trial_finished(*now).unwrap();
    }

    #[test]
    fn the_wearer_is_told_the_trial_and_the_instruction_says_when_it_is_done() {
        let p = plan(2);
        // Participant 2's fourth trial (0-based plan index 9 + 3).
        let step = Step::Trial { participant: 1, plan: 12 };
        assert_eq!(prompt(&step, &p), format!("Trial 4 of 9, {}.", "automatic"));
        let text = instruction("semi_auto", 0.8);
        assert!(text.starts_with("Semi-automatic") && text.contains("about 80 % of the"), "{text}");
        assert!(instruction("my_mode", 0.9).contains("90 %"));
    }

    #[test]
    fn the_steps_of_a_participant_are_the_seeds_session() {
        let s = session(1);
        // details, calibration, placement, then per mode: instruction, practice, 3 trials,
        // TLX, break.
        assert_eq!(s.steps.len(), 3 + 3 * 7);
        assert_eq!(s.steps[0], Step::Participant { participant: 0 });
        assert_eq!(s.steps[3], Step::Instruction { participant: 0, mode: "manual".into() });
        assert!(matches!(s.steps[4], Step::Practice { ref pattern, .. } if pattern == "practice"));
        assert_eq!(s.steps[5], Step::Trial { participant: 0, plan: 0 });
        assert_eq!(s.steps[8], Step::Tlx { participant: 0, mode: "manual".into() });
        let scored = s.steps.iter().filter(|x| matches!(x, Step::Trial { .. })).count();
        assert_eq!(scored, 9);
        let no_check = steps_of(
            &plan(1),
            &SessionOptions {
                practice_pattern: "practice".into(),
                placement: false,
                done_coverage: DONE_COVERAGE,
            },
        );
        assert_eq!(no_check.len(), s.steps.len() - 1);
    }

    #[test]
    fn a_whole_participant_with_a_pause_a_redo_and_a_recalibration() {
        let mut s = session(2);
        let mut now = 1000.0;
        s.enter(now);
        assert!(s.begin_trial("x", now).unwrap_err().0.contains("participant 1's details"));
        s.participant(who("P-01", true), now).unwrap();
        assert_eq!(s.calibrated(500, 1.2, 0.9, now), 1);
        s.next(true, now).unwrap(); // the placement check skipped
        for mode in 0..3 {
            s.next(false, now).unwrap(); // instruction
            run_trial(&mut s, &mut now); // practice
            for trial in 0..3 {
                if mode == 0 && trial == 1 {
                    let a = s.begin_trial("paused", now).unwrap();
                    s.pause(now + 10.0).unwrap();
                    assert!(s.paused());
                    assert!(s.pause(now + 11.0).is_err());
                    s.resume(now + 25.0).unwrap();
                    s.note("sneezed").unwrap();
                    s.trial_finished(now + 60.0).unwrap();
                    assert_eq!(s.attempts[a].paused_s, 15.0);
                    assert_eq!(s.attempts[a].pauses, 1);
                    // Redone: the old run kept as superseded, the step current again.
                    let step = s.redo(now + 61.0).unwrap();
                    assert_eq!(s.attempts[a].status, AttemptStatus::Superseded);
                    assert_eq!(s.cursor, step);
                    now += 70.0;
                }
                if mode == 1 && trial == 0 {
                    // A recalibration between trials: the next trial uses it.
                    assert_eq!(s.calibrated(480, 1.0, 0.8, now), 2);
                }
                run_trial(&mut s, &mut now);
            }
            s.tlx_submitted([50.0; 6], Vec::new(), now).unwrap();
            s.next(false, now).unwrap(); // break
        }
        assert_eq!(s.current(), Some(&Step::Participant { participant: 1 }));
        let scored: Vec<_> = s.scored().collect();
        assert_eq!(scored.len(), 9);
        assert_eq!(scored.iter().map(|(_, p)| *p).collect::<Vec<_>>(), (0..9).collect::<Vec<_>>());
        // Trials of the first mode used calibration 1, those after the recalibration 2.
        assert_eq!(scored[0].0.calibration, Some(1));
        assert_eq!(scored[3].0.calibration, Some(2));
        let superseded = s.attempts.iter().filter(|a| a.status == AttemptStatus::Superseded);
        assert_eq!(superseded.count(), 1);
        let practice =
            s.attempts.iter().filter(|a| matches!(s.steps[a.step], Step::Practice { .. }));
        assert_eq!(practice.count(), 3);
        // The second participant declines: their steps are skipped, the session is over.
        s.participant(who("P-02", false), now).unwrap();
        assert!(s.is_done());
        assert!(s.states.iter().rev().take(10).all(|x| matches!(x, StepState::Skipped { .. })));
        let csv = s.participants_csv();
        assert_eq!(csv.lines().count(), 3, "{csv}");
        assert!(csv.lines().nth(2).unwrap().starts_with("2,P-02,,,,,no,"), "{csv}");
    }

    #[test]
    fn a_redo_is_refused_once_the_session_has_gone_past_the_trial() {
        let mut s = session(1);
        let mut now = 0.0;
        s.participant(who("A", true), now).unwrap();
        s.calibrated(500, 1.0, 1.0, now);
        s.next(true, now).unwrap();
        s.next(false, now).unwrap();
        run_trial(&mut s, &mut now); // practice
        for _ in 0..3 {
            run_trial(&mut s, &mut now);
        }
        s.tlx_submitted([50.0; 6], Vec::new(), now).unwrap();
        let e = s.redo(now).unwrap_err();
        assert!(e.0.contains("gone on past it"), "{e}");
    }

    #[test]
    fn a_session_saved_mid_trial_resumes_with_that_trial_interrupted_and_run_again() {
        let mut s = session(1);
        let mut now = 0.0;
        s.participant(who("A", true), now).unwrap();
        s.calibrated(500, 1.0, 1.0, now);
        s.next(false, now).unwrap(); // placement check done
        s.next(false, now).unwrap();
        run_trial(&mut s, &mut now);
        s.begin_trial("killed", now).unwrap();
        s.pause(now + 5.0).unwrap();
        let saved = s.to_json();
        // The process dies here; a new one reads the file.
        let mut back = Session::from_json(&saved, &study(1)).unwrap();
        assert_eq!(back, s);
        assert_eq!(back.recover(now + 100.0), vec!["killed".to_string()]);
        let killed = back.attempts.last().unwrap();
        assert_eq!((killed.status, killed.paused_s), (AttemptStatus::Interrupted, 95.0));
        assert_eq!(back.current(), Some(&Step::Trial { participant: 0, plan: 0 }));
        let again = back.begin_trial("again", now + 101.0).unwrap();
        assert_eq!(back.attempts[again].number, 2);
        // Another study's folder, another format, not a session: refused with what to do.
        let e = Session::from_json(&saved, &study(2)).unwrap_err().0;
        assert!(e.contains("another study") && e.contains("--out"), "{e}");
        let old = saved.replacen("\"version\": 1", "\"version\": 0", 1);
        let e = Session::from_json(&old, &study(1)).unwrap_err().0;
        assert!(e.contains("format 0") && e.contains("new folder"), "{e}");
        assert!(Session::from_json("{", &study(1)).unwrap_err().0.contains("right folder"));
    }

    #[test]
    fn bad_details_are_refused_and_fields_are_quoted() {
        let mut s = session(2);
        assert!(s.participant(who(" ", true), 0.0).unwrap_err().0.contains("id is empty"));
        let mut first = who("P-01", true);
        first.gender = Some("non-binary, prefers not to say".into());
        s.participant(first, 0.0).unwrap();
        assert!(s.participants_csv().contains("\"non-binary, prefers not to say\""));
        assert!(s.tlx_submitted([50.0; 6], Vec::new(), 0.0).unwrap_err().0.contains("calibration"));
    }
}
