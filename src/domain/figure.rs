//! Figures as pixels: line charts with error bars (the calibration sweep, the placement check),
//! box plots with the points on top (the study, its analysis), and text on an image (the dose
//! map's labels). Drawn with `plotters` on an [`RgbImage`], in Ubuntu Light (the typeface egui
//! ships, from `epaint_default_fonts`, embedded in the binary: the same pixels on every machine,
//! no system font looked up). The text is laid out here with `ab_glyph` (each glyph at the caret
//! plus its kerning, where its outline falls), because plotters' own ab_glyph text drops the
//! glyphs' side bearings and its letters drift apart.
//!
//! A box is the quartiles of its values (linear interpolation between order statistics, R's
//! type 7 and NumPy's default), the median a line across it, the whiskers to the furthest values
//! within 1.5 × IQR of the box, and every value a dot on top (spread sideways by a fixed
//! sequence, so the same values give the same picture).

use super::colour::Srgb8;
use super::dose_image::RgbImage;
use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{BackendColor, BackendCoord, DrawingErrorKind};

/// The font family the figures are drawn in (registered with plotters for its estimates of
/// label sizes; the pixels are [`Page`]'s).
const FAMILY: &str = "holospray-sans";

/// The typeface, parsed once.
fn typeface() -> Result<&'static FontRef<'static>, FigureError> {
    static FACE: std::sync::OnceLock<Option<FontRef<'static>>> = std::sync::OnceLock::new();
    FACE.get_or_init(|| {
        let bytes = epaint_default_fonts::UBUNTU_LIGHT;
        let ok = plotters::style::register_font(FAMILY, FontStyle::Normal, bytes).is_ok();
        FontRef::try_from_slice(bytes).ok().filter(|_| ok)
    })
    .as_ref()
    .ok_or_else(|| FigureError("the embedded typeface did not load".into()))
}

fn font_ready() -> Result<(), FigureError> {
    typeface().map(|_| ())
}

/// A line of text laid out at `px` pixels (ascent to descent): its coverage per pixel, the
/// box's top-left corner at `(0, 0)`, and the box's size.
struct Line {
    coverage: Vec<(i32, i32, f32)>,
    width: i32,
    height: i32,
}

impl Line {
    /// Lays out `text`: each glyph at the caret plus its kerning, drawn where its outline
    /// falls (side bearing included), the baseline at the ascent.
    fn of(text: &str, px: f32) -> Result<Self, FigureError> {
        let font = typeface()?.as_scaled(PxScale::from(px.max(1.0)));
        let (mut caret, mut prev) = (0.0f32, None);
        let mut coverage = Vec::new();
        for c in text.chars() {
            let id = font.glyph_id(c);
            if let Some(p) = prev {
                caret += font.kern(p, id);
            }
            prev = Some(id);
            let glyph = id.with_scale_and_position(font.scale(), point(caret, font.ascent()));
            if let Some(outline) = font.outline_glyph(glyph) {
                let b = outline.px_bounds();
                outline.draw(|x, y, v| {
                    coverage.push((b.min.x as i32 + x as i32, b.min.y as i32 + y as i32, v));
                });
            }
            caret += font.h_advance(id);
        }
        let height = (font.ascent() - font.descent()).ceil() as i32;
        Ok(Self { coverage, width: caret.ceil() as i32, height })
    }
}

/// plotters' bitmap backend with the text laid out by [`Line`].
struct Page<'a>(BitMapBackend<'a>);

type Failed<'a> = DrawingErrorKind<<BitMapBackend<'a> as DrawingBackend>::ErrorType>;

