//! How far off a registered hologram is likely to be, before anyone looks: the registration's
//! uncertainty carried to the hologram error over a working volume.
//!
//! The error of `T_ho` is modelled as Gaussian, with the covariance of its right-multiplied
//! increment `[ρ; φ]`: the drift filter's at the walk's end ([`crate::drift`]), which holds the
//! noise, the drift and the uncertainty of `T_ro`, or the batch solve's. Draws of that error
//! give the distribution of the hologram error `mean_p |E·p − p|` over the volume's grid (mm) and
//! of the rotation angle (mrad): the predicted error is their mean, the bound their 95th
//! percentile.

use crate::se3::{Pose, retract};
use nalgebra::{Matrix6, Point3, Vector6};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// A box over which a hologram's error is averaged: a 5 × 3 × 5 grid of its points, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Volume {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Volume {
    /// The arena: 2 m × 1 m × 2 m around the origin, 0.8–1.8 m high (the simulated walks').
    pub const ROOM: Volume = Volume { min: [-1.0, 0.8, -1.0], max: [1.0, 1.8, 1.0] };

    /// The grid points.
    pub fn points(&self) -> impl Iterator<Item = Point3<f64>> + '_ {
        let at = |k: usize, i: usize, n: usize| {
            self.min[k] + (self.max[k] - self.min[k]) * i as f64 / (n - 1) as f64
        };
        (0..5).flat_map(move |i| {
            (0..3).flat_map(move |j| {
                (0..5).map(move |k| Point3::new(at(0, i, 5), at(1, j, 3), at(2, k, 5)))
            })
        })
    }

    /// The error of a hologram placed with `est` when the frame is `truth`: the mean distance
    /// between where a point is drawn and where it is (mm), and the rotation of `truth · est⁻¹`
    /// (mrad).
    #[must_use]
    pub fn error(&self, est: &Pose, truth: &Pose) -> (f64, f64) {
        let d = truth * est.inverse();
        let (sum, n) =
            self.points().fold((0.0, 0usize), |(s, n), p| (s + (d * p - p).norm(), n + 1));
        (1000.0 * sum / n as f64, 1000.0 * d.rotation.angle())
    }
}

/// The predicted hologram error and its 95 % bound.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    pub error_mm: f64,
    pub error_mrad: f64,
    pub bound_mm: f64,
    pub bound_mrad: f64,
}

/// Predicts the error of `t_ho` over `volume` from the covariance of its increment, with
/// `draws` draws of a fixed seed.
#[must_use]
pub fn predict(
    volume: &Volume,
    t_ho: &Pose,
    covariance: &Matrix6<f64>,
    draws: usize,
) -> Prediction {
    // Cholesky of the covariance (a small ridge for a nearly singular one).
    let sym = (covariance + covariance.transpose()) * 0.5 + Matrix6::identity() * 1e-18;
    let l = sym
        .cholesky()
        .map(|c| c.l())
        .unwrap_or_else(|| Matrix6::from_diagonal(&sym.diagonal().map(|v| v.max(0.0).sqrt())));
    let mut rng = ChaCha8Rng::seed_from_u64(0x0b0_0d5);
    let mut g = || -> f64 { StandardNormal.sample(&mut rng) };
    let (mut mm, mut mrad) = (Vec::with_capacity(draws), Vec::with_capacity(draws));
    for _ in 0..draws.max(2) {
        let z = Vector6::from_fn(|_, _| g());
        let est = retract(t_ho, &(l * z));
        let (a, b) = volume.error(&est, t_ho);
        mm.push(a);
        mrad.push(b);
    }
    let stats = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        (mean, v[((v.len() as f64 - 1.0) * 0.95).round() as usize])
    };
    let (error_mm, bound_mm) = stats(&mut mm);
    let (error_mrad, bound_mrad) = stats(&mut mrad);
    Prediction { error_mm, error_mrad, bound_mm, bound_mrad }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_known_spread_gives_its_error() {
        // Only translation noise, 1 mm per axis: the distance is Maxwell-distributed, mean
        // 2·√(2/π) = 1.596 mm, 95th percentile 2.795 mm.
        let mut c = Matrix6::zeros();
        for i in 0..3 {
            c[(i, i)] = 1e-6;
        }
        let p = predict(&Volume::ROOM, &Pose::identity(), &c, 4000);
        assert!((p.error_mm - 1.596).abs() < 0.05, "{p:?}");
        assert!((p.bound_mm - 2.795).abs() < 0.1, "{p:?}");
        assert!(p.error_mrad < 1e-3, "only the ridge of 1e-18 rad²: {p:?}");
    }
}
