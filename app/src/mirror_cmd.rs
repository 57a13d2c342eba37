//! `holospray mirror`: the desktop mirror on a simulated trial (the trials are the headless
//! app's, built here, where every plugin is known).

use crate::{RunOptions, SetupError, headless_app, load_scene};
use bevy::prelude::*;
use holospray::config::Config;
use holospray_mirror::{Capture, OutputClosers, TrialFactory, TrialRunner, TrialSetup};
use std::path::PathBuf;

/// What the mirror's trials are built with, beyond each trial's setup.
#[derive(Debug, Clone)]
pub struct MirrorOptions {
    /// Every trial's recording goes in this folder (`None`: not recorded).
    pub record_dir: Option<PathBuf>,
    /// Each trial logged to Rerun (a saved file gets the trial's name as a suffix).
    pub rerun: Option<holospray_rerun::RerunSink>,
    /// The simulated headset and its calibration (the view through the headset needs them).
    pub headset: bool,
}

/// The first trial's setup from a configuration.
pub fn first_setup(config: &Config, participant: u32) -> TrialSetup {
    TrialSetup {
        participant,
        pattern: config.target.pattern.clone(),
        mode: config.assist.mode.clone(),
        seed: config.sim.seed,
        number: 0,
    }
}

/// The file name of a mirror trial's recording.
pub fn trial_file_name(setup: &TrialSetup) -> String {
    let pattern = std::path::Path::new(&setup.pattern)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| setup.pattern.clone());
    format!(
        "trial-{:02}-p{:02}-{pattern}-{}-seed{}",
        setup.number + 1,
        setup.participant,
        setup.mode,
        setup.seed
    )
}

/// The first setup of a replay: the recorded trial's.
pub fn replay_setup(rec: &holospray_record::Recording) -> TrialSetup {
    TrialSetup {
        participant: rec.run.participant,
        pattern: rec.run.config.target.pattern.clone(),
        mode: rec.run.config.assist.mode.clone(),
        seed: rec.run.config.sim.seed,
        number: 0,
    }
}

/// Builds each trial as a replay of `rec` (`holospray replay`'s app): the recorded mode (and
/// its recorded switches) while the setup's mode is the recorded one, else the counterfactual
/// under the setup's mode. Replays are not recorded again (the source is a recording).
pub fn replay_factory(
    rec: std::sync::Arc<holospray_record::Recording>,
    rerun: Option<holospray_rerun::RerunSink>,
) -> TrialFactory {
    Box::new(move |setup: &TrialSetup| {
        let recorded = &rec.run.config.assist.mode;
        let mode = (setup.mode != *recorded).then(|| setup.mode.clone());
        let sink = rerun.as_ref().map(|s| s.for_trial(&trial_file_name(setup)));
        let mut app = crate::replay_app(rec.clone(), mode, sink.as_ref())
            .map_err(|e: SetupError| e.to_string())?;
        app.insert_resource(OutputClosers(vec![close_record, close_rerun]));
        Ok(app)
    })
}

/// Builds each trial as `simulate` would (same plugins, same seed → same trial).
pub fn trial_factory(base: Config, options: MirrorOptions) -> TrialFactory {
    Box::new(move |setup: &TrialSetup| {
        let mut config = base.clone();
        config.target.pattern = setup.pattern.clone();
        config.assist.mode = setup.mode.clone();
        config.sim.seed = setup.seed;
        let scene = load_scene(&config).map_err(|e| e.to_string())?;
        let name = trial_file_name(setup);
        let run = RunOptions {
            participant: setup.participant,
            traits_seed: None,
            record: options.record_dir.as_ref().map(|d| d.join(format!("{name}.mcap"))),
            rerun: options.rerun.as_ref().map(|s| s.for_trial(&name)),
            headset: options.headset,
        };
        let mut app = headless_app(&config, &scene, run).map_err(|e: SetupError| e.to_string())?;
        app.insert_resource(OutputClosers(vec![close_record, close_rerun]));
        Ok(app)
    })
}

fn close_record(world: &mut World) {
    if let Some(mut r) = world.get_resource_mut::<holospray_record::RecordState>() {
        let _ = r.finish();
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
    camera: holospray_mirror::view::ViewCamera,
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
