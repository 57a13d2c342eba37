//! What a trial writes: `metrics.json` and `dose.png`.

use bevy::prelude::*;
use holospray::components::*;
use holospray::config::Config;
use holospray::domain::dose_image::{DoseLabels, render_dose_map};
use serde::Serialize;
use std::path::Path;

/// The contents of `metrics.json`: every metric at the top level, then the run's identity and
/// configuration, then the score over time (10 samples a second).
#[derive(Debug, Clone, Serialize)]
pub struct MetricsFile {
    #[serde(flatten)]
    pub metrics: TrialMetrics,
    pub holospray_version: String,
    pub seed: u64,
    pub pattern: String,
    pub mode: String,
    /// The simulated participant, numbered from 1 (as in a study's `trials.csv`, its file names
    /// and `--participant`).
    pub participant: u32,
    pub participant_traits: Option<serde_json::Value>,
    /// The target mask's size when it was resampled to the atlas.
    pub mask_resampled_from: Option<(u32, u32)>,
    pub series: Series,
    pub config: Config,
}

/// Score, coverage and MSE over time.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Series {
    pub t_s: Vec<f64>,
    pub score: Vec<f64>,
    pub coverage: Vec<f64>,
    pub mse_bbox: Vec<f64>,
}

/// Collects the metrics file of the trial in `world`, whose participant has the 0-based index
/// `participant` (written from 1).
pub fn metrics_file(world: &World, participant: u32) -> MetricsFile {
    let config = world.resource::<RunConfig>().0.clone();
    let pattern = world.resource::<TargetPattern>();
    let score = world.resource::<TaskScore>();
    let mut series = Series::default();
    for s in score.series.sampled() {
        series.t_s.push(s.t);
        series.score.push(s.score);
        series.coverage.push(s.coverage);
        series.mse_bbox.push(s.mse_bbox);
    }
    MetricsFile {
        metrics: holospray::systems::trial_metrics(world),
        holospray_version: holospray::VERSION.to_string(),
        seed: config.sim.seed,
        pattern: pattern.name.clone(),
        mode: world.resource::<ActiveAssist>().0.clone(),
        participant: participant + 1,
        participant_traits: world.get_resource::<ParticipantInfo>().and_then(|p| p.traits.clone()),
        mask_resampled_from: pattern.resampled_from,
        series,
        config,
    }
}

/// The dose map of the trial in `world` as a PNG that reads on its own: the trial in a title, the
/// atlas (3 pixels per texel) with the built-in bust's parts outlined and named, the two legends in
/// mL/m² with the target dose T marked. `participant` is the 0-based index.
pub fn dose_png(world: &World, participant: u32) -> Vec<u8> {
    let surface = world.resource::<MannequinSurface>().0.clone();
    let pattern = world.resource::<TargetPattern>();
    let index = world.resource::<TexelIndex>();
    let config = &world.resource::<RunConfig>().0;
    let doses: Vec<f32> =
        index.entities.iter().map(|&e| world.get::<Dose>(e).map_or(0.0, |d| d.0)).collect();
    let scale = (768 / surface.atlas.width.max(1)).max(1);
    let m = holospray::systems::trial_metrics(world);
    let title = vec![
        format!(
            "Pattern {}, mode {}, seed {}, participant {}",
            pattern.name,
            world.resource::<ActiveAssist>().0,
            config.sim.seed,
            participant + 1
        ),
        format!(
            "Score {:.3}, MSE in the target box {:.3}, coverage {:.1} %",
            m.score,
            m.mse_bbox,
            100.0 * m.coverage
        ),
    ];
    let builtin = config.mannequin.mesh == "builtin";
    let part_of = builtin.then(|| holospray::domain::atlas::builtin_part_of(&surface.atlas));
    let labels = DoseLabels {
        title,
        t_ml_per_m2: config.target.dose_ml_per_m2,
        part_of: part_of.as_deref(),
        parts: &holospray::domain::atlas::BUILTIN_PARTS,
        note: builtin
            .then(|| "Seam: the left and right edges meet down the right side".to_string()),
        legend: true,
    };
    render_dose_map(&surface.atlas, &pattern.is_target, &doses, pattern.dose, scale, &labels)
        .to_png()
}

/// The fields where two metric sets (as JSON) differ, as `key: a → b`; empty when identical.
pub fn differences(a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else {
        return if a == b { vec![] } else { vec!["the two are not comparable".into()] };
    };
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| {
            format!(
                "{k}: {} → {}",
                a.get(k).map_or("–".into(), |v| v.to_string()),
                b.get(k).map_or("–".into(), |v| v.to_string())
            )
        })
        .collect()
}

/// Writes `metrics.json` and `dose.png` into `dir` (created if needed).
pub fn write_outputs(dir: &Path, metrics: &MetricsFile, png: &[u8]) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let json = serde_json::to_string_pretty(metrics).map_err(|e| e.to_string())? + "\n";
    let write = |name: &str, bytes: &[u8]| {
        let path = dir.join(name);
        std::fs::write(&path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))
    };
    write("metrics.json", json.as_bytes())?;
    write("dose.png", png)
}
