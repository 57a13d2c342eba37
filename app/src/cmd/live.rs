//! `holospray live`.

use super::*;

/// The options of `holospray live`.
#[derive(clap::Args, Debug)]
pub struct LiveArgs {
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Seed of the trial's random draws (the simulated parts: participant, mocap noise, spray).
    /// Default from the configuration: 1.
    #[arg(long, value_parser = holospray::config::parse_seed)]
    pub seed: Option<u64>,
    /// Assistance mode: manual, semi_auto or auto. Default from the configuration.
    #[arg(long)]
    pub mode: Option<String>,
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "live")]
    pub out: PathBuf,
    /// Replace the results an earlier run left in the output folder (only the files it
    /// wrote, as its manifest lists them); without it such a folder is refused.
    #[arg(long)]
    pub overwrite: bool,
    /// Do not record the trial.
    #[arg(long)]
    pub no_record: bool,
    /// Log the trial to Rerun: `save FILE.rrd`, `spawn` (a viewer from `rerun` on the PATH)
    /// or `connect [URL]` (a running viewer; default rerun+http://127.0.0.1:9876/proxy).
    #[arg(long, num_args = 1..=2, value_names = ["HOW", "WHERE"])]
    pub rerun: Option<Vec<String>>,
    /// The headset: `webxr` (a browser opens the printed URL), `hl2ss` (a HoloLens 2
    /// running hl2ss at --hl2ss-host), `sim`, or `none` (no headset and no link: the
    /// motion capture and the robot alone, say to try the hardware out).
    #[arg(long, value_enum, default_value_t = HeadsetChoice::Webxr)]
    pub headset: HeadsetChoice,
    #[command(flatten)]
    pub hl2ss: Hl2ssArgs,
    #[command(flatten)]
    pub link: LinkArgs,
    /// Longest trial in seconds (stop reason `max_duration`; sim.max_duration_s otherwise),
    /// counted from the trial's start.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Start the trial at once instead of waiting for the first headset to connect.
    #[arg(long)]
    pub start_now: bool,
    /// Run the placement check (seed §III-B) instead of waiting for the trial to end: once the
    /// headset is registered, the hologram of `placement.object` is shown at each of
    /// `placement.targets` poses; the person puts the tracked object into it and confirms by
    /// holding it still (or the robot's trigger). Writes placement.csv and
    /// placement_summary.csv; the run ends after the last target.
    #[arg(long)]
    pub placement: bool,
    /// With --placement: show the first target at once instead of after the headset's
    /// registration (a dry run of the routine and the headset's hologram; unregistered, the
    /// hologram is drawn in the mocap frame).
    #[arg(long, requires = "placement")]
    pub placement_unregistered: bool,
}

/// Runs the command.
pub fn run(args: LiveArgs) -> CommandResult {
    let LiveArgs {
        scene: SceneArgs { pattern, config },
        seed,
        mode,
        out,
        overwrite,
        no_record,
        rerun,
        headset,
        link: link_args,
        duration,
        start_now,
        hl2ss: hl2ss_args,
        placement,
        placement_unregistered,
    } = args;
    let _out = claim_out(&out, "live", overwrite, &[])?;
    let rerun = rerun_sink(rerun)?;
    if let Some(d) = duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(format!("--duration must be a positive number of seconds (it is {d})").into());
    }
    let mut cfg = load_config(config.as_deref(), pattern, seed, mode)?;
    if let Some(d) = duration {
        cfg.sim.max_duration_s = d;
    }
    let scene = load_scene(&cfg).map_err(|e| e.to_string())?;
    if cfg.lab.vrpn.is_some() && headset == HeadsetChoice::Sim {
        return Err("with the live motion capture the headset must be a real one \
                    (--headset webxr or hl2ss, or none): the simulated headset's marker \
                    is not in the lab's mocap"
            .into());
    }
    if placement {
        crate::trial::check_placement_object(&cfg, cfg.lab.vrpn.is_some())
            .map_err(|e| e.to_string())?;
    }
    let real = real_headset(headset, &link_args, &hl2ss_args)?;
    if !start_now {
        wait_for_headset(real.as_ref())?;
    }
    let headset = match real {
        Some(h) => SimHeadset::Real(h),
        None if headset == HeadsetChoice::Sim => SimHeadset::Simulated,
        None => SimHeadset::None,
    };
    let source = crate::lab_links(&cfg).source(Mover::default(), headset);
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
    let mut setup = TrialSetup::new(&cfg, &scene, source)
        .recorded((!no_record).then(|| out.join("trial.mcap")))
        .with_rerun(rerun.as_ref())
        .map_err(|e| e.to_string())?;
    if placement {
        use holospray_placement::plugin::Start;
        let start = if placement_unregistered { Start::AtOnce } else { Start::Registered };
        setup = setup.with_placement(start).map_err(|e| e.to_string())?;
    }
    let mut app = setup.build_app().map_err(|e| e.to_string())?;
    let started = std::time::Instant::now();
    use std::io::Write as _;
    let _ = std::io::stdout().flush();
    let (_, frame_times) = crate::run_in_real_time(&mut app);
    let metrics = run_and_write(&mut app, &out, 0)?;
    {
        let f = frame_times.summary();
        let path = out.join("frame_times.json");
        let text = serde_json::to_string_pretty(&f).unwrap_or_default();
        std::fs::write(&path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        holospray::outln!(
            "holospray: {} frames of {:.1} ms: median {:.2} ms, p99 {:.2} ms, longest {:.1} ms, \
             {} over three steps; {}",
            f.frames,
            f.step_s * 1e3,
            f.p50_ms,
            f.p99_ms,
            f.max_ms,
            f.over_3x_step,
            path.display()
        );
    }
    if let Some(link) = app.world().get_resource::<holospray_headset::HeadsetLink>() {
        let path = out.join("headset_link.json");
        let text = serde_json::to_string_pretty(&link.summary()).unwrap_or_default();
        std::fs::write(&path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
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
        std::fs::write(&path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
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
    for line in crate::placement::write_check(app.world(), &out, "")? {
        holospray::outln!("{line}");
    }
    print_summary("live", &metrics, &out, started.elapsed().as_secs_f64());
    if let Some(holospray_rerun::RerunSink::Save(p)) = &rerun {
        holospray::outln!("  Rerun log {} (open it with `rerun {}`)", p.display(), p.display());
    }
    Ok(())
}
