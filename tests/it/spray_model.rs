//! The deterministic `SprayModel` against the mean of many particle runs (DESIGN §4).

use crate::common::square_mesh;
use holospray::domain::rng::{Stream, stream};
use holospray::domain::spray::{NozzleFrame, SprayModel, sample_offset};
use holospray::domain::surface::Surface;
use parry3d::math::Vector;

/// Dose map of one straight pass over the plane, by the spray model or by particles.
fn pass(surface: &Surface, model: Option<&SprayModel>, seed: u64) -> Vec<f64> {
    let (q, v, h, range) = (0.12f32, 0.15f32, 0.15f32, 0.6f32);
    let alpha = 12f32.to_radians();
    let dt = 1.0 / 120.0f32;
    let mut dose = vec![0.0f64; surface.atlas.texels.len()];
    let mut rng = stream(seed, Stream::Spray);
    let mut out = Vec::new();
    let steps = (0.5 / (v * dt)) as usize; // 0.5 m of travel
    for i in 0..steps {
        let frame = NozzleFrame {
            origin: Vector::new(0.25 + v * dt * i as f32, 0.5, h),
            axis: Vector::new(0.0, 0.0, -1.0),
            across1: Vector::X,
            across2: Vector::Y,
        };
        let volume = q * dt;
        match model {
            Some(m) => {
                out.clear();
                m.predict(surface, &frame, volume, range, &mut out);
                for &(k, d) in &out {
                    dose[k as usize] += d as f64;
                }
            }
            None => {
                let n = 167; // 20 000 particles/s
                for _ in 0..n {
                    let dir = frame.direction_of_offset(sample_offset(&mut rng, alpha));
                    if let Some(hit) = surface.cast(frame.origin, dir, range) {
                        let k = hit.texel.unwrap();
                        dose[k as usize] +=
                            (volume / n as f32 / surface.atlas.texels[k as usize].area) as f64;
                    }
                }
            }
        }
    }
    dose
}

/// Cross-track profile in the middle of the pass: mean dose per texel row, rows y ∈ [0.4, 0.6].
fn profile(surface: &Surface, dose: &[f64]) -> Vec<(f32, f64)> {
    let mut rows = std::collections::BTreeMap::<u32, (f32, f64, u32)>::new();
    for (t, d) in surface.atlas.texels.iter().zip(dose) {
        if (0.35..0.65).contains(&t.position[0]) && (0.4..0.6).contains(&t.position[1]) {
            let e = rows.entry(t.iy).or_insert((t.position[1], 0.0, 0));
            e.1 += d;
            e.2 += 1;
        }
    }
    rows.values().map(|&(y, s, n)| (y, s / n as f64)).collect()
}

#[test]
fn the_spray_model_predicts_the_mean_of_the_particles() {
    let surface = Surface::new(square_mesh(), 256).unwrap();
    let model = SprayModel::new(12f32.to_radians(), 6, 12);
    let predicted = profile(&surface, &pass(&surface, Some(&model), 0));
    // The mean of 8 particle runs.
    let runs: Vec<Vec<(f32, f64)>> =
        (0..8).map(|s| profile(&surface, &pass(&surface, None, s))).collect();
    let mean: Vec<f64> =
        (0..predicted.len()).map(|i| runs.iter().map(|r| r[i].1).sum::<f64>() / 8.0).collect();
    let peak = mean.iter().cloned().fold(0.0, f64::max);
    // Same total, same centre, same spread, same shape.
    let moments = |p: &[f64]| {
        let m0: f64 = p.iter().sum();
        let m1: f64 = p.iter().zip(&predicted).map(|(d, (y, _))| d * *y as f64).sum::<f64>() / m0;
        let m2: f64 =
            p.iter().zip(&predicted).map(|(d, (y, _))| d * (*y as f64 - m1).powi(2)).sum::<f64>()
                / m0;
        (m0, m1, m2.sqrt())
    };
    let pm: Vec<f64> = predicted.iter().map(|p| p.1).collect();
    let (a0, a1, a2) = moments(&pm);
    let (b0, b1, b2) = moments(&mean);
    assert!((a0 / b0 - 1.0).abs() < 0.01, "total {a0} vs {b0}");
    assert!((a1 - b1).abs() < 0.0005, "centre {a1} vs {b1}");
    assert!((a2 / b2 - 1.0).abs() < 0.03, "spread {a2} vs {b2}");
    let worst = pm.iter().zip(&mean).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    eprintln!(
        "spray model vs 8 particle runs: total {a0:.1}/{b0:.1}, centre {a1:.5}/{b1:.5} m, \
         spread {a2:.5}/{b2:.5} m, worst row {worst:.2} of peak {peak:.2} mL/m²"
    );
    assert!(worst < 0.08 * peak, "largest difference {worst:.3} of a {peak:.2} mL/m² peak");
    // And a model of the wrong cone (σ = α instead of α/2) would not pass.
    let wrong = SprayModel::new(24f32.to_radians(), 6, 12);
    let wp: Vec<f64> =
        profile(&surface, &pass(&surface, Some(&wrong), 0)).iter().map(|p| p.1).collect();
    let (_, _, w2) = moments(&wp);
    assert!((w2 / b2 - 1.0).abs() > 0.3);
}
