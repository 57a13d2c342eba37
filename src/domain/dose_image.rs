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

/// What a dose picture says besides the colours: a title, the target dose's value and, where
/// the mesh's parts are known, their outlines on the atlas.
#[derive(Debug, Clone, Default)]
pub struct DoseLabels<'a> {
    /// Lines above the map (the trial: pattern, mode, seed, participant, score, MSE).
    pub title: Vec<String>,
    /// The target dose T, mL/m²: the legends' ticks are labelled in mL/m².
    pub t_ml_per_m2: f32,
    /// Per atlas texel, the index of its part in `parts`; `None`: no outlines.
    pub part_of: Option<&'a [u8]>,
    /// The parts' names, written at the middle of each.
    pub parts: &'a [&'a str],
    /// A note under the map (where the atlas's seam runs).
    pub note: Option<String>,
    /// Whether the two legend bars are drawn under the map (a grid of maps draws them once).
    pub legend: bool,
}

/// Renders the atlas (`doses[k]`, `is_target[k]` per atlas texel) at `scale` pixels per texel,
/// with `labels`' title above it, the parts outlined and named on it, and two legend bars below
/// it: target texels from 0 to 3T (blue, green at T, red overdosed), the other texels from 0 to
/// 2T (white to red), ticks at 0, T, 2T (and 3T) labelled in mL/m².
pub fn render_dose_map(
    atlas: &Atlas,
    is_target: &[bool],
    doses: &[f32],
    t_dose: f32,
    scale: u32,
    labels: &DoseLabels<'_>,
) -> RgbImage {
    let (w, h) = (atlas.width * scale, atlas.height * scale);
    let line_h = LABEL_PX + 8;
    let top = labels.title.len() as u32 * line_h + if labels.title.is_empty() { 0 } else { 8 };
    let note_h = if labels.note.is_some() { line_h } else { 0 };
    let legend_h = if labels.legend {
        2 * (line_h + LEGEND_BAR + LEGEND_GAP + LABEL_PX + 4) + LEGEND_GAP
    } else {
        4
    };
    let mut img = RgbImage::new(w.max(200), top + h + note_h + legend_h, [20, 20, 22]);
    for (i, line) in labels.title.iter().enumerate() {
        draw_text(&mut img, 6, 6 + i as u32 * line_h, line);
    }
    img.fill_rect(0, top, w, h, BACKGROUND);
    for ((t, &target), &d) in atlas.texels.iter().zip(is_target).zip(doses) {
        img.fill_rect(
            t.ix * scale,
            top + t.iy * scale,
            scale,
            scale,
            dose_colour(d, target, t_dose),
        );
    }
    if let Some(part_of) = labels.part_of {
        let line = Boundary { scale, top, thickness: 2, ink: [40, 40, 40] };
        outline_parts(&mut img, atlas, part_of, labels.parts, line);
    }
    let mut y = top + h + 4;
    if let Some(note) = &labels.note {
        draw_text(&mut img, 6, y, note);
        y += line_h;
    }
    if !labels.legend {
        return img;
    }
    y += LEGEND_GAP - 4;
    let t = labels.t_ml_per_m2;
    for (target, span, name) in [
        (true, 3.0f32, "Target texels: blue, green at the target dose T, red overdosed"),
        (false, 2.0f32, "Other texels: white (dry) to red"),
    ] {
        draw_text(&mut img, 6, y, name);
        y += line_h;
        let x0 = 16;
        let bw = w.saturating_sub(x0 + 40).max(2);
        for x in 0..bw {
            let d = span * t_dose * x as f32 / (bw - 1).max(1) as f32;
            let c = dose_colour(d, target, t_dose);
            img.fill_rect(x0 + x, y, 1, LEGEND_BAR, c);
        }
        for k in 0..=(span as u32) {
            let x = x0 + ((bw - 1) as f32 * k as f32 / span) as u32;
            img.fill_rect(x.saturating_sub(1), y + LEGEND_BAR, 2, 5, [230, 230, 230]);
            let value = format!("{}", (k as f32 * t * 10.0).round() / 10.0);
            let label = match k {
                0 => "0 mL/m²".to_string(),
                1 => format!("T = {value}"),
                _ => value,
            };
            let lw = text_width(&label, LABEL_PX);
            let lx = if k == 0 { x } else { x.saturating_sub(lw / 2) };
            draw_text(&mut img, lx, y + LEGEND_BAR + 6, &label);
        }
        y += LEGEND_BAR + LEGEND_GAP + LABEL_PX + 4;
    }
    img
}

