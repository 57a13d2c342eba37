//! The trial the mirror shows: an ordinary headless trial app (the one `simulate` runs, so a
//! trial in the mirror is the same trial, step for step), owned by the window's app and stepped
//! in real time. The researcher's controls act on it here; nothing in this module renders, so
//! the tests drive it headless.

use bevy::app::App;
use bevy::prelude::*;
use holospray::components::*;

/// What a trial is built from (the panels' "trial" section).
#[derive(Debug, Clone, PartialEq)]
pub struct TrialChoice {
    /// The simulated participant's index.
    pub participant: u32,
    /// `area`, `strips`, `islands` or a mask PNG.
    pub pattern: String,
    /// An assistance mode's registered name.
    pub mode: String,
    /// The run's seed.
    pub seed: u64,
    /// How many trials were built before this one in this window (names its recording).
    pub number: u32,
    /// Who moves the robot.
    pub driver: Driver,
}

/// Who moves the robot in a simulated trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Driver {
    /// The simulated participant.
    #[default]
    Participant,
    /// The person at the desk, with the mirror's mouse and keyboard.
    Desk,
}

impl Driver {
    pub fn name(self) -> &'static str {
        match self {
            Driver::Participant => "participant",
            Driver::Desk => "desk",
        }
    }
}

/// Builds the trial app for a setup (given by the app crate, which knows every plugin).
pub type TrialFactory = Box<dyn Fn(&TrialChoice) -> Result<App, String>>;

/// Makes the factory and the first setup for a source (given by the app crate): the
/// panel's source choice. `current` is the setup shown now (a simulated source keeps its mode,
/// participant, pattern and seed).
pub type SourceSwitch =
    Box<dyn Fn(&TrialSource, &TrialChoice) -> Result<(TrialFactory, TrialChoice), String>>;

/// The most steps one frame runs: a slow frame makes the trial run slower than real time
/// rather than the window freeze catching up.
pub const MAX_STEPS_PER_FRAME: u32 = 16;

/// The most a frame steps of a trial on real sources (the lab's hardware, a real headset),
/// seconds: such a trial keeps the wall clock's pace (its inputs arrive in real time, and are
/// put on the trial's clock by it), so a slow frame (the software renderer's 4–6 fps) runs
/// every step owed, up to this, and what is left is owed to the next frames, never dropped.
pub const MAX_CATCH_UP_S: f64 = 0.5;

/// Where the trials come from.
#[derive(Debug, Clone, PartialEq)]
pub enum TrialSource {
    /// A simulated participant, mocap and headset.
    Simulated,
    /// A recorded trial replayed from its inputs (the setup's participant, pattern and seed are
    /// the recording's; a new trial replays it again, under the chosen mode).
    Replay(std::path::PathBuf),
    /// The lab's hardware (the configuration's `[lab]`: motion capture over VRPN, the robot
    /// over its serial link).
    Live,
}

/// The trial being shown, and how it is paced.
pub struct TrialRunner {
    pub app: App,
    pub setup: TrialChoice,
    pub source: TrialSource,
    factory: TrialFactory,
    /// Simulated seconds per real second.
    pub speed: f64,
    pub paused: bool,
    /// Real time not yet stepped, seconds of simulation.
    owed: f64,
    /// Where a real-time trial's owed time was last counted to, on the wall clock.
    last_wall: Option<std::time::Instant>,
    /// Steps the last frame ran.
    pub last_steps: u32,
    /// Simulation fell behind real time (a slow frame hit [`MAX_STEPS_PER_FRAME`]).
    pub behind: bool,
    /// The last problem a control met (an unknown mode, a trial that could not be built).
    pub message: Option<String>,
    /// How to change the source from the window (`None`: fixed).
    pub sources: Option<SourceSwitch>,
}

impl TrialRunner {
    /// Whether the trial being shown takes real inputs (the lab's motion capture or robot, a
    /// real headset), which arrive in real time: it is then stepped at the wall clock's pace,
    /// not capped at [`MAX_STEPS_PER_FRAME`].
    #[must_use]
    pub fn is_real_time(&self) -> bool {
        let w = self.world();
        w.contains_resource::<holospray_lab::VrpnState>()
            || w.contains_resource::<holospray_lab::RobotLinkState>()
            || w.get_resource::<holospray_headset::HeadsetLink>()
                .is_some_and(|l| l.transport.remote())
            || w.contains_resource::<holospray_headset::Hl2ssState>()
    }

    /// Whether the trial being shown is driven from the desk.
    #[must_use]
    pub fn is_desk_trial(&self) -> bool {
        self.world().contains_resource::<holospray_sim::DeskInput>()
    }

    /// Builds the first trial.
    pub fn new(factory: TrialFactory, setup: TrialChoice) -> Result<Self, String> {
        let app = factory(&setup)?;
        Ok(Self::with(app, setup, factory))
    }

