//! The texel atlas: which texels of a `width × height` grid over UV space cover the surface, and
//! for each its surface position, normal and area.
//!
//! Each triangle is clipped against every texel square it overlaps (Sutherland–Hodgman); a
//! texel's area is the exact 3D area of the surface inside it, its position the centroid of that
//! surface, its normal the area-weighted face normal. So the texel areas add up to the mesh's
//! area, and any point of any triangle lies in a texel that exists: a hit never lands nowhere.
//!
//! Texel `(ix, iy)` spans u ∈ [ix/W, (ix+1)/W), v ∈ [iy/H, (iy+1)/H); `iy = 0` is the top row of
//! a mask image.

use super::mesh::{MeshError, SurfaceMesh, cross, norm, sub};

/// One texel that covers part of the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AtlasTexel {
    /// Column and row in the atlas.
    pub ix: u32,
    pub iy: u32,
    /// Centroid of the covered surface, mesh frame, metres.
    pub position: [f32; 3],
    /// Unit outward normal (area-weighted over the covered faces).
    pub normal: [f32; 3],
    /// Covered surface area, m².
    pub area: f32,
}

/// The texels of a mesh.
#[derive(Debug, Clone)]
pub struct Atlas {
    pub width: u32,
    pub height: u32,
    /// The covering texels, in row-major order of their atlas coordinates.
    pub texels: Vec<AtlasTexel>,
    /// `width × height` entries: index into `texels`, or [`Atlas::NONE`].
    pub index: Vec<u32>,
}

impl Atlas {
    /// Marks an atlas cell that covers no surface.
    pub const NONE: u32 = u32::MAX;

    /// The texel index at atlas cell `(ix, iy)`, if that cell covers the surface.
    #[inline]
    pub fn at(&self, ix: u32, iy: u32) -> Option<u32> {
        if ix >= self.width || iy >= self.height {
            return None;
        }
        let k = self.index[(iy * self.width + ix) as usize];
        (k != Self::NONE).then_some(k)
    }

    /// The cell containing UV `(u, v)` (clamped into the atlas).
    #[inline]
    pub fn cell_of(&self, uv: [f32; 2]) -> (u32, u32) {
        let x = (uv[0] * self.width as f32).floor().clamp(0.0, (self.width - 1) as f32) as u32;
        let y = (uv[1] * self.height as f32).floor().clamp(0.0, (self.height - 1) as f32) as u32;
        (x, y)
    }

    /// The texel holding UV `(u, v)`; when rounding puts a point of the surface just outside the
    /// texels that cover it, the nearest covering texel of the 3×3 neighbourhood.
    pub fn texel_of(&self, uv: [f32; 2]) -> Option<u32> {
        let (x, y) = self.cell_of(uv);
        if let Some(k) = self.at(x, y) {
            return Some(k);
        }
        let (fx, fy) = (uv[0] * self.width as f32, uv[1] * self.height as f32);
        let mut best: Option<(f32, u32)> = None;
        for dy in -1i32..=1 {
            for dx in -1i32..=1 {
                let (cx, cy) = (x as i32 + dx, y as i32 + dy);
                if cx < 0 || cy < 0 {
                    continue;
                }
                if let Some(k) = self.at(cx as u32, cy as u32) {
                    let d = (cx as f32 + 0.5 - fx).powi(2) + (cy as f32 + 0.5 - fy).powi(2);
                    if best.is_none_or(|(bd, _)| d < bd) {
                        best = Some((d, k));
                    }
                }
            }
        }
        best.map(|(_, k)| k)
    }

    /// Total covered area, m².
    pub fn area(&self) -> f64 {
        self.texels.iter().map(|t| t.area as f64).sum()
    }
}

#[derive(Clone, Copy, Default)]
struct Accum {
    uv_area: f64,
    area: f64,
    centroid: [f64; 3],
    normal: [f64; 3],
}