/// The atlas's layout, to paint a target mask on: `scale` pixels per texel; the cells that
/// cover the surface grey, shaded by how much they face up (`g = 40 + 60·(1 + n_y)/2`, so
/// shoulders, chin and crown stand out), with a contour line every [`LAYOUT_CONTOUR_M`] of
/// height; the rest black; the parts outlined and named in [`LAYOUT_INK`]. Every colour is below
/// the 50 % luminance at which a mask pixel counts as target, so the picture read as a mask is
/// empty, and what is painted white (or any light colour) on it is the target
/// ([`super::mask::TargetMask::from_png`] resamples it to the atlas).
#[must_use]
pub fn render_atlas_layout(
    atlas: &Atlas,
    part_of: Option<&[u8]>,
    names: &[&str],
    scale: u32,
) -> RgbImage {
    let (w, h) = (atlas.width * scale, atlas.height * scale);
    let mut img = RgbImage::new(w, h, [0, 0, 0]);
    for t in &atlas.texels {
        let g = (40.0 + 30.0 * (1.0 + t.normal[1].clamp(-1.0, 1.0))).round() as u8;
        img.fill_rect(t.ix * scale, t.iy * scale, scale, scale, [g, g, g]);
    }
    let band = |ix: u32, iy: u32| {
        atlas
            .at(ix, iy)
            .map(|k| (atlas.texels[k as usize].position[1] / LAYOUT_CONTOUR_M).floor() as i32)
    };
    let lines = Boundary { scale, top: 0, thickness: 1, ink: LAYOUT_CONTOUR };
    lines.draw(&mut img, atlas, |a, b| {
        let (a, b) = (band(a.0, a.1), band(b.0, b.1));
        a.is_some() && b.is_some() && a != b
    });
    if let Some(part_of) = part_of {
        outline_parts(
            &mut img,
            atlas,
            part_of,
            names,
            Boundary { scale, top: 0, thickness: 2, ink: LAYOUT_INK },
        );
    }
    img
}

/// The height between the layout's contour lines, metres.
pub const LAYOUT_CONTOUR_M: f32 = 0.05;
/// The contour lines' colour.
pub const LAYOUT_CONTOUR: Srgb8 = [20, 20, 20];
/// The layout's outlines and names (luminance 29 %).
pub const LAYOUT_INK: Srgb8 = [200, 40, 40];

/// Lines between neighbouring atlas cells, drawn on a picture of the atlas at `scale` pixels
/// per cell, `top` pixels down.
#[derive(Debug, Clone, Copy)]
struct Boundary {
    scale: u32,
    top: u32,
    thickness: u32,
    ink: Srgb8,
}

impl Boundary {
    /// A line between each cell and its right or lower neighbour where `differ(cell, other)`.
    fn draw(
        &self,
        img: &mut RgbImage,
        atlas: &Atlas,
        differ: impl Fn((u32, u32), (u32, u32)) -> bool,
    ) {
        let (s, top, t) = (self.scale, self.top, self.thickness);
        for iy in 0..atlas.height {
            for ix in 0..atlas.width {
                if ix + 1 < atlas.width && differ((ix, iy), (ix + 1, iy)) {
                    img.fill_rect((ix + 1) * s, top + iy * s, t, s, self.ink);
                }
                if iy + 1 < atlas.height && differ((ix, iy), (ix, iy + 1)) {
                    img.fill_rect(ix * s, top + (iy + 1) * s, s, t, self.ink);
                }
            }
        }
    }
}

/// Draws the boundaries between the atlas's parts (a cell whose part differs from its right or
/// lower neighbour's) and each part's name at its cells' middle.
fn outline_parts(
    img: &mut RgbImage,
    atlas: &Atlas,
    part_of: &[u8],
    names: &[&str],
    line: Boundary,
) {
    let part = |ix: u32, iy: u32| atlas.at(ix, iy).and_then(|k| part_of.get(k as usize).copied());
    line.draw(img, atlas, |a, b| part(a.0, a.1) != part(b.0, b.1));
    let (scale, top, ink) = (line.scale, line.top, line.ink);
    for (i, name) in names.iter().enumerate() {
        let cells: Vec<&super::atlas::AtlasTexel> = atlas
            .texels
            .iter()
            .zip(part_of)
            .filter(|(_, p)| **p as usize == i)
            .map(|(t, _)| t)
            .collect();
        if cells.is_empty() {
            continue;
        }
        let n = cells.len() as u32;
        let cx = cells.iter().map(|t| t.ix).sum::<u32>() / n * scale;
        let cy = cells.iter().map(|t| t.iy).sum::<u32>() / n * scale;
        let lw = text_width(name, LABEL_PX);
        let (x, y) = (cx.saturating_sub(lw / 2) as i32, (top + cy) as i32);
        // The typeface is embedded: a label it could not draw is left out, the map kept.
        let _ = super::figure::draw_text(img, x, y, LABEL_PX, ink, name);
    }
}

