//! The sprayed surface: a triangle mesh with a UV atlas, its checks, and the built-in mannequin.
//!
//! Coordinates are the mesh's own frame, metres. UV convention: u to the right, v down (row 0 at
//! the top of a mask image), as glTF. The built-in mannequin stands on its base at the origin,
//! Y up, its front facing +Z.

use parry3d::math::Vector;
use parry3d::shape::TriMesh;

/// A triangle mesh with one UV per vertex (and optional vertex normals, used only to orient
/// faces whose winding disagrees with them).
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceMesh {
    pub positions: Vec<[f32; 3]>,
    pub uvs: Vec<[f32; 2]>,
    pub normals: Option<Vec<[f32; 3]>>,
    pub triangles: Vec<[u32; 3]>,
}

/// Why a mesh cannot be sprayed. Each message says what is wrong and what to do.
#[derive(Debug, Clone, PartialEq)]
pub enum MeshError {
    NoTriangles,
    NoUvs,
    UvCountMismatch { uvs: usize, vertices: usize },
    IndexOutOfRange { triangle: usize, index: u32, vertices: usize },
    NonFinite { vertex: usize },
    UvOutOfRange { triangle: usize, uv: [f32; 2] },
    DegenerateUv { triangle: usize },
    OverlappingUvs { texel: [u32; 2], coverage: f64 },
    Read(String),
}

impl std::fmt::Display for MeshError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MeshError::NoTriangles => {
                write!(f, "the mesh has no triangles: give a surface mesh (not points or lines)")
            }
            MeshError::NoUvs => write!(
                f,
                "the mesh has no UVs (texture coordinates): unwrap it to a non-overlapping UV \
                 atlas (e.g. Blender's Smart UV Project) and export it with UVs"
            ),
            MeshError::UvCountMismatch { uvs, vertices } => write!(
                f,
                "the mesh has {uvs} UVs for {vertices} vertices: every vertex needs one UV"
            ),
            MeshError::IndexOutOfRange { triangle, index, vertices } => write!(
                f,
                "triangle {triangle} uses vertex {index}, but the mesh has only {vertices} vertices"
            ),
            MeshError::NonFinite { vertex } => {
                write!(f, "vertex {vertex} has a non-finite position or UV")
            }
            MeshError::UvOutOfRange { triangle, uv } => write!(
                f,
                "triangle {triangle} has UV ({}, {}) outside [0, 1]: the atlas must fit in the \
                 unit square (no tiling or wrapping UVs)",
                uv[0], uv[1]
            ),
            MeshError::DegenerateUv { triangle } => write!(
                f,
                "triangle {triangle} has a surface but no area in UV space (its three UVs are on \
                 a line): the liquid landing on it would have no texel; re-unwrap the mesh"
            ),
            MeshError::OverlappingUvs { texel, coverage } => write!(
                f,
                "overlapping UVs: texel ({}, {}) is covered {coverage:.2} times by the mesh's \
                 triangles; each point of the surface needs its own texel, so unwrap the mesh \
                 without overlapping or mirrored islands",
                texel[0], texel[1]
            ),
            MeshError::Read(msg) => f.write_str(msg),
        }
    }
}

impl std::error::Error for MeshError {}

impl SurfaceMesh {
    /// Checks the mesh's structure: triangles, one UV per vertex, indices, finite values, UVs in
    /// the unit square. (Overlap and degenerate UVs are found while building the atlas.)
    pub fn validate(&self) -> Result<(), MeshError> {
        if self.triangles.is_empty() {
            return Err(MeshError::NoTriangles);
        }
        if self.uvs.is_empty() {
            return Err(MeshError::NoUvs);
        }
        if self.uvs.len() != self.positions.len() {
            return Err(MeshError::UvCountMismatch {
                uvs: self.uvs.len(),
                vertices: self.positions.len(),
            });
        }
        for (vertex, (p, uv)) in self.positions.iter().zip(&self.uvs).enumerate() {
            if !p.iter().chain(uv.iter()).all(|c| c.is_finite()) {
                return Err(MeshError::NonFinite { vertex });
            }
        }
        let n = self.positions.len();
        for (triangle, tri) in self.triangles.iter().enumerate() {
            for &index in tri {
                if index as usize >= n {
                    return Err(MeshError::IndexOutOfRange { triangle, index, vertices: n });
                }
                let uv = self.uvs[index as usize];
                const EPS: f32 = 1e-6;
                if !(-EPS..=1.0 + EPS).contains(&uv[0]) || !(-EPS..=1.0 + EPS).contains(&uv[1]) {
                    return Err(MeshError::UvOutOfRange { triangle, uv });
                }
            }
        }
        Ok(())
    }

    /// Corner positions of triangle `t`.
    pub fn triangle_positions(&self, t: usize) -> [[f32; 3]; 3] {
        self.triangles[t].map(|i| self.positions[i as usize])
    }