impl<'a> DrawingBackend for Page<'a> {
    type ErrorType = <BitMapBackend<'a> as DrawingBackend>::ErrorType;
    fn get_size(&self) -> (u32, u32) {
        self.0.get_size()
    }
    fn ensure_prepared(&mut self) -> Result<(), Failed<'a>> {
        self.0.ensure_prepared()
    }
    fn present(&mut self) -> Result<(), Failed<'a>> {
        self.0.present()
    }
    fn draw_pixel(&mut self, p: BackendCoord, c: BackendColor) -> Result<(), Failed<'a>> {
        self.0.draw_pixel(p, c)
    }
    fn draw_line<S: plotters_backend::BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), Failed<'a>> {
        self.0.draw_line(from, to, style)
    }
    fn draw_rect<S: plotters_backend::BackendStyle>(
        &mut self,
        a: BackendCoord,
        b: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), Failed<'a>> {
        self.0.draw_rect(a, b, style, fill)
    }
    fn draw_path<S: plotters_backend::BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), Failed<'a>> {
        self.0.draw_path(path, style)
    }
    fn draw_circle<S: plotters_backend::BackendStyle>(
        &mut self,
        centre: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), Failed<'a>> {
        self.0.draw_circle(centre, radius, style, fill)
    }
    fn fill_polygon<S: plotters_backend::BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), Failed<'a>> {
        self.0.fill_polygon(vert, style)
    }
    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), Failed<'a>> {
        self.0.blit_bitmap(pos, size, src)
    }
    fn estimate_text_size<S: plotters_backend::BackendTextStyle>(
        &self,
        text: &str,
        style: &S,
    ) -> Result<(u32, u32), Failed<'a>> {
        let line = Line::of(text, style.size() as f32)
            .map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
        Ok((line.width.max(0) as u32, line.height.max(0) as u32))
    }
    fn draw_text<S: plotters_backend::BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), Failed<'a>> {
        let colour = style.color();
        if colour.alpha == 0.0 {
            return Ok(());
        }
        let line = Line::of(text, style.size() as f32)
            .map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
        let dx = match style.anchor().h_pos {
            HPos::Left => 0,
            HPos::Right => -line.width,
            HPos::Center => -line.width / 2,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0,
            VPos::Center => -line.height / 2,
            VPos::Bottom => -line.height,
        };
        let turn = style.transform();
        for &(x, y, v) in &line.coverage {
            let (x, y) = turn.transform(x + dx, y + dy);
            let c =
                BackendColor { alpha: colour.alpha * v.clamp(0.0, 1.0) as f64, rgb: colour.rgb };
            self.0.draw_pixel((pos.0 + x, pos.1 + y), c)?;
        }
        Ok(())
    }
}

/// A drawing area over `img`'s pixels.
fn page(img: &mut RgbImage) -> DrawingArea<Page<'_>, plotters::coord::Shift> {
    let (w, h) = (img.width, img.height);
    Page(BitMapBackend::with_buffer(&mut img.pixels, (w, h))).into_drawing_area()
}

/// A figure that could not be drawn (a drawing backend's error).
#[derive(Debug, Clone, PartialEq)]
pub struct FigureError(pub String);

impl std::fmt::Display for FigureError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cannot draw the figure: {}", self.0)
    }
}

impl std::error::Error for FigureError {}

impl From<FigureError> for String {
    fn from(e: FigureError) -> Self {
        e.to_string()
    }
}

fn fail<E: std::fmt::Debug>(e: E) -> FigureError {
    FigureError(format!("{e:?}"))
}

const INK: RGBColor = RGBColor(30, 30, 30);
const GRID: RGBColor = RGBColor(225, 225, 225);
const PAPER: Srgb8 = [255, 255, 255];

/// Colours for series, in order (colour-blind-safe Okabe–Ito).
pub const PALETTE: [Srgb8; 6] =
    [[0, 114, 178], [230, 159, 0], [0, 158, 115], [204, 121, 167], [86, 180, 233], [213, 94, 0]];

fn rgb(c: Srgb8) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

fn font(px: u32) -> TextStyle<'static> {
    (FAMILY, px as f64).into_font().color(&INK)
}

