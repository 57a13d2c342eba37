//! The dose colour scheme (seed §IV-A, fig. 4; DESIGN §4 "Reward and colour").
//!
//! - Target texel: blue at 0 → green at T → red at 2T (where its reward turns negative), red
//!   beyond.
//! - Non-target texel: white at 0 → red at T (overdose in proportion to the correct dose), red
//!   beyond.
//!
//! Blends are linear in Oklab (Björn Ottosson, 2020), so midpoints keep their lightness and
//! chroma instead of going muddy as an sRGB blend does.
//!
//! # Example
//! ```
//! use holospray::domain::colour::{dose_colour, BLUE, GREEN, RED, WHITE};
//! assert_eq!(dose_colour(0.0, true, 20.0), BLUE);
//! assert_eq!(dose_colour(20.0, true, 20.0), GREEN);
//! assert_eq!(dose_colour(40.0, true, 20.0), RED);
//! assert_eq!(dose_colour(0.0, false, 20.0), WHITE);
//! ```

/// An 8-bit sRGB colour.
pub type Srgb8 = [u8; 3];

/// Target, not yet sprayed. (The four colours are chosen so that both Oklab blends stay inside
/// the sRGB gamut all the way, so no blend is clipped.)
pub const BLUE: Srgb8 = [40, 110, 240];
/// Target at its dose.
pub const GREEN: Srgb8 = [40, 180, 70];
/// Overdosed (2T on a target, T elsewhere).
pub const RED: Srgb8 = [210, 40, 40];
/// Non-target, dry (the colour of the real mannequin).
pub const WHITE: Srgb8 = [255, 255, 255];

/// Colour of a texel holding dose `d` for target dose `t_dose`.
///
/// Read from a table of the exact blends at 1/1024 of T (a step finer than 8-bit colour can
/// show; the checkpoints 0, T/2, T, 3T/2, 2T are table entries, so they are exact).
pub fn dose_colour(d: f32, is_target: bool, t_dose: f32) -> Srgb8 {
    let x = if d.is_finite() { (d / t_dose).max(0.0) } else { f32::INFINITY };
    let table = tables();
    if is_target {
        table.target[round_index(x.min(2.0) * STEPS as f32).min(2 * STEPS)]
    } else {
        table.other[round_index(x.min(1.0) * STEPS as f32).min(STEPS)]
    }
}

/// `v.round() as usize` for `v` in `[0, 2·STEPS]`, without the call to `roundf` that
/// `f32::round` is on baseline x86-64 (the dose snapshots colour 65 536 texels at a time).
/// Exact there: `v − ⌊v⌋` has no rounding error below 2²³, and halves round up as `round` does.
#[inline]
fn round_index(v: f32) -> usize {
    let i = v as usize;
    if v - i as f32 >= 0.5 { i + 1 } else { i }
}

/// Table entries per T.
const STEPS: usize = 1024;

struct Tables {
    /// Target texels, dose 0 to 2T.
    target: Vec<Srgb8>,
    /// Other texels, dose 0 to T.
    other: Vec<Srgb8>,
}

fn tables() -> &'static Tables {
    static TABLES: std::sync::OnceLock<Tables> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| Tables {
        target: (0..=2 * STEPS).map(|i| dose_colour_exact(i as f32 / STEPS as f32, true)).collect(),
        other: (0..=STEPS).map(|i| dose_colour_exact(i as f32 / STEPS as f32, false)).collect(),
    })
}

/// The blend itself, for a dose `x` in units of T.
fn dose_colour_exact(x: f32, is_target: bool) -> Srgb8 {
    if is_target {
        if x <= 1.0 { mix_oklab(BLUE, GREEN, x) } else { mix_oklab(GREEN, RED, (x - 1.0).min(1.0)) }
    } else {
        mix_oklab(WHITE, RED, x.min(1.0))
    }
}

/// Linear blend of two sRGB colours in Oklab, `t` in [0, 1].
pub fn mix_oklab(a: Srgb8, b: Srgb8, t: f32) -> Srgb8 {
    if t <= 0.0 {
        return a;
    }
    if t >= 1.0 {
        return b;
    }
    let la = srgb8_to_oklab(a);
    let lb = srgb8_to_oklab(b);
    let m = [0, 1, 2].map(|i| la[i] + (lb[i] - la[i]) * t);
    oklab_to_srgb8(m)
}

/// sRGB transfer function, encoded [0, 1] → linear.
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
}

/// sRGB transfer function, linear → encoded [0, 1].
pub fn linear_to_srgb(c: f32) -> f32 {
    if c <= 0.003_130_8 { 12.92 * c } else { 1.055 * c.powf(1.0 / 2.4) - 0.055 }
}

/// 8-bit sRGB → Oklab `[L, a, b]`.
pub fn srgb8_to_oklab(c: Srgb8) -> [f32; 3] {
    let [r, g, b] = c.map(|v| srgb_to_linear(v as f32 / 255.0));
    let l = 0.412_221_46 * r + 0.536_332_55 * g + 0.051_445_995 * b;
    let m = 0.211_903_5 * r + 0.680_699_5 * g + 0.107_396_96 * b;
    let s = 0.088_302_46 * r + 0.281_718_85 * g + 0.629_978_7 * b;
    let (l, m, s) = (l.cbrt(), m.cbrt(), s.cbrt());
    [
        0.210_454_26 * l + 0.793_617_8 * m - 0.004_072_047 * s,
        1.977_998_5 * l - 2.428_592_2 * m + 0.450_593_7 * s,
        0.025_904_037 * l + 0.782_771_77 * m - 0.808_675_77 * s,
    ]
}

