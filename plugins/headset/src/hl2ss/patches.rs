//! The dose on the HoloLens as coloured quads on the mannequin's surface (pure).
//!
//! Remote Unity Scene has no mesh command, and every texture it is sent stays in the headset's
//! memory for good. So the wearer's picture of the dose is made of primitives whose colour is
//! set, which allocates nothing: the surface is cut into patches of about `size × size`, each
//! shown as one quad lying on the surface, facing out, in the area-weighted mean colour of its
//! texels (linear light, as the eye blends a patch seen from afar). The picture sits where the
//! liquid is, on the body, as in the seed's fig. 1, instead of an atlas the wearer has to map
//! onto the body in their head; a colour changes with a 28-byte command.
//!
//! Patches: texels binned by a `size` grid over the mannequin's frame and by the dominant axis
//! of their normal (so the two faces of a thin part stay apart). A patch's quad has the patch's
//! area (side `√A`), its centre at the texels' area-weighted centroid moved out along the
//! patch's mean normal past its outermost texel (plus [`LIFT_M`]), so the quad lies on the
//! surface rather than in it.

use holospray::domain::atlas::Atlas;
use holospray::domain::colour::{Srgb8, dose_colour, linear_to_srgb, srgb_to_linear};
use std::collections::HashMap;

/// How far a quad floats above the outermost texel of its patch, metres.
pub const LIFT_M: f32 = 0.002;

/// One patch of the surface, in the mannequin's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Patch {
    /// The quad's centre, metres.
    pub position: [f32; 3],
    /// Unit outward normal.
    pub normal: [f32; 3],
    /// The quad's side, metres (`√area`).
    pub side: f32,
    /// Surface area of the patch's texels, m².
    pub area: f32,
}

/// The surface cut into patches.
#[derive(Debug, Clone, PartialEq)]
pub struct PatchLayout {
    pub patches: Vec<Patch>,
    /// Per atlas texel (atlas order), its patch.
    pub texel_patch: Vec<u32>,
    /// The texels' bounding box in the mannequin's frame: min and max corner.
    pub bounds: ([f32; 3], [f32; 3]),
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn normalized(a: [f32; 3]) -> [f32; 3] {
    let n = dot(a, a).sqrt();
    if n > 1e-12 { a.map(|v| v / n) } else { [0.0, 0.0, 1.0] }
}

impl PatchLayout {
    /// Cuts the atlas's surface into patches of about `size` metres.
    #[must_use]
    pub fn new(atlas: &Atlas, size: f32) -> Self {
        let size = size.max(1e-3);
        let mut bins: HashMap<[i32; 4], u32> = HashMap::new();
        let mut texel_patch = Vec::with_capacity(atlas.texels.len());
        let mut sums: Vec<([f64; 3], [f64; 3], f64)> = Vec::new();
        let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for t in &atlas.texels {
            let n = t.normal;
            let axis = (0..3)
                .max_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs()))
                .map(|a| 2 * a as i32 + (n[a] < 0.0) as i32)
                .unwrap_or(0);
            let cell = t.position.map(|v| (v / size).floor() as i32);
            let key = [cell[0], cell[1], cell[2], axis];
            let next = sums.len() as u32;
            let k = *bins.entry(key).or_insert(next);
            if k == next {
                sums.push(([0.0; 3], [0.0; 3], 0.0));
            }
            let s = &mut sums[k as usize];
            let a = t.area as f64;
            for i in 0..3 {
                s.0[i] += a * t.position[i] as f64;
                s.1[i] += a * n[i] as f64;
                lo[i] = lo[i].min(t.position[i]);
                hi[i] = hi[i].max(t.position[i]);
            }
            s.2 += a;
            texel_patch.push(k);
        }
        let mut patches: Vec<Patch> = sums
            .iter()
            .map(|(p, n, a)| {
                let a = a.max(1e-12);
                Patch {
                    position: p.map(|v| (v / a) as f32),
                    normal: normalized(n.map(|v| v as f32)),
                    side: (a as f32).sqrt(),
                    area: a as f32,
                }
            })
            .collect();
        // Out past the outermost texel of the patch.
        let mut out = vec![0.0f32; patches.len()];
        for (t, &k) in atlas.texels.iter().zip(&texel_patch) {
            let p = &patches[k as usize];
            let d = dot([0, 1, 2].map(|i| t.position[i] - p.position[i]), p.normal);
            out[k as usize] = out[k as usize].max(d);
        }
        for (p, o) in patches.iter_mut().zip(out) {
            for i in 0..3 {
                p.position[i] += p.normal[i] * (o + LIFT_M);
            }
        }
        Self { patches, texel_patch, bounds: (lo, hi) }
    }

    /// Each patch's colour: the area-weighted mean, in linear light, of its texels' dose
    /// colours (`dose_colour`), back in 8-bit sRGB.
    #[must_use]
    pub fn colours(
        &self,
        atlas: &Atlas,
        is_target: &[bool],
        doses: &[f32],
        t_dose: f32,
    ) -> Vec<Srgb8> {
        let mut sums = vec![[0.0f32; 4]; self.patches.len()];
        for (i, (t, &k)) in atlas.texels.iter().zip(&self.texel_patch).enumerate() {
            let d = doses.get(i).copied().unwrap_or(0.0);
            let c = dose_colour(d, is_target.get(i).copied().unwrap_or(false), t_dose);
            let s = &mut sums[k as usize];
            for j in 0..3 {
                s[j] += t.area * lut()[c[j] as usize];
            }
            s[3] += t.area;
        }
        sums.iter()
            .map(|s| {
                let a = s[3].max(1e-12);
                [0, 1, 2]
                    .map(|j| (linear_to_srgb(s[j] / a) * 255.0).round().clamp(0.0, 255.0) as u8)
            })
            .collect()
    }
}

