//! Runs inputs through a target outside the fuzzer, to see a crash's panic and backtrace:
//! `cargo run -p holospray_fuzz --bin holospray-fuzz-replay -- TARGET FILE...`.

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((name, files)) = args.split_first() else {
        eprintln!("usage: holospray-fuzz-replay TARGET FILE...");
        return std::process::ExitCode::from(2);
    };
    let target = match holospray_fuzz::Target::from_name(name) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("{e}");
            return std::process::ExitCode::from(2);
        }
    };
    for f in files {
        match std::fs::read(f) {
            Ok(data) => {
                eprintln!("{f}: {} bytes", data.len());
                target.run(&data);
            }
            Err(e) => {
                eprintln!("{f}: {e}");
                return std::process::ExitCode::FAILURE;
            }
        }
    }
    std::process::ExitCode::SUCCESS
}
