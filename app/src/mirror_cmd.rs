//! `holospray mirror`: the desktop mirror on a simulated trial (the trials are the headless
//! app's, built here, where every plugin is known).

use crate::{Mover, SetupError, SimHeadset, TrialSetup, load_scene};
use bevy::prelude::*;
use holospray::config::Config;
use holospray_mirror::{Capture, OutputClosers, TrialChoice, TrialFactory, TrialRunner};
use std::path::PathBuf;

/// What the mirror's trials are built with, beyond each trial's setup.
#[derive(Debug, Clone)]
pub struct MirrorOptions {
    /// Every trial's recording goes in this folder (`None`: not recorded).
    pub record_dir: Option<PathBuf>,
    /// Each trial logged to Rerun (a saved file gets the trial's name as a suffix).
    pub rerun: Option<holospray_rerun::RerunSink>,
    /// The headset of the simulated trials: the simulated one and its calibration (the view
    /// through the headset needs them), or a real one (one link for the window, so a headset
    /// stays connected across trials), or none. The live source takes a real one only.
    pub headset: SimHeadset,
    /// The lab's hardware, for the live source (empty for simulated trials).
    pub lab: crate::LabLinks,
    /// The live trials run the placement check, their files in this folder (`DIR/TRIAL-placement.csv`).
    pub placement: Option<(holospray_placement::plugin::Start, PathBuf)>,
}

/// Where a mirror trial's placement check writes its files.
#[derive(Resource, Debug, Clone)]
struct PlacementFiles {
    dir: PathBuf,
    prefix: String,
}

/// The first trial's setup from a configuration.
pub fn first_setup(config: &Config, participant: u32) -> TrialChoice {
    TrialChoice {
        participant,
        pattern: config.target.pattern.clone(),
        mode: config.assist.mode.clone(),
        seed: config.sim.seed,
        number: 0,
        driver: Default::default(),
    }
}

/// The file name of a mirror trial's recording.
pub fn trial_file_name(setup: &TrialChoice) -> String {
    let pattern = std::path::Path::new(&setup.pattern)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| setup.pattern.clone());
    let who = match setup.driver {
        holospray_mirror::Driver::Participant => format!("p{:02}", setup.participant + 1),
        holospray_mirror::Driver::Desk => "desk".to_string(),
    };
    format!("trial-{:02}-{who}-{pattern}-{}-seed{}", setup.number + 1, setup.mode, setup.seed)
}

/// The first setup of a replay: the recorded trial's.
pub fn replay_setup(rec: &holospray_record::Recording) -> TrialChoice {
    TrialChoice {
        participant: rec.run.participant,
        pattern: rec.run.config.target.pattern.clone(),
        mode: rec.run.config.assist.mode.clone(),
        seed: rec.run.config.sim.seed,
        number: 0,
        driver: Default::default(),
    }
}

/// Builds each trial as a replay of `rec` (`holospray replay`'s app): the recorded mode (and
/// its recorded switches) while the setup's mode is the recorded one, else the counterfactual
/// under the setup's mode. Replays are not recorded again (the source is a recording).
pub fn replay_factory(
    rec: std::sync::Arc<holospray_record::Recording>,
    rerun: Option<holospray_rerun::RerunSink>,
) -> TrialFactory {
    Box::new(move |setup: &TrialChoice| {
        let recorded = &rec.run.config.assist.mode;
        let mode = (setup.mode != *recorded).then(|| setup.mode.clone());
        let sink = rerun.as_ref().map(|s| s.for_trial(&trial_file_name(setup)));
        let mut app = TrialSetup::replay(rec.clone(), mode)
            .and_then(|t| t.with_rerun(sink.as_ref()))
            .and_then(TrialSetup::build_app)
            .map_err(|e: SetupError| e.to_string())?;
        app.insert_resource(OutputClosers(vec![close_record, close_rerun]));
        Ok(app)
    })
}

