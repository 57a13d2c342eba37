//! A sprayable surface: the mesh, its collision BVH and its texel atlas, and the one query the
//! spray needs — where does a ray first meet the surface, and in which texel.
//!
//! Everything is in the surface's own frame (the mannequin's), so a moving mannequin only changes
//! the rays, never the surface.

use super::atlas::{Atlas, build_atlas};
use super::mesh::{MeshError, SurfaceMesh};
use parry3d::math::Vector;
use parry3d::query::Ray;
use parry3d::shape::{CompositeShapeRef, TriMesh};

/// Mesh + BVH + atlas.
pub struct Surface {
    pub mesh: SurfaceMesh,
    pub trimesh: TriMesh,
    pub atlas: Atlas,
    /// Per triangle, the linear map from a point to its barycentric coordinates and UV.
    maps: Vec<TriangleMap>,
}

/// `w_b = g_b · (p − a)`, `w_c = g_c · (p − a)`, `w_a = 1 − w_b − w_c` for a point `p` in the
/// triangle's plane; `g_b = (d11·e1 − d01·e2) / D`, `g_c = (d00·e2 − d01·e1) / D` with
/// `e1 = b − a`, `e2 = c − a`, `d_ij = e_i · e_j`, `D = d00·d11 − d01²`.
#[derive(Debug, Clone, Copy)]
struct TriangleMap {
    a: Vector,
    gb: Vector,
    gc: Vector,
    uv: [[f32; 2]; 3],
}

impl TriangleMap {
    fn new(p: [[f32; 3]; 3], uv: [[f32; 2]; 3]) -> Self {
        let [a, b, c] = p.map(Vector::from_array);
        let (e1, e2) = (b - a, c - a);
        let (d00, d01, d11) = (e1.dot(e1), e1.dot(e2), e2.dot(e2));
        let denom = d00 * d11 - d01 * d01;
        let (gb, gc) = if denom.abs() > 0.0 {
            ((e1 * d11 - e2 * d01) / denom, (e2 * d00 - e1 * d01) / denom)
        } else {
            (Vector::ZERO, Vector::ZERO)
        };
        Self { a, gb, gc, uv }
    }
}

/// Where a ray meets the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceHit {
    /// Distance along the (unit) ray, metres.
    pub distance: f32,
    /// The triangle hit.
    pub triangle: u32,
    /// Its UV.
    pub uv: [f32; 2],
    /// The texel that holds it (always `Some` on a mesh the atlas accepted, barring rounding).
    pub texel: Option<u32>,
}

impl Surface {
    /// Checks the mesh, builds its atlas at `size × size` and its BVH.
    pub fn new(mesh: SurfaceMesh, size: u32) -> Result<Self, MeshError> {
        let atlas = build_atlas(&mesh, size, size)?;
        let trimesh = mesh.to_trimesh()?;
        let maps = (0..mesh.triangles.len())
            .map(|t| TriangleMap::new(mesh.triangle_positions(t), mesh.triangle_uvs(t)))
            .collect();
        Ok(Self { mesh, trimesh, atlas, maps })
    }

    /// First hit of the ray from `origin` along unit `dir` within `max_distance`.
    #[inline]
    pub fn cast(&self, origin: Vector, dir: Vector, max_distance: f32) -> Option<SurfaceHit> {
        let ray = Ray::new(origin, dir);
        let (triangle, distance) =
            CompositeShapeRef(&self.trimesh).cast_local_ray(&ray, max_distance, false)?;
        let uv = self.uv_at(triangle, origin + dir * distance);
        Some(SurfaceHit { distance, triangle, uv, texel: self.atlas.texel_of(uv) })
    }

    /// UV of point `p` (on triangle `t`) from its barycentric coordinates, nudged a hair toward
    /// the triangle's centroid so that it lies strictly inside the triangle (and so inside a
    /// texel the triangle covers, even on a texel's edge).
    pub fn uv_at(&self, t: u32, p: Vector) -> [f32; 2] {
        let m = &self.maps[t as usize];
        let q = p - m.a;
        let (mut wb, mut wc) = (m.gb.dot(q), m.gc.dot(q));
        if m.gb == Vector::ZERO && m.gc == Vector::ZERO {
            (wb, wc) = (1.0 / 3.0, 1.0 / 3.0);
        }
        let mut wa = 1.0 - wb - wc;
        const NUDGE: f32 = 1e-4;
        wa = wa.clamp(0.0, 1.0) * (1.0 - NUDGE) + NUDGE / 3.0;
        wb = wb.clamp(0.0, 1.0) * (1.0 - NUDGE) + NUDGE / 3.0;
        wc = wc.clamp(0.0, 1.0) * (1.0 - NUDGE) + NUDGE / 3.0;
        let s = wa + wb + wc;
        let uv = m.uv;
        [
            (wa * uv[0][0] + wb * uv[1][0] + wc * uv[2][0]) / s,
            (wa * uv[0][1] + wb * uv[1][1] + wc * uv[2][1]) / s,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::mesh::builtin_mannequin;

    #[test]
    fn a_ray_at_a_known_point_lands_in_the_known_texel() {
        // The unit square at z = 0, UV (0,1)…(1,0), 8×8 texels: texel (ix, iy) holds
        // x ∈ [ix/8, (ix+1)/8), y ∈ (1 − (iy+1)/8, 1 − iy/8].
        let mesh = SurfaceMesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
            uvs: vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]],
            normals: None,
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        let s = Surface::new(mesh, 8).unwrap();
        let hit = s
            .cast(Vector::new(0.30, 0.80, 0.5), Vector::new(0.0, 0.0, -1.0), 1.0)
            .expect("hits the square");
        assert!((hit.distance - 0.5).abs() < 1e-6);
        let t = s.atlas.texels[hit.texel.unwrap() as usize];
        assert_eq!((t.ix, t.iy), (2, 1));
        assert!(s.cast(Vector::new(1.5, 0.5, 0.5), Vector::new(0.0, 0.0, -1.0), 1.0).is_none());
        assert!(s.cast(Vector::new(0.5, 0.5, 0.5), Vector::new(0.0, 0.0, -1.0), 0.4).is_none());
    }

    #[test]
    fn front_and_back_of_the_mannequin_are_where_the_atlas_says() {
        let s = Surface::new(builtin_mannequin(), 256).unwrap();
        // From 1 m in front, at chest height, straight back: the middle of the front.
        let hit = s.cast(Vector::new(0.0013, 0.30, 1.0), Vector::new(0.0, 0.0, -1.0), 2.0).unwrap();
        assert!((hit.uv[0] - 0.25).abs() < 0.01, "{:?}", hit.uv);
        let t = s.atlas.texels[hit.texel.unwrap() as usize];
        assert!((t.position[1] - 0.30).abs() < 0.01 && t.normal[2] > 0.9, "{t:?}");
        // From behind: the middle of the back.
        let hit = s.cast(Vector::new(0.0013, 0.30, -1.0), Vector::new(0.0, 0.0, 1.0), 2.0).unwrap();
        assert!((hit.uv[0] - 0.75).abs() < 0.01, "{:?}", hit.uv);
        // From the right side (−X): the seam.
        let hit = s.cast(Vector::new(-1.0, 0.30, 0.0013), Vector::new(1.0, 0.0, 0.0), 2.0).unwrap();
        assert!(hit.uv[0] < 0.01 || hit.uv[0] > 0.99, "{:?}", hit.uv);
    }
}