    /// A runner on a trial built elsewhere (a study's: its trials come from its order, so a
    /// "new trial" is refused).
    pub fn from_app(app: App, setup: TrialChoice) -> Self {
        let factory: TrialFactory = Box::new(|_: &TrialChoice| {
            Err("a study's trials come in its order: no other trial can be started".to_string())
        });
        Self::with(app, setup, factory)
    }

    fn with(mut app: App, setup: TrialChoice, factory: TrialFactory) -> Self {
        prime(&mut app);
        Self {
            app,
            setup,
            source: TrialSource::Simulated,
            factory,
            speed: 1.0,
            paused: false,
            owed: 0.0,
            last_wall: None,
            last_steps: 0,
            behind: false,
            message: None,
            sources: None,
        }
    }

    /// Keeps the message of a control that failed (the panel shows it), and returns it.
    fn failed<T>(&mut self, result: Result<T, String>) -> Result<T, String> {
        if let Err(e) = &result {
            self.message = Some(e.clone());
        }
        result
    }

    /// The first trial of `source`, with the window able to change source later.
    pub fn from_source(
        switch: SourceSwitch,
        source: TrialSource,
        hint: TrialChoice,
    ) -> Result<Self, String> {
        let (factory, setup) = switch(&source, &hint)?;
        let mut runner = Self::new(factory, setup)?;
        runner.source = source;
        runner.sources = Some(switch);
        Ok(runner)
    }

    /// Shows a trial from another source (the old trial is stopped and its files closed). On
    /// failure (a file that is not a recording, …) the old trial stays, with the message.
    pub fn set_source(&mut self, source: TrialSource) -> Result<(), String> {
        let built = match &self.sources {
            None => Err("this window's source is fixed".to_string()),
            Some(switch) => switch(&source, &self.setup).and_then(|(factory, mut setup)| {
                setup.number = self.setup.number + 1;
                Ok((factory(&setup)?, factory, setup))
            }),
        };
        let (app, factory, setup) = self.failed(built)?;
        self.factory = factory;
        self.source = source;
        self.show(app, setup);
        Ok(())
    }

    pub fn world(&self) -> &World {
        self.app.world()
    }

    /// Step length of the trial, seconds.
    pub fn dt(&self) -> f64 {
        self.world().resource::<TrialClock>().dt
    }

    /// Simulation time of the trial, seconds.
    pub fn t(&self) -> f64 {
        self.world().resource::<TrialClock>().t()
    }

    pub fn phase(&self) -> TrialPhase {
        self.world().resource::<TrialState>().phase
    }

    /// The registered assistance modes a live trial can run (the causal ones).
    pub fn modes(&self) -> Vec<AssistModeInfo> {
        let registry = self.world().resource::<AssistRegistry>();
        registry.modes.iter().filter(|m| m.causal).cloned().collect()
    }

    pub fn mode(&self) -> String {
        self.world().resource::<ActiveAssist>().0.clone()
    }

    /// Switches the running trial's assistance mode: it acts from the next step (the mode is
    /// read in `Assist`, after the step's `Ingest`). An unknown name changes nothing.
    pub fn set_mode(&mut self, name: &str) -> Result<(), String> {
        let known = self.modes();
        if !known.iter().any(|m| m.name == name) {
            let names: Vec<_> = known.iter().map(|m| m.name.as_str()).collect();
            let e = format!("no assistance mode `{name}`: this build has {}", names.join(", "));
            return self.failed(Err(e));
        }
        self.app.world_mut().resource_mut::<ActiveAssist>().0 = name.to_string();
        // A new trial built from the panel keeps the mode the researcher chose last.
        self.setup.mode = name.to_string();
        self.message = None;
        Ok(())
    }

    /// Stops the trial as the operator (the valve shuts, the particles in flight land, the
    /// recording closes when it has finished).
    pub fn stop(&mut self) {
        request_stop(&mut self.app);
    }

    /// Replaces the trial with a new one built from `setup` (the old one is stopped and its
    /// recording closed first). On failure the old trial stays. A replay keeps the recording's
    /// participant, pattern and seed.
    pub fn restart(&mut self, mut setup: TrialChoice) -> Result<(), String> {
        setup.number = self.setup.number + 1;
        if let TrialSource::Replay(_) = self.source {
            setup.participant = self.setup.participant;
            setup.pattern = self.setup.pattern.clone();
            setup.seed = self.setup.seed;
        }
        let built = (self.factory)(&setup);
        let app = self.failed(built)?;
        self.show(app, setup);
        Ok(())
    }

    /// Shows a trial built elsewhere (a study's next trial): the old one is stopped and its
    /// files closed; the new one's start-up is run.
    pub fn show(&mut self, mut app: App, setup: TrialChoice) {
        prime(&mut app);
        let mut old = std::mem::replace(&mut self.app, app);
        close(&mut old);
        self.setup = setup;
        self.owed = 0.0;
        self.last_wall = None;
        self.message = None;
    }

