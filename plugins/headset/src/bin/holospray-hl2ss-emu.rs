//! `holospray-hl2ss-emu`: an emulated HoloLens 2 running hl2ss and Remote Unity Scene
//! ([`holospray_headset::hl2ss::emulator`]) on the standard ports of an address, to try
//! `holospray live --headset hl2ss` without a headset. Prints a JSON line when ready and one a
//! second with what a person would see; runs until `quit` on standard input or a signal.

use holospray_headset::hl2ss::emulator::{EmuOptions, Hl2ssEmu};
use std::io::BufRead;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "--help" || a == "-h") {
        println!(
            "holospray-hl2ss-emu [--listen IP] [--version A.B.C.D] [--standalone]\n\nAn emulated \
             HoloLens 2 (hl2ss and its Unity app's Remote Unity Scene, as their sources behave) on \
             ports 3809, 3812 and 3816 of IP (default 127.0.0.1). --version sets the hl2ss version \
             it reports (default 1.0.34.0; before 1.0.34 head poses come at 30 Hz); --standalone \
             is the hl2ss app without the Unity app (every command answered 0xFFFFFFFF). Prints a \
             JSON line a second: connections, objects, visible objects by kind, textures. Stops \
             on `quit` on standard input."
        );
        return;
    }
    let fail = |msg: String| -> ! {
        eprintln!("holospray-hl2ss-emu: {msg}");
        std::process::exit(2)
    };
    let value = |name: &str| -> Option<&String> {
        let i = args.iter().position(|a| a == name)?;
        Some(args.get(i + 1).unwrap_or_else(|| fail(format!("{name} needs a value"))))
    };
    let ip = value("--listen").map_or(std::net::Ipv4Addr::LOCALHOST.into(), |v| {
        v.parse().unwrap_or_else(|_| fail(format!("--listen needs an IP address (got {v:?})")))
    });
    let mut version = [1, 0, 34, 0];
    if let Some(v) = value("--version") {
        let parts: Vec<u16> = v.split('.').filter_map(|p| p.parse().ok()).collect();
        if parts.len() != 4 {
            fail(format!("--version needs four numbers like 1.0.34.0 (got {v:?})"));
        }
        version.copy_from_slice(&parts);
    }
    let options = EmuOptions {
        version,
        standalone: args.iter().any(|a| a == "--standalone"),
        speed: 1.0,
        listen: Some(ip),
    };
    let emu = Hl2ssEmu::start(options).unwrap_or_else(|e| {
        fail(format!(
            "cannot listen on {ip} ports 3809, 3812 and 3816: {e} (another emulator running?)"
        ))
    });
    println!(
        "{}",
        serde_json::json!({"event": "ready", "si": emu.si, "umq": emu.umq, "rc": emu.rc})
    );
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::stdin().lock().lines() {
            match line {
                Ok(l) if l.trim() == "quit" => break,
                Ok(_) => {}
                Err(_) => break,
            }
        }
        let _ = tx.send(());
    });
    loop {
        match rx.recv_timeout(std::time::Duration::from_secs(1)) {
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                let _ = emu.frames();
                println!("{}", emu.status());
            }
            _ => return,
        }
    }
}