/// Builds the atlas of `mesh` at `width × height` texels.
///
/// Refuses a mesh that fails [`SurfaceMesh::validate`], a triangle with surface but no UV area,
/// and overlapping UVs (a texel covered more than once).
pub fn build_atlas(mesh: &SurfaceMesh, width: u32, height: u32) -> Result<Atlas, MeshError> {
    mesh.validate()?;
    let (w, h) = (width as usize, height as usize);
    let mut acc = vec![Accum::default(); w * h];
    let mut total_area = 0.0;
    for t in 0..mesh.triangles.len() {
        total_area += super::mesh::triangle_area(mesh.triangle_positions(t));
    }
    // Below this a triangle is a sliver that no spray can meaningfully hit.
    let tiny_area = total_area * 1e-12;
    for t in 0..mesh.triangles.len() {
        let p = mesh.triangle_positions(t);
        let uv = mesh.triangle_uvs(t);
        let fnormal = cross(sub(p[1], p[0]), sub(p[2], p[0]));
        let area3 = 0.5 * norm(fnormal);
        if area3 <= tiny_area {
            continue;
        }
        let mut n = fnormal.map(|c| c / (2.0 * area3));
        if let Some(normals) = &mesh.normals {
            let vn = mesh.triangles[t].map(|i| normals[i as usize]);
            let dot: f64 = (0..3).map(|k| n[k] * (vn[0][k] + vn[1][k] + vn[2][k]) as f64).sum();
            if dot < 0.0 {
                n = n.map(|c| -c);
            }
        }
        // UV corners in texel units.
        let q = uv.map(|c| [c[0] as f64 * w as f64, c[1] as f64 * h as f64]);
        let uv_area2 =
            (q[1][0] - q[0][0]) * (q[2][1] - q[0][1]) - (q[2][0] - q[0][0]) * (q[1][1] - q[0][1]);
        let uv_area = 0.5 * uv_area2.abs();
        // A triangle needs an UV area that can be resolved relative to its size.
        let uv_scale = (0..3)
            .map(|k| {
                let a = q[k];
                let b = q[(k + 1) % 3];
                (a[0] - b[0]).hypot(a[1] - b[1])
            })
            .fold(0.0f64, f64::max);
        if uv_area <= 1e-9 * uv_scale * uv_scale + 1e-12 {
            return Err(MeshError::DegenerateUv { triangle: t });
        }
        let scale = area3 / uv_area; // m² per texel-unit²
        // Affine map from texel-unit UV to 3D: P = P0 + a·(q − q0).x + b·(q − q0).y
        let (e1, e2) = (sub(p[1], p[0]), sub(p[2], p[0]));
        let (d1, d2) =
            ([q[1][0] - q[0][0], q[1][1] - q[0][1]], [q[2][0] - q[0][0], q[2][1] - q[0][1]]);
        let det = d1[0] * d2[1] - d2[0] * d1[1];
        let map3 = |c: [f64; 2]| -> [f64; 3] {
            let (x, y) = (c[0] - q[0][0], c[1] - q[0][1]);
            let s = (x * d2[1] - y * d2[0]) / det;
            let r = (d1[0] * y - d1[1] * x) / det;
            [0, 1, 2].map(|k| p[0][k] as f64 + s * e1[k] + r * e2[k])
        };
        let xmin = q.iter().map(|c| c[0]).fold(f64::MAX, f64::min).floor().max(0.0) as usize;
        let ymin = q.iter().map(|c| c[1]).fold(f64::MAX, f64::min).floor().max(0.0) as usize;
        let xmax = (q.iter().map(|c| c[0]).fold(f64::MIN, f64::max).ceil() as usize).min(w);
        let ymax = (q.iter().map(|c| c[1]).fold(f64::MIN, f64::max).ceil() as usize).min(h);
        for cy in ymin..ymax.max(ymin + 1).min(h) {
            for cx in xmin..xmax.max(xmin + 1).min(w) {
                let poly = clip_to_cell(&q, cx as f64, cy as f64);
                let (a, c) = polygon_area_centroid(&poly);
                if a <= 0.0 {
                    continue;
                }
                let cell = &mut acc[cy * w + cx];
                let a3 = a * scale;
                let c3 = map3(c);
                cell.uv_area += a;
                cell.area += a3;
                for k in 0..3 {
                    cell.centroid[k] += c3[k] * a3;
                    cell.normal[k] += n[k] * a3;
                }
            }
        }
    }
    let mut texels = Vec::new();
    let mut index = vec![Atlas::NONE; w * h];
    for cy in 0..h {
        for cx in 0..w {
            let cell = acc[cy * w + cx];
            if cell.uv_area > 1.0 + 1e-4 {
                return Err(MeshError::OverlappingUvs {
                    texel: [cx as u32, cy as u32],
                    coverage: cell.uv_area,
                });
            }
            if cell.area <= 0.0 {
                continue;
            }
            let nn = norm(cell.normal).max(1e-30);
            index[cy * w + cx] = texels.len() as u32;
            texels.push(AtlasTexel {
                ix: cx as u32,
                iy: cy as u32,
                position: cell.centroid.map(|c| (c / cell.area) as f32),
                normal: cell.normal.map(|c| (c / nn) as f32),
                area: cell.area as f32,
            });
        }
    }
    Ok(Atlas { width, height, texels, index })
}

