//! `holospray mirror`.

use super::*;

/// The options of `holospray mirror`.
#[derive(clap::Args, Debug)]
pub struct MirrorArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Seed of the first trial (of the study, with --study). Default from the configuration: 1.
    #[arg(long, value_parser = holospray::config::parse_seed)]
    pub seed: Option<u64>,
    /// Assistance mode of the first trial (switchable in the window). Default from the
    /// configuration.
    #[arg(long)]
    pub mode: Option<String>,
    /// The simulated participant, numbered from 1 as in a study's trials.csv.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..), conflicts_with = "study")]
    pub participant: u32,
    /// Folder of the trials' recordings.
    #[arg(long, value_name = "DIR", default_value = "mirror")]
    pub out: PathBuf,
    /// Replace the results an earlier run left in the output folder (only the files it
    /// wrote, as its manifest lists them); without it such a folder is refused.
    #[arg(long)]
    pub overwrite: bool,
    /// Do not record the trials.
    #[arg(long)]
    pub no_record: bool,
    /// Leave out the simulated headset and its calibration (no view through the headset).
    #[arg(long)]
    pub no_headset: bool,
    /// Log each trial to Rerun, as `simulate --rerun` does.
    #[arg(long, num_args = 1..=2, value_names = ["HOW", "WHERE"])]
    pub rerun: Option<Vec<String>>,
    /// Open on this view: orbit, or headset (through the headset, once it is registered).
    #[arg(long, value_enum, default_value_t = ViewChoice::Orbit)]
    pub view: ViewChoice,
    /// Run the trial to this many seconds before the window opens (for a picture of a
    /// trial under way).
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    pub at: f64,
    /// Save a screenshot to FILE.png after --frames frames (each 1/60 s of the trial) and
    /// exit, once the renderer has compiled everything (documentation, tests).
    #[arg(long, value_name = "FILE")]
    pub screenshot: Option<PathBuf>,
    /// Frames before the screenshot.
    #[arg(long, value_name = "N", default_value_t = 60)]
    pub frames: u32,
    /// Show a recorded trial (trial.mcap) replayed from its inputs instead of a simulated
    /// one; switching the mode in the window replays it under that mode (a counterfactual).
    /// Replays are not recorded again.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["pattern", "seed", "participant", "drive"])]
    pub replay: Option<PathBuf>,
    /// Open on the live source: the lab's hardware in the `[lab]` of --config lab.toml (the
    /// motion capture over VRPN, the robot over its serial port; plugins/lab/README.md). The window's source section switches between simulated, replay and
    /// live. With --study, every trial of the session runs on them.
    #[arg(long, conflicts_with_all = ["replay", "drive"])]
    pub live: bool,
    /// With --live: each trial runs the placement check (seed §III-B) once the headset is
    /// registered: the hologram of `placement.object` at each target, in the headset and in
    /// the view; the panel shows each placement's error, the mean ± SD and the verdict, and
    /// confirms with a button or P (holding the object still confirms too). Files in --out:
    /// TRIAL-placement.csv and TRIAL-placement_summary.csv. With --study, the check is offered
    /// after each calibration instead (files in --out/placement/).
    #[arg(long, requires = "live")]
    pub placement: bool,
    /// With --placement: show the first target at once instead of after the registration
    /// (a dry run; unregistered, the headset draws the hologram in the mocap frame).
    #[arg(long, requires = "placement")]
    pub placement_unregistered: bool,
    /// Who moves the robot: the simulated participant, or you at the desk (the cursor on
    /// the mannequin aims, Space sprays, Q/E stand-off, arrow keys tilt). Also in the window.
    #[arg(long, value_enum, default_value_t = DriveChoice::Participant)]
    pub drive: DriveChoice,
    /// Run a study session of this many participants in the window, as `holospray study`
    /// plans it (each participant all three modes on all three patterns, the modes in a
    /// counterbalanced order), step by step: the participant's details and consent, the
    /// calibration walk, per mode an instruction, a practice trial, the scored trials, the
    /// NASA-TLX and a break. --seed is the study's. On the simulated sources, or with --live
    /// the lab's. Files in --out (session.json, participants.csv, trials.csv, tlx.csv,
    /// summary.csv, trials/*.mcap), saved after every step.
    #[arg(long, value_name = "N", conflicts_with_all = ["replay", "pattern", "mode", "at"], value_parser = clap::value_parser!(u32).range(1..))]
    pub study: Option<u32>,
    /// Continue the study session in --out where it was left (a closed window, a crash): a
    /// trial cut off is kept as interrupted and run again.
    #[arg(long, requires = "study")]
    pub resume: bool,
    /// In a study, go on by itself wherever no one needs to answer (start each trial, accept
    /// a solved calibration, pass the instruction and break screens, skip the placement
    /// check); the participant's form and the NASA-TLX still wait.
    #[arg(long, requires = "study")]
    pub study_auto: bool,
    /// The headset: `sim` (the simulated one, calibrated against the simulated mocap),
    /// `webxr` (a real headset's browser opens the printed URL; its viewer pose is the
    /// headset's pose, and it sees the mannequin in its dose colours), `hl2ss` (a HoloLens 2
    /// running hl2ss at --hl2ss-host) or `none` (as --no-headset).
    #[arg(long, value_enum, default_value_t = HeadsetChoice::Sim, conflicts_with = "no_headset")]
    pub headset: HeadsetChoice,
    #[command(flatten)]
    pub hl2ss: Hl2ssArgs,
    #[command(flatten)]
    pub link: LinkArgs,
}

