//! The fuzz targets' checked-in inputs (tests/fuzz): every seed of the corpus and every input
//! that once crashed a target runs through it without a panic, on each `cargo test`.

use holospray_fuzz::Target;
use std::path::Path;

fn inputs(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok()).map(|e| e.path()).filter(|p| p.is_file()).collect())
        .unwrap_or_default();
    files.sort();
    files
}

#[test]
fn every_seed_and_every_crash_found_runs_through_its_target() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz");
    let (mut seeds, mut crashes) = (0, 0);
    for target in Target::ALL {
        let corpus = inputs(&root.join("corpus").join(target.name()));
        assert!(!corpus.is_empty(), "no seed inputs for the {} target", target.name());
        let found = inputs(&root.join("regressions").join(target.name()));
        for path in corpus.iter().chain(&found) {
            let data = std::fs::read(path).unwrap();
            let run = std::panic::catch_unwind(|| target.run(&data));
            assert!(run.is_ok(), "{} panicked on {}", target.name(), path.display());
        }
        seeds += corpus.len();
        crashes += found.len();
    }
    assert!(crashes >= 20, "the regressions are there ({crashes})");
    eprintln!("{seeds} seeds and {crashes} crash inputs ran through the targets");
}

#[test]
fn the_target_names_are_the_run_scripts() {
    let script =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/run")).unwrap();
    let line = script.lines().find(|l| l.starts_with("targets=")).expect("the targets line");
    let names: Vec<&str> = Target::ALL.iter().map(|t| t.name()).collect();
    assert_eq!(line, format!("targets=\"{}\"", names.join(" ")));
    assert_eq!(Target::from_name("vrpn"), Ok(Target::Vrpn));
    assert!(Target::from_name("nope").unwrap_err().contains("mesh_gltf"));
}