type Poly = ([[f64; 2]; 12], usize);

fn clip_to_cell(tri: &[[f64; 2]; 3], x0: f64, y0: f64) -> Poly {
    let mut poly: Poly = ([[0.0; 2]; 12], 3);
    poly.0[..3].copy_from_slice(tri);
    // Four half-planes: x ≥ x0, x ≤ x0+1, y ≥ y0, y ≤ y0+1.
    for (axis, bound, keep_above) in
        [(0, x0, true), (0, x0 + 1.0, false), (1, y0, true), (1, y0 + 1.0, false)]
    {
        poly = clip_half_plane(&poly, axis, bound, keep_above);
        if poly.1 == 0 {
            break;
        }
    }
    poly
}

fn clip_half_plane(poly: &Poly, axis: usize, bound: f64, keep_above: bool) -> Poly {
    let inside = |p: &[f64; 2]| {
        if keep_above { p[axis] >= bound } else { p[axis] <= bound }
    };
    let mut out: Poly = ([[0.0; 2]; 12], 0);
    let n = poly.1;
    for i in 0..n {
        let cur = poly.0[i];
        let prev = poly.0[(i + n - 1) % n];
        let (ci, pi) = (inside(&cur), inside(&prev));
        if ci != pi {
            let t = (bound - prev[axis]) / (cur[axis] - prev[axis]);
            let mut x = [prev[0] + t * (cur[0] - prev[0]), prev[1] + t * (cur[1] - prev[1])];
            x[axis] = bound;
            out.0[out.1] = x;
            out.1 += 1;
        }
        if ci {
            out.0[out.1] = cur;
            out.1 += 1;
        }
    }
    out
}

fn polygon_area_centroid(poly: &Poly) -> (f64, [f64; 2]) {
    let n = poly.1;
    if n < 3 {
        return (0.0, [0.0; 2]);
    }
    let (mut a2, mut cx, mut cy) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let p = poly.0[i];
        let q = poly.0[(i + 1) % n];
        let cr = p[0] * q[1] - q[0] * p[1];
        a2 += cr;
        cx += (p[0] + q[0]) * cr;
        cy += (p[1] + q[1]) * cr;
    }
    if a2.abs() < 1e-18 {
        return (0.0, [0.0; 2]);
    }
    (0.5 * a2.abs(), [cx / (3.0 * a2), cy / (3.0 * a2)])
}

/// The built-in mannequin's parts, by the index [`builtin_part_of`] gives.
pub const BUILTIN_PARTS: [&str; 3] = ["FRONT", "BACK", "HEAD"];

