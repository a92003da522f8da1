//! Off-screen line plots (training curves, method comparisons) as `RgbImage`s: white
//! background, framed axes with 1-2-5 ticks and light grid lines, title, axis labels,
//! anti-aliased solid or dashed series, optional shaded bands (mean +- std over seeds) and a
//! legend placed in the least covered corner. Non-finite points break a line into pieces.

use super::font::{self, draw_text, draw_text_up, text_height, text_width};
use super::{Color, Style};
use image::{Rgb, RgbImage};

const WHITE: Color = [255, 255, 255];
const INK: Color = [30, 30, 30];
const FRAME: Color = [60, 60, 60];
const GRID: Color = [232, 232, 232];
const LEGEND_EDGE: Color = [200, 200, 200];
/// Opacity of a series' band.
const BAND_ALPHA: f32 = 0.22;
/// Fraction of the data span added on each side of the axis ranges.
const MARGIN: f64 = 0.05;

/// One curve of a [`LinePlot`].
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text; series with an empty name are left out of the legend.
    pub name: String,
    pub color: Color,
    pub style: Style,
    /// (x, y) in drawing order; a point with a non-finite coordinate leaves a gap.
    pub points: Vec<(f64, f64)>,
    /// Optional shaded band (x, lo, hi) in x order, e.g. mean +- std over seeds; an entry
    /// with a non-finite value leaves a gap.
    pub band: Option<Vec<(f64, f64, f64)>>,
}

impl Series {
    /// A solid series without a band.
    pub fn new(name: impl Into<String>, color: Color, points: Vec<(f64, f64)>) -> Self {
        Series { name: name.into(), color, style: Style::Solid, points, band: None }
    }

    /// The same series, dashed.
    pub fn dashed(mut self) -> Self {
        self.style = Style::Dashed;
        self
    }

    /// The same series with a shaded band.
    pub fn with_band(mut self, band: Vec<(f64, f64, f64)>) -> Self {
        self.band = Some(band);
        self
    }
}

/// A line plot: title, axis labels and series.
#[derive(Clone, Debug, Default)]
pub struct LinePlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
}

/// Where a plot's data area lies in the image and what it shows; `draw` uses exactly this.
#[derive(Clone, Debug, PartialEq)]
pub struct Axes {
    /// Data area in pixels: columns `left..right`, rows `top..bottom` (exclusive ends); the
    /// frame lies just outside it.
    pub left: u32,
    pub top: u32,
    pub right: u32,
    pub bottom: u32,
    /// Data values at the left/right and bottom/top edges of the data area.
    pub x_range: (f64, f64),
    pub y_range: (f64, f64),
    pub x_ticks: Vec<f64>,
    pub y_ticks: Vec<f64>,
    /// Integer font scale of tick labels, axis labels and legend.
    pub font_scale: u32,
}

impl Axes {
    /// Continuous pixel coordinates of data point (x, y): `x_range.0` maps to `left`,
    /// `x_range.1` to `right`, `y_range.0` to `bottom`, `y_range.1` to `top`; the point lies in
    /// pixel (floor(px), floor(py)).
    pub fn to_px(&self, x: f64, y: f64) -> (f64, f64) {
        let (x0, x1) = self.x_range;
        let (y0, y1) = self.y_range;
        let px = self.left as f64 + (x - x0) / (x1 - x0) * (self.right - self.left) as f64;
        let py = self.bottom as f64 - (y - y0) / (y1 - y0) * (self.bottom - self.top) as f64;
        (px, py)
    }

    fn width(&self) -> u32 {
        self.right - self.left
    }

    fn height(&self) -> u32 {
        self.bottom - self.top
    }
}

/// Tick step for a span: the smallest value of the form {1, 2, 5} x 10^k with
/// `span / step <= max_intervals` (at least 1 interval). Returns NaN for a non-finite or
/// non-positive span.
pub fn nice_step(span: f64, max_intervals: usize) -> f64 {
    if !(span.is_finite() && span > 0.0) {
        return f64::NAN;
    }
    let raw = span / max_intervals.max(1) as f64;
    let k = raw.log10().floor() as i32;
    for e in [k - 1, k, k + 1] {
        for m in [1.0, 2.0, 5.0] {
            let step = m * 10f64.powi(e);
            if step >= raw * (1.0 - 1e-9) {
                return step;
            }
        }
    }
    10f64.powi(k + 2)
}

/// Tick values for the range `lo..=hi`: all multiples of [`nice_step`]`(hi - lo,
/// max_intervals)` inside the range (within a relative 1e-9). E.g. `0..7.3` with 5 intervals
/// gives 0, 2, 4, 6 and with 10 intervals gives 0, 1, ..., 7. Empty for a bad range.
pub fn nice_ticks(lo: f64, hi: f64, max_intervals: usize) -> Vec<f64> {
    let step = nice_step(hi - lo, max_intervals);
    if !step.is_finite() {
        return Vec::new();
    }
    let eps = 1e-9;
    let first = (lo / step - eps).ceil() as i64;
    let last = (hi / step + eps).floor() as i64;
    (first..=last).map(|k| if k == 0 { 0.0 } else { k as f64 * step }).collect()
}

