//! Target masks: which texels of the atlas should receive the target dose.
//!
//! A mask is a PNG over the atlas (pixel `(x, y)` is texel `(x, y)`, row 0 at the top, v down).
//! A pixel is target when its luminance is at least 50 % (and it is not transparent). A mask of
//! another size than the atlas is resampled to it (nearest texel) when the aspect ratios agree,
//! and refused when they do not: it is never silently misread.
//!
//! The three built-in patterns of the seed (fig. 9) — `area`, `strips`, `islands`, with the
//! boundary-to-area ratio rising in that order — are generated from the built-in mannequin by
//! [`generate_pattern`], saved in `assets/targets/` and embedded in the binary.

use super::atlas::Atlas;

/// Names of the built-in patterns, in the order of the seed's rounds.
pub const BUILTIN_PATTERNS: [&str; 3] = ["area", "strips", "islands"];

/// The pattern of a study's practice trials: none of the scored ones, so that practising a mode
/// rehearses no round (a rounded panel on the back, 16 cm × 12 cm).
pub const PRACTICE_PATTERN: &str = "practice";

/// Every pattern shipped in `assets/targets/`: the rounds', then the practice's.
pub const SHIPPED_PATTERNS: [&str; 4] = ["area", "strips", "islands", PRACTICE_PATTERN];

/// A target mask at atlas resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetMask {
    pub width: u32,
    pub height: u32,
    /// Row-major, `width × height`.
    pub target: Vec<bool>,
    /// The size of the source image when it was resampled to the atlas.
    pub resampled_from: Option<(u32, u32)>,
}

/// Why a mask cannot be used.
#[derive(Debug, Clone, PartialEq)]
pub enum MaskError {
    NotPng(String),
    /// Its header asks for more than [`MAX_MASK_SIDE`] a side: refused before decoding.
    TooLarge {
        width: u32,
        height: u32,
    },
    AspectMismatch {
        mask: (u32, u32),
        atlas: (u32, u32),
    },
    Empty,
    NoTargetOnSurface,
    UnknownPattern(String),
}

impl std::fmt::Display for MaskError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MaskError::NotPng(e) => write!(f, "cannot read the target mask as a PNG image: {e}"),
            MaskError::TooLarge { width, height } => write!(
                f,
                "the target mask's PNG says it is {width}×{height} pixels, over the limit of \
                 {MAX_MASK_SIDE} a side (an atlas is at most 4096): draw it at the atlas's size"
            ),
            MaskError::AspectMismatch { mask, atlas } => write!(
                f,
                "the target mask is {}×{} but the atlas is {}×{}: their aspect ratios differ, so \
                 the mask cannot be mapped onto the atlas; draw it at {}×{} (or the same shape)",
                mask.0, mask.1, atlas.0, atlas.1, atlas.0, atlas.1
            ),
            MaskError::Empty => write!(
                f,
                "the target mask has no target pixel: targets are pixels of luminance ≥ 50 % \
                 (white on black)"
            ),
            MaskError::NoTargetOnSurface => write!(
                f,
                "none of the mask's target pixels falls on a texel of the mesh's surface: the mask \
                 must be drawn over this mesh's UV atlas"
            ),
            MaskError::UnknownPattern(name) => write!(
                f,
                "unknown pattern `{name}`: use area, strips, islands, practice, or a path to a \
                 .png mask"
            ),
        }
    }
}

impl std::error::Error for MaskError {}

/// The PNG bytes of a built-in pattern (made for the built-in mannequin at 256×256).
pub fn builtin_png(name: &str) -> Option<&'static [u8]> {
    match name {
        "area" => Some(include_bytes!("../../assets/targets/area.png")),
        "strips" => Some(include_bytes!("../../assets/targets/strips.png")),
        "islands" => Some(include_bytes!("../../assets/targets/islands.png")),
        "practice" => Some(include_bytes!("../../assets/targets/practice.png")),
        _ => None,
    }
}

/// The largest side of a target mask, pixels. An atlas is at most 4096 a side
/// (`mannequin.atlas_size`); a mask is resampled onto it, so four times that is plenty. The
/// limit is checked on the PNG's header, before anything is decoded: a header that says
/// 60 000 × 60 000 would otherwise ask for gigabytes.
pub const MAX_MASK_SIDE: u32 = 16_384;