/// The window's sources: a simulated trial as `simulate` runs it (from the current setup), or
/// a recording replayed from its inputs (its setup and its recorded mode; switching the mode
/// then replays it under another). A file that cannot be replayed is refused with the reader's
/// reason.
pub fn source_switch(
    base: Config,
    options: MirrorOptions,
) -> holospray_mirror::runner::SourceSwitch {
    use holospray_mirror::runner::TrialSource;
    // The lab's links are made the first time the live source is chosen, and kept (the
    // window's live trials share them).
    let lab = std::sync::Mutex::new(None::<crate::LabLinks>);
    Box::new(move |source: &TrialSource, current: &TrialChoice| match source {
        TrialSource::Simulated => {
            let setup = TrialChoice { number: current.number, ..current.clone() };
            // The check needs the lab's tracked object: simulated trials have none.
            let options =
                MirrorOptions { lab: Default::default(), placement: None, ..options.clone() };
            Ok((trial_factory(base.clone(), options), setup))
        }
        TrialSource::Live => {
            live_sources(&base, &options.headset)?;
            let links = {
                let mut l = lab.lock().map_err(|_| "the lab links are unusable".to_string())?;
                l.get_or_insert_with(|| crate::lab_links(&base)).clone()
            };
            let setup = TrialChoice { number: current.number, ..current.clone() };
            let options = MirrorOptions { lab: links, ..options.clone() };
            Ok((trial_factory(base.clone(), options), setup))
        }
        TrialSource::Replay(path) => {
            let rec = holospray_record::Recording::open(path)
                .map_err(|e| format!("{}: {e}", path.display()))?;
            if let Some(why) = &rec.cut_short {
                eprintln!(
                    "holospray: {}: the recording was cut short ({why}): replaying as far as it goes",
                    path.display()
                );
            }
            let mut setup = replay_setup(&rec);
            setup.number = current.number;
            Ok((replay_factory(std::sync::Arc::new(rec), options.rerun.clone()), setup))
        }
    })
}

/// Whether the lab's sources can be used with `headset`: a `[lab]` in the configuration, and
/// a real headset (or none) beside a real motion capture.
pub fn live_sources(base: &Config, headset: &SimHeadset) -> Result<(), String> {
    if base.lab.vrpn.is_none() && base.lab.robot.is_none() {
        return Err("no [lab] in the configuration: start the mirror with --config lab.toml \
                    (plugins/lab/README.md)"
            .into());
    }
    if matches!(headset, SimHeadset::Simulated) && base.lab.vrpn.is_some() {
        return Err("the live motion capture needs a real headset: start the mirror with \
                    --headset webxr or hl2ss, or --no-headset"
            .into());
    }
    Ok(())
}

/// Builds each trial as `simulate` would (same plugins, same seed → same trial).
pub fn trial_factory(base: Config, options: MirrorOptions) -> TrialFactory {
    Box::new(move |setup: &TrialChoice| {
        let mut config = base.clone();
        config.target.pattern = setup.pattern.clone();
        config.assist.mode = setup.mode.clone();
        config.sim.seed = setup.seed;
        let scene = load_scene(&config).map_err(|e| e.to_string())?;
        let name = trial_file_name(setup);
        let mover = match setup.driver {
            holospray_mirror::Driver::Desk => Mover::Desk { index: setup.participant },
            holospray_mirror::Driver::Participant => {
                Mover::Participant { index: setup.participant, traits_seed: None }
            }
        };
        let source = options.lab.source(mover, options.headset.clone());
        let sink = options.rerun.as_ref().map(|s| s.for_trial(&name));
        let mut setup = TrialSetup::new(&config, &scene, source)
            .recorded(options.record_dir.as_ref().map(|d| d.join(format!("{name}.mcap"))))
            .with_rerun(sink.as_ref());
        if let Some((start, _)) = &options.placement {
            setup = setup.and_then(|s| s.with_placement(*start));
        }
        let mut app =
            setup.and_then(TrialSetup::build_app).map_err(|e: SetupError| e.to_string())?;
        app.insert_resource(OutputClosers(vec![close_record, close_rerun, close_placement]));
        if let Some((_, dir)) = &options.placement {
            app.insert_resource(PlacementFiles { dir: dir.clone(), prefix: format!("{name}-") });
        }
        Ok(app)
    })
}

fn close_record(world: &mut World) {
    if let Some(mut r) = world.get_resource_mut::<holospray_record::RecordState>() {
        let _ = r.finish();
    }
}

/// The placement check's files, and its lines on the terminal (an error said, the window goes on).
fn close_placement(world: &mut World) {
    // Once: a trial is closed when replaced and again when the window goes.
    let Some(files) = world.remove_resource::<PlacementFiles>() else { return };
    match crate::placement::write_check(world, &files.dir, &files.prefix) {
        Ok(lines) => lines.iter().for_each(|l| holospray::outln!("{l}")),
        Err(e) => eprintln!("holospray: the placement check's results were not saved: {e}"),
    }
}

fn close_rerun(world: &mut World) {
    if let Some(mut r) = world.get_resource_mut::<holospray_rerun::RerunState>()
        && let Err(e) = r.finish()
    {
        r.error.get_or_insert(e);
    }
}

/// The mirror's window app around `runner`.
pub fn mirror_app(
    runner: TrialRunner,
    capture: Option<Capture>,
    camera: holospray_mirror::ViewCamera,
) -> App {
    let mut app = App::new();
    app.add_plugins(holospray_mirror::window_plugins("holospray mirror"));
    app.insert_non_send(runner);
    app.add_plugins(holospray_mirror::MirrorPlugin {
        capture,
        camera,
        interrupt: Some(&crate::INTERRUPTED),
    });
    app
}