/// The atlas picture for the atlas quad: the dose image at half the atlas's size (each pixel
/// the linear-light mean of 2 × 2 cells), as a PNG: a quarter of the texture memory of the
/// full atlas on the headset, where it stays for good.
#[must_use]
pub fn atlas_picture(atlas: &Atlas, is_target: &[bool], doses: &[f32], t_dose: f32) -> Vec<u8> {
    let full = holospray::domain::dose_image::atlas_rgb(atlas, is_target, doses, t_dose);
    let (w, h) = ((full.width / 2).max(1), (full.height / 2).max(1));
    let mut half = holospray::domain::dose_image::RgbImage::new(w, h, [0, 0, 0]);
    for y in 0..h {
        for x in 0..w {
            for j in 0..3 {
                let mut sum = 0.0;
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let (sx, sy) =
                        ((2 * x + dx).min(full.width - 1), (2 * y + dy).min(full.height - 1));
                    sum += lut()[full.pixels[((sy * full.width + sx) * 3 + j) as usize] as usize];
                }
                half.pixels[((y * w + x) * 3 + j) as usize] =
                    (linear_to_srgb(sum / 4.0) * 255.0).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    half.to_png()
}

/// sRGB byte → linear light.
fn lut() -> &'static [f32; 256] {
    static LUT: std::sync::OnceLock<[f32; 256]> = std::sync::OnceLock::new();
    LUT.get_or_init(|| std::array::from_fn(|i| srgb_to_linear(i as f32 / 255.0)))
}

/// The rotation (x, y, z, w) that turns +Z onto the unit vector `n` by the shortest arc: a
/// quad's front faces +Z in the right-handed frame (Unity's quad faces −Z in its left-handed
/// one, and the frames differ by the sign of z).
#[must_use]
pub fn facing(n: [f32; 3]) -> [f32; 4] {
    let n = normalized(n);
    // q = (z × n, 1 + z·n), normalised; opposite: a half turn about x.
    let w = 1.0 + n[2];
    if w < 1e-6 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let q = [-n[1], n[0], 0.0, w];
    let l = dot([q[0], q[1], q[2]], [q[0], q[1], q[2]]) + w * w;
    q.map(|v| v / l.sqrt())
}

/// `q · v`.
#[must_use]
pub fn rotate(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
    let u = [q[0], q[1], q[2]];
    let t = super::cross(u, v).map(|x| 2.0 * x);
    let c = super::cross(u, t);
    [0, 1, 2].map(|i| v[i] + q[3] * t[i] + c[i])
}

/// `a · b` of two quaternions (x, y, z, w).
#[must_use]
pub fn compose(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
    let (ax, ay, az, aw) = (a[0], a[1], a[2], a[3]);
    let (bx, by, bz, bw) = (b[0], b[1], b[2], b[3]);
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use holospray::domain::colour::{BLUE, GREEN, WHITE};

    fn scene() -> (Atlas, Vec<bool>) {
        use holospray::domain::{atlas::build_atlas, mask, mesh::builtin_mannequin};
        let atlas = build_atlas(&builtin_mannequin(), 256, 256).unwrap();
        let png = mask::builtin_png("strips").unwrap();
        let mask = mask::TargetMask::from_png(png, 256, 256).unwrap();
        let is_target = atlas.texels.iter().map(|t| mask.is_target(t.ix, t.iy)).collect();
        (atlas, is_target)
    }

    #[test]
    fn patches_cover_the_surface_once_and_face_out() {
        let (atlas, _) = scene();
        let layout = PatchLayout::new(&atlas, 0.04);
        let area: f32 = atlas.texels.iter().map(|t| t.area).sum();
        let patch_area: f32 = layout.patches.iter().map(|p| p.area).sum();
        assert!((area - patch_area).abs() < 1e-4 * area, "{area} vs {patch_area}");
        assert_eq!(layout.texel_patch.len(), atlas.texels.len());
        let n = layout.patches.len();
        assert!((100..2000).contains(&n), "{n} patches");
        // Every texel lies behind its patch's quad (or on it), within a patch of it.
        for (t, &k) in atlas.texels.iter().zip(&layout.texel_patch) {
            let p = &layout.patches[k as usize];
            let d = [0, 1, 2].map(|i| t.position[i] - p.position[i]);
            assert!(dot(d, p.normal) <= -LIFT_M + 1e-5, "a texel in front of its quad");
            assert!(dot(d, d).sqrt() < 0.04 * 1.8 + 0.01);
            assert!(dot(t.normal, p.normal) > 0.0, "a texel facing away from its patch");
        }
    }

    #[test]
    fn a_patch_shows_the_blend_of_its_texels() {
        let (atlas, is_target) = scene();
        let layout = PatchLayout::new(&atlas, 0.04);
        let t = 20.0;
        let dry = layout.colours(&atlas, &is_target, &vec![0.0; atlas.texels.len()], t);
        let done = layout.colours(&atlas, &is_target, &vec![t; atlas.texels.len()], t);
        // A patch of target texels only is blue when dry, green at T; one of skin only, white.
        let only = |want: bool| {
            (0..layout.patches.len())
                .find(|&k| {
                    let mut ts =
                        layout.texel_patch.iter().zip(&is_target).filter(|(p, _)| **p == k as u32);
                    ts.all(|(_, &x)| x == want)
                })
                .unwrap()
        };
        let (target, skin) = (only(true), only(false));
        assert_eq!(dry[target], BLUE);
        assert_eq!(done[target], GREEN);
        assert_eq!(dry[skin], WHITE);
        // A mixed patch lies between blue and white in every channel.
        let mixed = (0..layout.patches.len())
            .find(|&k| {
                let v: Vec<bool> = layout
                    .texel_patch
                    .iter()
                    .zip(&is_target)
                    .filter(|(p, _)| **p == k as u32)
                    .map(|(_, &x)| x)
                    .collect();
                v.contains(&true) && v.contains(&false)
            })
            .unwrap();
        for j in 0..3 {
            let (a, b) = (BLUE[j].min(WHITE[j]), BLUE[j].max(WHITE[j]));
            assert!((a..=b).contains(&dry[mixed][j]), "{:?}", dry[mixed]);
        }
        assert_ne!(dry[mixed], BLUE);
        assert_ne!(dry[mixed], WHITE);
    }

    #[test]
    fn facing_turns_plus_z_onto_the_normal() {
        for n in
            [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.3, -0.8, 0.2], [0.0, 1.0, 0.0]]
        {
            let n = normalized(n);
            let q = facing(n);
            let z = rotate(q, [0.0, 0.0, 1.0]);
            for i in 0..3 {
                assert!((z[i] - n[i]).abs() < 1e-5, "{n:?} → {z:?}");
            }
        }
        let a = facing([1.0, 0.0, 0.0]);
        let b = facing([0.0, 1.0, 0.0]);
        let v = [0.2, 0.5, -0.1];
        let ab = rotate(compose(a, b), v);
        let a_b = rotate(a, rotate(b, v));
        for i in 0..3 {
            assert!((ab[i] - a_b[i]).abs() < 1e-5);
        }
    }
}
