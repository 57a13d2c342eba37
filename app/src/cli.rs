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

/// The mannequin's target and the configuration, for the commands that run trials as they
/// come (the mirror, live).
#[derive(clap::Args, Debug)]
pub struct SceneArgs {
    /// Target pattern: area, strips, islands, practice (a study's practice trials), or a PNG
    /// mask over the mannequin's atlas.
    /// Default from the configuration.
    #[arg(long)]
    pub pattern: Option<String>,
    /// Configuration file (TOML); the lab's hardware is its `[lab]` section.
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
    /// motion capture over VRPN, the robot over its serial port; plugins/lab/README.md),
    /// a headset over the built-in WebXR page (`--headset webxr`), hl2ss, or the simulated
    /// headset. What the configuration leaves out is simulated (the mocap and the participant)
    /// or absent (the robot). With a headset link the trial starts when the first headset has
    /// connected (or at once with --start-now). Writes DIR/metrics.json, DIR/dose.png,
    /// DIR/trial.mcap (unless --no-record), DIR/headset_link.json (with --headset webxr or
    /// hl2ss: what the link saw) and DIR/lab_links.json (with a `[lab]` in the configuration:
    /// what the motion capture and robot links saw). Ctrl-C stops the trial.
    Live(crate::cmd::live::LiveArgs),
    /// Run one simulated trial headless and write DIR/metrics.json and DIR/dose.png.
    ///
    /// A simulated participant sweeps the target pattern with the robot (hand speed, tremor and
    /// reaction time drawn from the seed) until it sees no more reasonable progress or the
    /// longest trial is reached. Same seed and inputs, byte-identical outputs.
    Simulate(crate::cmd::simulate::SimulateArgs),
    /// Open the desktop mirror: the AR view on a monitor, on a simulated trial in progress.
    ///
    /// The mannequin in its dose colours, the robot with its nozzle on the gantry, the spray,
    /// the headset and its view frustum; an orbit camera and the view through the headset; the
    /// trial's controls (mode, participant, pattern, seed, stop, new trial), its metrics and
    /// live plots. Each trial is the one `simulate` would run with the same settings, and is
    /// recorded to DIR/trial-NN-….mcap. Needs a display (X11; `xvfb-run` without one).
    Mirror(crate::cmd::mirror::MirrorArgs),
    /// Re-run a recorded trial from its inputs, and write DIR/metrics.json and DIR/dose.png as
    /// `simulate` does.
    ///
    /// With the recorded mode the metrics are the recording's, to the bit. With --mode, the same
    /// person's motion and trigger under another assistance mode: a counterfactual (what would
    /// semi_auto have done with this motion?), printed beside the recorded metrics. A recording
    /// cut short (a killed process) is replayed as far as it goes.
    Replay(crate::cmd::replay::ReplayArgs),
    /// Register the headset's world frame to the motion capture (seed §III): T_ho, T_ro, the
    /// clock offset and the residuals, from a simulated walk or a recorded CSV.
    ///
    /// The walk: walk round the arena for a few seconds while turning your head left-right and
    /// nodding up-down. POSES.csv has the columns `t,source,px,py,pz,qx,qy,qz,qw` (named in its
    /// header, in any order; other columns are ignored), one pose per row, `source` `mocap` (the
    /// headset marker) or `headset` (the headset's own pose of its optical centre), each stamped
    /// by its own clock in seconds; pairing, clock offset and hold-off are done here.
    Calibrate(crate::cmd::calibrate::CalibrateArgs),
    /// Run the seed's user study headless: every simulated participant does each assistance
    /// mode once on each pattern (9 trials), modes in a counterbalanced (Latin square) order.
    ///
    /// Writes DIR/trials.csv (one row per trial), DIR/summary.csv (per mode × pattern: median,
    /// mean, SEM of each metric), DIR/time_10_90.png and DIR/mse_bbox.png (the seed's figs. 6
    /// and 7: box plots by mode and round, every trial a dot; the time of 10 to 90 % of the
    /// final coverage), and DIR/study.json (the study's state). Trials run on every core; the
    /// same seed gives the same files. `holospray analyse DIR` then tests the differences and
    /// writes the report.
    ///
    /// Ctrl-C starts no new trial and stops the running ones as the operator would: they are
    /// marked `interrupted` in trials.csv and left out of summary.csv and the figures; `study
    /// --resume DIR` then runs exactly the trials missing, and the folder ends as an
    /// uninterrupted run's.
    ///
    /// On many machines: `--shard K/N` runs every N-th participant (from the K-th) into its
    /// own folder, and `study merge DIR… --out DIR` joins the N folders into the one the
    /// unsharded run writes, byte for byte.
    Study(crate::cmd::study::StudyArgs),
    /// The statistics of a study folder (`study`'s, or a session's of the mirror): per metric
    /// of DIR/trials.csv, the modes compared within participants (a participant's value for a
    /// mode: the mean of its defined, scored trials; a participant without every mode left out
    /// and counted) by the Friedman test with Kendall's W and pairwise Wilcoxon signed-rank
    /// tests (Holm-corrected, effect size r), over all patterns and per pattern, computed as
    /// SciPy computes them. Writes DIR/analysis/stats.json, the seed's figures as PNG (figs. 5a
    /// and 5b, the NASA-TLX, when the folder has forms; fig. 6, the 10 to 90 % time, on each of
    /// the three bases; fig. 7, the MSE; fig. 8, a typical dose map per mode and pattern, when
    /// the folder has the recordings) and DIR/analysis/report.html: one page with the figures,
    /// the tests, what was left out and why, and the command and version that made it.
    Analyse(crate::cmd::analyse::AnalyseArgs),
    /// Benchmark the assistance modes: for each study seed, each simulated participant's
    /// manual trial of each pattern (the study's own) is replayed under every other registered
    /// mode and under the ceilings that know the motion in advance (hindsight-valve,
    /// hindsight-gantry), so every mode meets the same motions.
    ///
    /// Writes DIR/modes.csv (one row per mode and motion: MSE in the target box, 10→90 % time
    /// of the final score, liquid used), DIR/summary.csv and DIR/summary.md (per pattern and
    /// over all: the mean over seeds with its 95 % confidence interval, and each mode's
    /// efficiency (MSE_manual − MSE_mode) / (MSE_manual − MSE_ceiling) against the ceiling of
    /// its freedom), DIR/modes.png (each mode's MSE on a motion as a fraction of manual's, by
    /// pattern) and DIR/bench.json. Motions run on every core; `--shard K/N` and `modes merge`
    /// split it over machines.
    Modes(crate::cmd::modes::ModesArgs),
    /// Check a calibration the way the seed does (§III-B, fig. 3): a tracked box placed where
    /// its hologram is shown. `--simulate` runs it with simulated walks of each length in
    /// --counts and simulated people (their depth, lateral and rotation errors from
    /// `[placement]` in the configuration), and writes DIR/placement.csv (one row per placement:
    /// its error, the calibration's part and the person's part, the poses), DIR/summary.csv
    /// (per walk length: mean, SD and 95 % interval, the verdict against placement.threshold_mm
    /// and threshold_mrad) and DIR/placement.png (the seed's fig. 3).
    Placement(crate::cmd::placement::PlacementArgs),
    /// Write the built-in target patterns (area, strips, islands, practice) as PNG masks into DIR.
    MakeTargets(crate::cmd::make_targets::MakeTargetsArgs),
    /// Write the built-in mannequin mesh (.obj or .glb, with its UV atlas) and its atlas layout
    /// as a PNG, to paint your own target masks over, or to start your own mesh from.
    ///
    /// The layout (FILE's name with -atlas.png, e.g. mannequin-atlas.png) is the atlas at 4
    /// pixels per texel: the surface grey, shaded by how much it faces up, with a contour line
    /// every 5 cm of height, the front, back and head outlined and named in red. Paint the
    /// target white on it and use the picture as the target pattern (target.pattern in the
    /// configuration): every colour of the layout itself reads as not target.
    ExportMannequin(crate::cmd::export_mannequin::ExportMannequinArgs),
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

/// The headset a command's `--headset` names.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeadsetChoice {
    /// The simulated headset (and its calibration walk).
    Sim,
    /// A browser on the built-in WebXR page.
    Webxr,
    /// A HoloLens 2 running hl2ss.
    Hl2ss,
    /// No headset and no link.
    None,
}

/// Who moves the robot in the mirror's trials (`--drive`).
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriveChoice {
    /// The simulated participant.
    Participant,
    /// You, with the mouse and keyboard.
    Desk,
}

/// The mirror's camera (`--view`).
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewChoice {
    /// Orbit about the mannequin.
    Orbit,
    /// Through the headset.
    Headset,
}