impl TargetMask {
    /// Decodes a PNG mask and fits it to a `width × height` atlas. A header of more than
    /// [`MAX_MASK_SIDE`] a side is refused before decoding.
    pub fn from_png(bytes: &[u8], width: u32, height: u32) -> Result<Self, MaskError> {
        let reader = || {
            image::ImageReader::with_format(std::io::Cursor::new(bytes), image::ImageFormat::Png)
        };
        let (mw, mh) = reader().into_dimensions().map_err(|e| MaskError::NotPng(e.to_string()))?;
        if mw > MAX_MASK_SIDE || mh > MAX_MASK_SIDE {
            return Err(MaskError::TooLarge { width: mw, height: mh });
        }
        let img = reader().decode().map_err(|e| MaskError::NotPng(e.to_string()))?.to_luma_alpha8();
        let (mw, mh) = img.dimensions();
        if mw == 0 || mh == 0 {
            return Err(MaskError::Empty);
        }
        // Aspect ratios must agree to 1 %.
        let ratio = (mw as f64 / mh as f64) / (width as f64 / height as f64);
        if (ratio - 1.0).abs() > 0.01 {
            return Err(MaskError::AspectMismatch { mask: (mw, mh), atlas: (width, height) });
        }
        let mut target = vec![false; (width * height) as usize];
        for y in 0..height {
            let sy = ((y as u64 * mh as u64 + mh as u64 / 2) / height as u64).min(mh as u64 - 1);
            for x in 0..width {
                let sx = ((x as u64 * mw as u64 + mw as u64 / 2) / width as u64).min(mw as u64 - 1);
                let p = img.get_pixel(sx as u32, sy as u32).0;
                target[(y * width + x) as usize] = p[0] >= 128 && p[1] >= 128;
            }
        }
        if !target.iter().any(|&t| t) {
            return Err(MaskError::Empty);
        }
        let resampled_from = ((mw, mh) != (width, height)).then_some((mw, mh));
        Ok(Self { width, height, target, resampled_from })
    }

    /// Checks the mask against an atlas: at least one target pixel on the surface.
    pub fn check_against(&self, atlas: &Atlas) -> Result<(), MaskError> {
        let on_surface = atlas.texels.iter().any(|t| self.is_target(t.ix, t.iy));
        if on_surface { Ok(()) } else { Err(MaskError::NoTargetOnSurface) }
    }

    #[inline]
    pub fn is_target(&self, ix: u32, iy: u32) -> bool {
        self.target[(iy * self.width + ix) as usize]
    }

    /// Encodes the mask as an 8-bit greyscale PNG (white = target).
    pub fn to_png(&self) -> Vec<u8> {
        let pixels: Vec<u8> = self.target.iter().map(|&t| if t { 255 } else { 0 }).collect();
        let img = image::GrayImage::from_raw(self.width, self.height, pixels)
            .expect("mask buffer has width × height pixels");
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png).expect("PNG encoding into memory");
        out.into_inner()
    }

    /// Boundary pixels (target with a non-target 4-neighbour or at the image edge) over target
    /// pixels: the seed's boundary-to-area ratio.
    pub fn boundary_to_area(&self) -> f64 {
        let (w, h) = (self.width as i64, self.height as i64);
        let at = |x: i64, y: i64| {
            x >= 0 && y >= 0 && x < w && y < h && self.target[(y * w + x) as usize]
        };
        let (mut boundary, mut area) = (0usize, 0usize);
        for y in 0..h {
            for x in 0..w {
                if !at(x, y) {
                    continue;
                }
                area += 1;
                if !(at(x - 1, y) && at(x + 1, y) && at(x, y - 1) && at(x, y + 1)) {
                    boundary += 1;
                }
            }
        }
        if area == 0 { 0.0 } else { boundary as f64 / area as f64 }
    }
}

