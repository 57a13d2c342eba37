//! The commands, one file each: its options (`…Args`, a clap `Args`) and its `run`. What two
//! commands share — the links' set-up, the trial's summary, the output folder's claim, the
//! options of a merge of shards — is written once, here.

pub mod analyse;
pub mod calibrate;
pub mod export_mannequin;
pub mod live;
pub mod make_targets;
pub mod mirror;
pub mod modes;
pub mod placement;
pub mod replay;
pub mod simulate;
pub mod study;

pub(crate) use crate::cli::{
    DriveChoice, HeadsetChoice, Hl2ssArgs, LinkArgs, SceneArgs, ViewChoice,
};
pub(crate) use crate::{
    Actuator, Mover, RealHeadset, SimHeadset, Source, TrialSetup, load_scene, output, run_to_end,
};
pub(crate) use holospray::config::Config;
pub(crate) use std::path::PathBuf;

/// The options of `holospray study merge` and `holospray modes merge`.
#[derive(clap::Args, Debug)]
pub struct MergeArgs {
    /// The shards' folders (each shard once, in any order).
    #[arg(required = true, value_name = "DIR")]
    pub shards: Vec<PathBuf>,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Replace the results an earlier run left in the output folder.
    #[arg(long)]
    pub overwrite: bool,
}

/// Why a command did not do all it was asked; `main` prints it after `holospray: error:` and
/// exits with [`CommandError::exit_code`]. Every message says what is wrong and what to do.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CommandError {
    /// It could not go on: what it was given cannot be used (an argument, a file, the
    /// configuration, the output folder) or something it needs failed (a device, a peer, a
    /// write). Exit code 2.
    Failed(String),
    /// Ctrl-C stopped it: what finished is kept, and the message says how to go on. Exit code
    /// 130 (128 + SIGINT, as shells report a process stopped by Ctrl-C).
    Interrupted(String),
}

impl CommandError {
    /// The process's exit code for this error.
    #[must_use]
    pub fn exit_code(&self) -> u8 {
        match self {
            CommandError::Failed(_) => 2,
            CommandError::Interrupted(_) => 130,
        }
    }
}