/// Writes `text` on `img` with its top-left corner at `(x, y)`, `px` pixels high, in `colour`.
pub fn draw_text(
    img: &mut RgbImage,
    x: i32,
    y: i32,
    px: u32,
    colour: Srgb8,
    text: &str,
) -> Result<(), FigureError> {
    let line = Line::of(text, px as f32)?;
    let (w, h) = (img.width as i32, img.height as i32);
    for (gx, gy, v) in line.coverage {
        let (px, py) = (x + gx, y + gy);
        if px < 0 || py < 0 || px >= w || py >= h {
            continue;
        }
        let i = ((py * w + px) * 3) as usize;
        let v = v.clamp(0.0, 1.0);
        for (k, c) in colour.iter().enumerate() {
            let under = img.pixels[i + k] as f32;
            img.pixels[i + k] = (under + (*c as f32 - under) * v).round() as u8;
        }
    }
    Ok(())
}

/// The width in pixels of `text` at `px` pixels high (0 if the typeface did not load).
#[must_use]
pub fn text_width(text: &str, px: u32) -> u32 {
    Line::of(text, px as f32).map_or(0, |l| l.width.max(0) as u32)
}

/// One point of a [`Series`], with its error bar `y ± err` (0: none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub err: f64,
}

/// One series of points, joined by a line or drawn as a scatter.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub colour: Srgb8,
    pub points: Vec<Point>,
    pub joined: bool,
}

/// A line chart: series of points with error bars, a legend, labelled axes.
#[derive(Debug, Clone)]
pub struct LineChart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub width: u32,
    pub height: u32,
}

/// A tick's label: the value with at most 4 decimals, trailing zeros dropped (`100`, `0.25`).
fn tick(v: &f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

/// `[lo, hi]` padded by 5 % (a span of zero opened to ±1), with `zero` kept inside when asked.
fn padded(lo: f64, hi: f64, zero: bool) -> (f64, f64) {
    let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() { (lo, hi) } else { (0.0, 1.0) };
    if zero {
        lo = lo.min(0.0);
        hi = hi.max(0.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 1.0, hi + 1.0);
    }
    let pad = 0.05 * (hi - lo);
    (if zero && lo == 0.0 { 0.0 } else { lo - pad }, hi + pad)
}

impl LineChart {
    /// Draws the chart (the value axis includes zero; points that are not finite are left out).
    pub fn render(&self) -> Result<RgbImage, FigureError> {
        font_ready()?;
        let (w, h) = (self.width.max(300), self.height.max(200));
        let mut img = RgbImage::new(w, h, PAPER);
        let points = || {
            self.series
                .iter()
                .flat_map(|s| s.points.iter())
                .filter(|p| p.x.is_finite() && p.y.is_finite())
        };
        let fold = |f: fn(&Point) -> f64, lo: bool| {
            points().map(f).fold(if lo { f64::INFINITY } else { f64::NEG_INFINITY }, |a, b| {
                if lo { a.min(b) } else { a.max(b) }
            })
        };
        let (x0, x1) = padded(fold(|p| p.x, true), fold(|p| p.x, false), false);
        let err = |p: &Point| if p.err.is_finite() { p.err.abs() } else { 0.0 };
        let ylo = points().map(|p| p.y - err(p)).fold(f64::INFINITY, f64::min);
        let yhi = points().map(|p| p.y + err(p)).fold(f64::NEG_INFINITY, f64::max);
        let (y0, y1) = padded(ylo, yhi, true);
        {
            let root = page(&mut img);
            let mut chart = ChartBuilder::on(&root)
                .caption(&self.title, font(20))
                .margin(14)
                .x_label_area_size(44)
                .y_label_area_size(64)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(fail)?;
            chart
                .configure_mesh()
                .x_desc(&self.x_label)
                .y_desc(&self.y_label)
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .label_style(font(14))
                .axis_desc_style(font(15))
                .bold_line_style(GRID)
                .light_line_style(WHITE)
                .draw()
                .map_err(fail)?;
            for s in &self.series {
                let c = rgb(s.colour);
                let pts: Vec<Point> = s
                    .points
                    .iter()
                    .filter(|p| p.x.is_finite() && p.y.is_finite())
                    .copied()
                    .collect();
                if s.joined {
                    chart
                        .draw_series(LineSeries::new(
                            pts.iter().map(|p| (p.x, p.y)),
                            c.stroke_width(2),
                        ))
                        .map_err(fail)?;
                }
                chart
                    .draw_series(pts.iter().filter(|p| err(p) > 0.0).map(|p| {
                        ErrorBar::new_vertical(
                            p.x,
                            p.y - err(p),
                            p.y,
                            p.y + err(p),
                            c.stroke_width(1),
                            8,
                        )
                    }))
                    .map_err(fail)?;
                chart
                    .draw_series(pts.iter().map(|p| Circle::new((p.x, p.y), 3, c.filled())))
                    .map_err(fail)?
                    .label(&s.name)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(3))
                    });
            }
            chart
                .configure_series_labels()
                .label_font(font(14))
                .background_style(WHITE.mix(0.85))
                .border_style(GRID)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(fail)?;
            root.present().map_err(fail)?;
        }
        Ok(img)
    }
}