/// Generates a built-in pattern over the atlas of the built-in mannequin (front is +Z, Y up,
/// base at y = 0). Shapes are defined on the body in metres, so they read the same whatever the
/// atlas resolution.
pub fn generate_pattern(name: &str, atlas: &Atlas) -> Result<TargetMask, MaskError> {
    let front = |t: &super::atlas::AtlasTexel| t.position[2] > 0.0 && t.normal[2] > 0.25;
    let back = |t: &super::atlas::AtlasTexel| t.position[2] < 0.0 && t.normal[2] < -0.25;
    let mut target = vec![false; (atlas.width * atlas.height) as usize];
    let select: Box<dyn Fn(&super::atlas::AtlasTexel) -> bool> = match name {
        // One large rounded panel on the chest and belly, 20 cm × 26 cm.
        "area" => Box::new(move |t| {
            let [x, y, _] = t.position;
            front(t) && (x / 0.10).powi(4) + ((y - 0.25) / 0.13).powi(4) <= 1.0
        }),
        // Three horizontal strips across the front, 3 cm tall and 24 cm long, and one vertical
        // strip down the back.
        "strips" => Box::new(move |t| {
            let [x, y, _] = t.position;
            let across = front(t)
                && x.abs() <= 0.12
                && [0.14f32, 0.24, 0.34].iter().any(|&c| (y - c).abs() <= 0.015);
            let down = back(t) && x.abs() <= 0.015 && (0.12..=0.38).contains(&y);
            across || down
        }),
        // Seven small discs (radius 1.5 cm): four on the front, one on the neck, two on the back.
        "islands" => {
            let spots: [(bool, f32, f32); 7] = [
                (true, -0.08, 0.34),
                (true, 0.07, 0.31),
                (true, -0.03, 0.19),
                (true, 0.09, 0.13),
                (true, 0.0, 0.59),
                (false, -0.06, 0.28),
                (false, 0.07, 0.16),
            ];
            // Each disc's centre is the surface texel seen at (x, y) from the front or the back.
            let centres: Vec<[f32; 3]> = spots
                .iter()
                .filter_map(|&(is_front, x, y)| {
                    atlas
                        .texels
                        .iter()
                        .filter(|t| if is_front { front(t) } else { back(t) })
                        .min_by(|a, b| {
                            let da = (a.position[0] - x).powi(2) + (a.position[1] - y).powi(2);
                            let db = (b.position[0] - x).powi(2) + (b.position[1] - y).powi(2);
                            da.total_cmp(&db)
                        })
                        .map(|t| t.position)
                })
                .collect();
            Box::new(move |t| {
                centres.iter().any(|c| {
                    let d2: f32 = (0..3).map(|k| (t.position[k] - c[k]).powi(2)).sum();
                    d2 <= 0.015 * 0.015 && (c[2] * t.normal[2]) > 0.0
                })
            })
        }
        // The practice panel: on the back, where no round has a large target.
        "practice" => Box::new(move |t| {
            let [x, y, _] = t.position;
            back(t) && (x / 0.08).powi(4) + ((y - 0.26) / 0.06).powi(4) <= 1.0
        }),
        other => return Err(MaskError::UnknownPattern(other.to_string())),
    };
    for t in &atlas.texels {
        if select(t) {
            target[(t.iy * atlas.width + t.ix) as usize] = true;
        }
    }
    Ok(TargetMask { width: atlas.width, height: atlas.height, target, resampled_from: None })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::atlas::build_atlas;
    use crate::domain::mesh::builtin_mannequin;

    /// A PNG of `w × h` (8-bit grey) in header only: its signature, IHDR, an empty IDAT and
    /// IEND, each chunk with its CRC.
    fn png_header(w: u32, h: u32) -> Vec<u8> {
        let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
        let mut ihdr = w.to_be_bytes().to_vec();
        ihdr.extend_from_slice(&h.to_be_bytes());
        ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
        for (kind, data) in [(b"IHDR", ihdr), (b"IDAT", vec![]), (b"IEND", vec![])] {
            let mut chunk = kind.to_vec();
            chunk.extend_from_slice(&data);
            // CRC-32 (ISO-HDLC) of the chunk's type and data, bit by bit.
            let mut crc = !0u32;
            for &b in &chunk {
                crc ^= b as u32;
                for _ in 0..8 {
                    crc = if crc & 1 == 1 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
                }
            }
            out.extend_from_slice(&(data.len() as u32).to_be_bytes());
            out.extend_from_slice(&chunk);
            out.extend_from_slice(&(!crc).to_be_bytes());
        }
        out
    }

    fn atlas() -> Atlas {
        build_atlas(&builtin_mannequin(), 256, 256).unwrap()
    }

    #[test]
    fn shipped_pngs_are_what_the_generator_makes() {
        let atlas = atlas();
        for name in SHIPPED_PATTERNS {
            let generated = generate_pattern(name, &atlas).unwrap();
            let shipped = TargetMask::from_png(builtin_png(name).unwrap(), 256, 256).unwrap();
            assert_eq!(
                generated.target, shipped.target,
                "assets/targets/{name}.png is stale: run `holospray make-targets`"
            );
        }
    }

    #[test]
    fn boundary_to_area_rises_area_strips_islands() {
        let atlas = atlas();
        let r: Vec<f64> = BUILTIN_PATTERNS
            .iter()
            .map(|n| generate_pattern(n, &atlas).unwrap().boundary_to_area())
            .collect();
        assert!(r[0] < r[1] && r[1] < r[2], "boundary/area ratios {r:?}");
        // Every pattern has target texels on the front and on the back, except `area`.
        for name in ["strips", "islands"] {
            let m = generate_pattern(name, &atlas).unwrap();
            assert!(atlas.texels.iter().any(|t| m.is_target(t.ix, t.iy) && t.position[2] < 0.0));
            assert!(atlas.texels.iter().any(|t| m.is_target(t.ix, t.iy) && t.position[2] > 0.0));
        }
    }

    #[test]
    fn other_sizes_are_resampled_or_refused() {
        let atlas = atlas();
        let m = generate_pattern("area", &atlas).unwrap();
        // Same aspect, half size: resampled, and nearly the same texels.
        let half = image::imageops::resize(
            &image::GrayImage::from_raw(
                256,
                256,
                m.target.iter().map(|&t| t as u8 * 255).collect(),
            )
            .unwrap(),
            128,
            128,
            image::imageops::FilterType::Nearest,
        );
        let mut bytes = std::io::Cursor::new(Vec::new());
        half.write_to(&mut bytes, image::ImageFormat::Png).unwrap();
        let r = TargetMask::from_png(bytes.get_ref(), 256, 256).unwrap();
        assert_eq!(r.resampled_from, Some((128, 128)));
        let same = r.target.iter().zip(&m.target).filter(|(a, b)| a == b).count();
        assert!(same as f64 / m.target.len() as f64 > 0.99);
        // Another aspect: refused, with both sizes in the message.
        let wide = image::GrayImage::from_pixel(300, 100, image::Luma([255]));
        let mut bytes = std::io::Cursor::new(Vec::new());
        wide.write_to(&mut bytes, image::ImageFormat::Png).unwrap();
        let e = TargetMask::from_png(bytes.get_ref(), 256, 256).unwrap_err();
        assert!(e.to_string().contains("300×100") && e.to_string().contains("256×256"), "{e}");
    }

    #[test]
    fn empty_garbage_and_off_surface_masks_are_refused() {
        let black = image::GrayImage::from_pixel(256, 256, image::Luma([0]));
        let mut bytes = std::io::Cursor::new(Vec::new());
        black.write_to(&mut bytes, image::ImageFormat::Png).unwrap();
        assert_eq!(TargetMask::from_png(bytes.get_ref(), 256, 256), Err(MaskError::Empty));
        assert!(matches!(
            TargetMask::from_png(b"not a png at all", 256, 256),
            Err(MaskError::NotPng(_))
        ));
        // A PNG whose header says 60 000 × 60 000 (3.6 G pixels): refused from the header, with
        // the limit, before any of it is decoded.
        let bomb = png_header(60_000, 60_000);
        let e = TargetMask::from_png(&bomb, 256, 256).unwrap_err();
        assert_eq!(e, MaskError::TooLarge { width: 60_000, height: 60_000 });
        assert!(e.to_string().contains("over the limit of 16384 a side"), "{e}");
        // At the limit the header passes (and the missing pixel data is what is wrong).
        let e = TargetMask::from_png(&png_header(MAX_MASK_SIDE, 4), 256, 256).unwrap_err();
        assert!(matches!(e, MaskError::NotPng(_)), "{e}");
        // A mesh covering only the left half of the atlas, and a mask on the right half.
        let half_square = crate::domain::mesh::SurfaceMesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
            uvs: vec![[0.0, 1.0], [0.5, 1.0], [0.5, 0.0], [0.0, 0.0]],
            normals: None,
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        let atlas = build_atlas(&half_square, 16, 16).unwrap();
        let mut m =
            TargetMask { width: 16, height: 16, target: vec![false; 256], resampled_from: None };
        m.target[16 * 5 + 12] = true;
        assert_eq!(m.check_against(&atlas), Err(MaskError::NoTargetOnSurface));
    }
}

#[cfg(test)]
mod regenerate {
    /// Writes assets/targets/*.png from the generator (run with `--ignored` after changing it).
    #[test]
    #[ignore]
    fn regenerate_builtin_targets() {
        let atlas =
            crate::domain::atlas::build_atlas(&crate::domain::mesh::builtin_mannequin(), 256, 256)
                .unwrap();
        for name in super::SHIPPED_PATTERNS {
            let m = super::generate_pattern(name, &atlas).unwrap();
            let path = format!("{}/assets/targets/{name}.png", env!("CARGO_MANIFEST_DIR"));
            std::fs::write(path, m.to_png()).unwrap();
        }
    }
}