    /// Corner UVs of triangle `t`.
    pub fn triangle_uvs(&self, t: usize) -> [[f32; 2]; 3] {
        self.triangles[t].map(|i| self.uvs[i as usize])
    }

    /// Total surface area, m².
    pub fn area(&self) -> f64 {
        (0..self.triangles.len()).map(|t| triangle_area(self.triangle_positions(t))).sum()
    }

    /// The parry3d collision mesh (with its BVH) for ray casts in the mesh's frame.
    pub fn to_trimesh(&self) -> Result<TriMesh, MeshError> {
        let vertices = self.positions.iter().map(|p| Vector::new(p[0], p[1], p[2])).collect();
        TriMesh::new(vertices, self.triangles.clone())
            .map_err(|e| MeshError::Read(format!("cannot build the collision mesh: {e:?}")))
    }
}

/// Area of a 3D triangle, m².
pub fn triangle_area(p: [[f32; 3]; 3]) -> f64 {
    let a = sub(p[1], p[0]);
    let b = sub(p[2], p[0]);
    0.5 * norm(cross(a, b))
}

pub(crate) fn sub(a: [f32; 3], b: [f32; 3]) -> [f64; 3] {
    [(a[0] - b[0]) as f64, (a[1] - b[1]) as f64, (a[2] - b[2]) as f64]
}

pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

pub(crate) fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

/// Meridian profile of the built-in bust: (height, half-width along X, half-depth along Z),
/// metres, from the waist up to the crown. Shoulders, a neck, and an egg-shaped head.
const PROFILE: [[f64; 3]; 17] = [
    [0.000, 0.140, 0.100],
    [0.100, 0.145, 0.105],
    [0.220, 0.155, 0.115],
    [0.320, 0.165, 0.120],
    [0.400, 0.180, 0.110],
    [0.450, 0.185, 0.100],
    [0.490, 0.150, 0.085],
    [0.515, 0.090, 0.070],
    [0.540, 0.058, 0.058],
    [0.600, 0.052, 0.055],
    [0.640, 0.065, 0.075],
    [0.690, 0.078, 0.095],
    [0.750, 0.082, 0.100],
    [0.810, 0.072, 0.088],
    [0.850, 0.050, 0.062],
    [0.872, 0.024, 0.030],
    [0.878, 0.000, 0.000],
];

/// Height of the built-in mannequin, metres.
pub const MANNEQUIN_HEIGHT: f32 = 0.878;

/// The built-in mannequin: a torso with shoulders, a neck and a head, as one closed-top surface
/// of elliptical cross-sections (open at the waist, where it stands on its base).
///
/// The UV atlas is one chart: u = angle about the vertical axis, v = arc length down the
/// meridian (v = 0 at the crown, v = 1 at the waist). The seam (u = 0 and 1) runs down the
/// mannequin's right side (−X), so the front is the left half of the atlas (its middle at
/// u = 0.25), the back the right half (u = 0.75). Front and back are both sprayable.
pub fn builtin_mannequin() -> SurfaceMesh {
    mannequin_with_resolution(128, 96)
}

/// The built-in mannequin with `nu` segments around and `nv` rows down.
pub fn mannequin_with_resolution(nu: usize, nv: usize) -> SurfaceMesh {
    let meridian = sample_meridian(nv);
    let mut positions = Vec::new();
    let mut uvs = Vec::new();
    let mut triangles = Vec::new();
    let ring = |j: usize| j * (nu + 1);
    // Rows j = 0 (crown) ..= nv (waist); the crown row is a point, so its vertices are the
    // per-segment pole vertices added after the grid.
    for (j, &[y, a, b]) in meridian.iter().enumerate() {
        for i in 0..=nu {
            let u = i as f64 / nu as f64;
            let phi = std::f64::consts::TAU * u;
            positions.push([(-a * phi.cos()) as f32, y as f32, (b * phi.sin()) as f32]);
            uvs.push([u as f32, (j as f64 / nv as f64) as f32]);
        }
    }
    let pole_base = positions.len() as u32;
    let crown = meridian[0];
    for i in 0..nu {
        positions.push([0.0, crown[0] as f32, 0.0]);
        uvs.push([((i as f64 + 0.5) / nu as f64) as f32, 0.0]);
    }
    for j in 0..nv {
        for i in 0..nu {
            let p00 = (ring(j) + i) as u32;
            let p10 = (ring(j) + i + 1) as u32;
            let p01 = (ring(j + 1) + i) as u32;
            let p11 = (ring(j + 1) + i + 1) as u32;
            if j == 0 {
                triangles.push([pole_base + i as u32, p01, p11]);
            } else {
                triangles.push([p00, p01, p10]);
                triangles.push([p10, p01, p11]);
            }
        }
    }
    // The crown ring's own grid vertices are unused; keep them (harmless) so indices stay simple.
    SurfaceMesh { positions, uvs, normals: None, triangles }
}

