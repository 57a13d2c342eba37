//! `holospray`: the command line.

use clap::Parser;
use holospray::config::Config;
use holospray_app::cli::{Cli, Command, Hl2ssArgs, LinkArgs, LiveTrialArgs, TrialArgs};
use holospray_app::{
    Actuator, Mover, RealHeadset, SimHeadset, Source, TrialSetup, load_scene, output, run_to_end,
};
use std::process::ExitCode;

/// What the lab's links saw (`DIR/lab_links.json`), and a line each on the terminal.
fn write_lab_summary(app: &bevy::app::App, out: &std::path::Path) -> Result<(), String> {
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
            "holospray: VRPN: {} connection(s), {} reports kept ({} dropped as jumps, {} not \
             finite); the trial took {}: {} samples to the bodies, {} out of order, {} for no \
             body; {} came after its last step",
            s.connections,
            s.reports_kept,
            s.dropped_jumps,
            s.dropped_not_finite,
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
fn webxr_link(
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
fn load_config(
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
fn rerun_sink(words: Option<Vec<String>>) -> Result<Option<holospray_rerun::RerunSink>, String> {
    words.map(|w| holospray_rerun::RerunSink::parse(&w)).transpose()
}

/// Runs the trial to its end, says what went wrong with the recording or the Rerun log (the
/// trial went on without them), and writes DIR/metrics.json and DIR/dose.png.
fn run_and_write(
    app: &mut bevy::app::App,
    out: &std::path::Path,
    participant: u32,
) -> Result<output::MetricsFile, String> {
    run_to_end(app);
    if let Some(e) = holospray_app::recording_error(app) {
        eprintln!("holospray: warning: the recording stopped: {e} (the trial went on)");
    }
    if let Some(e) = holospray_app::rerun_error(app) {
        eprintln!("holospray: warning: {e} (the trial went on)");
    }
    let metrics = output::metrics_file(app.world(), participant);
    output::write_outputs(out, &metrics, &output::dose_png(app.world(), participant))?;
    Ok(metrics)
}

/// Claims `--out` for `command` (see [`holospray_app::out_dir`]): an earlier run's results are
/// refused, or removed first with `--overwrite`.
fn claim_out(
    out: &std::path::Path,
    command: &str,
    overwrite: bool,
    inputs: &[&std::path::Path],
) -> Result<holospray_app::out_dir::OutDir, String> {
    use holospray_app::out_dir::{Earlier, claim};
    claim(out, command, if overwrite { Earlier::Overwrite } else { Earlier::Refuse }, inputs)
}

/// How the console shows a value that is undefined: the 10→90 % time of a trial whose final
/// score is not positive, the SEM of one value. Files leave it empty (CSV) or `null` (JSON).
const NOT_DEFINED: &str = "n/a";

/// `v` to `digits` decimals, or [`NOT_DEFINED`].
fn shown(v: f64, digits: usize) -> String {
    if v.is_finite() { format!("{v:.digits$}") } else { NOT_DEFINED.into() }
}

/// "1 participant", "18 participants".
fn participants_text(n: u32) -> String {
    if n == 1 { "1 participant".into() } else { format!("{n} participants") }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Ctrl-C: the trial stops as the operator would stop it, its recording is closed cleanly;
    // a second Ctrl-C quits at once.
    // Signals within a second of the first count as one (`timeout -s INT` and some terminals
    // deliver two).
    let first: std::sync::Mutex<Option<std::time::Instant>> = std::sync::Mutex::new(None);
    let _ = ctrlc::set_handler(move || {
        let mut first = first.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        match *first {
            Some(at) if at.elapsed() < std::time::Duration::from_secs(1) => {}
            Some(_) => std::process::exit(130),
            None => {
                *first = Some(std::time::Instant::now());
                holospray_app::INTERRUPTED.store(true, std::sync::atomic::Ordering::SeqCst);
                eprintln!(
                    "\nholospray: interrupted: stopping as the operator would, keeping what is \
                     finished and closing the recordings (Ctrl-C again, a second or more later, \
                     to quit now)"
                );
            }
        }
    });
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("holospray: error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(command: Command) -> Result<(), String> {
    match command {
        Command::Mirror {
            trial: TrialArgs { pattern, seed, mode, config },
            participant,
            out,
            overwrite,
            no_record,
            no_headset,
            rerun,
            view,
            at,
            screenshot,
            frames,
            replay,
            live,
            drive,
            study,
            study_auto,
            headset,
            link: link_args,
            hl2ss: hl2ss_args,
        } => {
            let inputs: Vec<&std::path::Path> = replay.iter().map(|p| p.as_path()).collect();
            // A study at the mirror goes on in its folder session after session (each session
            // keeps the other participants' rows); a plain session owns its folder.
            let _out = match study {
                Some(_) if !overwrite => holospray_app::out_dir::claim(
                    &out,
                    "mirror",
                    holospray_app::out_dir::Earlier::Continue,
                    &inputs,
                )?,
                _ => claim_out(&out, "mirror", overwrite, &inputs)?,
            };
            // The flag counts from 1, the code from 0.
            let participant = participant - 1;
            use holospray_app::mirror_cmd::*;
            let rerun = rerun_sink(rerun)?;
            let cfg_mode = mode.clone();
            let cfg = load_config(config.as_deref(), pattern, seed, mode)?;
            if !(at.is_finite() && at >= 0.0) {
                return Err(format!("--at must be a time in seconds, 0 or more (it is {at})"));
            }
            let headset = match real_headset(&headset, &link_args, &hl2ss_args)? {
                Some(h) => SimHeadset::Real(h),
                None if no_headset => SimHeadset::None,
                None => SimHeadset::Simulated,
            };
            let options = MirrorOptions {
                record_dir: (!no_record).then(|| out.clone()),
                rerun,
                headset,
                lab: Default::default(),
            };
            // winit would panic without a display; say what to do instead.
            match std::env::var("DISPLAY") {
                Ok(d) => check_display(&d)?,
                Err(_) => {
                    return Err("the mirror needs an X11 display, and DISPLAY is not set: run \
                                it on a desktop, or under a virtual one: `xvfb-run -a -s \
                                \"-screen 0 1280x720x24\" holospray mirror …`"
                        .into());
                }
            }
            use holospray_mirror::runner::TrialSource;
            let camera = match view.as_str() {
                "headset" => holospray_mirror::view::ViewCamera::Headset,
                _ => holospray_mirror::view::ViewCamera::Orbit,
            };
            let capture = screenshot.map(|path| holospray_mirror::Capture {
                path,
                frames,
                sim_s_per_frame: 1.0 / 60.0,
            });
            if let Some(participants) = study {
                let options = MirrorOptions {
                    record_dir: (!no_record).then(|| out.join("trials")),
                    ..options
                };
                let book = MirrorStudy::new(
                    &cfg,
                    participants,
                    participant,
                    cfg.sim.seed,
                    out.clone(),
                    &options,
                    drive == "desk",
                )?;
                let (session, runner) =
                    holospray_mirror::study::StudySession::open(Box::new(book), study_auto)?;
                holospray::outln!(
                    "holospray: study of {} (seed {}), from participant {}: results in {}",
                    participants_text(participants),
                    cfg.sim.seed,
                    participant + 1,
                    out.display()
                );
                let mut app = holospray_app::mirror_cmd::mirror_app(runner, capture, camera);
                app.insert_non_send(session);
                return match app.run() {
                    bevy::app::AppExit::Success => Ok(()),
                    bevy::app::AppExit::Error(_) => Err("the mirror stopped with an error".into()),
                };
            }
            let source = match &replay {
                Some(path) => TrialSource::Replay(path.clone()),
                None if live => TrialSource::Live,
                None => TrialSource::Simulated,
            };
            let mut hint = first_setup(&cfg, participant);
            if drive == "desk" {
                hint.driver = holospray_mirror::Driver::Desk;
            }
            let switch = source_switch(cfg.clone(), options);
            let mut runner = holospray_mirror::TrialRunner::from_source(switch, source, hint)?;
            // A replay opens under its recorded mode; --mode asks for the counterfactual.
            if let (Some(_), Some(m)) = (&replay, &cfg_mode)
                && *m != runner.setup.mode
            {
                let setup =
                    holospray_mirror::TrialChoice { mode: m.clone(), ..runner.setup.clone() };
                runner.restart(setup)?;
            }
            let steps = (at / runner.dt()).round() as u64;
            for _ in 0..steps {
                if !runner.step() {
                    break;
                }
            }
            let exit = holospray_app::mirror_cmd::mirror_app(runner, capture, camera).run();
            match exit {
                bevy::app::AppExit::Success => Ok(()),
                bevy::app::AppExit::Error(_) => Err("the mirror stopped with an error".into()),
            }
        }
        Command::Live {
            trial: LiveTrialArgs { pattern, seed, mode, config },
            out,
            overwrite,
            no_record,
            headset,
            link: link_args,
            duration,
            start_now,
            hl2ss: hl2ss_args,
        } => {
            let _out = claim_out(&out, "live", overwrite, &[])?;
            if let Some(d) = duration
                && !(d.is_finite() && d > 0.0)
            {
                return Err(format!("--duration must be a positive number of seconds (it is {d})"));
            }
            let mut cfg = load_config(config.as_deref(), pattern, seed, mode)?;
            if let Some(d) = duration {
                cfg.sim.max_duration_s = d;
            }
            let scene = load_scene(&cfg).map_err(|e| e.to_string())?;
            if cfg.lab.vrpn.is_some() && headset == "sim" {
                return Err("with the live motion capture the headset must be a real one \
                            (--headset webxr or hl2ss, or none): the simulated headset's marker \
                            is not in the lab's mocap"
                    .into());
            }
            let real = real_headset(&headset, &link_args, &hl2ss_args)?;
            if !start_now {
                wait_for_headset(real.as_ref())?;
            }
            let lab = holospray_app::lab_links(&cfg);
            let robot = lab.robot.clone().map_or(Actuator::Model, Actuator::Serial);
            let source = match lab.vrpn.clone() {
                Some(vrpn) => Source::Lab { vrpn, headset: real, robot },
                None => Source::Simulated {
                    mover: Mover::default(),
                    headset: match real {
                        Some(h) => SimHeadset::Real(h),
                        None if headset == "sim" => SimHeadset::Simulated,
                        None => SimHeadset::None,
                    },
                    robot,
                },
            };
            if let Some(v) = &cfg.lab.vrpn {
                let names: Vec<_> =
                    v.bodies.iter().map(|b| format!("{} = {}", b.body, b.tracker)).collect();
                holospray::outln!(
                    "holospray: motion capture over VRPN from {} ({})",
                    v.server,
                    names.join(", ")
                );
            }
            if let Some(r) = &cfg.lab.robot {
                holospray::outln!("holospray: robot on {} at {} baud", r.port, r.baud);
            }
            let mut app = TrialSetup::new(&cfg, &scene, source)
                .recorded((!no_record).then(|| out.join("trial.mcap")))
                .build_app()
                .map_err(|e| e.to_string())?;
            let started = std::time::Instant::now();
            use std::io::Write as _;
            let _ = std::io::stdout().flush();
            holospray_app::run_in_real_time(&mut app);
            let metrics = run_and_write(&mut app, &out, 0)?;
            if let Some(link) = app.world().get_resource::<holospray_headset::HeadsetLink>() {
                let path = out.join("headset_link.json");
                let text = serde_json::to_string_pretty(&link.summary()).unwrap_or_default();
                std::fs::write(&path, text)
                    .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
                holospray::outln!(
                    "holospray: headset link: {} poses from the headset, {} bytes sent; {}",
                    link.poses_in,
                    link.transport.bytes_sent(),
                    path.display()
                );
            }
            if let Some(h) = app.world().get_resource::<holospray_headset::Hl2ssState>() {
                for (t, line) in &h.log {
                    holospray::outln!("  {t:7.2} s  {line}");
                }
                let path = out.join("headset_link.json");
                let text = serde_json::to_string_pretty(&h.summary()).unwrap_or_default();
                std::fs::write(&path, text)
                    .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
                let s = h.link.stats();
                holospray::outln!(
                    "holospray: hl2ss: {} head poses from the headset; {} display lists, {} failed \
                     results, {:.1} of {:.0} MiB of textures; {}",
                    h.heads_in,
                    s.display_lists,
                    s.failures(),
                    s.texture_bytes as f64 / (1u64 << 20) as f64,
                    s.texture_budget_bytes as f64 / (1u64 << 20) as f64,
                    path.display()
                );
            }
            write_lab_summary(&app, &out)?;
            print_summary("live", &metrics, &out, started.elapsed().as_secs_f64());
            Ok(())
        }
        Command::Simulate {
            pattern,
            seed,
            duration,
            out,
            overwrite,
            mode,
            participant,
            study_seed,
            config,
            no_record,
            headset,
            rerun,
        } => {
            let _out = claim_out(&out, "simulate", overwrite, &[])?;
            // The flag counts from 1, the code from 0.
            let participant = participant - 1;
            let rerun = rerun_sink(rerun)?;
            let mut cfg = load_config(config.as_deref(), pattern, seed, mode)?;
            if let Some(d) = duration {
                cfg.sim.max_duration_s = d;
            }
            let started = std::time::Instant::now();
            let scene = load_scene(&cfg).map_err(|e| e.to_string())?;
            let record = (!no_record).then(|| out.join("trial.mcap"));
            let source = Source::Simulated {
                mover: Mover::Participant { index: participant, traits_seed: study_seed },
                headset: if headset { SimHeadset::Simulated } else { SimHeadset::None },
                robot: Actuator::Model,
            };
            let mut app = TrialSetup::new(&cfg, &scene, source)
                .recorded(record.clone())
                .with_rerun(rerun.as_ref())
                .and_then(TrialSetup::build_app)
                .map_err(|e| e.to_string())?;
            let metrics = run_and_write(&mut app, &out, participant)?;
            let wall = started.elapsed().as_secs_f64();
            print_summary("simulate", &metrics, &out, wall);
            if let Some(r) = record {
                holospray::outln!("  recorded {}", r.display());
            }
            if let Some(holospray_rerun::RerunSink::Save(p)) = &rerun {
                holospray::outln!(
                    "  Rerun log {} (open it with `rerun {}`)",
                    p.display(),
                    p.display()
                );
            }
            Ok(())
        }
        Command::Replay { recording, out, overwrite, mode, rerun } => {
            let _out = claim_out(&out, "replay", overwrite, &[&recording])?;
            let rerun = rerun_sink(rerun)?;
            let rec = holospray_record::Recording::open(&recording)
                .map_err(|e| format!("{}: {e}", recording.display()))?;
            let dt = rec.run.dt;
            if let Some(why) = &rec.cut_short {
                eprintln!(
                    "holospray: {}: the recording was cut short ({why}); it holds the trial up to step {} ({:.2} s): replaying that far",
                    recording.display(),
                    rec.last_step,
                    rec.last_step as f64 * dt
                );
            } else if rec.metrics.is_none() {
                eprintln!(
                    "holospray: {}: the recording ends before the trial's end (no final metrics): replaying as far as it goes",
                    recording.display()
                );
            }
            let recorded = rec.metrics.clone();
            let recorded_mode = rec.run.config.assist.mode.clone();
            let rec = std::sync::Arc::new(rec);
            let participant = rec.run.participant;
            let mut app = TrialSetup::replay(rec, mode.clone())
                .and_then(|t| t.with_rerun(rerun.as_ref()))
                .and_then(TrialSetup::build_app)
                .map_err(|e| e.to_string())?;
            let metrics = run_and_write(&mut app, &out, participant)?;
            let replayed = serde_json::to_value(&metrics.metrics).map_err(|e| e.to_string())?;
            holospray::outln!(
                "holospray replay: {} ({:.1} s of trial), mode {}",
                recording.display(),
                metrics.metrics.duration_s,
                metrics.mode
            );
            match (&mode, &recorded) {
                (None, Some(rm)) => {
                    let diffs = holospray_app::output::differences(rm, &replayed);
                    if diffs.is_empty() {
                        holospray::outln!("  metrics identical to the recording's, to the bit");
                    } else {
                        holospray::outln!("  metrics DIFFER from the recording's:");
                        for d in diffs {
                            holospray::outln!("    {d}");
                        }
                    }
                }
                (Some(m), Some(rm)) => {
                    holospray::outln!(
                        "  {:<24} {:>16} {:>16}",
                        "metric",
                        format!("recorded ({recorded_mode})"),
                        format!("replayed ({m})")
                    );
                    for key in [
                        "score",
                        "mse_bbox",
                        "time_10_90_s",
                        "coverage",
                        "volume_emitted_ml",
                        "volume_on_target_ml",
                        "spray_time_s",
                        "duration_s",
                        "n_overdosed_target",
                        "n_overdosed_nontarget",
                    ] {
                        let show = |v: Option<&serde_json::Value>| match v {
                            Some(serde_json::Value::Number(n)) if n.is_u64() || n.is_i64() => {
                                n.to_string()
                            }
                            Some(serde_json::Value::Number(n)) => {
                                format!("{:.4}", n.as_f64().unwrap_or(f64::NAN))
                            }
                            Some(serde_json::Value::Null) | None => NOT_DEFINED.into(),
                            Some(other) => other.to_string(),
                        };
                        holospray::outln!(
                            "  {key:<24} {:>16} {:>16}",
                            show(rm.get(key)),
                            show(replayed.get(key))
                        );
                    }
                }
                (_, None) => {
                    holospray::outln!("  (the recording has no final metrics to compare with)")
                }
            }
            holospray::outln!(
                "  wrote {} and {}",
                out.join("metrics.json").display(),
                out.join("dose.png").display()
            );
            Ok(())
        }
        Command::Calibrate {
            poses,
            simulate,
            pairs,
            seed,
            json,
            write_csv,
            track,
            sweep,
            resume,
            walks,
            coverage,
            out,
            overwrite,
            config,
        } => {
            use holospray_app::calibrate_cmd as cal;
            let cfg = load_config(config.as_deref(), None, None, None)?;
            let out = resume.clone().unwrap_or(out);
            let _out = match &resume {
                Some(_) => Some(holospray_app::out_dir::claim(
                    &out,
                    "calibrate",
                    holospray_app::out_dir::Earlier::Continue,
                    &[],
                )?),
                None => (sweep || walks.is_some() || coverage.is_some())
                    .then(|| claim_out(&out, "calibrate", overwrite, &[]))
                    .transpose()?,
            };
            if let Some(n) = walks {
                let rows = cal::independent_walks(&cfg, n, &out)?;
                holospray::outln!(
                    "walk         motion        Hz   offset ms  found ms  ± se    hologram mm  mrad"
                );
                for r in &rows {
                    holospray::outln!(
                        "{:<12} {:<12} {:>4.0}  {:>+8.1}  {:>+8.2}  {:>5.2}  {:>9.2}  {:>6.2}{}",
                        r.name,
                        r.motion,
                        r.headset_hz,
                        r.true_offset_s * 1e3,
                        r.clock_offset_s * 1e3,
                        r.clock_offset_se_s.unwrap_or(f64::NAN) * 1e3,
                        r.error_mm,
                        r.error_mrad,
                        r.clock_note.as_ref().map_or(String::new(), |n| format!("  ({n})"))
                    );
                }
                holospray::outln!("wrote {}", out.join("walks.json").display());
                return Ok(());
            }
            if let Some(n) = coverage {
                eprintln!("calibrating {n} simulated walks of {} pairs …", cfg.calibration.pairs);
                let rows = cal::coverage(&cfg, n);
                let (csv, png) = (out.join("coverage.csv"), out.join("coverage.png"));
                std::fs::write(&csv, cal::coverage_csv(&rows))
                    .map_err(|e| format!("{}: {e}", csv.display()))?;
                std::fs::write(&png, cal::coverage_png(&rows))
                    .map_err(|e| format!("{}: {e}", png.display()))?;
                let (mm, mrad) = cal::covered(&rows);
                let median = |f: fn(&cal::CoverageRow) -> f64| {
                    let mut v: Vec<f64> = rows.iter().map(f).collect();
                    v.sort_by(f64::total_cmp);
                    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
                };
                holospray::outln!(
                    "{} walks ({} refused): the true error under the 95 % bound in {mm} (mm) and {mrad} \
                     (mrad); median predicted {:.2} mm, true {:.2} mm; median {:.0} pairs over {:.1} s \
                     (longest {:.1} s)",
                    rows.len(),
                    n as usize - rows.len(),
                    median(|r| r.predicted_mm),
                    median(|r| r.error_mm),
                    median(|r| r.pairs as f64),
                    median(|r| r.collection_s),
                    rows.iter().map(|r| r.collection_s).fold(0.0, f64::max)
                );
                holospray::outln!("wrote {} and {}", csv.display(), png.display());
                return Ok(());
            }
            if sweep {
                use holospray_app::out_dir::write_file;
                let mut state = match &resume {
                    Some(dir) => {
                        let path = dir.join("sweep.json");
                        let text = std::fs::read_to_string(&path).map_err(|e| {
                            format!(
                                "cannot read {} ({e}): --resume needs the folder of a sweep \
                                 that was interrupted",
                                path.display()
                            )
                        })?;
                        serde_json::from_str::<cal::SweepState>(&text).map_err(|e| {
                            format!("{} is not a sweep's state: {e}", path.display())
                        })?
                    }
                    None => cal::SweepState::new(
                        &cfg,
                        seed,
                        &[50, 100, 200, 300, 400, 500, 750, 1000, 1500, 2000],
                        10,
                    ),
                };
                let reps = state.walks.len();
                let save = |s: &cal::SweepState| -> Result<(), String> {
                    let json = serde_json::to_string_pretty(s).map_err(|e| e.to_string())?;
                    write_file(&out, "sweep.json", json.as_bytes())
                };
                save(&state)?;
                eprintln!(
                    "sweeping {} pair counts × {reps} simulated walks ({} to run) …",
                    state.counts.len(),
                    state.missing()
                );
                let mut failed = None;
                cal::run_sweep(&mut state, &holospray_app::INTERRUPTED, |s| {
                    if let Err(e) = save(s) {
                        failed.get_or_insert(e);
                    }
                });
                if let Some(e) = failed {
                    return Err(e);
                }
                if state.missing() > 0 {
                    return Err(format!(
                        "the sweep was interrupted: {} of {reps} walks finished, kept in {}; \
                         `holospray calibrate --sweep --resume {}` runs the rest",
                        reps - state.missing(),
                        out.join("sweep.json").display(),
                        out.display()
                    ));
                }
                let rows = cal::sweep_rows(&state);
                let (csv, png) = (out.join("sweep.csv"), out.join("sweep.png"));
                write_file(&out, "sweep.csv", cal::sweep_csv(&rows).as_bytes())?;
                write_file(&out, "sweep.png", &cal::sweep_png(&rows, reps))?;
                holospray::outln!(
                    "pairs  walk s  hologram error mm (mean ± sd)  predicted mm  mrad (mean ± sd)  refused"
                );
                for r in &rows {
                    holospray::outln!(
                        "{:>5}  {:>6.1}  {:>8.2} ± {:<5.2}               {:>8.2}     {:>6.2} ± {:<5.2}     {}",
                        r.pairs,
                        r.collection_s_mean,
                        r.error_mm_mean,
                        r.error_mm_sd,
                        r.predicted_mm_mean,
                        r.error_mrad_mean,
                        r.error_mrad_sd,
                        r.refused
                    );
                }
                holospray::outln!("wrote {} and {}", csv.display(), png.display());
                return Ok(());
            }
            let mut tracking = None;
            let (report, sim, source) = match (&poses, simulate) {
                (Some(path), _) => {
                    (cal::calibrate_csv(&cfg, path, pairs)?, None, path.display().to_string())
                }
                (None, true) if track.is_some() => {
                    let n = pairs.unwrap_or(cfg.calibration.pairs);
                    let secs = track.unwrap_or(0.0);
                    if !(secs.is_finite() && secs > 0.0) {
                        return Err(format!(
                            "--track needs a positive number of seconds (it is {secs})"
                        ));
                    }
                    let (r, s, t) = cal::track_simulated(&cfg, seed, n, secs)?;
                    tracking = Some(t);
                    (r, Some(s), format!("simulated walk, seed {seed}, then {secs} s tracked"))
                }
                (None, true) => {
                    let n = pairs.unwrap_or(cfg.calibration.pairs);
                    let (r, s) = cal::calibrate_simulated(&cfg, seed, n)?;
                    if let Some(path) = &write_csv {
                        let text = holospray_calibration::poses_csv::write(&s.headset, &s.mocap);
                        std::fs::write(path, text)
                            .map_err(|e| format!("{}: {e}", path.display()))?;
                        eprintln!(
                            "holospray calibrate: wrote the walk's two streams to {} ({} headset \
                             and {} mocap poses)",
                            path.display(),
                            s.headset.len(),
                            s.mocap.len()
                        );
                    }
                    (r, Some(s), format!("simulated walk, seed {seed}"))
                }
                (None, false) => {
                    return Err("give a POSES.csv to calibrate, or --simulate, or --sweep (see holospray calibrate --help)".into());
                }
            };
            let mut j = cal::to_json(&report, sim.as_ref());
            j.tracking = tracking;
            if json {
                holospray::outln!(
                    "{}",
                    serde_json::to_string_pretty(&j).map_err(|e| e.to_string())?
                );
            } else {
                holospray::out!("{}", cal::to_text(&source, &j));
            }
            Ok(())
        }
        Command::Study {
            participants,
            seed,
            out,
            overwrite,
            threads,
            config,
            no_record,
            rerun,
            resume,
        } => {
            let out = resume.clone().unwrap_or(out);
            let _out = match resume {
                Some(_) => holospray_app::out_dir::claim(
                    &out,
                    "study",
                    holospray_app::out_dir::Earlier::Continue,
                    &[],
                )?,
                None => claim_out(&out, "study", overwrite, &[])?,
            };
            let rerun = rerun_sink(rerun)?;
            use holospray_app::study;
            use std::io::IsTerminal;
            let (cfg, participants, seed, record, done) = match &resume {
                Some(dir) => {
                    let path = dir.join("study.json");
                    let text = std::fs::read_to_string(&path).map_err(|e| {
                        format!(
                            "cannot resume from {}: {e} (holospray study writes it into its --out)",
                            path.display()
                        )
                    })?;
                    let state: study::StudyState = serde_json::from_str(&text)
                        .map_err(|e| format!("{}: not a study's state: {e}", path.display()))?;
                    let done = state.rows();
                    (state.config, state.participants, state.seed, state.record, done)
                }
                None => {
                    let cfg = load_config(config.as_deref(), None, None, None)?;
                    let n = study::plan(participants, seed, &study::MODES).len();
                    (cfg, participants, seed, !no_record, vec![None; n])
                }
            };
            let threads = threads
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
            let started = std::time::Instant::now();
            let tty = std::io::stderr().is_terminal();
            let mut last_tenth = usize::MAX;
            let record_dir = record.then(|| out.join("trials"));
            let planned = study::resume_study(
                &cfg,
                participants,
                seed,
                threads,
                record_dir.as_deref(),
                rerun.as_ref(),
                done,
                |done, total| {
                    let elapsed = started.elapsed().as_secs_f64();
                    if tty {
                        let width = 30;
                        let filled = done * width / total.max(1);
                        eprint!(
                            "\r[{}{}] {done}/{total} trials, {elapsed:.0} s",
                            "#".repeat(filled),
                            ".".repeat(width - filled)
                        );
                    } else if done * 10 / total.max(1) != last_tenth {
                        last_tenth = done * 10 / total.max(1);
                        eprintln!("{done}/{total} trials, {elapsed:.0} s");
                    }
                },
            )?;
            let state = study::StudyState::of(participants, seed, record, &cfg, &planned);
            let missing = state.trials.iter().filter(|t| t.is_none()).count();
            let rows: Vec<study::TrialRow> = planned.into_iter().flatten().collect();
            if tty {
                eprintln!();
            }
            // The folder is claimed (and made) above; each file written whole or not at all.
            let write =
                |name: &str, bytes: &[u8]| holospray_app::out_dir::write_file(&out, name, bytes);
            let json = serde_json::to_string_pretty(&state).map_err(|e| e.to_string())?;
            write("study.json", json.as_bytes())?;
            write("trials.csv", study::trials_csv(&rows, &Default::default()).as_bytes())?;
            write("summary.csv", study::summary_csv(&rows).as_bytes())?;
            write(
                "time_10_90.png",
                &study::figure(
                    &rows,
                    "time_10_90_s",
                    "TIME FROM 10 % TO 90 % OF THE FINAL SCORE",
                    "SECONDS (MEAN ± SEM)",
                ),
            )?;
            write(
                "mse_bbox.png",
                &study::figure(
                    &rows,
                    "mse_bbox",
                    "MSE PER TEXEL IN THE TARGET'S BOUNDING BOX",
                    "MSE (MEAN ± SEM)",
                ),
            )?;
            holospray::outln!(
                "holospray study: {} × 3 modes × 3 patterns = {} trials, {} finished in {:.1} s",
                participants_text(participants),
                state.trials.len(),
                state.trials.len() - missing,
                started.elapsed().as_secs_f64()
            );
            holospray::outln!(
                "  mode        MSE bbox median (mean ± SEM)    10→90 % s median     final score median"
            );
            let manual = study::summarise(&rows, "manual", None, "mse_bbox").mean;
            for mode in study::MODES {
                let m = study::summarise(&rows, mode, None, "mse_bbox");
                let t = study::summarise(&rows, mode, None, "time_10_90_s");
                let s = study::summarise(&rows, mode, None, "final_score");
                holospray::outln!(
                    "  {mode:<10}  {:.4} ({:.4} ± {}) {:>+5.0} %   {:>6}               {:.3}",
                    m.median,
                    m.mean,
                    shown(m.sem, 4),
                    100.0 * (m.mean / manual - 1.0),
                    shown(t.median, 1),
                    s.median
                );
            }
            holospray::outln!(
                "  wrote {}/trials.csv, summary.csv, time_10_90.png, mse_bbox.png, study.json",
                out.display()
            );
            if missing > 0 {
                let total = state.trials.len();
                let stopped = rows.iter().filter(|r| r.interrupted).count();
                return Err(format!(
                    "the study was interrupted: {} of {total} trials finished ({stopped} stopped, \
                     marked `interrupted` in trials.csv and left out of summary.csv and the \
                     figures); `holospray study --resume {}` runs the {missing} missing",
                    total - missing,
                    out.display()
                ));
            }
            Ok(())
        }
        Command::MakeTargets { out, atlas_size } => {
            let atlas = holospray::domain::atlas::build_atlas(
                &holospray::domain::mesh::builtin_mannequin(),
                atlas_size,
                atlas_size,
            )
            .map_err(|e| e.to_string())?;
            std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
            for name in holospray::domain::mask::BUILTIN_PATTERNS {
                let mask = holospray::domain::mask::generate_pattern(name, &atlas)
                    .map_err(|e| e.to_string())?;
                let path = out.join(format!("{name}.png"));
                std::fs::write(&path, mask.to_png())
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                holospray::outln!(
                    "{}: {} target texels, boundary/area {:.3}",
                    path.display(),
                    mask.target.iter().filter(|&&t| t).count(),
                    mask.boundary_to_area()
                );
            }
            Ok(())
        }
        Command::ExportMannequin { file, atlas_size } => {
            use holospray::domain::mesh::{BUILTIN_PARTS, builtin_mannequin, builtin_part_of};
            let mesh = builtin_mannequin();
            let ext = file.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
            let bytes = match ext.as_str() {
                "obj" => holospray::domain::mesh_io::write_obj(&mesh).into_bytes(),
                "glb" => holospray::domain::mesh_io::write_glb(&mesh),
                _ => return Err(format!("{}: use a .obj or .glb file name", file.display())),
            };
            let atlas = holospray::domain::atlas::build_atlas(&mesh, atlas_size, atlas_size)
                .map_err(|e| e.to_string())?;
            let part_of = builtin_part_of(&atlas);
            let layout = holospray::domain::dose_image::render_atlas_layout(
                &atlas,
                Some(&part_of),
                &BUILTIN_PARTS,
                4,
            );
            let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or("mannequin");
            let png = file.with_file_name(format!("{stem}-atlas.png"));
            std::fs::write(&file, bytes).map_err(|e| format!("{}: {e}", file.display()))?;
            std::fs::write(&png, layout.to_png()).map_err(|e| format!("{}: {e}", png.display()))?;
            holospray::outln!("{}: {} triangles", file.display(), mesh.triangles.len());
            holospray::outln!(
                "{}: the atlas layout ({atlas_size} × {atlas_size} texels, 4 px each): paint the \
                 target white on it and give it as --pattern",
                png.display()
            );
            Ok(())
        }
    }
}

/// Waits until the first headset has connected (a WebXR page joined, hl2ss head poses came
/// in), saying so on stderr; head poses from before the trial are dropped. Ctrl-C ends the wait
/// with no trial run.
fn wait_for_headset(headset: Option<&RealHeadset>) -> Result<(), String> {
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
        if holospray_app::INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst) {
            return Err(format!(
                "stopped while waiting for the headset ({waited:.0} s): no trial was run"
            ));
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
fn real_headset(
    choice: &str,
    link: &LinkArgs,
    hl2ss: &Hl2ssArgs,
) -> Result<Option<RealHeadset>, String> {
    Ok(match choice {
        "webxr" => {
            let (server, token) = webxr_link(link)?;
            Some(RealHeadset::WebXr { server, token })
        }
        "hl2ss" => Some(RealHeadset::Hl2ss(hl2ss_link(hl2ss)?)),
        _ => None,
    })
}

/// Starts the hl2ss link to the HoloLens 2 (its standard ports).
fn hl2ss_link(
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

fn print_summary(command: &str, m: &output::MetricsFile, out: &std::path::Path, wall_s: f64) {
    let x = &m.metrics;
    let reason = match x.stop_reason {
        Some(holospray::components::StopReason::ParticipantDone) => {
            "the participant saw no more progress to make"
        }
        Some(holospray::components::StopReason::MaxDuration) => "the longest trial was reached",
        Some(holospray::components::StopReason::Operator) => "stopped by the operator",
        None => "not stopped",
    };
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
    let t1090 = x.time_10_90_s.map_or(NOT_DEFINED.to_string(), |t| format!("{t:.1} s"));
    holospray::outln!(
        "  score {:.3}   MSE in target bbox {:.3}   10→90 % time {t1090}   coverage {:.1} %",
        x.score,
        x.mse_bbox,
        100.0 * x.coverage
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