impl std::fmt::Display for CommandError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CommandError::Failed(m) | CommandError::Interrupted(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for CommandError {}

impl From<String> for CommandError {
    fn from(message: String) -> Self {
        CommandError::Failed(message)
    }
}

impl From<&str> for CommandError {
    fn from(message: &str) -> Self {
        CommandError::Failed(message.into())
    }
}

/// What a command's `run` returns.
pub type CommandResult = Result<(), CommandError>;

/// What the lab's links saw (`DIR/lab_links.json`), and a line each on the terminal.
pub(crate) fn write_lab_summary(app: &bevy::app::App, out: &std::path::Path) -> Result<(), String> {
    let world = app.world();
    let mut summary = serde_json::Map::new();
    if let Some(v) = world.get_resource::<holospray_lab::VrpnState>() {
        let s = v.link.stats();
        for (t, line) in &s.log {
            holospray::outln!("  {t:7.2} s  vrpn: {line}");
        }
        // Kept by the link until now, which is after the trial's last step.
        let after = s.reports_kept.saturating_sub(v.reports_taken);
        holospray::outln!(
            "holospray: VRPN: {} connection(s), {} reports kept ({} dropped as jumps, {} \
             invalid); the trial took {}: {} samples to the bodies, {} out of order, {} for no \
             body; {} came after its last step",
            s.connections,
            s.reports_kept,
            s.dropped_jumps,
            s.dropped_invalid,
            v.reports_taken,
            v.samples_in,
            v.out_of_order,
            v.without_body,
            after
        );
        let mut j = serde_json::to_value(&s).unwrap_or_default();
        j["reports_taken_by_the_trial"] = v.reports_taken.into();
        j["reports_after_the_last_step"] = after.into();
        j["samples_to_bodies"] = v.samples_in.into();
        j["out_of_order"] = v.out_of_order.into();
        j["reports_for_no_body"] = v.without_body.into();
        j["clock_offset_s"] = v.clock_offset.into();
        summary.insert("vrpn".into(), j);
    }
    if let Some(r) = world.get_resource::<holospray_lab::RobotLinkState>() {
        let s = r.link.stats();
        for (t, line) in &s.log {
            holospray::outln!("  {t:7.2} s  robot: {line}");
        }
        holospray::outln!(
            "holospray: robot: {} commands sent, {} states in, {} frames refused",
            s.commands_sent,
            s.states_in,
            s.rejected
        );
        let mut j = serde_json::to_value(&s).unwrap_or_default();
        j["max_gantry_gap_m"] = (r.max_gantry_gap_m as f64).into();
        j["silent_steps"] = r.silent_steps.into();
        summary.insert("robot".into(), j);
    }
    if summary.is_empty() {
        return Ok(());
    }
    let path = out.join("lab_links.json");
    let text = serde_json::to_string_pretty(&summary).unwrap_or_default();
    std::fs::write(&path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Starts the WebXR link as `args` say, and prints where a headset opens it (URL, QR code,
/// the certificate's fingerprint).
pub(crate) fn webxr_link(
    args: &LinkArgs,
) -> Result<(std::sync::Arc<holospray_headset::server::Server>, String), String> {
    use holospray_headset::transport::Transport as _;
    let token = match &args.token {
        Some(t) if !t.is_empty() && t.len() <= 64 && t.chars().all(|c| c.is_ascii_graphic()) => {
            t.clone()
        }
        Some(_) => return Err("--token must be 1 to 64 printable characters, no spaces".into()),
        None => holospray_headset::new_token(),
    };
    let tls = match (&args.tls_cert, &args.tls_key) {
        (Some(cert), Some(key)) => Some(holospray_headset::tls::load(cert, key)?),
        _ if args.tls => {
            let dir = holospray_headset::tls::default_dir().ok_or(
                "--tls: no $XDG_CONFIG_HOME or $HOME to keep the certificate in (give \
                 --tls-cert and --tls-key)",
            )?;
            let names = holospray_headset::tls::local_names(args.listen);
            let (id, made) = holospray_headset::tls::self_signed(&dir, &names)?;
            if made {
                holospray::outln!(
                    "holospray: made a self-signed certificate for {}: the headset's browser will \
                     ask to accept it once",
                    names.join(", ")
                );
            }
            Some(id)
        }
        _ => None,
    };
    let server = holospray_headset::start_server(args.listen, &token, 8, tls.as_ref())?;
    if !server.addr.ip().is_loopback() {
        eprintln!(
            "holospray: the headset link listens on {} (not only this machine): anyone on the \
             network can load the page; the token guards the link",
            server.addr
        );
        if tls.is_none() {
            eprintln!(
                "holospray: without --tls a headset's browser will not start WebXR from this \
                 address (it needs HTTPS off loopback)"
            );
        }
    }
    if let Some(id) = &tls {
        holospray::outln!(
            "holospray: HTTPS with {}; SHA-256 fingerprint {}",
            id.source,
            id.fingerprint
        );
    }
    let url = server.url(&token).unwrap_or_default();
    if server.addr.ip().is_loopback() {
        // Only a browser on this machine can open a loopback address: no QR code for a headset.
        holospray::outln!(
            "holospray: headset link: open {url} in a browser on this machine (pairing token \
             {token})"
        );
        holospray::outln!(
            "holospray: for a headset on the network: --listen 0.0.0.0:{} --tls",
            server.addr.port()
        );
    } else {
        holospray::outln!(
            "holospray: headset link: open {url} in the headset's browser (pairing token {token})"
        );
        if tls.is_some()
            && let Some(qr) = holospray_headset::qr_text(&url)
        {
            holospray::outln!("{qr}");
        }
    }
    Ok((server, token))
}

/// The configuration file's settings (or the defaults), with the command line's pattern, seed
/// and mode over them.
pub(crate) fn load_config(
    file: Option<&std::path::Path>,
    pattern: Option<String>,
    seed: Option<u64>,
    mode: Option<String>,
) -> Result<Config, String> {
    let mut cfg = match file {
        Some(path) => Config::from_file(path).map_err(|e| e.to_string())?,
        None => Config::default(),
    };
    if let Some(p) = pattern {
        cfg.target.pattern = p;
    }
    if let Some(seed) = seed {
        cfg.sim.seed = seed;
    }
    if let Some(m) = mode {
        cfg.assist.mode = m;
    }
    Ok(cfg)
}

/// The `--rerun` words, read.
pub(crate) fn rerun_sink(
    words: Option<Vec<String>>,
) -> Result<Option<holospray_rerun::RerunSink>, String> {
    words.map(|w| holospray_rerun::RerunSink::parse(&w)).transpose()
}

/// Runs the trial to its end, says what went wrong with the recording or the Rerun log (the
/// trial went on without them), and writes DIR/metrics.json and DIR/dose.png.
pub(crate) fn run_and_write(
    app: &mut bevy::app::App,
    out: &std::path::Path,
    participant: u32,
) -> Result<output::MetricsFile, String> {
    run_to_end(app);
    if let Some(e) = crate::recording_error(app) {
        eprintln!("holospray: warning: the recording stopped: {e} (the trial went on)");
    }
    if let Some(e) = crate::rerun_error(app) {
        eprintln!("holospray: warning: {e} (the trial went on)");
    }
    let metrics = output::metrics_file(app.world(), participant);
    output::write_outputs(out, &metrics, &output::dose_png(app.world(), participant))?;
    Ok(metrics)
}

/// Claims `--out` for `command` (see [`crate::out_dir`]): an earlier run's results are
/// refused, or removed first with `--overwrite`.
pub(crate) fn claim_out(
    out: &std::path::Path,
    command: &str,
    overwrite: bool,
    inputs: &[&std::path::Path],
) -> Result<crate::out_dir::OutDir, String> {
    use crate::out_dir::{Earlier, claim};
    claim(out, command, if overwrite { Earlier::Overwrite } else { Earlier::Refuse }, inputs)
}

/// How the console shows a value that is undefined: the 10→90 % time of a trial whose final
/// score is not positive, the SEM of one value. Files leave it empty (CSV) or `null` (JSON).
pub(crate) const NOT_DEFINED: &str = "n/a";

/// `v` to `digits` decimals, or [`NOT_DEFINED`].
pub(crate) fn shown(v: f64, digits: usize) -> String {
    if v.is_finite() { format!("{v:.digits$}") } else { NOT_DEFINED.into() }
}

/// "1 participant", "18 participants".
pub(crate) fn participants_text(n: u32) -> String {
    if n == 1 { "1 participant".into() } else { format!("{n} participants") }
}

/// Waits until the first headset has connected (a WebXR page joined, hl2ss head poses came
/// in), saying so on stderr; head poses from before the trial are dropped. Ctrl-C ends the wait
/// with no trial run.
pub(crate) fn wait_for_headset(headset: Option<&RealHeadset>) -> CommandResult {
    use holospray_headset::transport::Transport as _;
    use std::io::IsTerminal as _;
    let (webxr, hl2ss) = match headset {
        None => return Ok(()),
        Some(RealHeadset::WebXr { server, .. }) => (Some(server.as_ref()), None),
        Some(RealHeadset::Hl2ss(link)) => (None, Some(link.as_ref())),
    };
    let started = std::time::Instant::now();
    let tty = std::io::stderr().is_terminal();
    eprintln!(
        "holospray: waiting for the headset to connect; the trial starts then (--start-now starts \
         it without one; Ctrl-C stops)"
    );
    let mut shown = 0u64;
    loop {
        let waited = started.elapsed().as_secs_f64();
        if crate::INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst) {
            return Err(CommandError::Interrupted(format!(
                "stopped while waiting for the headset ({waited:.0} s): no trial was run"
            )));
        }
        if let Some(h) = hl2ss {
            drop(h.heads());
        }
        if webxr.is_some_and(|s| s.has_clients()) || hl2ss.is_some_and(|h| h.stats().head_poses > 0)
        {
            if tty {
                eprintln!();
            }
            eprintln!("holospray: the headset connected after {waited:.1} s: the trial starts");
            return Ok(());
        }
        let whole = waited as u64;
        if tty && whole > shown {
            eprint!("\rholospray: waiting for the headset … {whole} s");
            shown = whole;
        } else if !tty && whole >= shown + 30 {
            eprintln!("holospray: still waiting for the headset ({whole} s)");
            shown = whole;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// The real headset `--headset` names (`webxr`, `hl2ss`), its link started; `None` for the
/// others (`sim`, `none`).
pub(crate) fn real_headset(
    choice: HeadsetChoice,
    link: &LinkArgs,
    hl2ss: &Hl2ssArgs,
) -> Result<Option<RealHeadset>, String> {
    Ok(match choice {
        HeadsetChoice::Webxr => {
            let (server, token) = webxr_link(link)?;
            Some(RealHeadset::WebXr { server, token })
        }
        HeadsetChoice::Hl2ss => Some(RealHeadset::Hl2ss(hl2ss_link(hl2ss)?)),
        HeadsetChoice::Sim | HeadsetChoice::None => None,
    })
}

/// Starts the hl2ss link to the HoloLens 2 (its standard ports).
pub(crate) fn hl2ss_link(
    args: &Hl2ssArgs,
) -> Result<std::sync::Arc<holospray_headset::hl2ss::link::Hl2ssLink>, String> {
    use holospray_headset::hl2ss::link::{Hl2ssConfig, Hl2ssLink};
    let host = args.hl2ss_host.as_deref().ok_or("--headset hl2ss needs --hl2ss-host HOST")?;
    if !(args.hl2ss_texture_mb.is_finite() && args.hl2ss_texture_mb >= 0.0) {
        return Err(format!(
            "--hl2ss-texture-mb must be 0 or more MiB (it is {})",
            args.hl2ss_texture_mb
        ));
    }
    let mut config = Hl2ssConfig::standard(host)?;
    config.texture_budget_bytes = (args.hl2ss_texture_mb * (1u64 << 20) as f64) as u64;
    holospray::outln!(
        "holospray: hl2ss: head poses from {}, the scene to {}, the version from {}; up to {} MiB \
         of textures (reconnecting until the headset answers)",
        config.si,
        config.umq,
        config.rc,
        args.hl2ss_texture_mb
    );
    Ok(std::sync::Arc::new(Hl2ssLink::start(config)))
}

pub(crate) fn print_summary(
    command: &str,
    m: &output::MetricsFile,
    out: &std::path::Path,
    wall_s: f64,
) {
    let x = &m.metrics;
    let reason = x.stop_reason.map_or("not stopped", |r| r.describe());
    holospray::outln!(
        "holospray {command}: pattern {}, mode {}, seed {}, participant {}",
        m.pattern,
        m.mode,
        m.seed,
        m.participant
    );
    holospray::outln!(
        "  trial: {:.1} s, valve open {:.1} s; ended because {reason}",
        x.duration_s,
        x.spray_time_s
    );
    let time = |t: Option<f64>| t.map_or(NOT_DEFINED.to_string(), |t| format!("{t:.1} s"));
    holospray::outln!(
        "  score {:.3}   MSE in target bbox {:.3}   coverage {:.1} %",
        x.score,
        x.mse_bbox,
        100.0 * x.coverage
    );
    holospray::outln!(
        "  10→90 % time: of the final coverage {}, of the maximum score {}, of the final score {}",
        time(x.time_10_90_final_coverage_s),
        time(x.time_10_90_max_score_s),
        time(x.time_10_90_final_score_s)
    );
    holospray::outln!(
        "  liquid: emitted {:.3} mL = deposited {:.3} + missed {:.3}; {:.3} mL on target",
        x.volume_emitted_ml,
        x.volume_deposited_ml,
        x.volume_missed_ml,
        x.volume_on_target_ml
    );
    holospray::outln!(
        "  wrote {} and {} ({:.1} s wall, {:.0}× real time)",
        out.join("metrics.json").display(),
        out.join("dose.png").display(),
        wall_s,
        x.duration_s / wall_s.max(1e-9)
    );
}