/// One series of a [`BoxChart`]: the values of each group (a box per group).
#[derive(Debug, Clone)]
pub struct Boxes {
    pub name: String,
    pub colour: Srgb8,
    /// The values of each group, in the chart's group order (not finite ones are left out).
    pub values: Vec<Vec<f64>>,
}

/// Grouped box plots with the points on top: a group per round (or subscale), a box per mode.
#[derive(Debug, Clone)]
pub struct BoxChart {
    pub title: String,
    pub y_label: String,
    pub groups: Vec<String>,
    pub series: Vec<Boxes>,
    /// The value axis's range; `None`: the values', with zero in it.
    pub y_range: Option<(f64, f64)>,
    pub width: u32,
    pub height: u32,
}

/// The `q`-quantile of `sorted` (ascending, not empty) by linear interpolation between order
/// statistics (R's type 7, NumPy's default): `x[⌊h⌋] + (h − ⌊h⌋)(x[⌊h⌋+1] − x[⌊h⌋])` with
/// `h = (n − 1) q`.
///
/// ```
/// use holospray::domain::figure::quantile;
/// assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 0.25), 1.75);
/// assert_eq!(quantile(&[5.0], 0.75), 5.0);
/// ```
#[must_use]
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let (i, f) = (h.floor() as usize, h - h.floor());
    let next = sorted.get(i + 1).copied().unwrap_or(sorted[i]);
    sorted[i] + f * (next - sorted[i])
}

/// The parts of one box: quartiles, median and whisker ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxStats {
    pub q1: f64,
    pub median: f64,
    pub q3: f64,
    pub lo: f64,
    pub hi: f64,
}

impl BoxStats {
    /// The box of `values` (not finite ones left out); `None` when none is left.
    #[must_use]
    pub fn of(values: &[f64]) -> Option<Self> {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let (q1, median, q3) = (quantile(&v, 0.25), quantile(&v, 0.5), quantile(&v, 0.75));
        let reach = 1.5 * (q3 - q1);
        let lo = v.iter().copied().find(|x| *x >= q1 - reach).unwrap_or(q1);
        let hi = v.iter().rev().copied().find(|x| *x <= q3 + reach).unwrap_or(q3);
        Some(Self { q1, median, q3, lo, hi })
    }
}

/// The sideways place of the `i`-th dot of a box, in `[-0.5, 0.5)` of the box's width: the
/// fractional parts of `i·φ` (well spread, and the same for the same values).
fn spread(i: usize) -> f64 {
    ((i as f64 * 0.618_033_988_749_895) % 1.0) - 0.5
}

