//! The AFL++ driver: `holospray-fuzz TARGET` reads inputs as AFL++ hands them over and runs each
//! through the target (tests/fuzz/run builds and starts it).

fn main() {
    let name = std::env::args().nth(1).unwrap_or_default();
    let target = match holospray_fuzz::Target::from_name(&name) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(2);
        }
    };
    afl::fuzz!(|data: &[u8]| {
        target.run(data);
    });
}