/// Tick labels with as many decimals as the step needs; scientific notation (e.g. `1.5e6`)
/// for magnitudes of 1e6 and more or below 1e-3.
pub fn format_ticks(ticks: &[f64]) -> Vec<String> {
    if ticks.is_empty() {
        return Vec::new();
    }
    let step = if ticks.len() > 1 { ticks[1] - ticks[0] } else { ticks[0].abs().max(1.0) };
    let big = ticks.iter().fold(0.0f64, |m, t| m.max(t.abs()));
    if big >= 1e6 || (big > 0.0 && big < 1e-3) {
        return ticks.iter().map(|&t| sci(t)).collect();
    }
    let decimals = (-step.log10() - 1e-9).ceil().max(0.0) as usize;
    ticks
        .iter()
        .map(|&t| {
            let s = format!("{t:.decimals$}");
            // no "-0.0"
            if s.trim_start_matches('-').bytes().all(|b| b == b'0' || b == b'.') {
                s.trim_start_matches('-').to_string()
            } else {
                s
            }
        })
        .collect()
}

fn sci(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let s = format!("{v:.3e}");
    let (mant, exp) = s.split_once('e').unwrap_or((&s, "0"));
    let mant = if mant.contains('.') { mant.trim_end_matches('0').trim_end_matches('.') } else { mant };
    format!("{mant}e{exp}")
}

/// Integer font scale for an image of this size: 1 up to about 360 px on the short side, then
/// one more per 240 px.
pub fn font_scale(width: u32, height: u32) -> u32 {
    ((width.min(height) as f64 / 240.0).round() as u32).max(1)
}

#[derive(Clone, Copy)]
struct Extent {
    lo: f64,
    hi: f64,
}

impl Extent {
    fn new() -> Self {
        Extent { lo: f64::INFINITY, hi: f64::NEG_INFINITY }
    }

