//! The `holospray` executable: parses the command line and runs the command
//! ([`holospray_app::cmd`]); Ctrl-C stops a run as the operator would.

use clap::Parser;
use holospray_app::cli::{Cli, Command};
use holospray_app::cmd;
use std::process::ExitCode;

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
            ExitCode::from(e.exit_code())
        }
    }
}

fn run(command: Command) -> cmd::CommandResult {
    match command {
        Command::Live(args) => cmd::live::run(args),
        Command::Simulate(args) => cmd::simulate::run(args),
        Command::Mirror(args) => cmd::mirror::run(args),
        Command::Replay(args) => cmd::replay::run(args),
        Command::Calibrate(args) => cmd::calibrate::run(args),
        Command::Study(args) => cmd::study::run(args),
        Command::Analyse(args) => cmd::analyse::run(args),
        Command::Modes(args) => cmd::modes::run(args),
        Command::Placement(args) => cmd::placement::run(args),
        Command::MakeTargets(args) => cmd::make_targets::run(args),
        Command::ExportMannequin(args) => cmd::export_mannequin::run(args),
    }
}
