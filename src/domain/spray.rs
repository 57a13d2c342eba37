//! The spray cone: random particle directions, and its deterministic twin for prediction
//! (DESIGN §4 "Spray and deposition").
//!
//! Directions are Gaussian about the nozzle axis: the angular offset `(θx, θy)` is a 2D normal
//! with σ = α/2 per axis, truncated at |θ| ≤ α (α the cone half-angle). The [`SprayModel`] is a
//! fixed quadrature of the same distribution: `rings` annuli of equal probability, `per_ring`
//! directions each, equal weights, so its expected deposit is the particle model's mean.
//!
//! On a plane at distance `h`, one straight pass at speed `v` with flow `Q` lays along its centre
//! line about `Q / (v·√(2π)·σ_r)` with `σ_r = h·tan(α/2)` ([`centre_line_dose`]);
//! [`centre_line_dose_truncated`] corrects for the truncation at α.

use super::surface::Surface;
use parry3d::math::Vector;
use rand::Rng as _;
use rand_distr::StandardNormal;
use std::f32::consts::TAU;

/// An orthonormal nozzle frame: the spray axis and two directions across it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NozzleFrame {
    pub origin: Vector,
    pub axis: Vector,
    pub across1: Vector,
    pub across2: Vector,
}

impl NozzleFrame {
    /// Unit direction at angle `theta` from the axis and azimuth `psi` about it.
    #[inline]
    pub fn direction(&self, theta: f32, psi: f32) -> Vector {
        let (st, ct) = theta.sin_cos();
        let (sp, cp) = psi.sin_cos();
        self.axis * ct + (self.across1 * cp + self.across2 * sp) * st
    }

    /// Unit direction of the angular offset `(θx, θy)` (θ = |offset| from the axis, toward
    /// `across1·θx + across2·θy`); the same as [`Self::direction`] without the trigonometry of ψ.
    #[inline]
    pub fn direction_of_offset(&self, offset: (f32, f32)) -> Vector {
        let (x, y) = offset;
        let theta = (x * x + y * y).sqrt();
        if theta <= 0.0 {
            return self.axis;
        }
        let (st, ct) = theta.sin_cos();
        let k = st / theta;
        self.axis * ct + (self.across1 * x + self.across2 * y) * k
    }
}

/// Draws one particle's angular offset `(θx, θy)`: a 2D Gaussian, σ = α/2 per axis, truncated
/// at |θ| ≤ α.
#[inline]
pub fn sample_offset(rng: &mut super::rng::Rng, half_angle: f32) -> (f32, f32) {
    let sigma = 0.5 * half_angle;
    loop {
        let x: f32 = rng.sample::<f32, _>(StandardNormal) * sigma;
        let y: f32 = rng.sample::<f32, _>(StandardNormal) * sigma;
        if x * x + y * y <= half_angle * half_angle {
            return (x, y);
        }
    }
}

/// The deterministic twin of the spray: fixed directions with weights summing to one, each
/// spreading its share over the surface as a small Gaussian (so that a few dozen rays give a
/// smooth deposit, not a few dozen spikes).
#[derive(Debug, Clone, PartialEq)]
pub struct SprayModel {
    pub directions: Vec<Ray>,
    /// Angular standard deviation of each ray's own spread, radians.
    pub kernel: f32,
}

/// One of [`SprayModel`]'s directions: its angle from the spray axis θ and around it ψ
/// (radians), and its share of the volume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    pub theta: f32,
    pub psi: f32,
    pub weight: f32,
}

/// Each ray's spread as a fraction of the cone's σ.
const KERNEL_FRACTION: f64 = 0.35;

