//! `holospray placement`.

use super::*;

/// The options of `holospray placement`.
#[derive(clap::Args, Debug)]
pub struct PlacementArgs {
    /// Run the check in simulation: for each walk length in --counts and each of --repeats
    /// people, a simulated calibration walk, then a simulated person placing the box at the
    /// placement.targets targets.
    #[arg(long)]
    pub simulate: bool,
    /// Calibration walk lengths, in pairs.
    #[arg(long, value_delimiter = ',', default_value = "50,100,200,500,1000")]
    pub counts: Vec<usize>,
    /// Repeats (each a person with their own depth bias, and their own targets).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u32).range(1..))]
    pub repeats: u32,
    /// The run's seed (walks, targets, people).
    #[arg(long, default_value_t = 1, value_parser = holospray::config::parse_seed)]
    pub seed: u64,
    /// Output folder: placement.csv, summary.csv, placement.png.
    #[arg(long, value_name = "DIR", default_value = "placement")]
    pub out: PathBuf,
    /// Replace the results an earlier run left in the output folder (only the files it
    /// wrote, as its manifest lists them); without it such a folder is refused.
    #[arg(long)]
    pub overwrite: bool,
    /// Configuration file (TOML): `[placement]` and the calibration's settings.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// Runs the command.
pub fn run(args: PlacementArgs) -> CommandResult {
    let PlacementArgs { simulate, counts, repeats, seed, out, overwrite, config } = args;
    if !simulate {
        return Err("holospray placement runs the simulated check: give --simulate".into());
    }
    let cfg = load_config(config.as_deref(), None, None, None)?;
    let min = cfg.calibration.min_pairs;
    if let Some(c) = counts.iter().find(|&&c| c < min) {
        return Err(format!(
            "--counts: a walk of {c} pairs is below calibration.min_pairs ({min}), which the \
             calibration refuses; give counts of {min} or more"
        )
        .into());
    }
    let _out = claim_out(&out, "placement", overwrite, &[])?;
    eprintln!(
        "placement: {} walk lengths × {repeats} repeats × {} targets …",
        counts.len(),
        cfg.placement.targets
    );
    let rows = crate::placement::simulate(&cfg, &counts, repeats as usize, seed)?;
    let threshold = holospray_placement::summary::Threshold::from_config(&cfg.placement);
    let summaries = crate::placement::summarise(&rows, &counts, threshold);
    let write = |name: &str, bytes: &[u8]| crate::out_dir::write_file(&out, name, bytes);
    write("placement.csv", crate::placement::placement_csv(&rows).as_bytes())?;
    write("summary.csv", crate::placement::summary_csv(&summaries).as_bytes())?;
    write("placement.png", &crate::placement::placement_png(&summaries)?)?;
    holospray::outln!(
        "  pairs   position mm (mean ± SD)   angle mrad (mean ± SD)   calibration alone"
    );
    for c in &summaries {
        let (p, a) = (&c.summary.position_mm, &c.summary.angle_mrad);
        holospray::outln!(
            "  {:>5}   {:>6.2} ± {:<5.2}            {:>6.2} ± {:<5.2}           {:.2} mm, {:.2} mrad",
            c.count,
            p.mean,
            p.sd.unwrap_or(f64::NAN),
            a.mean,
            a.sd.unwrap_or(f64::NAN),
            c.calib_mm,
            c.calib_mrad
        );
    }
    if let Some(last) = summaries.last() {
        holospray::outln!("  at {} pairs: {}", last.count, last.summary.verdict());
    }
    holospray::outln!("  wrote {}/placement.csv, summary.csv, placement.png", out.display());
    Ok(())
}
