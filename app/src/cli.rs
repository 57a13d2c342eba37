//! The command line: every command, its options and their help texts (clap derives).
//! `main.rs` runs them; tests read the help texts from here.

use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "holospray",
    version,
    about = "Shared-control spraying with AR feedback: simulate, score and record spraying trials.",
    long_about = "holospray simulates the virtual liquid of a handheld spraying robot over a \
                  mannequin, decides how much the robot helps, scores the result against a target \
                  pattern, and shows the dose map. Every default is documented in \
                  assets/holospray.toml."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// The mirror's first trial (the window starts the next ones).
#[derive(clap::Args, Debug)]
pub struct TrialArgs {
    /// Target pattern: area, strips, islands, or a PNG mask over the mannequin's atlas.
    /// Default from the configuration.
    #[arg(long)]
    pub pattern: Option<String>,
    /// Seed of the first trial (of the study, with --study). Default from the configuration: 1.
    #[arg(long, value_parser = holospray::config::parse_seed)]
    pub seed: Option<u64>,
    /// Assistance mode of the first trial (switchable in the window). Default from the
    /// configuration.
    #[arg(long)]
    pub mode: Option<String>,
    /// Configuration file (TOML).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// The live trial.
#[derive(clap::Args, Debug)]
pub struct LiveTrialArgs {
    /// Target pattern: area, strips, islands, or a PNG mask over the mannequin's atlas.
    /// Default from the configuration.
    #[arg(long)]
    pub pattern: Option<String>,
    /// Seed of the trial's random draws (the simulated parts: participant, mocap noise, spray).
    /// Default from the configuration: 1.
    #[arg(long, value_parser = holospray::config::parse_seed)]
    pub seed: Option<u64>,
    /// Assistance mode: manual, semi_auto or auto. Default from the configuration.
    #[arg(long)]
    pub mode: Option<String>,
    /// Configuration file (TOML); the lab's hardware is its [lab] section.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// The WebXR link's options (`--headset webxr`).
#[derive(clap::Args, Clone, Debug)]
pub struct LinkArgs {
    /// Where the headset link listens: loopback unless you say otherwise (a headset on the
    /// network needs e.g. 0.0.0.0:8090, and --tls: WebXR needs HTTPS off loopback).
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8090")]
    pub listen: std::net::SocketAddr,
    /// The pairing token (default: a fresh random one, printed).
    #[arg(long, value_name = "TOKEN")]
    pub token: Option<String>,
    /// Serve the page and the link over HTTPS/WSS with a self-signed certificate, made once
    /// and kept in $XDG_CONFIG_HOME/holospray/tls (~/.config/holospray/tls): the headset's
    /// browser asks to accept it the first time (compare the printed SHA-256 fingerprint).
    #[arg(long)]
    pub tls: bool,
    /// Serve HTTPS/WSS with the lab's own certificate instead (PEM; the chain, leaf first).
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The private key of --tls-cert (PEM: PKCS#8, PKCS#1 or SEC1).
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
}

#[derive(Subcommand)]
pub enum Command {
    /// Run a trial in real time with the lab's hardware and real headsets.
    ///
    /// Run a trial in real time for real peers: the lab's hardware (`--config lab.toml`: the
    /// motion capture over VRPN, the robot over its serial port; README "Live lab hardware"),
    /// a headset over the built-in WebXR page (`--headset webxr`), hl2ss, or the simulated
    /// headset. What the configuration leaves out is simulated (the mocap and the participant)
    /// or absent (the robot). With a headset link the trial starts when the first headset has
    /// connected (or at once with --start-now). Writes DIR/metrics.json, DIR/dose.png,
    /// DIR/trial.mcap (unless --no-record), DIR/headset_link.json (with --headset webxr or
    /// hl2ss: what the link saw) and DIR/lab_links.json (with a [lab] in the configuration:
    /// what the motion capture and robot links saw). Ctrl-C stops the trial.
    Live {
        #[command(flatten)]
        trial: LiveTrialArgs,
        /// Output directory.
        #[arg(long, value_name = "DIR", default_value = "live")]
        out: PathBuf,
        /// Replace the results an earlier run left in the output folder (only the files it
        /// wrote, as its manifest lists them); without it such a folder is refused.
        #[arg(long)]
        overwrite: bool,
        /// Do not record the trial.
        #[arg(long)]
        no_record: bool,
        /// The headset: `webxr` (a browser opens the printed URL), `hl2ss` (a HoloLens 2
        /// running hl2ss at --hl2ss-host), `sim`, or `none` (no headset and no link: the
        /// motion capture and the robot alone, say to try the hardware out).
        #[arg(long, default_value = "webxr", value_parser = ["sim", "webxr", "hl2ss", "none"])]
        headset: String,
        #[command(flatten)]
        hl2ss: Hl2ssArgs,
        #[command(flatten)]
        link: LinkArgs,
        /// Longest trial in seconds (stop reason `max_duration`; sim.max_duration_s otherwise),
        /// counted from the trial's start.
        #[arg(long, value_name = "S")]
        duration: Option<f64>,
        /// Start the trial at once instead of waiting for the first headset to connect.
        #[arg(long)]
        start_now: bool,
    },
    /// Run one simulated trial headless and write DIR/metrics.json and DIR/dose.png.
    ///
    /// A simulated participant sweeps the target pattern with the robot (hand speed, tremor and
    /// reaction time drawn from the seed) until it sees no more reasonable progress or the
    /// longest trial is reached. Same seed and inputs, byte-identical outputs.
    Simulate {
        /// Target pattern: area, strips, islands (the seed's fig. 9), or a PNG mask over the
        /// mannequin's atlas (white = target). Default from the configuration: area.
        #[arg(long)]
        pattern: Option<String>,
        /// Seed of every random draw (participant, mocap noise, spray). Default from the
        /// configuration: 1.
        #[arg(long, value_parser = holospray::config::parse_seed)]
        seed: Option<u64>,
        /// Longest trial in seconds (the participant usually stops earlier).
        #[arg(long, value_name = "S")]
        duration: Option<f64>,
        /// Output directory (created if missing).
        #[arg(long, value_name = "DIR", default_value = "out")]
        out: PathBuf,
        /// Replace the results an earlier run left in the output folder (only the files it
        /// wrote, as its manifest lists them); without it such a folder is refused.
        #[arg(long)]
        overwrite: bool,
        /// Assistance mode (default from the configuration: manual).
        #[arg(long)]
        mode: Option<String>,
        /// The simulated participant, numbered from 1 as in a study's trials.csv and file names;
        /// each has its own traits.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
        participant: u32,
        /// Draw the participant's traits from this study seed, as `holospray study --seed S`
        /// does (otherwise from --seed): with a trials.csv row's seed, mode, pattern and
        /// participant, this re-runs that row exactly.
        #[arg(long, value_name = "S", value_parser = holospray::config::parse_seed)]
        study_seed: Option<u64>,
        /// Configuration file (TOML); missing fields keep the defaults of
        /// assets/holospray.toml.
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Do not record the trial (by default it is recorded to DIR/trial.mcap).
        #[arg(long)]
        no_record: bool,
        /// Add the simulated headset and its calibration (the wearer does the calibration walk,
        /// then steps up to the mannequin and watches its chest); it changes nothing of the spray or the metrics.
        #[arg(long)]
        headset: bool,
        /// Log the run to Rerun: `save FILE.rrd`, `spawn` (a viewer from `rerun` on the PATH)
        /// or `connect [URL]` (a running viewer; default rerun+http://127.0.0.1:9876/proxy).
        #[arg(long, num_args = 1..=2, value_names = ["HOW", "WHERE"])]
        rerun: Option<Vec<String>>,
    },
    /// Open the desktop mirror: the AR view on a monitor, on a simulated trial in progress.
    ///
    /// The mannequin in its dose colours, the robot with its nozzle on the gantry, the spray,
    /// the headset and its view frustum; an orbit camera and the view through the headset; the
    /// trial's controls (mode, participant, pattern, seed, stop, new trial), its metrics and
    /// live plots. Each trial is the one `simulate` would run with the same settings, and is
    /// recorded to DIR/trial-NN-….mcap. Needs a display (X11; `xvfb-run` without one).
    Mirror {
        #[command(flatten)]
        trial: TrialArgs,
        /// The simulated participant, numbered from 1 as in a study's trials.csv; with --study,
        /// the first participant of this session.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
        participant: u32,
        /// Folder of the trials' recordings.
        #[arg(long, value_name = "DIR", default_value = "mirror")]
        out: PathBuf,
        /// Replace the results an earlier run left in the output folder (only the files it
        /// wrote, as its manifest lists them); without it such a folder is refused.
        #[arg(long)]
        overwrite: bool,
        /// Do not record the trials.
        #[arg(long)]
        no_record: bool,
        /// Leave out the simulated headset and its calibration (no view through the headset).
        #[arg(long)]
        no_headset: bool,
        /// Log each trial to Rerun, as `simulate --rerun` does.
        #[arg(long, num_args = 1..=2, value_names = ["HOW", "WHERE"])]
        rerun: Option<Vec<String>>,
        /// Open on this view: orbit, or headset (through the headset, once it is registered).
        #[arg(long, default_value = "orbit", value_parser = ["orbit", "headset"])]
        view: String,
        /// Run the trial to this many seconds before the window opens (for a picture of a
        /// trial under way).
        #[arg(long, value_name = "S", default_value_t = 0.0)]
        at: f64,
        /// Save a screenshot to FILE.png after --frames frames (each 1/60 s of the trial) and
        /// exit, once the renderer has compiled everything (documentation, tests).
        #[arg(long, value_name = "FILE")]
        screenshot: Option<PathBuf>,
        /// Frames before the screenshot.
        #[arg(long, value_name = "N", default_value_t = 60)]
        frames: u32,
        /// Show a recorded trial (trial.mcap) replayed from its inputs instead of a simulated
        /// one; switching the mode in the window replays it under that mode (a counterfactual).
        /// Replays are not recorded again.
        #[arg(long, value_name = "FILE", conflicts_with_all = ["pattern", "seed", "participant", "drive"])]
        replay: Option<PathBuf>,
        /// Open on the live source: the lab's hardware in the [lab] of --config lab.toml (the
        /// motion capture over VRPN, the robot over its serial port; README "Live lab
        /// hardware"). The window's source section switches between simulated, replay and
        /// live.
        #[arg(long, conflicts_with_all = ["replay", "study", "drive"])]
        live: bool,
        /// Who moves the robot: the simulated participant, or you at the desk (the cursor on
        /// the mannequin aims, Space sprays, Q/E stand-off, arrow keys tilt). Also in the window.
        #[arg(long, default_value = "participant", value_parser = ["participant", "desk"])]
        drive: String,
        /// Run a study of this many participants in the window, as `holospray study` plans it
        /// (each participant all three modes on all three patterns, the modes in a
        /// counterbalanced order), one participant at a time from --participant on, with the
        /// NASA-TLX after each mode. --seed is the study's; results in --out (trials.csv with
        /// the TLX, tlx.csv, summary.csv, trials/*.mcap), saved after every trial and form.
        #[arg(long, value_name = "N", conflicts_with_all = ["replay", "pattern", "mode", "at"], value_parser = clap::value_parser!(u32).range(1..))]
        study: Option<u32>,
        /// In a study, start each trial as soon as the last one (and its form) is done.
        #[arg(long, requires = "study")]
        study_auto: bool,
        /// The headset: `sim` (the simulated one, calibrated against the simulated mocap) or
        /// `webxr` (a real headset's browser opens the printed URL; its viewer pose is the
        /// headset's pose, and it sees the mannequin in its dose colours).
        #[arg(long, default_value = "sim", value_parser = ["sim", "webxr", "hl2ss"], conflicts_with = "no_headset")]
        headset: String,
        #[command(flatten)]
        hl2ss: Hl2ssArgs,
        #[command(flatten)]
        link: LinkArgs,
    },
    /// Re-run a recorded trial from its inputs, and write DIR/metrics.json and DIR/dose.png as
    /// `simulate` does.
    ///
    /// With the recorded mode the metrics are the recording's, to the bit. With --mode, the same
    /// person's motion and trigger under another assistance mode: a counterfactual (what would
    /// semi_auto have done with this motion?), printed beside the recorded metrics. A recording
    /// cut short (a killed process) is replayed as far as it goes.
    Replay {
        /// The recording (trial.mcap, as `simulate` or `study` write it).
        recording: PathBuf,
        /// Output directory.
        #[arg(long, value_name = "DIR", default_value = "replay")]
        out: PathBuf,
        /// Replace the results an earlier run left in the output folder (only the files it
        /// wrote, as its manifest lists them); without it such a folder is refused.
        #[arg(long)]
        overwrite: bool,
        /// Replay under this assistance mode instead of the recorded one(s).
        #[arg(long)]
        mode: Option<String>,
        /// Log the run to Rerun: `save FILE.rrd`, `spawn` (a viewer from `rerun` on the PATH)
        /// or `connect [URL]` (a running viewer; default rerun+http://127.0.0.1:9876/proxy).
        #[arg(long, num_args = 1..=2, value_names = ["HOW", "WHERE"])]
        rerun: Option<Vec<String>>,
    },
    /// Register the headset's world frame to the motion capture (seed §III): T_ho, T_ro, the
    /// clock offset and the residuals, from a simulated walk or a recorded CSV.
    ///
    /// The walk: walk round the arena for a few seconds while turning your head left-right and
    /// nodding up-down. POSES.csv has the header `t,source,px,py,pz,qx,qy,qz,qw`, one pose per
    /// row, `source` `mocap` (the headset marker) or `headset` (the headset's own pose of its
    /// optical centre), each stamped by its own clock in seconds; pairing, clock offset and
    /// hold-off are done here.
    Calibrate {
        /// A recorded CSV of the two pose streams.
        #[arg(value_name = "POSES.csv", conflicts_with_all = ["simulate", "sweep", "walks"])]
        poses: Option<PathBuf>,
        /// Calibrate a simulated walk (simulated mocap and headset, with their noise, drift and
        /// clocks), and compare with the hidden truth.
        #[arg(long)]
        simulate: bool,
        /// Pairs used for the solve (default: calibration.pairs = 500; a CSV uses all its pairs
        /// unless this is given).
        #[arg(long)]
        pairs: Option<usize>,
        /// Seed of the simulated walk.
        #[arg(long, default_value_t = 1, value_parser = holospray::config::parse_seed)]
        seed: u64,
        /// Print JSON (t_ho and t_ro as 4×4 row-major arrays, clock_offset_s, pairs,
        /// residual_mm, residual_mrad, and in simulation error_mm, error_mrad).
        #[arg(long)]
        json: bool,
        /// Write the simulated walk's two streams as a poses CSV.
        #[arg(long, value_name = "FILE", requires = "simulate")]
        write_csv: Option<PathBuf>,
        /// After the batch, track S seconds of the simulated walk with its drift and jumps
        /// (headset.jumps_per_minute), and report the jumps, how many were detected, false
        /// detections, each recovery (until the hologram is back within 2 mm) and the error's
        /// median and 95th percentile.
        #[arg(long, value_name = "S", requires = "simulate")]
        track: Option<f64>,
        /// The seed's fig. 3: registration error against the number of pairs (50 to 2000, 10
        /// simulated walks each), written as DIR/sweep.csv and DIR/sweep.png, with each walk's
        /// outcomes in DIR/sweep.json. Ctrl-C starts no new walk, keeps the finished ones and
        /// exits 2; --resume DIR then runs the rest.
        #[arg(long)]
        sweep: bool,
        /// Go on with the interrupted sweep in DIR (its seed and configuration from
        /// DIR/sweep.json): the folder then equals an uninterrupted sweep's.
        #[arg(long, value_name = "DIR", requires = "sweep", conflicts_with_all = ["out", "overwrite", "seed", "config"])]
        resume: Option<PathBuf>,
        /// Calibrate N walks of the second, independent walk generator for each of four clock
        /// offsets (in sync, +10, +37, −60 ms), written to DIR/walks.json with each walk's streams
        /// and its pairs at the true offset (for another tool, such as OpenCV's hand-eye
        /// calibration, to solve the same walks).
        #[arg(long, value_name = "N", conflicts_with_all = ["simulate", "sweep"])]
        walks: Option<u64>,
        /// Calibrate N simulated walks of calibration.pairs pairs and set each one's predicted
        /// hologram error and 95 % bound against its true error: DIR/coverage.csv and
        /// DIR/coverage.png (the bound against the true error), and how many walks lie under
        /// their bound.
        #[arg(long, value_name = "N", conflicts_with_all = ["simulate", "sweep", "walks"])]
        coverage: Option<u64>,
        /// Output directory of --sweep, --walks and --coverage.
        #[arg(long, value_name = "DIR", default_value = "out")]
        out: PathBuf,
        /// Replace the results an earlier run left in the output folder (only the files it
        /// wrote, as its manifest lists them); without it such a folder is refused.
        #[arg(long)]
        overwrite: bool,
        /// Configuration file (TOML).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
    },
    /// Run the seed's user study headless: every simulated participant does each assistance
    /// mode once on each pattern (9 trials), modes in a counterbalanced (Latin square) order.
    ///
    /// Writes DIR/trials.csv (one row per trial), DIR/summary.csv (per mode × pattern: median,
    /// mean, SEM of each metric), DIR/time_10_90.png and DIR/mse_bbox.png (the seed's figs. 6
    /// and 7: mean ± SEM by mode and round), and DIR/study.json (the study's state). Trials run
    /// on every core; the same seed gives the same files.
    ///
    /// Ctrl-C starts no new trial and stops the running ones as the operator would: they are
    /// marked `interrupted` in trials.csv and left out of summary.csv and the figures; `study
    /// --resume DIR` then runs exactly the trials missing, and the folder ends as an
    /// uninterrupted run's.
    Study {
        /// Number of simulated participants (the seed had 18), at least 1.
        #[arg(long, default_value_t = 18, value_parser = clap::value_parser!(u32).range(1..))]
        participants: u32,
        /// Seed of the study (participants' traits, and each trial's randomness).
        #[arg(long, default_value_t = 1, value_parser = holospray::config::parse_seed)]
        seed: u64,
        /// Output directory.
        #[arg(long, value_name = "DIR", default_value = "study")]
        out: PathBuf,
        /// Replace the results an earlier run left in the output folder (only the files it
        /// wrote, as its manifest lists them); without it such a folder is refused.
        #[arg(long)]
        overwrite: bool,
        /// Worker threads (default: one per core).
        #[arg(long)]
        threads: Option<usize>,
        /// Configuration file (TOML).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Do not record the trials (by default each is recorded to DIR/trials/*.mcap).
        #[arg(long)]
        no_record: bool,
        /// Log every trial to Rerun: `save FILE.rrd` (one file per trial, named after it:
        /// FILE-p01-t1-manual-area.rrd, …), `spawn` or `connect [URL]` (each trial its own
        /// recording in the viewer).
        #[arg(long, num_args = 1..=2, value_names = ["HOW", "WHERE"])]
        rerun: Option<Vec<String>>,
        /// Go on with the interrupted study in DIR (its participants, seed, configuration and
        /// recording as it was started), running the trials it lacks.
        #[arg(long, value_name = "DIR", conflicts_with_all = ["participants", "seed", "out", "overwrite", "config", "no_record"])]
        resume: Option<PathBuf>,
    },
    /// Write the built-in target patterns (area, strips, islands) as PNG masks into DIR.
    MakeTargets {
        /// Output directory.
        #[arg(long, value_name = "DIR", default_value = "assets/targets")]
        out: PathBuf,
        /// Atlas resolution of the masks.
        #[arg(long, default_value_t = 256)]
        atlas_size: u32,
    },
    /// Write the built-in mannequin mesh (.obj or .glb, with its UV atlas) and its atlas layout
    /// as a PNG, to paint your own target masks over, or to start your own mesh from.
    ///
    /// The layout (FILE's name with -atlas.png, e.g. mannequin-atlas.png) is the atlas at 4
    /// pixels per texel: the surface grey, shaded by how much it faces up, with a contour line
    /// every 5 cm of height, the front, back and head outlined and named in red. Paint the
    /// target white on it and use the picture as the target pattern (target.pattern in the
    /// configuration): every colour of the layout itself reads as not target.
    ExportMannequin {
        /// Output file; its extension chooses the format (.obj or .glb).
        file: PathBuf,
        /// Atlas resolution of the layout (as mannequin.atlas_size).
        #[arg(long, default_value_t = 256, value_parser = clap::value_parser!(u32).range(8..=4096))]
        atlas_size: u32,
    },
}

/// Where the HoloLens 2 is and what it may be left holding.
#[derive(clap::Args, Debug, Clone)]
pub struct Hl2ssArgs {
    /// The HoloLens 2's address for `--headset hl2ss` (its Spatial Input on port 3812, its
    /// Unity Message Queue on 3816, the version asked on 3809).
    #[arg(long, value_name = "HOST", required_if_eq("headset", "hl2ss"))]
    pub hl2ss_host: Option<String>,
    /// Textures the hl2ss link may leave on the headset over its life, MiB (Remote Unity Scene
    /// frees none): past it the atlas picture above the mannequin is hidden; the coloured
    /// patches on the mannequin go on.
    #[arg(long, value_name = "MB", default_value_t = 64.0)]
    pub hl2ss_texture_mb: f64,
}