impl SprayModel {
    /// `rings × per_ring` directions for a cone of half-angle `half_angle` (radians).
    ///
    /// Ring `i` sits at the probability midpoint of the `i`-th of `rings` equal-probability
    /// annuli of the truncated distribution of θ, whose CDF is
    /// `F(θ) = (1 − e^{−θ²/2σ²}) / (1 − e^{−α²/2σ²})`; so
    /// `θ_i = σ·√(−2·ln(1 − p_i·(1 − e^{−α²/2σ²})))`, `p_i = (i + ½)/rings`.
    /// Alternate rings are turned by half a step in ψ.
    ///
    /// Each ray spreads its share as a Gaussian of angular σ_k = 0.35·σ; to keep the model's
    /// spread equal to the cone's, the ring angles are scaled by `c = √(1 − σ_k² / m₂)`, where
    /// `m₂ = mean(θ_i²)/2` is the rings' variance per axis (variances of independent spreads
    /// add).
    pub fn new(half_angle: f32, rings: u32, per_ring: u32) -> Self {
        let sigma = 0.5 * half_angle as f64;
        let mass = 1.0 - (-(half_angle as f64).powi(2) / (2.0 * sigma * sigma)).exp();
        let w = 1.0 / (rings * per_ring) as f32;
        let thetas: Vec<f64> = (0..rings)
            .map(|i| {
                let p = (i as f64 + 0.5) / rings as f64;
                sigma * (-2.0 * (1.0 - p * mass).ln()).sqrt()
            })
            .collect();
        let m2 = thetas.iter().map(|t| t * t).sum::<f64>() / (2.0 * rings as f64);
        let kernel = KERNEL_FRACTION * sigma;
        let c = (1.0 - kernel * kernel / m2).max(0.0).sqrt();
        let mut directions = Vec::with_capacity((rings * per_ring) as usize);
        for (i, theta) in thetas.iter().enumerate() {
            let turn = if i % 2 == 1 { 0.5 } else { 0.0 };
            for j in 0..per_ring {
                let psi = TAU * (j as f32 + turn) / per_ring as f32;
                directions.push(Ray { theta: (theta * c) as f32, psi, weight: w });
            }
        }
        Self { directions, kernel: kernel as f32 }
    }

    /// The expected deposit of `volume` mL sprayed from `frame` onto `surface` (range `range`
    /// metres): `(texel, dose increase in mL/m²)` entries appended to `out` (a texel may appear
    /// more than once). Each ray that hits spreads its share over the texels around the hit
    /// (atlas neighbourhood, ±2 σ) with Gaussian weights of σ = distance · tan(kernel) — the
    /// product of a Gaussian across u and one across v, with the hit texel's own size in metres
    /// along each (the surface is locally flat at this scale) — times each texel's area,
    /// normalised, so the volume is kept exactly. Returns the volume that would land.
    pub fn predict(
        &self,
        surface: &Surface,
        frame: &NozzleFrame,
        volume: f32,
        range: f32,
        out: &mut Vec<(u32, f32)>,
    ) -> f32 {
        let atlas = &surface.atlas;
        let mut landed = 0.0;
        let mut near: Vec<(u32, f32)> = Vec::new();
        for &Ray { theta, psi, weight: w } in &self.directions {
            let dir = frame.direction(theta, psi);
            let Some(hit) = surface.cast(frame.origin, dir, range) else { continue };
            let Some(k0) = hit.texel else { continue };
            let v = volume * w;
            landed += v;
            let centre = atlas.texels[k0 as usize];
            let s = (hit.distance * self.kernel.tan()).max(1e-6);
            // Metres per cell along u and v at the hit, and where in its cell the hit is.
            let (du, dv) = cell_size(atlas, centre.ix, centre.iy);
            let (fx, fy) = (
                hit.uv[0] * atlas.width as f32 - (centre.ix as f32 + 0.5),
                hit.uv[1] * atlas.height as f32 - (centre.iy as f32 + 0.5),
            );
            let rx = ((2.0 * s / du).ceil() as i64).clamp(1, 8);
            let ry = ((2.0 * s / dv).ceil() as i64).clamp(1, 8);
            let (mut wx, mut wy) = ([0.0f32; 17], [0.0f32; 17]);
            for (i, d) in (-rx..=rx).enumerate() {
                wx[i] = (-0.5 * ((d as f32 - fx) * du / s).powi(2)).exp();
            }
            for (j, d) in (-ry..=ry).enumerate() {
                wy[j] = (-0.5 * ((d as f32 - fy) * dv / s).powi(2)).exp();
            }
            near.clear();
            let mut total = 0.0f32;
            for (j, dy) in (-ry..=ry).enumerate() {
                let y = centre.iy as i64 + dy;
                if y < 0 {
                    continue;
                }
                for (i, dx) in (-rx..=rx).enumerate() {
                    let x = centre.ix as i64 + dx;
                    if x < 0 {
                        continue;
                    }
                    let Some(k) = atlas.at(x as u32, y as u32) else { continue };
                    let g = wx[i] * wy[j] * atlas.texels[k as usize].area;
                    if g > 0.0 {
                        near.push((k, g));
                        total += g;
                    }
                }
            }
            if total <= 0.0 {
                out.push((k0, v / centre.area));
                continue;
            }
            for &(k, g) in &near {
                out.push((k, v * (g / total) / atlas.texels[k as usize].area));
            }
        }
        landed
    }
}