/// Oklab `[L, a, b]` → 8-bit sRGB (clamped to the gamut).
pub fn oklab_to_srgb8(lab: [f32; 3]) -> Srgb8 {
    let [ll, a, b] = lab;
    let l = ll + 0.396_337_78 * a + 0.215_803_76 * b;
    let m = ll - 0.105_561_346 * a - 0.063_854_17 * b;
    let s = ll - 0.089_484_18 * a - 1.291_485_5 * b;
    let (l, m, s) = (l * l * l, m * m * m, s * s * s);
    let rgb = [
        4.076_741_7 * l - 3.307_711_6 * m + 0.230_969_94 * s,
        -1.268_438 * l + 2.609_757_4 * m - 0.341_319_38 * s,
        -0.004_196_086_3 * l - 0.703_418_6 * m + 1.707_614_7 * s,
    ];
    rgb.map(|c| (linear_to_srgb(c.clamp(0.0, 1.0)) * 255.0).round() as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_index_is_round() {
        // Every f32 in [0, 2·STEPS] near a half or a whole step, and a sweep between.
        let top = (2 * STEPS) as f32;
        let mut v = 0.0f32;
        while v <= top {
            for w in [v, v.next_up(), v.next_down().max(0.0), v + 0.5, (v + 0.5).next_down()] {
                if w <= top {
                    assert_eq!(round_index(w), w.round() as usize, "{w}");
                }
            }
            v += 0.25;
        }
        for k in 0..200_000u32 {
            let w = k as f32 * top / 200_000.0;
            assert_eq!(round_index(w), w.round() as usize, "{w}");
        }
    }

    const T: f32 = 20.0;

    fn lab_distance(a: Srgb8, b: [f32; 3]) -> f32 {
        let la = srgb8_to_oklab(a);
        ((la[0] - b[0]).powi(2) + (la[1] - b[1]).powi(2) + (la[2] - b[2]).powi(2)).sqrt()
    }

    fn lab_mid(a: Srgb8, b: Srgb8, t: f32) -> [f32; 3] {
        let (la, lb) = (srgb8_to_oklab(a), srgb8_to_oklab(b));
        [0, 1, 2].map(|i| la[i] + (lb[i] - la[i]) * t)
    }

    #[test]
    fn round_trip_is_exact_on_8_bits() {
        for c in [BLUE, GREEN, RED, WHITE, [0, 0, 0], [128, 64, 200]] {
            assert_eq!(oklab_to_srgb8(srgb8_to_oklab(c)), c);
        }
    }

    #[test]
    fn target_colours_at_the_checkpoints() {
        assert_eq!(dose_colour(0.0, true, T), BLUE);
        assert_eq!(dose_colour(T, true, T), GREEN);
        assert_eq!(dose_colour(2.0 * T, true, T), RED);
        assert_eq!(dose_colour(3.0 * T, true, T), RED);
        // Midpoints are the Oklab midpoints (within 8-bit quantisation) …
        let half = dose_colour(0.5 * T, true, T);
        assert!(lab_distance(half, lab_mid(BLUE, GREEN, 0.5)) < 0.006, "{half:?}");
        let one_half = dose_colour(1.5 * T, true, T);
        assert!(lab_distance(one_half, lab_mid(GREEN, RED, 0.5)) < 0.006, "{one_half:?}");
        // … which is not the sRGB average (that one is darker and muddier).
        let srgb_avg: Srgb8 = [0, 1, 2].map(|i| ((GREEN[i] as u16 + RED[i] as u16) / 2) as u8);
        assert_ne!(one_half, srgb_avg);
        assert!(srgb8_to_oklab(one_half)[0] > srgb8_to_oklab(srgb_avg)[0]);
    }

    #[test]
    fn non_target_colours_at_the_checkpoints() {
        assert_eq!(dose_colour(0.0, false, T), WHITE);
        assert_eq!(dose_colour(T, false, T), RED);
        assert_eq!(dose_colour(1.5 * T, false, T), RED);
        assert_eq!(dose_colour(2.0 * T, false, T), RED);
        assert_eq!(dose_colour(3.0 * T, false, T), RED);
        let half = dose_colour(0.5 * T, false, T);
        assert!(lab_distance(half, lab_mid(WHITE, RED, 0.5)) < 0.006, "{half:?}");
        // Pinkish: more red than green or blue, lighter than red.
        assert!(half[0] > half[1] && half[0] > half[2]);
    }

    #[test]
    fn colour_is_monotone_from_blue_to_red() {
        // The green weight rises to T then falls; the blue weight only falls.
        let g: Vec<u8> = (0..=40).map(|i| dose_colour(i as f32, true, T)[1]).collect();
        let b: Vec<u8> = (0..=40).map(|i| dose_colour(i as f32, true, T)[2]).collect();
        assert!(b.windows(2).all(|w| w[1] <= w[0]), "{b:?}");
        assert!(g[..20].windows(2).all(|w| w[1] + 2 >= w[0]));
        assert!(g[20..].windows(2).all(|w| w[1] <= w[0] + 2));
    }

    #[test]
    fn the_table_is_the_blend() {
        // Between table entries the colour is within one 8-bit level of the exact blend.
        for i in 0..=3000 {
            let x = i as f32 / 1000.0;
            for target in [true, false] {
                let a = dose_colour(x * T, target, T);
                let b = dose_colour_exact(x, target);
                assert!(
                    a.iter().zip(&b).all(|(p, q)| p.abs_diff(*q) <= 1),
                    "{x} {target}: {a:?} {b:?}"
                );
            }
        }
    }

    #[test]
    fn bad_doses_do_not_panic() {
        assert_eq!(dose_colour(-1.0, true, T), BLUE);
        assert_eq!(dose_colour(f32::NAN, true, T), RED);
        assert_eq!(dose_colour(f32::INFINITY, false, T), RED);
    }
}