impl BoxChart {
    /// Draws the chart.
    pub fn render(&self) -> Result<RgbImage, FigureError> {
        font_ready()?;
        let (w, h) = (self.width.max(300), self.height.max(200));
        let mut img = RgbImage::new(w, h, PAPER);
        let all =
            || self.series.iter().flat_map(|s| s.values.iter().flatten()).filter(|v| v.is_finite());
        let (y0, y1) = self.y_range.unwrap_or_else(|| {
            padded(
                all().copied().fold(f64::INFINITY, f64::min),
                all().copied().fold(f64::NEG_INFINITY, f64::max),
                true,
            )
        });
        let groups = self.groups.len().max(1);
        let nb = self.series.len().max(1) as f64;
        // Group g spans [g, g + 1); its boxes share the middle 80 %.
        let slot = 0.8 / nb;
        let centre = |g: usize, s: usize| g as f64 + 0.1 + slot * (s as f64 + 0.5);
        {
            let root = page(&mut img);
            let mut chart = ChartBuilder::on(&root)
                .caption(&self.title, font(20))
                .margin(14)
                .x_label_area_size(34)
                .y_label_area_size(64)
                .build_cartesian_2d(0.0..groups as f64, y0..y1)
                .map_err(fail)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .disable_x_axis()
                .y_desc(&self.y_label)
                .y_label_formatter(&tick)
                .label_style(font(14))
                .axis_desc_style(font(15))
                .bold_line_style(GRID)
                .light_line_style(WHITE)
                .draw()
                .map_err(fail)?;
            for (s, series) in self.series.iter().enumerate() {
                let c = rgb(series.colour);
                let half = 0.38 * slot;
                for (g, values) in series.values.iter().enumerate().take(groups) {
                    let Some(b) = BoxStats::of(values) else { continue };
                    let x = centre(g, s);
                    let area = chart.plotting_area();
                    area.draw(&Rectangle::new(
                        [(x - half, b.q1), (x + half, b.q3)],
                        c.mix(0.25).filled(),
                    ))
                    .map_err(fail)?;
                    area.draw(&Rectangle::new(
                        [(x - half, b.q1), (x + half, b.q3)],
                        c.stroke_width(2),
                    ))
                    .map_err(fail)?;
                    area.draw(&PathElement::new(
                        vec![(x - half, b.median), (x + half, b.median)],
                        c.stroke_width(3),
                    ))
                    .map_err(fail)?;
                    for (from, to) in [(b.q1, b.lo), (b.q3, b.hi)] {
                        area.draw(&PathElement::new(vec![(x, from), (x, to)], c.stroke_width(1)))
                            .map_err(fail)?;
                        area.draw(&PathElement::new(
                            vec![(x - half / 2.0, to), (x + half / 2.0, to)],
                            c.stroke_width(1),
                        ))
                        .map_err(fail)?;
                    }
                    let finite = values.iter().copied().filter(|v| v.is_finite());
                    for (i, v) in finite.enumerate() {
                        let dot = (x + spread(i) * 1.4 * half, v);
                        area.draw(&Circle::new(dot, 3, INK.mix(0.75).filled())).map_err(fail)?;
                    }
                }
                // The legend's entry (an empty series carries it).
                chart
                    .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                    .map_err(fail)?
                    .label(&series.name)
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 14, y + 5)], c.filled())
                    });
            }
            // Group names under the plot, centred on each group.
            for (g, name) in self.groups.iter().enumerate() {
                let (px, py) = chart.backend_coord(&(g as f64 + 0.5, y0));
                let tw = text_width(name, 15) as i32;
                root.draw_text(name, &font(15), (px - tw / 2, py + 10)).map_err(fail)?;
            }
            chart
                .configure_series_labels()
                .label_font(font(14))
                .background_style(WHITE.mix(0.85))
                .border_style(GRID)
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(fail)?;
            root.present().map_err(fail)?;
        }
        Ok(img)
    }
}