/// Where a spray lands: the axis's hit on the surface (the aim point) and, around it, a ring of
/// the hits at the model's outermost ring angle (`None` where that direction misses).
#[derive(Debug, Clone, PartialEq)]
pub struct Footprint {
    pub aim: Vector,
    pub ring: Vec<Option<Vector>>,
}

impl SprayModel {
    /// The largest angle θ of the model's directions, radians: its outermost ring, inside
    /// which about (rings − ½)/rings of the volume lands.
    #[must_use]
    pub fn outer_angle(&self) -> f32 {
        self.directions.iter().map(|r| r.theta).fold(0.0, f32::max)
    }

    /// The footprint of the spray from `frame` on `surface` (range `range` metres): the aim
    /// point, where the axis hits, and `points` hits around it at [`Self::outer_angle`]:
    /// `frame.direction(θ_max, 2πk/points)`. `None` if the axis misses.
    ///
    /// ```
    /// use holospray::domain::{mesh::SurfaceMesh, spray::{NozzleFrame, SprayModel}};
    /// use holospray::domain::surface::Surface;
    /// use parry3d::math::Vector;
    /// // A 1 m square in the XY plane, centred on the origin.
    /// let square = SurfaceMesh {
    ///     positions: vec![[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.5, 0.5, 0.0], [-0.5, 0.5, 0.0]],
    ///     uvs: vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]],
    ///     normals: None,
    ///     triangles: vec![[0, 1, 2], [0, 2, 3]],
    /// };
    /// let surface = Surface::new(square, 32).unwrap();
    /// let model = SprayModel::new(0.2, 4, 8);
    /// // 0.2 m above the middle, spraying straight down.
    /// let frame = NozzleFrame {
    ///     origin: Vector::new(0.0, 0.0, 0.2),
    ///     axis: Vector::new(0.0, 0.0, -1.0),
    ///     across1: Vector::new(1.0, 0.0, 0.0),
    ///     across2: Vector::new(0.0, 1.0, 0.0),
    /// };
    /// let f = model.footprint(&surface, &frame, 1.0, 12).unwrap();
    /// assert!(f.aim.length() < 1e-6);
    /// let r = 0.2 * model.outer_angle().tan();
    /// assert_eq!(f.ring.iter().flatten().count(), 12);
    /// for p in f.ring.iter().flatten() {
    ///     assert!((p.x.hypot(p.y) - r).abs() < 1e-4 && p.z.abs() < 1e-6);
    /// }
    /// // Near the edge the ring has gaps; off the surface there is no footprint.
    /// let near_edge = NozzleFrame { origin: Vector::new(0.49, 0.0, 0.2), ..frame };
    /// let f = model.footprint(&surface, &near_edge, 1.0, 12).unwrap();
    /// assert!(f.ring.iter().any(|p| p.is_none()));
    /// let off = NozzleFrame { origin: Vector::new(2.0, 0.0, 0.2), ..frame };
    /// assert!(model.footprint(&surface, &off, 1.0, 12).is_none());
    /// ```
    #[must_use]
    pub fn footprint(
        &self,
        surface: &Surface,
        frame: &NozzleFrame,
        range: f32,
        points: usize,
    ) -> Option<Footprint> {
        let aim = surface.cast(frame.origin, frame.axis, range)?;
        let theta = self.outer_angle();
        let ring = (0..points)
            .map(|k| {
                let dir = frame.direction(theta, TAU * k as f32 / points as f32);
                surface.cast(frame.origin, dir, range).map(|h| frame.origin + dir * h.distance)
            })
            .collect();
        Some(Footprint { aim: frame.origin + frame.axis * aim.distance, ring })
    }
}

/// Metres per atlas cell along u and v at texel `(ix, iy)`, from the distances to its
/// neighbours' centroids (its own size where a neighbour is missing).
fn cell_size(atlas: &super::atlas::Atlas, ix: u32, iy: u32) -> (f32, f32) {
    let at = |x: i64, y: i64| -> Option<Vector> {
        (x >= 0 && y >= 0)
            .then(|| atlas.at(x as u32, y as u32))
            .flatten()
            .map(|k| Vector::from_array(atlas.texels[k as usize].position))
    };
    let (x, y) = (ix as i64, iy as i64);
    let own = atlas.at(ix, iy).map_or(0.004, |k| atlas.texels[k as usize].area.sqrt());
    let c = at(x, y);
    let along = |dx: i64, dy: i64| -> f32 {
        match (c, at(x + dx, y + dy), at(x - dx, y - dy)) {
            (Some(c), Some(n), _) | (Some(c), None, Some(n)) => (n - c).length(),
            _ => own,
        }
        .max(1e-6)
    };
    (along(1, 0), along(0, 1))
}

