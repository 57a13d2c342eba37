//! The outline of the target patches on the surface, for drawing: one segment along every
//! edge between a target texel and a texel that is not (or no surface), in the mesh's frame,
//! lifted a little off the surface along its normal so it is not hidden in it.
//!
//! An edge's ends are atlas corners; a corner's position is the mean of the centroids of the
//! (up to four) texels around it, which is within a texel of the surface point there.

use super::atlas::Atlas;

/// Segments `[a, b]` (mesh frame, metres) outlining the texels with `is_target[k]`, `lift`
/// metres off the surface.
pub fn target_outline(atlas: &Atlas, is_target: &[bool], lift: f32) -> Vec<[[f32; 3]; 2]> {
    let target = |ix: i64, iy: i64| -> bool {
        ix >= 0
            && iy >= 0
            && atlas
                .at(ix as u32, iy as u32)
                .is_some_and(|k| is_target.get(k as usize).copied().unwrap_or(false))
    };
    // The corner (cx, cy) of the cell grid: between cells (cx − 1 .. cx, cy − 1 .. cy).
    let corner = |cx: i64, cy: i64| -> Option<[f32; 3]> {
        let mut p = [0.0f32; 3];
        let mut n = [0.0f32; 3];
        let mut count = 0;
        for (x, y) in [(cx - 1, cy - 1), (cx, cy - 1), (cx - 1, cy), (cx, cy)] {
            if x < 0 || y < 0 {
                continue;
            }
            if let Some(k) = atlas.at(x as u32, y as u32) {
                let t = &atlas.texels[k as usize];
                for i in 0..3 {
                    p[i] += t.position[i];
                    n[i] += t.normal[i];
                }
                count += 1;
            }
        }
        if count == 0 {
            return None;
        }
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt().max(1e-12);
        Some([0, 1, 2].map(|i| p[i] / count as f32 + n[i] / len * lift))
    };
    let mut out = Vec::new();
    for iy in 0..atlas.height as i64 {
        for ix in 0..atlas.width as i64 {
            if !target(ix, iy) {
                continue;
            }
            // Left, right, top, bottom edges whose other side is not target.
            let edges = [
                ((ix - 1, iy), (ix, iy), (ix, iy + 1)),
                ((ix + 1, iy), (ix + 1, iy), (ix + 1, iy + 1)),
                ((ix, iy - 1), (ix, iy), (ix + 1, iy)),
                ((ix, iy + 1), (ix, iy + 1), (ix + 1, iy + 1)),
            ];
            for (other, a, b) in edges {
                if target(other.0, other.1) {
                    continue;
                }
                if let (Some(a), Some(b)) = (corner(a.0, a.1), corner(b.0, b.1)) {
                    out.push([a, b]);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::atlas::AtlasTexel;

    /// A flat `n × n` atlas in the z = 0 plane, texel (ix, iy) centred at (ix + ½, iy + ½),
    /// normal +Z.
    fn flat(n: u32) -> Atlas {
        let mut texels = Vec::new();
        let mut index = Vec::new();
        for iy in 0..n {
            for ix in 0..n {
                index.push(texels.len() as u32);
                texels.push(AtlasTexel {
                    ix,
                    iy,
                    position: [ix as f32 + 0.5, iy as f32 + 0.5, 0.0],
                    normal: [0.0, 0.0, 1.0],
                    area: 1.0,
                });
            }
        }
        Atlas { width: n, height: n, texels, index }
    }

    #[test]
    fn a_square_patch_is_outlined_by_its_perimeter() {
        let atlas = flat(8);
        // A 3 × 2 patch at cells x 2..5, y 3..5.
        let is_target: Vec<bool> =
            atlas.texels.iter().map(|t| (2..5).contains(&t.ix) && (3..5).contains(&t.iy)).collect();
        let segs = target_outline(&atlas, &is_target, 0.25);
        assert_eq!(segs.len(), 2 * (3 + 2), "one segment per boundary edge");
        for [a, b] in &segs {
            // Interior corners are exact grid points; lifted by 0.25 along +Z.
            assert_eq!((a[2], b[2]), (0.25, 0.25));
            let len = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            assert!((len - 1.0).abs() < 1e-6, "{a:?} {b:?}");
            // On the patch's border: x ∈ {2, 5} or y ∈ {3, 5}.
            let on = |p: &[f32; 3]| {
                (p[0] == 2.0 || p[0] == 5.0 || p[1] == 3.0 || p[1] == 5.0)
                    && (2.0..=5.0).contains(&p[0])
                    && (3.0..=5.0).contains(&p[1])
            };
            assert!(on(a) && on(b), "{a:?} {b:?}");
        }
        assert!(target_outline(&atlas, &[false; 64], 0.0).is_empty());
        // All target: only the atlas border (the surface's edge) is outlined: 4 × 8 edges.
        assert_eq!(target_outline(&atlas, &[true; 64], 0.0).len(), 32);
    }
}