/// Whether the X server named by `display` (`DISPLAY`: `:N`, `:N.S`, `host:N`) answers; a
/// window on an absent one would stop the process with a panic deep in winit.
pub fn check_display(display: &str) -> Result<(), String> {
    let fail = |why: String| {
        Err(format!(
            "no X display at DISPLAY={display} ({why}): run the mirror on a desktop, or under a \
             virtual display: `xvfb-run -a -s \"-screen 0 1280x720x24\" holospray mirror …`"
        ))
    };
    let Some((host, rest)) = display.rsplit_once(':') else {
        return fail("not of the form :N or host:N".into());
    };
    let number: u16 = match rest.split('.').next().and_then(|n| n.parse().ok()) {
        Some(n) => n,
        None => return fail("no display number".into()),
    };
    let timeout = std::time::Duration::from_secs(2);
    if host.is_empty() || host == "unix" {
        let path = format!("/tmp/.X11-unix/X{number}");
        #[cfg(unix)]
        return match std::os::unix::net::UnixStream::connect(&path) {
            Ok(_) => Ok(()),
            Err(e) => fail(format!("{path}: {e}")),
        };
        #[cfg(not(unix))]
        return Ok(());
    }
    let addr = format!("{host}:{}", 6000 + number as u32);
    let resolved =
        std::net::ToSocketAddrs::to_socket_addrs(&addr.as_str()).ok().and_then(|mut a| a.next());
    match resolved.map(|a| std::net::TcpStream::connect_timeout(&a, timeout)) {
        Some(Ok(_)) => Ok(()),
        Some(Err(e)) => fail(format!("{addr}: {e}")),
        None => fail(format!("cannot resolve {host}")),
    }
}

/// The mirror's study mode runs a [`crate::session::LabSession`]: each app it builds closes
/// its recording and its Rerun log when the window replaces or closes it.
impl holospray_mirror::study::SessionBook for crate::session::LabSession {
    fn session(&self) -> &holospray::domain::session::Session {
        &self.session
    }

    fn destination(&self) -> String {
        self.out().display().to_string()
    }

    fn has_headset(&self) -> bool {
        crate::session::LabSession::has_headset(self)
    }

    fn instruction(&self) -> Option<String> {
        crate::session::LabSession::instruction(self)
    }

    fn idle_app(&mut self) -> Result<App, String> {
        crate::session::LabSession::idle_app(self).map(closed)
    }

    fn participant(
        &mut self,
        info: holospray::domain::session::ParticipantInfo,
    ) -> Result<(), String> {
        crate::session::LabSession::participant(self, info)
    }

    fn next(&mut self, skipped: bool) -> Result<(), String> {
        crate::session::LabSession::next(self, skipped)
    }

    fn calibration_app(&mut self) -> Result<App, String> {
        crate::session::LabSession::calibration_app(self).map(closed)
    }

    fn calibrated(&mut self, world: &World) -> Result<u32, String> {
        crate::session::LabSession::calibrated(self, world)
    }

    fn placement_app(&mut self) -> Result<App, String> {
        crate::session::LabSession::placement_app(self).map(closed)
    }

    fn placement_done(&mut self, world: &mut World) -> Result<Vec<String>, String> {
        let lines = crate::session::LabSession::placement_done(self, world)?;
        lines.iter().for_each(|l| holospray::outln!("{l}"));
        Ok(lines)
    }

    fn trial_app(&mut self) -> Result<(App, String), String> {
        crate::session::LabSession::trial_app(self).map(|(app, name)| (closed(app), name))
    }

    fn trial_ended(&mut self, world: &World, aborted: bool) -> Result<(), String> {
        crate::session::LabSession::trial_ended(self, world, aborted)
    }

    fn redo(&mut self, world: Option<&World>) -> Result<(), String> {
        crate::session::LabSession::redo(self, world)
    }

    fn pause(&mut self, world: &mut World) -> Result<(), String> {
        crate::session::LabSession::pause(self, world)
    }

    fn resume(&mut self, world: &mut World) -> Result<(), String> {
        crate::session::LabSession::resume(self, world)
    }

    fn follow(&mut self, world: &mut World) -> Result<(), String> {
        crate::session::LabSession::follow(self, world)
    }

    fn note(&mut self, text: &str) -> Result<(), String> {
        crate::session::LabSession::note(self, text)
    }

    fn tlx(
        &mut self,
        ratings: [f64; 6],
        choices: &[holospray::domain::tlx::Subscale],
    ) -> Result<holospray::domain::tlx::TlxScore, String> {
        crate::session::LabSession::tlx(self, ratings, choices)
    }
}

/// A session app whose recording and Rerun log close when the window replaces it.
fn closed(mut app: App) -> App {
    app.insert_resource(OutputClosers(vec![close_record, close_rerun]));
    app
}