    /// Steps the trial by `real_dt` seconds of real time (× [`TrialRunner::speed`], which a
    /// real-time trial ignores); returns the steps run. Stops stepping once the trial has
    /// finished.
    pub fn advance(&mut self, real_dt: f64) -> u32 {
        if self.paused {
            self.last_steps = 0;
            self.last_wall = None;
            return 0;
        }
        let dt = self.dt();
        let real_time = self.is_real_time();
        let (owed, cap) = if real_time {
            // By the wall clock itself, none of it dropped (the frame's own time is clamped
            // for the simulated trials' sake).
            let now = std::time::Instant::now();
            let since = match self.last_wall {
                Some(w) => (now - w).as_secs_f64(),
                None => {
                    // Paced from the frame the trial is first shown (none of the time before
                    // it is owed: the inputs that came in while its app was built are from
                    // before its start), so the simulation time due at a wall instant is
                    // known, and the inputs are put on it (see WallAnchor::wall_paced).
                    let due = self.t() + self.owed;
                    if let Some(mut w) = self.app.world_mut().get_resource_mut::<WallClock>() {
                        w.0.wall_paced(now, due);
                    }
                    0.0
                }
            };
            self.last_wall = Some(now);
            (since, (MAX_CATCH_UP_S / dt).ceil() as u32)
        } else {
            (real_dt.max(0.0) * self.speed, MAX_STEPS_PER_FRAME)
        };
        self.owed += owed;
        let mut steps = 0;
        while self.owed >= dt && steps < cap {
            if !self.step() {
                self.owed = 0.0;
                break;
            }
            self.owed -= dt;
            steps += 1;
        }
        self.behind = self.owed >= dt;
        if self.behind && !real_time {
            // Not owed forever: the trial runs slower than real time instead (a real-time
            // trial catches up over the next frames).
            self.owed = 0.0;
        }
        self.last_steps = steps;
        steps
    }

    /// One step, unless the trial has finished (then its files are closed); whether it ran.
    pub fn step(&mut self) -> bool {
        if self.phase() == TrialPhase::Finished {
            return false;
        }
        self.app.update();
        if self.phase() == TrialPhase::Finished {
            close(&mut self.app);
        }
        true
    }
}

impl Drop for TrialRunner {
    fn drop(&mut self) {
        close(&mut self.app);
    }
}

/// Runs a new trial's start-up (it spawns the scene the view shows; the headless app's first
/// update steps no fixed step, so the trial is still at step 0).
fn prime(app: &mut App) {
    app.update();
}

/// Asks a running trial to stop, as the operator (the valve shuts, the particles land).
fn request_stop(app: &mut App) {
    let mut state = app.world_mut().resource_mut::<TrialState>();
    if state.phase == TrialPhase::Running && state.stop_request.is_none() {
        state.stop_request = Some(StopReason::Operator);
    }
}

/// Most steps [`close`] runs to let the particles in flight land.
const CLOSE_STEPS: u32 = 2_000;

/// Stops a trial app as the operator, runs it until the particles in flight have landed
/// (bounded) and closes what it writes (its recording, its Rerun log). Idempotent.
pub fn close(app: &mut App) {
    request_stop(app);
    let mut n = 0;
    while app.world().resource::<TrialState>().phase != TrialPhase::Finished && n < CLOSE_STEPS {
        app.update();
        n += 1;
    }
    let closers = app.world().get_resource::<OutputClosers>().map(|c| c.0.clone());
    for closer in closers.unwrap_or_default() {
        closer(app.world_mut());
    }
}

/// What closes a trial app's outputs; the app crate registers one per output plugin (the
/// mirror does not know them). Each must be idempotent.
#[derive(Resource, Clone, Default)]
pub struct OutputClosers(pub Vec<fn(&mut World)>);

/// Steps the trial by the frame's time.
pub(crate) fn advance_trial(
    mut runner: NonSendMut<TrialRunner>,
    time: Res<Time<Real>>,
    capture: Option<Res<crate::capture::Capture>>,
    capture_state: Option<Res<crate::capture::CaptureState>>,
) {
    // A capture paces the trial by frames and holds it after its N frames while the renderer
    // finishes compiling: the picture shows the same moment on any machine.
    let real = match (capture, capture_state) {
        (Some(c), Some(s)) if s.frame >= c.frames => 0.0,
        (Some(c), _) => c.sim_s_per_frame,
        _ => time.delta_secs_f64().min(0.25),
    };
    runner.advance(real);
}

/// The runner's systems: the trial stepped by the frame's time.
pub(crate) fn plugin(app: &mut App) {
    app.add_systems(Update, advance_trial.in_set(crate::shared::MirrorSystems::Step));
}