/// `n + 1` points of the meridian from the crown (index 0) to the waist (index n), spaced evenly
/// in arc length (measured on the mean radius), as (height, half-width, half-depth).
fn sample_meridian(n: usize) -> Vec<[f64; 3]> {
    // Catmull-Rom through the profile, crown first; phantom end points keep the crown's tangent
    // horizontal (mirror through the axis) and extend the waist straight down.
    let mut pts: Vec<[f64; 3]> = PROFILE.iter().rev().copied().collect();
    let mirror = [pts[1][0], -pts[1][1], -pts[1][2]];
    let last = pts[pts.len() - 1];
    let before = pts[pts.len() - 2];
    let tail = [2.0 * last[0] - before[0], 2.0 * last[1] - before[1], 2.0 * last[2] - before[2]];
    pts.insert(0, mirror);
    pts.push(tail);
    let segments = pts.len() - 3;
    let fine = 4000;
    let mut curve = Vec::with_capacity(fine + 1);
    for k in 0..=fine {
        let s = k as f64 / fine as f64 * segments as f64;
        let seg = (s.floor() as usize).min(segments - 1);
        let t = s - seg as f64;
        let p = [0, 1, 2].map(|c| {
            catmull_rom(pts[seg][c], pts[seg + 1][c], pts[seg + 2][c], pts[seg + 3][c], t)
        });
        curve.push([p[0], p[1].max(0.0), p[2].max(0.0)]);
    }
    let mut arc = vec![0.0];
    for w in curve.windows(2) {
        let dy = w[1][0] - w[0][0];
        let dr = 0.5 * ((w[1][1] + w[1][2]) - (w[0][1] + w[0][2]));
        let last = *arc.last().unwrap();
        arc.push(last + (dy * dy + dr * dr).sqrt());
    }
    let total = *arc.last().unwrap();
    let mut out = Vec::with_capacity(n + 1);
    let mut k = 0;
    for j in 0..=n {
        let target = total * j as f64 / n as f64;
        while k + 1 < arc.len() - 1 && arc[k + 1] < target {
            k += 1;
        }
        let span = (arc[k + 1] - arc[k]).max(1e-12);
        let t = ((target - arc[k]) / span).clamp(0.0, 1.0);
        out.push([0, 1, 2].map(|c| curve[k][c] + (curve[k + 1][c] - curve[k][c]) * t));
    }
    out[0] = [PROFILE[PROFILE.len() - 1][0], 0.0, 0.0];
    out[n] = PROFILE[0];
    out
}

fn catmull_rom(p0: f64, p1: f64, p2: f64, p3: f64, t: f64) -> f64 {
    let t2 = t * t;
    let t3 = t2 * t;
    0.5 * ((2.0 * p1)
        + (-p0 + p2) * t
        + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * t2
        + (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * t3)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_is_valid_and_human_sized() {
        let m = builtin_mannequin();
        m.validate().unwrap();
        assert_eq!(m.triangles.len(), 128 * 96 * 2 - 128);
        let area = m.area();
        // A bust of ~0.9 m with a ~0.9 m chest: between 0.5 and 1.2 m².
        assert!((0.5..1.2).contains(&area), "area {area}");
        let ymax = m.positions.iter().map(|p| p[1]).fold(f32::MIN, f32::max);
        assert!((ymax - MANNEQUIN_HEIGHT).abs() < 1e-6);
    }

    #[test]
    fn faces_point_outwards() {
        let m = builtin_mannequin();
        let mut outward = 0;
        for t in 0..m.triangles.len() {
            let p = m.triangle_positions(t);
            let n = cross(sub(p[1], p[0]), sub(p[2], p[0]));
            let c = [0, 1, 2].map(|k| (p[0][k] + p[1][k] + p[2][k]) as f64 / 3.0);
            // Outward from the vertical axis (or up at the crown).
            if n[0] * c[0] + n[2] * c[2] + n[1] * (c[1] - 0.75).max(0.0) > 0.0 {
                outward += 1;
            }
        }
        assert_eq!(outward, m.triangles.len());
    }

    #[test]
    fn refusals_name_the_problem() {
        let mut m = builtin_mannequin();
        m.uvs.clear();
        assert_eq!(m.validate(), Err(MeshError::NoUvs));
        assert!(MeshError::NoUvs.to_string().contains("no UVs"));
        let mut m = builtin_mannequin();
        m.triangles.clear();
        assert_eq!(m.validate(), Err(MeshError::NoTriangles));
        let mut m = builtin_mannequin();
        let used = m.triangles[300][0] as usize;
        m.uvs[used] = [1.5, 0.2];
        assert!(matches!(m.validate(), Err(MeshError::UvOutOfRange { .. })));
        let mut m = builtin_mannequin();
        m.positions[200][1] = f32::NAN;
        assert_eq!(m.validate(), Err(MeshError::NonFinite { vertex: 200 }));
    }
}
