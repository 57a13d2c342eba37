//! The dose map as a picture: the atlas in the colour scheme, scaled up, with a legend.

use super::atlas::Atlas;
use super::colour::{Srgb8, dose_colour};

/// Colour of atlas cells that cover no surface.
pub const BACKGROUND: Srgb8 = [48, 48, 52];

/// An 8-bit RGB image, row-major.
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<u8>,
}

impl RgbImage {
    /// An image filled with `fill`.
    pub fn new(width: u32, height: u32, fill: Srgb8) -> Self {
        let mut pixels = Vec::with_capacity((width * height * 3) as usize);
        for _ in 0..width * height {
            pixels.extend_from_slice(&fill);
        }
        Self { width, height, pixels }
    }

    /// Sets one pixel (ignored outside the image).
    pub fn put(&mut self, x: u32, y: u32, c: Srgb8) {
        if x < self.width && y < self.height {
            let i = ((y * self.width + x) * 3) as usize;
            self.pixels[i..i + 3].copy_from_slice(&c);
        }
    }

    /// Fills a rectangle (clipped to the image).
    pub fn fill_rect(&mut self, x: u32, y: u32, w: u32, h: u32, c: Srgb8) {
        for yy in y..y + h {
            for xx in x..x + w {
                self.put(xx, yy, c);
            }
        }
    }

    /// PNG bytes.
    pub fn to_png(&self) -> Vec<u8> {
        let img = image::RgbImage::from_raw(self.width, self.height, self.pixels.clone())
            .expect("buffer is width × height × 3");
        let mut out = std::io::Cursor::new(Vec::new());
        img.write_to(&mut out, image::ImageFormat::Png).expect("PNG encoding into memory");
        out.into_inner()
    }
}

/// The atlas alone, one pixel per texel (row-major RGB, `atlas.width × atlas.height`), cells
/// that cover no surface in [`BACKGROUND`]: the top of [`render_dose_map`] at scale 1, painted
/// directly (the recorder's dose snapshots, at 1 Hz on a writer thread).
pub fn atlas_rgb(atlas: &Atlas, is_target: &[bool], doses: &[f32], t_dose: f32) -> RgbImage {
    let (w, h) = (atlas.width as usize, atlas.height as usize);
    let mut pixels = BACKGROUND.repeat(w * h);
    for ((t, &target), &d) in atlas.texels.iter().zip(is_target).zip(doses) {
        let (x, y) = (t.ix as usize, t.iy as usize);
        if x < w && y < h {
            let i = (y * w + x) * 3;
            pixels[i..i + 3].copy_from_slice(&dose_colour(d, target, t_dose));
        }
    }
    RgbImage { width: atlas.width, height: atlas.height, pixels }
}

/// Renders the atlas (`doses[k]`, `is_target[k]` per atlas texel) at `scale` pixels per texel,
/// with two legend bars below it: target texels from 0 to 3T, non-target texels from 0 to 2T,
/// ticks at 0, T, 2T (and 3T).
pub fn render_dose_map(
    atlas: &Atlas,
    is_target: &[bool],
    doses: &[f32],
    t_dose: f32,
    scale: u32,
) -> RgbImage {
    let (w, h) = (atlas.width * scale, atlas.height * scale);
    let legend_h = 2 * (LEGEND_BAR + LEGEND_GAP + GLYPH_H * 2 + 4) + LEGEND_GAP;
    let mut img = RgbImage::new(w, h + legend_h, [20, 20, 22]);
    img.fill_rect(0, 0, w, h, BACKGROUND);
    for ((t, &target), &d) in atlas.texels.iter().zip(is_target).zip(doses) {
        img.fill_rect(t.ix * scale, t.iy * scale, scale, scale, dose_colour(d, target, t_dose));
    }
    let mut y = h + LEGEND_GAP;
    for (target, span) in [(true, 3.0f32), (false, 2.0f32)] {
        // A letter mark: "T" for the target bar, "N" for the non-target bar.
        draw_text(
            &mut img,
            4,
            y + (LEGEND_BAR - GLYPH_H * 2) / 2,
            if target { "T:" } else { "N:" },
            2,
        );
        let x0 = 40;
        let bw = w.saturating_sub(x0 + 16).max(2);
        for x in 0..bw {
            let d = span * t_dose * x as f32 / (bw - 1).max(1) as f32;
            let c = dose_colour(d, target, t_dose);
            img.fill_rect(x0 + x, y, 1, LEGEND_BAR, c);
        }
        for k in 0..=(span as u32) {
            let x = x0 + ((bw - 1) as f32 * k as f32 / span) as u32;
            img.fill_rect(x.saturating_sub(1), y + LEGEND_BAR, 2, 5, [230, 230, 230]);
            let label = match k {
                0 => "0".to_string(),
                1 => "T".to_string(),
                k => format!("{k}T"),
            };
            let lw = label.len() as u32 * (GLYPH_W + 1) * 2;
            draw_text(&mut img, x.saturating_sub(lw / 2), y + LEGEND_BAR + 6, &label, 2);
        }
        y += LEGEND_BAR + LEGEND_GAP + GLYPH_H * 2 + 4;
    }
    img
}

const LEGEND_BAR: u32 = 20;
const LEGEND_GAP: u32 = 10;
use super::font::{GLYPH_H, GLYPH_W};

fn draw_text(img: &mut RgbImage, x: u32, y: u32, text: &str, size: u32) {
    super::font::draw_text(text, x as i64, y as i64, size, |px, py| {
        if px >= 0 && py >= 0 {
            img.put(px as u32, py as u32, [230, 230, 230]);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::colour::{BLUE, GREEN, RED, WHITE};
    use crate::domain::mesh::SurfaceMesh;

    #[test]
    fn texels_are_painted_in_their_colours() {
        let mesh = SurfaceMesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
            uvs: vec![[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]],
            normals: None,
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        };
        let atlas = crate::domain::atlas::build_atlas(&mesh, 2, 2).unwrap();
        let is_target = vec![true, true, false, false];
        let doses = vec![0.0, 20.0, 0.0, 20.0];
        let img = render_dose_map(&atlas, &is_target, &doses, 20.0, 4);
        let px = |x: u32, y: u32| {
            let i = ((y * img.width + x) * 3) as usize;
            [img.pixels[i], img.pixels[i + 1], img.pixels[i + 2]]
        };
        assert_eq!(px(1, 1), BLUE);
        assert_eq!(px(5, 1), GREEN);
        assert_eq!(px(1, 5), WHITE);
        assert_eq!(px(5, 5), RED);
        // The direct painter gives the same atlas as the picture at scale 1, legend aside.
        let one = render_dose_map(&atlas, &is_target, &doses, 20.0, 1);
        let direct = atlas_rgb(&atlas, &is_target, &doses, 20.0);
        assert_eq!((direct.width, direct.height), (2, 2));
        assert_eq!(direct.pixels[..], one.pixels[..2 * 2 * 3]);
        assert!(img.to_png().starts_with(b"\x89PNG"));
    }
}