const LEGEND_BAR: u32 = 20;
const LEGEND_GAP: u32 = 10;
/// The labels' height in pixels.
const LABEL_PX: u32 = 16;
use super::figure::text_width;

/// A light label on the dark page (the typeface is embedded: a label it could not draw is left
/// out, the map kept).
fn draw_text(img: &mut RgbImage, x: u32, y: u32, text: &str) {
    let _ = super::figure::draw_text(img, x as i32, y as i32, LABEL_PX, [230, 230, 230], text);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::colour::{BLUE, GREEN, RED, WHITE};
    use crate::domain::mesh::SurfaceMesh;

    /// The layout read as a mask is empty; the front painted white on it reads back as exactly
    /// the front's texels.
    #[test]
    fn a_mask_painted_on_the_atlas_layout_reads_back_as_what_was_painted() {
        use crate::domain::atlas::{BUILTIN_PARTS, builtin_part_of};
        use crate::domain::mask::{MaskError, TargetMask};
        use crate::domain::mesh::builtin_mannequin;
        let atlas = crate::domain::atlas::build_atlas(&builtin_mannequin(), 64, 64).unwrap();
        let part_of = builtin_part_of(&atlas);
        let mut img = render_atlas_layout(&atlas, Some(&part_of), &BUILTIN_PARTS, 4);
        assert_eq!((img.width, img.height), (256, 256));
        let red = img.pixels.chunks(3).filter(|p| *p == LAYOUT_INK).count();
        assert!(red > 500, "outlines and names drawn: {red} px");
        assert_eq!(TargetMask::from_png(&img.to_png(), 64, 64), Err(MaskError::Empty));
        for (t, &p) in atlas.texels.iter().zip(&part_of) {
            if p == 0 {
                img.fill_rect(t.ix * 4, t.iy * 4, 4, 4, [255, 255, 255]);
            }
        }
        let mask = TargetMask::from_png(&img.to_png(), 64, 64).unwrap();
        assert_eq!(mask.resampled_from, Some((256, 256)));
        for (t, &p) in atlas.texels.iter().zip(&part_of) {
            assert_eq!(mask.is_target(t.ix, t.iy), p == 0, "texel {} {}", t.ix, t.iy);
        }
        let painted = mask.target.iter().filter(|&&x| x).count();
        assert_eq!(painted, part_of.iter().filter(|&&p| p == 0).count());
    }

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
        let img = render_dose_map(&atlas, &is_target, &doses, 20.0, 4, &DoseLabels::default());
        let px = |x: u32, y: u32| {
            let i = ((y * img.width + x) * 3) as usize;
            [img.pixels[i], img.pixels[i + 1], img.pixels[i + 2]]
        };
        assert_eq!(px(1, 1), BLUE);
        assert_eq!(px(5, 1), GREEN);
        assert_eq!(px(1, 5), WHITE);
        assert_eq!(px(5, 5), RED);
        // The direct painter gives the same atlas as the picture at scale 1, legend aside.
        let one = render_dose_map(&atlas, &is_target, &doses, 20.0, 1, &DoseLabels::default());
        let direct = atlas_rgb(&atlas, &is_target, &doses, 20.0);
        assert_eq!((direct.width, direct.height), (2, 2));
        let row = |img: &RgbImage, y: u32| {
            let i = (y * img.width * 3) as usize;
            img.pixels[i..i + 6].to_vec()
        };
        assert_eq!((row(&direct, 0), row(&direct, 1)), (row(&one, 0), row(&one, 1)));
        assert!(img.to_png().starts_with(b"\x89PNG"));
        // With labels: the title above the map, the parts' boundary drawn, the map moved down.
        let labels = DoseLabels {
            title: vec!["PATTERN TEST".into()],
            t_ml_per_m2: 20.0,
            part_of: Some(&[0, 1, 0, 1]),
            parts: &["LEFT", "RIGHT"],
            note: Some("A NOTE".into()),
            legend: true,
        };
        let big = render_dose_map(&atlas, &is_target, &doses, 20.0, 40, &labels);
        let at = |x: u32, y: u32| {
            let i = ((y * big.width + x) * 3) as usize;
            [big.pixels[i], big.pixels[i + 1], big.pixels[i + 2]]
        };
        let top = LABEL_PX + 8 + 8;
        let title_ink = (0..top).flat_map(|y| (0..big.width).map(move |x| (x, y)));
        // The title's letters, anti-aliased: light pixels on the dark page.
        let light = title_ink.filter(|&(x, y)| at(x, y).iter().all(|c| *c > 128)).count();
        assert!(light > 50, "{light} light pixels in the title");
        assert_eq!(at(10, top + 35), BLUE, "the map starts under the title");
        assert_eq!(at(40, top + 35), [40, 40, 40], "the boundary between the parts");
        assert_eq!(at(60, top + 35), GREEN);
    }
}