/// Places `tiles` in a grid of `columns`, `gap` pixels apart on `background`.
#[must_use]
pub fn grid(tiles: &[RgbImage], columns: usize, gap: u32, background: Srgb8) -> RgbImage {
    let columns = columns.max(1);
    let rows = tiles.len().div_ceil(columns);
    let cw = tiles.iter().map(|t| t.width).max().unwrap_or(0);
    let ch = tiles.iter().map(|t| t.height).max().unwrap_or(0);
    let w = columns as u32 * cw + (columns as u32 + 1) * gap;
    let h = rows as u32 * ch + (rows as u32 + 1) * gap;
    let mut out = RgbImage::new(w.max(1), h.max(1), background);
    for (i, t) in tiles.iter().enumerate() {
        let (ox, oy) =
            (gap + (i % columns) as u32 * (cw + gap), gap + (i / columns) as u32 * (ch + gap));
        for y in 0..t.height {
            let (src, dst) = ((y * t.width * 3) as usize, (((oy + y) * w + ox) * 3) as usize);
            let len = (t.width * 3) as usize;
            out.pixels[dst..dst + len].copy_from_slice(&t.pixels[src..src + len]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_chart_draws_its_series_and_text() {
        let chart = LineChart {
            title: "Test".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![Series {
                name: "a".into(),
                colour: PALETTE[0],
                points: vec![
                    Point { x: 0.0, y: 1.0, err: 0.1 },
                    Point { x: 10.0, y: 2.0, err: 0.2 },
                    Point { x: 5.0, y: f64::NAN, err: 0.0 },
                ],
                joined: true,
            }],
            width: 400,
            height: 300,
        };
        let img = chart.render().unwrap();
        let n = img.pixels.chunks(3).filter(|p| *p == PALETTE[0]).count();
        assert!(n > 100, "{n} series pixels");
        let ink = img.pixels.chunks(3).filter(|p| p[0] < 120 && p[1] < 120 && p[2] < 120).count();
        assert!(ink > 200, "{ink} pixels of text and axes");
        assert!(img.to_png().starts_with(b"\x89PNG"));
    }

    #[test]
    fn boxes_are_quartiles_and_whiskers_stop_at_one_and_a_half_iqr() {
        // Quartiles of 1..=8 (type 7): 2.75, 4.5, 6.25; IQR 3.5, reach 5.25: 30 is out.
        let b = BoxStats::of(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 30.0, f64::NAN]).unwrap();
        assert_eq!((b.q1, b.median, b.q3), (3.0, 5.0, 7.0));
        assert_eq!((b.lo, b.hi), (1.0, 8.0));
        assert_eq!(BoxStats::of(&[f64::NAN]), None);
        let chart = BoxChart {
            title: "Boxes".into(),
            y_label: "value".into(),
            groups: vec!["one".into(), "two".into()],
            series: vec![
                Boxes {
                    name: "a".into(),
                    colour: PALETTE[1],
                    values: vec![vec![1.0, 2.0, 3.0], vec![]],
                },
                Boxes {
                    name: "b".into(),
                    colour: PALETTE[2],
                    values: vec![vec![2.0], vec![4.0, 5.0]],
                },
            ],
            y_range: None,
            width: 500,
            height: 300,
        };
        let img = chart.render().unwrap();
        for c in [PALETTE[1], PALETTE[2]] {
            let n = img.pixels.chunks(3).filter(|p| *p == c).count();
            assert!(n > 50, "{n} pixels of {c:?}");
        }
    }

    #[test]
    fn ticks_drop_trailing_zeros() {
        let labels: Vec<String> = [100.0, 0.25, -0.0, 12.5, 1e-5].iter().map(tick).collect();
        assert_eq!(labels, ["100", "0.25", "0", "12.5", "0"]);
    }

    #[test]
    fn a_grid_places_its_tiles() {
        let tiles = [RgbImage::new(2, 2, [1, 1, 1]), RgbImage::new(2, 1, [2, 2, 2])];
        let g = grid(&tiles, 2, 1, [0, 0, 0]);
        assert_eq!((g.width, g.height), (7, 4));
        let at = |x: usize, y: usize| &g.pixels[(y * 7 + x) * 3..(y * 7 + x) * 3 + 3];
        assert_eq!(at(1, 1), &[1, 1, 1]);
        assert_eq!(at(4, 1), &[2, 2, 2]);
        assert_eq!(at(4, 2), &[0, 0, 0]);
    }
}