/// Runs the command.
pub fn run(args: MirrorArgs) -> CommandResult {
    let MirrorArgs {
        scene: SceneArgs { pattern, config },
        seed,
        mode,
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
        resume,
        study_auto,
        headset,
        link: link_args,
        hl2ss: hl2ss_args,
        placement,
        placement_unregistered,
    } = args;
    let inputs: Vec<&std::path::Path> = replay.iter().map(|p| p.as_path()).collect();
    // A study at the mirror goes on in its folder session after session (each session
    // keeps the other participants' rows); a plain session owns its folder.
    // Nothing recorded and no study: nothing goes to the folder, so none is claimed (or made).
    let _out = match study {
        Some(_) if !overwrite => {
            Some(crate::out_dir::claim(&out, "mirror", crate::out_dir::Earlier::Continue, &inputs)?)
        }
        None if no_record && !placement => None,
        _ => Some(claim_out(&out, "mirror", overwrite, &inputs)?),
    };
    // The flag counts from 1, the code from 0.
    let participant = participant - 1;
    use crate::mirror_cmd::*;
    let rerun = rerun_sink(rerun)?;
    let cfg_mode = mode.clone();
    let cfg = load_config(config.as_deref(), pattern, seed, mode)?;
    if !(at.is_finite() && at >= 0.0) {
        return Err(format!("--at must be a time in seconds, 0 or more (it is {at})").into());
    }
    let headset = match real_headset(headset, &link_args, &hl2ss_args)? {
        Some(h) => SimHeadset::Real(h),
        None if no_headset || headset == HeadsetChoice::None => SimHeadset::None,
        None => SimHeadset::Simulated,
    };
    if placement {
        crate::trial::check_placement_object(&cfg, cfg.lab.vrpn.is_some())
            .map_err(|e| e.to_string())?;
    }
    use holospray_placement::plugin::Start;
    let start = if placement_unregistered { Start::AtOnce } else { Start::Registered };
    let options = MirrorOptions {
        record_dir: (!no_record).then(|| out.clone()),
        rerun,
        headset,
        lab: Default::default(),
        placement: placement.then(|| (start, out.clone())),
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
    let camera = match view {
        ViewChoice::Headset => holospray_mirror::ViewCamera::Headset,
        ViewChoice::Orbit => holospray_mirror::ViewCamera::Orbit,
    };
    let capture = screenshot.map(|path| holospray_mirror::Capture {
        path,
        frames,
        sim_s_per_frame: 1.0 / 60.0,
    });
    if let Some(participants) = study {
        use crate::session::{LabSession, SessionConfig, SessionSources};
        let sources = if live {
            live_sources(&cfg, &options.headset)?;
            SessionSources { links: crate::lab_links(&cfg), headset: options.headset, desk: false }
        } else {
            SessionSources {
                links: Default::default(),
                headset: options.headset,
                desk: drive == DriveChoice::Desk,
            }
        };
        let config = SessionConfig {
            base: cfg.clone(),
            participants,
            seed: cfg.sim.seed,
            out: out.clone(),
            record: !no_record,
            rerun: options.rerun,
            sources,
            placement,
        };
        let (lab, interrupted) = LabSession::open(config, resume)?;
        for name in interrupted {
            holospray::outln!(
                "holospray: {name} was cut off: kept as interrupted (its row replayed from its \
                 recording), and run again"
            );
        }
        let (session, runner) =
            holospray_mirror::study::StudySession::open(Box::new(lab), study_auto)?;
        holospray::outln!(
            "holospray: study session of {} (seed {}){}: files in {}",
            participants_text(participants),
            cfg.sim.seed,
            if live { " on the lab's sources" } else { "" },
            out.display()
        );
        let mut app = crate::mirror_cmd::mirror_app(runner, capture, camera);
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
    if drive == DriveChoice::Desk {
        hint.driver = holospray_mirror::Driver::Desk;
    }
    let switch = source_switch(cfg.clone(), options);
    let mut runner = holospray_mirror::TrialRunner::from_source(switch, source, hint)?;
    // A replay opens under its recorded mode; --mode asks for the counterfactual.
    if let (Some(_), Some(m)) = (&replay, &cfg_mode)
        && *m != runner.setup.mode
    {
        let setup = holospray_mirror::TrialChoice { mode: m.clone(), ..runner.setup.clone() };
        runner.restart(setup)?;
    }
    let steps = (at / runner.dt()).round() as u64;
    for _ in 0..steps {
        if !runner.step() {
            break;
        }
    }
    let exit = crate::mirror_cmd::mirror_app(runner, capture, camera).run();
    match exit {
        bevy::app::AppExit::Success => Ok(()),
        bevy::app::AppExit::Error(_) => Err("the mirror stopped with an error".into()),
    }
}
