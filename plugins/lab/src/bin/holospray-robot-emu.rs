//! holospray-robot-emu: the robot's firmware on a pseudo-terminal, for tests and demos
//! without the robot. It makes a pty pair, prints the port to give holospray
//! (`{"event":"ready","port":"/dev/pts/N"}`), and then runs the firmware's logic
//! (`holospray_lab::robot::Firmware`): commands in, the valve and the gantry, the 90 ms
//! heartbeat, a state frame every 10 ms. Every valve change, and the frames it refused, are
//! printed as JSON lines with the time on CLOCK_MONOTONIC (`mono`, s), so a test can compare
//! them with when it killed holospray.
//!
//! On standard input: `trigger 1` / `trigger 0` (the handle's button), `garbage` (send a
//! corrupted state frame, then a good one), `quit`.

use holospray_lab::emulator;
use std::io::Write;

fn say(line: serde_json::Value) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "--help" || a == "-h") {
        println!(
            "holospray-robot-emu [--half-travel M] [--speed M_PER_S]\n\nThe robot's firmware on a \
             pseudo-terminal: prints the port for holospray's lab.robot.port, then runs until \
             `quit` on standard input (or a signal). Standard input: `trigger 1`, `trigger 0`, \
             `garbage`, `quit`."
        );
        return;
    }
    let value = |name: &str, default: f32| -> f32 {
        match args.iter().position(|a| a == name).map(|i| args.get(i + 1)) {
            None => default,
            Some(Some(v)) => v.parse().unwrap_or_else(|_| {
                eprintln!("holospray-robot-emu: {name} needs a number (got {v:?})");
                std::process::exit(2)
            }),
            Some(None) => {
                eprintln!("holospray-robot-emu: {name} needs a value");
                std::process::exit(2)
            }
        }
    };
    let (half, speed) = (value("--half-travel", 0.025), value("--speed", 0.1));
    let pty = emulator::open_pty().unwrap_or_else(|e| {
        eprintln!("holospray-robot-emu: cannot make a pseudo-terminal: {e}");
        std::process::exit(1)
    });
    say(serde_json::json!({"event": "ready", "port": pty.name, "mono": emulator::mono()}));
    // Standard input on its own thread.
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    std::thread::spawn(move || {
        let mut line = String::new();
        while std::io::stdin().read_line(&mut line).is_ok_and(|n| n > 0) {
            let _ = tx.send(line.trim().to_string());
            line.clear();
        }
    });
    let stop = std::sync::atomic::AtomicBool::new(false);
    emulator::serve(&pty, half, speed, &rx, &stop, &mut say);
}