    fn add(&mut self, v: f64) {
        if v.is_finite() {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    /// The range shown on an axis: the data span plus [`MARGIN`] on each side; a single value
    /// v is shown as v +- 10% (+- 0.5 for 0), no data as 0..1.
    fn padded(self) -> (f64, f64) {
        if self.lo > self.hi {
            return (0.0, 1.0);
        }
        let span = self.hi - self.lo;
        if span <= 1e-12 * self.lo.abs().max(self.hi.abs()) || span == 0.0 {
            let d = if self.lo == 0.0 { 0.5 } else { self.lo.abs() * 0.1 };
            return (self.lo - d, self.hi + d);
        }
        let (lo, hi) = (self.lo - MARGIN * span, self.hi + MARGIN * span);
        if lo.is_finite() && hi.is_finite() {
            (lo, hi)
        } else {
            (self.lo, self.hi)
        }
    }
}

/// Densest ticks (at most 8 intervals) whose spacing on `length_px` pixels leaves at least
/// `min_gap` pixels between neighbours of size `size(label)`.
fn fit_ticks(range: (f64, f64), length_px: u32, min_gap: f64, size: impl Fn(&str) -> f64) -> Vec<f64> {
    let mut best = Vec::new();
    for n in (1..=8).rev() {
        let ticks = nice_ticks(range.0, range.1, n);
        if ticks.is_empty() {
            continue;
        }
        let labels = format_ticks(&ticks);
        let biggest = labels.iter().map(|l| size(l)).fold(0.0, f64::max);
        let step_px = if ticks.len() > 1 {
            (ticks[1] - ticks[0]) / (range.1 - range.0) * length_px as f64
        } else {
            f64::INFINITY
        };
        best = ticks;
        if step_px >= biggest + min_gap {
            break;
        }
    }
    best
}

impl LinePlot {
    pub fn new(title: impl Into<String>, x_label: impl Into<String>, y_label: impl Into<String>) -> Self {
        LinePlot { title: title.into(), x_label: x_label.into(), y_label: y_label.into(), series: Vec::new() }
    }

    /// The same plot with one more series.
    pub fn with_series(mut self, s: Series) -> Self {
        self.series.push(s);
        self
    }

    fn data_ranges(&self) -> ((f64, f64), (f64, f64)) {
        let (mut xs, mut ys) = (Extent::new(), Extent::new());
        for s in &self.series {
            for &(x, y) in &s.points {
                if x.is_finite() && y.is_finite() {
                    xs.add(x);
                    ys.add(y);
                }
            }
            for &(x, lo, hi) in s.band.iter().flatten() {
                if x.is_finite() && lo.is_finite() && hi.is_finite() {
                    xs.add(x);
                    ys.add(lo);
                    ys.add(hi);
                }
            }
        }
        (xs.padded(), ys.padded())
    }

    /// The layout `draw(width, height)` uses: margins sized for the title, labels and tick
    /// labels; ticks as dense as the labels allow without overlapping.
    pub fn axes(&self, width: u32, height: u32) -> Axes {
        let s = font_scale(width, height);
        let th = text_height(s);
        let pad = 4 * s;
        let tick = 3 * s;
        let (x_range, y_range) = self.data_ranges();
        let top = if self.title.is_empty() { 3 * pad } else { title_scale(s) * font::GLYPH_H + 4 * pad };
        let mut bottom_margin = tick + pad + th + font::DESCENT * s + pad;
        if !self.x_label.is_empty() {
            bottom_margin += th + font::DESCENT * s + pad;
        }
        let bottom = height.saturating_sub(bottom_margin).max(top + 1);
        let plot_h = bottom - top;
        let y_ticks = fit_ticks(y_range, plot_h, 2.0 * th as f64, |_| th as f64);
        let y_label_w = format_ticks(&y_ticks).iter().map(|l| text_width(l, s)).max().unwrap_or(0);
        let mut left = pad + y_label_w + tick + s;
        if !self.y_label.is_empty() {
            left += th + font::DESCENT * s + 2 * pad;
        }
        let left = left.min(width.saturating_sub(2));
        let right_margin = 4 * pad;
        let right = width.saturating_sub(right_margin).max(left + 1);
        let gap = 2.0 * (font::ADVANCE * s) as f64;
        let x_ticks = fit_ticks(x_range, right - left, gap, |l| text_width(l, s) as f64);
        // room for half of the last label to the right of the frame
        let last_half = format_ticks(&x_ticks).last().map_or(0, |l| text_width(l, s) / 2);
        let right = width.saturating_sub(right_margin.max(last_half + pad)).max(left + 1);
        Axes { left, top, right, bottom, x_range, y_range, x_ticks, y_ticks, font_scale: s }
    }

    /// Render the plot to a `width` x `height` image.
    pub fn draw(&self, width: u32, height: u32) -> RgbImage {
        let (width, height) = (width.max(1), height.max(1));
        let mut img = RgbImage::from_pixel(width, height, Rgb(WHITE));
        let ax = self.axes(width, height);
        let s = ax.font_scale;
        let th = text_height(s) as i32;
        let tick = 3 * s as i32;
        let pad = 4 * s as i32;
        let lw = (1.0 + 0.5 * s as f32).max(2.0);

        // grid lines
        let mut occupancy = vec![0u32; (ax.width() * ax.height()) as usize];
        for &t in &ax.x_ticks {
            let x = ax.to_px(t, 0.0).0.floor() as i64;
            fill(&mut img, x, ax.top as i64, 1, ax.height() as i64, GRID);
        }
        for &t in &ax.y_ticks {
            let y = ax.to_px(0.0, t).1.floor() as i64;
            fill(&mut img, ax.left as i64, y.min(ax.bottom as i64 - 1), ax.width() as i64, 1, GRID);
        }
        // bands under all lines
        for sr in &self.series {
            if let Some(band) = &sr.band {
                draw_band(&mut img, &ax, band, sr.color, &mut occupancy);
            }
        }
        for sr in &self.series {
            draw_series(&mut img, &ax, sr, lw, &mut occupancy);
        }
        // frame and ticks
        let (l, t, r, b) = (ax.left as i64, ax.top as i64, ax.right as i64, ax.bottom as i64);
        fill(&mut img, l - 1, t - 1, r - l + 2, 1, FRAME);
        fill(&mut img, l - 1, b, r - l + 2, 1, FRAME);
        fill(&mut img, l - 1, t - 1, 1, b - t + 2, FRAME);
        fill(&mut img, r, t - 1, 1, b - t + 2, FRAME);
        for (&v, label) in ax.x_ticks.iter().zip(format_ticks(&ax.x_ticks)) {
            let x = ax.to_px(v, 0.0).0.floor() as i32;
            fill(&mut img, x as i64, b + 1, 1, tick as i64, FRAME);
            let w = text_width(&label, s) as i32 - s as i32;
            draw_text(&mut img, x - w / 2, b as i32 + 1 + tick + pad / 2, &label, INK, s);
        }
        for (&v, label) in ax.y_ticks.iter().zip(format_ticks(&ax.y_ticks)) {
            let y = ax.to_px(0.0, v).1.floor().min(b as f64 - 1.0) as i32;
            fill(&mut img, l - 1 - tick as i64, y as i64, tick as i64, 1, FRAME);
            let w = text_width(&label, s) as i32 - s as i32;
            draw_text(&mut img, l as i32 - 1 - tick - s as i32 - w - s as i32, y - th / 2, &label, INK, s);
        }
        // title, axis labels
        if !self.title.is_empty() {
            let mut ts = title_scale(s);
            while ts > 1 && text_width(&self.title, ts) > width {
                ts -= 1;
            }
            let w = text_width(&self.title, ts) as i32 - ts as i32;
            let x = ((l + r) as i32 / 2 - w / 2).max(0);
            let y = (t as i32 - 1 - (ts * font::GLYPH_H) as i32) / 2;
            draw_text(&mut img, x, y, &self.title, INK, ts);
            if ts >= 2 {
                draw_text(&mut img, x + 1, y, &self.title, INK, ts); // bold
            }
        }
        if !self.x_label.is_empty() {
            let w = text_width(&self.x_label, s) as i32 - s as i32;
            let y = b as i32 + 1 + tick + pad / 2 + th + font::DESCENT as i32 * s as i32 + pad;
            draw_text(&mut img, ((l + r) as i32 / 2 - w / 2).max(0), y, &self.x_label, INK, s);
        }
        if !self.y_label.is_empty() {
            let len = text_width(&self.y_label, s) as i32;
            let y = ((t + b) as i32 / 2 - len / 2).max(0);
            draw_text_up(&mut img, pad, y, &self.y_label, INK, s);
        }
        // legend in the least covered place
        let items: Vec<LegendItem> = self
            .series
            .iter()
            .filter(|sr| !sr.name.is_empty())
            .map(|sr| LegendItem { name: &sr.name, color: sr.color, style: sr.style, band: sr.band.is_some() })
            .collect();
        if !items.is_empty() {
            let (lw_box, lh_box) = legend_size(&items, s);
            let (m, aw, ah) = (2 * s as i64 + 2, ax.width() as i64, ax.height() as i64);
            let (bw, bh) = (lw_box as i64, lh_box as i64);
            let xs = [aw - bw - m, m, (aw - bw) / 2];
            let ys = [m, ah - bh - m, (ah - bh) / 2];
            // matplotlib's "best" order: upper right, upper left, lower left, lower right, ...
            let candidates = [(0, 0), (1, 0), (1, 1), (0, 1), (0, 2), (1, 2), (2, 1), (2, 0)];
            let mut best = (u64::MAX, 0i64, 0i64);
            for &(cx, cy) in &candidates {
                let (x0, y0) = (xs[cx].max(0), ys[cy].max(0));
                let mut score = 0u64;
                for y in y0..(y0 + bh).min(ah) {
                    for x in x0..(x0 + bw).min(aw) {
                        score += occupancy[(y * aw + x) as usize] as u64;
                    }
                }
                if score < best.0 {
                    best = (score, x0, y0);
                }
            }
            draw_legend_box(&mut img, l + best.1, t + best.2, &items, s, lw, 0.85);
        }
        img
    }
}

fn title_scale(s: u32) -> u32 {
    if s == 1 {
        2
    } else {
        s + 1
    }
}

/// Tile `plots` row by row into a grid `cols` wide, each drawn at `cell_w` x `cell_h`.
pub fn grid_of(plots: &[LinePlot], cols: usize, cell_w: u32, cell_h: u32) -> RgbImage {
    let cols = cols.max(1);
    let rows = plots.len().div_ceil(cols).max(1);
    let mut img = RgbImage::from_pixel(cols as u32 * cell_w, rows as u32 * cell_h, Rgb(WHITE));
    for (i, p) in plots.iter().enumerate() {
        let tile = p.draw(cell_w, cell_h);
        let (ox, oy) = ((i % cols) as u32 * cell_w, (i / cols) as u32 * cell_h);
        for (x, y, px) in tile.enumerate_pixels() {
            img.put_pixel(ox + x, oy + y, *px);
        }
    }
    img
}

fn fill(img: &mut RgbImage, x: i64, y: i64, w: i64, h: i64, c: Color) {
    let (iw, ih) = (img.width() as i64, img.height() as i64);
    for py in y.max(0)..(y + h).min(ih) {
        for px in x.max(0)..(x + w).min(iw) {
            img.put_pixel(px as u32, py as u32, Rgb(c));
        }
    }
}

fn blend(img: &mut RgbImage, x: u32, y: u32, c: Color, a: f32) {
    let p = img.get_pixel_mut(x, y);
    for (v, &ck) in p.0.iter_mut().zip(&c) {
        *v = (*v as f32 * (1.0 - a) + ck as f32 * a).round() as u8;
    }
}

/// Shaded band: for each pixel column of the data area, the interpolated lo..hi span of the
/// band segment covering the column's centre.
fn draw_band(img: &mut RgbImage, ax: &Axes, band: &[(f64, f64, f64)], c: Color, occ: &mut [u32]) {
    let px: Vec<(f64, f64, f64)> = band
        .iter()
        .map(|&(x, lo, hi)| {
            let (bx, ylo) = ax.to_px(x, lo);
            let (_, yhi) = ax.to_px(x, hi);
            (bx, ylo.max(yhi), ylo.min(yhi))
        })
        .collect();
    let good = |p: &(f64, f64, f64)| p.0.is_finite() && p.1.is_finite() && p.2.is_finite();
    for w in px.windows(2) {
        if !good(&w[0]) || !good(&w[1]) {
            continue;
        }
        let (a, b) = if w[0].0 <= w[1].0 { (w[0], w[1]) } else { (w[1], w[0]) };
        let c0 = (a.0 - 0.5).ceil().max(ax.left as f64) as i64;
        let c1 = (b.0 - 0.5).ceil().min(ax.right as f64) as i64; // columns with centre in [a, b)
        for col in c0..c1 {
            let xc = col as f64 + 0.5;
            let t = if b.0 > a.0 { (xc - a.0) / (b.0 - a.0) } else { 0.0 };
            let bot = a.1 + t * (b.1 - a.1);
            let top = a.2 + t * (b.2 - a.2);
            let r0 = (top - 0.5).ceil().max(ax.top as f64) as i64;
            let r1 = (bot - 0.5).ceil().min(ax.bottom as f64) as i64;
            for row in r0..r1.max(r0) {
                blend(img, col as u32, row as u32, c, BAND_ALPHA);
                occ[((row as u32 - ax.top) * ax.width() + col as u32 - ax.left) as usize] += 1;
            }
        }
    }
}

/// Anti-aliased polyline of width `lw`, broken at non-finite points; a lone finite point is
/// drawn as a dot. Coverage is the max over segments, so joints are not blended twice.
fn draw_series(img: &mut RgbImage, ax: &Axes, sr: &Series, lw: f32, occ: &mut [u32]) {
    let (aw, ah) = (ax.width() as usize, ax.height() as usize);
    let mut cov = vec![0f32; aw * ah];
    let s = ax.font_scale as f64;
    let (dash, gap) = (6.0 * s, 3.5 * s);
    let pts: Vec<Option<(f64, f64)>> = sr
        .points
        .iter()
        .map(|&(x, y)| if x.is_finite() && y.is_finite() { Some(ax.to_px(x, y)) } else { None })
        .collect();
    let mut arc = 0.0;
    let half = lw as f64 / 2.0;
    let splat = |cov: &mut [f32], a: (f64, f64), b: (f64, f64), arc0: f64, dashed: bool, r: f64| {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len2 = dx * dx + dy * dy;
        let len = len2.sqrt();
        let reach = r + 1.0;
        let x0 = (a.0.min(b.0) - reach).floor().max(ax.left as f64) as i64;
        let x1 = (a.0.max(b.0) + reach).ceil().min(ax.right as f64 - 1.0) as i64;
        let y0 = (a.1.min(b.1) - reach).floor().max(ax.top as f64) as i64;
        let y1 = (a.1.max(b.1) + reach).ceil().min(ax.bottom as f64 - 1.0) as i64;
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (cx, cy) = (x as f64 + 0.5, y as f64 + 0.5);
                let t = if len2 > 0.0 { (((cx - a.0) * dx + (cy - a.1) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
                if dashed && (arc0 + t * len) % (dash + gap) > dash {
                    continue;
                }
                let d = ((cx - a.0 - t * dx).powi(2) + (cy - a.1 - t * dy).powi(2)).sqrt();
                let c = (r + 0.5 - d).clamp(0.0, 1.0) as f32;
                let i = (y as usize - ax.top as usize) * aw + (x as usize - ax.left as usize);
                if c > cov[i] {
                    cov[i] = c;
                }
            }
        }
    };
    let dashed = sr.style == Style::Dashed;
    for i in 0..pts.len() {
        match (pts[i], pts.get(i + 1).copied().flatten()) {
            (Some(a), Some(b)) => {
                splat(&mut cov, a, b, arc, dashed, half);
                arc += ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
            }
            (Some(a), None) => {
                let lone = i == 0 || pts[i - 1].is_none();
                if lone {
                    splat(&mut cov, a, a, 0.0, false, 2.0 * half + 0.5);
                }
                arc = 0.0;
            }
            (None, _) => arc = 0.0,
        }
    }
    for (i, &c) in cov.iter().enumerate() {
        if c > 0.0 {
            let (x, y) = ((i % aw) as u32 + ax.left, (i / aw) as u32 + ax.top);
            blend(img, x, y, sr.color, c);
            occ[i] += 8;
        }
    }
}

/// One legend row.
pub(crate) struct LegendItem<'a> {
    pub name: &'a str,
    pub color: Color,
    pub style: Style,
    /// Whether to draw a band patch behind the line sample.
    pub band: bool,
}

/// Gap between a legend's line sample and its text, in font pixels.
const LEGEND_GAP: i64 = 4;

/// Length of a legend's line sample at font scale `s`.
pub(crate) fn legend_sample_len(s: u32) -> u32 {
    18 * s + 4
}

fn legend_row_h(s: u32) -> u32 {
    text_height(s) + font::DESCENT * s + 3 * s
}

/// Width and height of a legend box at font scale `s`.
pub(crate) fn legend_size(items: &[LegendItem], s: u32) -> (u32, u32) {
    let pad = 4 * s;
    let text = items.iter().map(|i| text_width(i.name, s)).max().unwrap_or(0);
    (pad + legend_sample_len(s) + LEGEND_GAP as u32 * s + text + pad - s, 2 * pad - 2 * s + items.len() as u32 * legend_row_h(s))
}

/// Legend box with its top-left corner at (x, y): background white at `bg_alpha`, grey edge,
/// one row per item: line sample (`lw` thick, dashed like the series) and name.
pub(crate) fn draw_legend_box(img: &mut RgbImage, x: i64, y: i64, items: &[LegendItem], s: u32, lw: f32, bg_alpha: f32) {
    let (w, h) = legend_size(items, s);
    let (w, h) = (w as i64, h as i64);
    let (iw, ih) = (img.width() as i64, img.height() as i64);
    for py in y.max(0)..(y + h).min(ih) {
        for px in x.max(0)..(x + w).min(iw) {
            blend(img, px as u32, py as u32, WHITE, bg_alpha);
        }
    }
    fill(img, x, y, w, 1, LEGEND_EDGE);
    fill(img, x, y + h - 1, w, 1, LEGEND_EDGE);
    fill(img, x, y, 1, h, LEGEND_EDGE);
    fill(img, x + w - 1, y, 1, h, LEGEND_EDGE);
    let pad = 4 * s as i64;
    let th = text_height(s) as i64;
    let sample = legend_sample_len(s) as i64;
    let thick = (lw.round() as i64).max(1);
    let (dash, gap) = (6 * s as i64, 3 * s as i64 + 1);
    for (k, it) in items.iter().enumerate() {
        let ty = y + pad - s as i64 + k as i64 * legend_row_h(s) as i64 + s as i64;
        let mid = ty + th / 2;
        let sx = x + pad;
        if it.band {
            for py in (mid - th / 2).max(0)..(mid + th / 2 + 1).min(ih) {
                for px in sx.max(0)..(sx + sample).min(iw) {
                    blend(img, px as u32, py as u32, it.color, BAND_ALPHA);
                }
            }
        }
        let mut px = 0;
        while px < sample {
            let run = if it.style == Style::Dashed { dash.min(sample - px) } else { sample };
            fill(img, sx + px, mid - thick / 2, run, thick, it.color);
            px += run + gap;
        }
        draw_text(img, (sx + sample + LEGEND_GAP * s as i64) as i32, ty as i32, it.name, INK, s);
    }
}

#[cfg(test)]
mod tests {
    use super::super::{BLUE, ORANGE, PURPLE, TEAL};
    use super::*;

    fn curves() -> Vec<LinePlot> {
        let eps: Vec<f64> = (0..300).map(|i| i as f64).collect();
        let len = |k: f64, e: f64| 40.0 + 60.0 * (-e / k).exp() + 3.0 * (e * 0.37).sin();
        let mean = |k: f64| eps.iter().map(|&e| (e, len(k, e))).collect::<Vec<_>>();
        let band = |k: f64| eps.iter().map(|&e| (e, len(k, e) - 6.0, len(k, e) + 6.0)).collect::<Vec<_>>();
        let mut gaps = mean(90.0);
        gaps[150].1 = f64::NAN;
        gaps[151].1 = f64::INFINITY;
        vec![
            LinePlot::new("Path length per episode", "episode", "path length (cells)")
                .with_series(Series::new("GRU-DDQN", BLUE, mean(40.0)).with_band(band(40.0)))
                .with_series(Series::new("DDQN", ORANGE, gaps).dashed().with_band(band(90.0)))
                .with_series(Series::new("A* optimum", [40, 40, 40], vec![(0.0, 40.0), (299.0, 40.0)]).dashed()),
            LinePlot::new("Return per episode", "episode", "return")
                .with_series(Series::new("GRU-DDQN", BLUE, eps.iter().map(|&e| (e, -50.0 + 0.3 * e)).collect())),
            LinePlot::new("Loss", "update", "Huber loss")
                .with_series(Series::new("loss", PURPLE, eps.iter().map(|&e| (e * 100.0, 0.002 * (-e / 50.0).exp())).collect())),
            LinePlot::new("Mean Q", "update", "mean Q")
                .with_series(Series::new("constant", TEAL, vec![(0.0, 3.0), (1.0e6, 3.0)]))
                .with_series(Series::new("single point", ORANGE, vec![(5.0e5, 2.9)])),
        ]
    }

    fn near(img: &RgbImage, p: (f64, f64), r: i64, c: Color) -> bool {
        let (cx, cy) = (p.0.floor() as i64, p.1.floor() as i64);
        (cy - r..=cy + r).any(|y| {
            (cx - r..=cx + r).any(|x| {
                x >= 0 && y >= 0 && x < img.width() as i64 && y < img.height() as i64 && img.get_pixel(x as u32, y as u32).0 == c
            })
        })
    }

    fn count(img: &RgbImage, x0: u32, y0: u32, x1: u32, y1: u32, c: Color) -> usize {
        (y0..y1).flat_map(|y| (x0..x1).map(move |x| (x, y))).filter(|&(x, y)| img.get_pixel(x, y).0 == c).count()
    }

    #[test]
    fn ticks_follow_the_1_2_5_rule() {
        let close = |a: Vec<f64>, b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
        assert!(close(nice_ticks(0.0, 7.3, 5), &[0.0, 2.0, 4.0, 6.0]));
        assert!(close(nice_ticks(0.0, 7.3, 10), &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]));
        assert!(close(nice_ticks(-1.0, 1.0, 5), &[-1.0, -0.5, 0.0, 0.5, 1.0]));
        assert!(close(nice_ticks(0.013, 0.0871, 4), &[0.02, 0.04, 0.06, 0.08]));
        assert!(close(nice_ticks(-365.0, 7665.0, 5), &[0.0, 2000.0, 4000.0, 6000.0]));
        assert_eq!(nice_step(7.3, 5), 2.0);
        assert_eq!(nice_step(100.0, 4), 50.0);
        assert!(nice_step(0.0, 5).is_nan() && nice_step(f64::NAN, 5).is_nan());
        assert!(nice_ticks(1.0, f64::INFINITY, 5).is_empty());
        assert_eq!(format_ticks(&[-1.0, -0.5, 0.0, 0.5]), ["-1.0", "-0.5", "0.0", "0.5"]);
        assert_eq!(format_ticks(&[0.0, 50.0, 100.0]), ["0", "50", "100"]);
        assert_eq!(format_ticks(&[0.0, 0.02 * 3.0, 0.12]), ["0.00", "0.06", "0.12"]);
        assert_eq!(format_ticks(&[0.0, 2e6, 4e6]), ["0", "2e6", "4e6"]);
        assert_eq!(format_ticks(&[1e-4, 1.5e-4]), ["1e-4", "1.5e-4"]);
        assert_eq!(format_ticks(&[-1e-17, 1.0]), ["0", "1"]);
    }

    #[test]
    fn series_lands_on_the_axis_mapping() {
        let p = LinePlot::new("t", "x", "y").with_series(Series::new("", BLUE, vec![(0.0, 0.0), (10.0, 10.0)]));
        let img = p.draw(480, 480);
        let ax = p.axes(480, 480);
        assert_eq!(ax.font_scale, 2);
        assert_eq!((ax.x_range, ax.y_range), ((-0.5, 10.5), (-0.5, 10.5)));
        let (px0, py0) = ax.to_px(0.0, 0.0);
        let w = (ax.right - ax.left) as f64;
        assert!((px0 - (ax.left as f64 + w / 22.0)).abs() < 1e-9);
        assert!((py0 - (ax.bottom as f64 - (ax.bottom - ax.top) as f64 / 22.0)).abs() < 1e-9);
        assert!(close_ticks(&ax.x_ticks, &[0.0, 2.0, 4.0, 6.0, 8.0, 10.0]) || ax.x_ticks.len() >= 6, "{:?}", ax.x_ticks);
        for t in [0.0, 1.0, 2.5, 5.0, 7.5, 9.0, 10.0] {
            assert!(near(&img, ax.to_px(t, t), 1, BLUE), "no line at {t}");
        }
        for (x, y) in [(8.0, 2.0), (2.0, 8.0), (5.0, 3.0)] {
            assert!(!near(&img, ax.to_px(x, y), 4, BLUE), "line at {x},{y}");
        }
        // frame just outside the data area
        assert_eq!(img.get_pixel(ax.left - 1, (ax.top + ax.bottom) / 2).0, FRAME);
        assert_eq!(img.get_pixel((ax.left + ax.right) / 2, ax.bottom).0, FRAME);
        // tick labels: ink below the frame and left of it, inside the image
        assert!(count(&img, ax.left, ax.bottom + 1, ax.right, 480, INK) > 50);
        assert!(count(&img, 0, ax.top, ax.left - 1, ax.bottom, INK) > 50);
    }

    fn close_ticks(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
    }

    #[test]
    fn non_finite_points_leave_gaps() {
        let pts = vec![(0.0, 0.0), (1.0, 1.0), (2.0, f64::NAN), (3.0, 3.0), (f64::INFINITY, 3.5), (4.0, 4.0), (5.0, 5.0)];
        let p = LinePlot::new("", "", "").with_series(Series::new("", ORANGE, pts));
        let img = p.draw(400, 400);
        let ax = p.axes(400, 400);
        assert_eq!(ax.x_range, (-0.25, 5.25));
        assert!(near(&img, ax.to_px(0.5, 0.5), 1, ORANGE));
        assert!(near(&img, ax.to_px(4.5, 4.5), 1, ORANGE));
        assert!(!near(&img, ax.to_px(2.0, 2.0), 5, ORANGE)); // (1,1)-(3,3) not joined
        assert!(!near(&img, ax.to_px(3.5, 3.5), 3, ORANGE)); // (3,3)-(4,4) not joined
        assert!(near(&img, ax.to_px(3.0, 3.0), 1, ORANGE)); // lone point drawn as a dot
        // degenerate inputs do not panic
        let all_nan = Series::new("nan", BLUE, vec![(f64::NAN, 1.0), (2.0, f64::NEG_INFINITY)]);
        let empty = Series::new("empty", TEAL, vec![]).with_band(vec![(f64::NAN, 0.0, 1.0)]);
        let p = LinePlot::new("all bad", "x", "y").with_series(all_nan).with_series(empty);
        assert_eq!(p.axes(300, 200).x_range, (0.0, 1.0));
        for (w, h) in [(300, 200), (40, 30), (1, 1), (0, 0)] {
            let img = p.draw(w, h);
            assert_eq!(img.dimensions(), (w.max(1), h.max(1)));
        }
        assert_eq!(LinePlot::default().draw(50, 50).dimensions(), (50, 50));
    }

    #[test]
    fn constant_and_single_point_series() {
        let p = LinePlot::new("", "", "").with_series(Series::new("", TEAL, (0..=10).map(|i| (i as f64, 5.0)).collect()));
        let ax = p.axes(400, 300);
        assert_eq!(ax.y_range, (4.5, 5.5));
        assert!(!ax.y_ticks.is_empty() && ax.y_ticks.iter().all(|t| t.is_finite() && (4.5..=5.5).contains(t)));
        let img = p.draw(400, 300);
        assert!(near(&img, ax.to_px(5.0, 5.0), 1, TEAL));
        let p = LinePlot::new("", "", "").with_series(Series::new("", PURPLE, vec![(3.0, 0.0)]));
        let ax = p.axes(400, 300);
        assert_eq!(ax.y_range, (-0.5, 0.5));
        assert!((ax.x_range.0 - 2.7).abs() < 1e-12 && (ax.x_range.1 - 3.3).abs() < 1e-12);
        let img = p.draw(400, 300);
        let (cx, cy) = ax.to_px(3.0, 0.0);
        assert_eq!(img.get_pixel(cx as u32, cy as u32).0, PURPLE);
    }

    #[test]
    fn band_is_shaded_between_lo_and_hi() {
        let p = LinePlot::new("", "", "").with_series(
            Series::new("", BLUE, vec![(0.0, 5.0), (10.0, 5.0)]).with_band(vec![(0.0, 0.0, 10.0), (10.0, 2.0, 8.0)]),
        );
        let (img, ax) = (p.draw(400, 300), p.axes(400, 300));
        let at = |x: f64, y: f64| {
            let (px, py) = ax.to_px(x, y);
            img.get_pixel(px as u32, py as u32).0
        };
        let shade = [0, 1, 2].map(|k| (255.0 * (1.0 - BAND_ALPHA) + BLUE[k] as f32 * BAND_ALPHA).round() as u8);
        assert_eq!(at(1.1, 8.7), shade); // inside: hi at x=1.1 is 9.78
        assert_eq!(at(9.1, 3.1), shade);
        assert_eq!(at(9.1, 8.6), WHITE); // above hi(9.1) = 8.18
        assert!(near(&img, ax.to_px(5.1, 5.0), 1, BLUE));
    }

    #[test]
    fn legend_lists_every_series_and_avoids_data() {
        // data in the lower half only: legend goes upper right
        let p = LinePlot::new("", "", "")
            .with_series(Series::new("A*", BLUE, vec![(0.0, 0.0), (10.0, 1.0)]))
            .with_series(Series::new("DDQN", ORANGE, vec![(0.0, 1.0), (10.0, 0.0)]).dashed())
            .with_series(Series::new("", TEAL, vec![(0.0, 10.0), (0.0, 0.0), (10.0, 0.0)]));
        let (img, ax) = (p.draw(400, 300), p.axes(400, 300));
        let (mx, my) = ((ax.left + ax.right) / 2, ax.top + (ax.bottom - ax.top) / 3);
        assert!(count(&img, mx, ax.top, ax.right - 20, my, BLUE) >= 10);
        assert!(count(&img, mx, ax.top, ax.right - 20, my, ORANGE) >= 10);
        assert!(count(&img, mx, ax.top, ax.right - 20, my, INK) >= 20); // names
        assert!(count(&img, mx, ax.top, ax.right - 20, my, LEGEND_EDGE) >= 40);
        assert_eq!(count(&img, ax.left, ax.top, mx, my, LEGEND_EDGE), 0);
        // a diagonal up to the upper right corner: legend moves to the upper left
        let p = LinePlot::new("", "", "").with_series(Series::new("rising", PURPLE, vec![(0.0, 0.0), (10.0, 10.0)]));
        let (img, ax) = (p.draw(400, 300), p.axes(400, 300));
        assert!(count(&img, ax.left, ax.top, mx, my, LEGEND_EDGE) >= 40);
        assert_eq!(count(&img, mx, ax.top, ax.right, my, LEGEND_EDGE), 0);
    }

    #[test]
    fn x_tick_labels_never_overlap() {
        for (lo, hi) in [(0.0, 7.3), (0.0, 30000.0), (-123456.0, 987654.0), (0.001, 0.0123), (1e6, 3e7), (-2.5, -2.4)] {
            for w in [160, 240, 400, 640, 1200] {
                let p = LinePlot::new("", "", "").with_series(Series::new("", BLUE, vec![(lo, 0.0), (hi, 1.0)]));
                let ax = p.axes(w, 300);
                let labels = format_ticks(&ax.x_ticks);
                assert!(!labels.is_empty());
                for k in 1..ax.x_ticks.len() {
                    let d = ax.to_px(ax.x_ticks[k], 0.0).0 - ax.to_px(ax.x_ticks[k - 1], 0.0).0;
                    let need = (text_width(&labels[k], ax.font_scale) + text_width(&labels[k - 1], ax.font_scale)) as f64 / 2.0;
                    assert!(d >= need || ax.x_ticks.len() <= 2, "{lo}..{hi} at {w}: {labels:?}");
                }
            }
        }
    }

    #[test]
    fn grid_of_tiles_panels() {
        let plots = curves();
        let img = grid_of(&plots[2..], 2, 200, 150);
        assert_eq!(img.dimensions(), (400, 150));
        let right = plots[3].draw(200, 150);
        assert!(right.enumerate_pixels().all(|(x, y, p)| img.get_pixel(200 + x, y) == p));
        let img = grid_of(&plots, 3, 100, 80);
        assert_eq!(img.dimensions(), (300, 160));
        assert_eq!(img.get_pixel(250, 120).0, WHITE); // empty sixth cell
        assert_eq!(grid_of(&[], 0, 10, 10).dimensions(), (10, 10));
    }

    /// `GRIDNAV_PLOT_DEMO_DIR=/tmp cargo test --release --lib render::plot::tests::demo`
    /// writes the demo figures there.
    #[test]
    fn demo() {
        let plots = curves();
        let single = plots[0].draw(640, 480);
        let grid = grid_of(&plots, 2, 560, 400);
        assert_eq!(grid.dimensions(), (1120, 800));
        if let Ok(dir) = std::env::var("GRIDNAV_PLOT_DEMO_DIR") {
            let dir = std::path::Path::new(&dir);
            super::super::save_png(&single, &dir.join("gridnav_plot.png")).unwrap();
            super::super::save_png(&grid, &dir.join("gridnav_curves.png")).unwrap();
            super::super::save_png(&plots[0].draw(320, 240), &dir.join("gridnav_plot_small.png")).unwrap();
            use crate::map::{Grid, Pos};
            use super::super::{render, draw_legend, StyledPath};
            let mut g = Grid::new(20, 14);
            for y in 3..11 {
                g.set_blocked(Pos::new(9, y), true);
            }
            let a: Vec<Pos> = (1..=8).map(|x| Pos::new(x, 12 - x)).chain((9..=18).map(|x| Pos::new(x, 2))).collect();
            let d: Vec<Pos> = (1..=18).map(|x| Pos::new(x, 11 + (x == 9) as u32)).collect();
            let paths = [
                StyledPath { cells: a, color: BLUE, style: Style::Solid },
                StyledPath { cells: d, color: ORANGE, style: Style::Dashed },
            ];
            let mut map = render(&g, Some(Pos::new(1, 11)), Some(Pos::new(18, 2)), &paths, 24);
            let entries = [("A*".to_string(), BLUE, Style::Solid), ("GRU-DDQN".to_string(), ORANGE, Style::Dashed)];
            draw_legend(&mut map, &entries);
            super::super::save_png(&map, &dir.join("gridnav_map_legend.png")).unwrap();
            let mut sheet = RgbImage::from_pixel(680, 140, Rgb(WHITE));
            let lines = [
                "0123456789 ABCDEFGHIJKLMNOPQRSTUVWXYZ",
                "abcdefghijklmnopqrstuvwxyz",
                ".,-+_:/()%=*#<>[]'\" !?;|&~\u{b1} @",
                "Mean Q: 3.14 (+-0.5), loss=1e-4 [ep 250/300] GRU_DDQN",
            ];
            for (i, l) in lines.iter().enumerate() {
                font::draw_text(&mut sheet, 8, 8 + 32 * i as i32, l, INK, 2);
            }
            super::super::save_png(&sheet, &dir.join("gridnav_font.png")).unwrap();
        }
    }
}
