//! `holospray make-targets`.

use super::*;

/// The options of `holospray make-targets`.
#[derive(clap::Args, Debug)]
pub struct MakeTargetsArgs {
    /// Output directory.
    #[arg(long, value_name = "DIR", default_value = "assets/targets")]
    pub out: PathBuf,
    /// Atlas resolution of the masks.
    #[arg(long, default_value_t = 256)]
    pub atlas_size: u32,
}

/// Runs the command.
pub fn run(args: MakeTargetsArgs) -> CommandResult {
    let MakeTargetsArgs { out, atlas_size } = args;
    let atlas = holospray::domain::atlas::build_atlas(
        &holospray::domain::mesh::builtin_mannequin(),
        atlas_size,
        atlas_size,
    )
    .map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    for name in holospray::domain::mask::SHIPPED_PATTERNS {
        let mask =
            holospray::domain::mask::generate_pattern(name, &atlas).map_err(|e| e.to_string())?;
        let path = out.join(format!("{name}.png"));
        std::fs::write(&path, mask.to_png()).map_err(|e| format!("{}: {e}", path.display()))?;
        holospray::outln!(
            "{}: {} target texels, boundary/area {:.3}",
            path.display(),
            mask.target.iter().filter(|&&t| t).count(),
            mask.boundary_to_area()
        );
    }
    Ok(())
}