/// Centre-line dose of one straight pass over a plane (small-angle, untruncated Gaussian):
/// `Q / (v·√(2π)·σ_r)`, `σ_r = h·tan(α/2)`. Units: Q mL/s, v m/s, h m → mL/m².
pub fn centre_line_dose(flow: f64, speed: f64, standoff: f64, half_angle: f64) -> f64 {
    let sigma_r = standoff * (0.5 * half_angle).tan();
    flow / (speed * (std::f64::consts::TAU).sqrt() * sigma_r)
}

/// [`centre_line_dose`] for the distribution truncated at α = 2σ: the line integral through the
/// centre keeps `erf(√2)` of the untruncated one, and the truncation renormalises by
/// `1 / (1 − e^{−2})`.
pub fn centre_line_dose_truncated(flow: f64, speed: f64, standoff: f64, half_angle: f64) -> f64 {
    // erf(√2), to double precision.
    const ERF_SQRT2: f64 = 0.954_499_736_103_642;
    centre_line_dose(flow, speed, standoff, half_angle) * ERF_SQRT2 / (1.0 - (-2.0f64).exp())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::rng::{Stream, stream};

    #[test]
    fn samples_stay_in_the_cone_with_the_right_spread() {
        let alpha = 12f32.to_radians();
        let mut rng = stream(3, Stream::Spray);
        let n = 200_000;
        let (mut sx, mut sxx, mut max) = (0.0f64, 0.0f64, 0.0f32);
        for _ in 0..n {
            let (x, y) = sample_offset(&mut rng, alpha);
            let t = (x * x + y * y).sqrt();
            let x = x as f64;
            sx += x;
            sxx += x * x;
            max = max.max(t);
        }
        assert!(max <= alpha);
        let mean = sx / n as f64;
        let sd = (sxx / n as f64 - mean * mean).sqrt();
        // σ of the truncated marginal: below α/2, above 0.8·α/2.
        let sigma = 0.5 * alpha as f64;
        assert!(mean.abs() < 0.002, "{mean}");
        assert!(sd < sigma && sd > 0.8 * sigma, "sd {sd} vs σ {sigma}");
    }

    #[test]
    fn model_rings_split_the_probability_evenly() {
        let alpha = 12f32.to_radians();
        let m = SprayModel::new(alpha, 6, 12);
        assert_eq!(m.directions.len(), 72);
        let wsum: f32 = m.directions.iter().map(|d| d.weight).sum();
        assert!((wsum - 1.0).abs() < 1e-5);
        // Empirical fraction of samples below each ring's θ (before the kernel's compensation)
        // ≈ its probability midpoint.
        let sigma = 0.5 * alpha;
        let m2 = m.directions.iter().map(|d| d.theta * d.theta).sum::<f32>() / (2.0 * 72.0);
        let c = (1.0 - m.kernel * m.kernel / (m2 + m.kernel * m.kernel)).sqrt();
        assert!((m.kernel - 0.35 * sigma).abs() < 1e-6);
        let mut rng = stream(4, Stream::Spray);
        let thetas: Vec<f32> = (0..100_000)
            .map(|_| {
                let (x, y) = sample_offset(&mut rng, alpha);
                (x * x + y * y).sqrt()
            })
            .collect();
        for (i, d) in m.directions.iter().step_by(12).enumerate() {
            let theta = d.theta / c;
            let below = thetas.iter().filter(|&&t| t < theta).count() as f64 / thetas.len() as f64;
            let p = (i as f64 + 0.5) / 6.0;
            assert!((below - p).abs() < 0.01, "ring {i}: {below} vs {p}");
        }
    }

    #[test]
    fn centre_line_relation_of_the_defaults() {
        // Q = 0.12 mL/s, v = 0.15 m/s, h = 0.15 m, α = 12° → ≈ 20 mL/m², the default target.
        let d = centre_line_dose(0.12, 0.15, 0.15, 12f64.to_radians());
        assert!((d - 20.24).abs() < 0.05, "{d}");
        let dt = centre_line_dose_truncated(0.12, 0.15, 0.15, 12f64.to_radians());
        assert!((dt / d - 1.104).abs() < 0.002, "{dt}");
    }
}