/// Where the built-in bust's neck begins, metres above its waist: above it, the "HEAD".
pub const NECK_M: f32 = 0.53;

/// Per texel of the built-in mannequin's atlas ([`super::mesh::builtin_mannequin`]), its part in [`BUILTIN_PARTS`]: the head (with
/// the neck) above [`NECK_M`], otherwise the front (the atlas's left half) or the back (its
/// right half).
#[must_use]
pub fn builtin_part_of(atlas: &Atlas) -> Vec<u8> {
    atlas
        .texels
        .iter()
        .map(|t| {
            if t.position[1] >= NECK_M {
                2
            } else if t.ix < atlas.width / 2 {
                0
            } else {
                1
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::mesh::builtin_mannequin;

    /// A unit square in the XY plane (1 m × 1 m), UV spanning the atlas, two triangles.
    pub(crate) fn square() -> SurfaceMesh {
        SurfaceMesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
            uvs: vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]],
            normals: None,
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        }
    }

    #[test]
    fn square_texels_tile_exactly() {
        let atlas = build_atlas(&square(), 8, 8).unwrap();
        assert_eq!(atlas.texels.len(), 64);
        for t in &atlas.texels {
            assert!((t.area - 1.0 / 64.0).abs() < 1e-6);
            assert!((t.normal[2] - 1.0).abs() < 1e-6);
            // Texel (ix, iy): x = (ix + 0.5)/8, y = 1 − (iy + 0.5)/8 (v down, y up).
            assert!((t.position[0] - (t.ix as f32 + 0.5) / 8.0).abs() < 1e-5);
            assert!((t.position[1] - (1.0 - (t.iy as f32 + 0.5) / 8.0)).abs() < 1e-5);
        }
        assert!((atlas.area() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn builtin_atlas_covers_the_whole_surface() {
        let mesh = builtin_mannequin();
        let atlas = build_atlas(&mesh, 256, 256).unwrap();
        let rel = (atlas.area() - mesh.area()).abs() / mesh.area();
        assert!(rel < 1e-5, "texel areas sum to {} of {} m²", atlas.area(), mesh.area());
        // All but the crown's row of teeth covers: nearly every texel exists.
        assert!(atlas.texels.len() > 256 * 255, "{}", atlas.texels.len());
        assert!(
            atlas.texels.iter().all(|t| t.area > 0.0 && t.normal.iter().all(|c| c.is_finite()))
        );
    }

    #[test]
    fn overlapping_uvs_are_refused() {
        let mut m = square();
        // A third triangle over the first: every texel under it is covered twice.
        m.positions.push([0.0, 0.0, 1.0]);
        m.uvs.push([0.0, 1.0]);
        m.triangles.push([4, 1, 2]);
        let e = build_atlas(&m, 8, 8).unwrap_err();
        assert!(matches!(e, MeshError::OverlappingUvs { .. }), "{e:?}");
        assert!(e.to_string().contains("overlapping UVs"));
    }

    #[test]
    fn degenerate_uv_is_refused() {
        let mut m = square();
        m.uvs[2] = [0.5, 1.0]; // first triangle's UVs on the line v = 1
        let e = build_atlas(&m, 8, 8).unwrap_err();
        assert_eq!(e, MeshError::DegenerateUv { triangle: 0 });
    }

    #[test]
    fn texel_of_finds_the_covering_texel_on_edges() {
        let mut m = square();
        // Shrink the square's UVs into the left half: right-half cells are empty.
        for uv in &mut m.uvs {
            uv[0] *= 0.5;
        }
        let atlas = build_atlas(&m, 8, 8).unwrap();
        assert_eq!(atlas.texels.len(), 32);
        let k = atlas.texel_of([0.5, 0.3]).unwrap(); // on the boundary u = 0.5
        assert_eq!(atlas.texels[k as usize].ix, 3);
    }
}
