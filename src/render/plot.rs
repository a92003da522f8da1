//! Line plots (training curves, method comparisons) drawn with `plotters` into `RgbImage`s:
//! white background, framed axes with plotters' 1-2-5 ticks and grid lines at the ticks, title,
//! axis labels, solid or dashed series, optional shaded bands (mean +- std over seeds) and a
//! legend in a strip under the axes, wrapped into rows, so it is never clipped and never hides
//! data. Non-finite points break a line into pieces; a lone point is a dot.

use super::legend::{self, Entry, BAND_ALPHA};
use super::{draw_into, rgb, stroke, text, text_width, Area, Color, Drawn, Style, INK};
use image::{Rgb, RgbImage};
use plotters::coord::ranged1d::Ranged;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::{ChartBuilder, PathElement, Polygon};
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::Color as _;

const WHITE: Color = [255, 255, 255];
const FRAME: Color = [60, 60, 60];
const GRID: Color = [232, 232, 232];
/// Fraction of the data span added on each side of the axis ranges.
const MARGIN: f64 = 0.05;
/// Most ticks on an axis.
const MAX_TICKS: usize = 10;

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

/// Where a drawn plot's data area lies in its image and what it shows.
#[derive(Clone, Debug, PartialEq)]
pub struct Axes {
    /// Data area in pixels, ends included: columns `left..=right`, rows `top..=bottom`; the
    /// frame lies just outside it.
    pub left: i32,
    pub top: i32,
    pub right: i32,
    pub bottom: i32,
    /// Data values at the left/right and bottom/top edges of the data area.
    pub x_range: (f64, f64),
    pub y_range: (f64, f64),
    pub x_ticks: Vec<f64>,
    pub y_ticks: Vec<f64>,
    /// Font size of tick labels, axis labels and legend, in pixels.
    pub font_px: f64,
}

impl Axes {
    /// Continuous pixel coordinates of data point (x, y), as plotters maps it: `x_range.0`
    /// goes to column `left`, `x_range.1` to `right`, `y_range.0` to row `bottom`, `y_range.1`
    /// to `top`; plotters draws the point in pixel (floor(px), floor(py)).
    pub fn to_px(&self, x: f64, y: f64) -> (f64, f64) {
        let (x0, x1) = self.x_range;
        let (y0, y1) = self.y_range;
        let px = self.left as f64 + (x - x0) / (x1 - x0) * (self.right - self.left) as f64;
        let py = self.bottom as f64 + (y - y0) / (y1 - y0) * (self.top - self.bottom) as f64;
        (px, py)
    }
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

/// Font size in pixels for a plot of this size: 1/25 of the short side, 9 px at least.
pub fn font_px(width: u32, height: u32) -> f64 {
    (width.min(height) as f64 / 25.0).round().max(9.0)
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

/// Plotters' ticks for `range` when asked for at most `n`.
fn ticks_for(range: (f64, f64), n: usize) -> Vec<f64> {
    RangedCoordf64::from(range.0..range.1).key_points(n)
}

/// The largest tick count (at most [`MAX_TICKS`]) whose ticks, spread over `length_px`
/// pixels, leave at least `min_gap` pixels between neighbouring labels of size `size(label)`;
/// with its ticks. One tick when none fits.
fn fit_ticks(range: (f64, f64), length_px: u32, min_gap: f64, size: impl Fn(&str) -> f64) -> (usize, Vec<f64>) {
    for n in (2..=MAX_TICKS).rev() {
        let ticks = ticks_for(range, n);
        let biggest = format_ticks(&ticks).iter().map(|l| size(l)).fold(0.0, f64::max);
        let step_px = match ticks.as_slice() {
            [a, b, ..] => (b - a) / (range.1 - range.0) * length_px as f64,
            _ => f64::INFINITY,
        };
        if step_px >= biggest + min_gap {
            return (n, ticks);
        }
    }
    (1, ticks_for(range, 1))
}

/// The label of tick value `v`: its entry in `labels` (made by [`format_ticks`] from `ticks`).
fn label_of(ticks: &[f64], labels: &[String], v: f64) -> String {
    let tol = 1e-9 * ticks.iter().fold(1e-300f64, |m, t| m.max(t.abs()));
    match ticks.iter().position(|t| (t - v).abs() <= tol) {
        Some(i) => labels[i].clone(),
        None => format_ticks(&[v]).remove(0),
    }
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

    /// Render the plot to a `width` x `height` image (at least 1 x 1; one too small for axes
    /// stays white).
    pub fn draw(&self, width: u32, height: u32) -> RgbImage {
        self.draw_with_axes(width, height).0
    }

    /// [`LinePlot::draw`] and where the data area went (`None`: too small to draw).
    pub fn draw_with_axes(&self, width: u32, height: u32) -> (RgbImage, Option<Axes>) {
        let mut img = RgbImage::from_pixel(width.max(1), height.max(1), Rgb(WHITE));
        let axes = draw_into(&mut img, |area| self.draw_on(area));
        (img, axes)
    }

    /// Draw the plot on `area`; the layout: title, axes with tick labels and axis labels,
    /// then the legend strip, with tick counts as dense as the labels allow without touching.
    fn draw_on(&self, area: &Area) -> Drawn<Option<Axes>> {
        let (w, h) = area.dim_in_pixel();
        let f = font_px(w, h);
        let pad = (0.6 * f).round() as u32;
        let tick = (0.3 * f).round().max(2.0) as u32;
        let line_width = (f / 8.0).round().max(2.0) as u32;
        let entries: Vec<Entry> = self
            .series
            .iter()
            .filter(|s| !s.name.is_empty())
            .map(|s| Entry { name: &s.name, color: s.color, style: s.style, band: s.band.is_some() })
            .collect();
        // legend font: the plot's, smaller only where a single entry would not fit the width
        let room = w.saturating_sub(2 * pad);
        let mut legend_px = f;
        let mut lay = legend::layout(&entries, room, legend_px);
        while lay.width > room && legend_px > 7.0 {
            legend_px -= 1.0;
            lay = legend::layout(&entries, room, legend_px);
        }
        let legend_h = if entries.is_empty() { 0 } else { lay.height + pad / 2 };
        let mut title_px = (1.3 * f).round();
        while title_px > 7.0 && text_width(&self.title, title_px) + 2 * pad > w {
            title_px -= 1.0;
        }
        let title_h = if self.title.is_empty() { pad } else { (1.2 * title_px) as u32 + pad };
        // x area: tick, gap of a tick, labels (plotters anchors them at the top), then the axis
        // label (anchored at the bottom of the area)
        let line_h = (1.1 * f).ceil() as u32;
        let x_area = 2 * tick + if self.x_label.is_empty() { 0.9 * f } else { 2.0 * f }.ceil() as u32;
        let plot_h = h as i64 - (title_h + x_area + legend_h + pad / 2) as i64;
        if plot_h < 8 || w < 40 {
            return Ok(None);
        }
        let (x_range, y_range) = self.data_ranges();
        let (ny, y_ticks) = fit_ticks(y_range, plot_h as u32, f, |_| f);
        let y_labels = format_ticks(&y_ticks);
        let y_label_w = y_labels.iter().map(|l| text_width(l, f)).max().unwrap_or(0);
        let y_area = 2 * tick + y_label_w + if self.y_label.is_empty() { 0 } else { pad / 2 + line_h };
        let plot_w = w as i64 - (pad + y_area + 2 * pad) as i64;
        if plot_w < 8 {
            return Ok(None);
        }
        let (nx, x_ticks) = fit_ticks(x_range, plot_w as u32, 1.5 * f, |l| text_width(l, f) as f64);
        let x_labels = format_ticks(&x_ticks);
        // room for half of the last label to the right of the frame
        let last_half = x_labels.last().map_or(0, |l| text_width(l, f) / 2);
        let right_margin = (2 * pad).max(last_half + pad / 2);

        let label_style = text(f, INK);
        if !self.title.is_empty() {
            let style = text(title_px, INK).pos(Pos::new(HPos::Center, VPos::Top));
            // plotters' text rises about 0.13 of its size above a top anchor
            area.draw_text(&self.title, &style, (w as i32 / 2, (pad / 2) as i32 + (0.15 * title_px) as i32))?;
        }
        let body = area.margin(title_h, legend_h + pad / 2, 0, 0);
        let mut chart = ChartBuilder::on(&body)
            .margin_left(pad)
            .margin_right(right_margin)
            .x_label_area_size(x_area)
            .y_label_area_size(y_area)
            .build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)?;
        let x_fmt = |v: &f64| label_of(&x_ticks, &x_labels, *v);
        let y_fmt = |v: &f64| label_of(&y_ticks, &y_labels, *v);
        let mut mesh = chart.configure_mesh();
        mesh.x_labels(nx)
            .y_labels(ny)
            .max_light_lines(0)
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .label_style(label_style.clone())
            .axis_desc_style(label_style)
            .bold_line_style(rgb(GRID))
            .axis_style(rgb(FRAME))
            .set_all_tick_mark_size(tick);
        if !self.x_label.is_empty() {
            mesh.x_desc(&self.x_label);
        }
        if !self.y_label.is_empty() {
            mesh.y_desc(&self.y_label);
        }
        mesh.draw()?;

        let (base_x, base_y) = area.get_base_pixel();
        let (xs, ys) = chart.plotting_area().get_pixel_range();
        let axes = Axes {
            left: xs.start - base_x,
            right: xs.end - 1 - base_x,
            top: ys.start - base_y,
            bottom: ys.end - 1 - base_y,
            x_range,
            y_range,
            x_ticks,
            y_ticks,
            font_px: f,
        };
        let finite = |x: f64, y: f64| x.is_finite() && y.is_finite();
        // bands under all lines: one polygon (lo forward, hi back) per run of finite entries
        for s in &self.series {
            for run in s.band.iter().flat_map(|b| b.split(|&(x, lo, hi)| !(finite(x, lo) && hi.is_finite()))) {
                if run.len() >= 2 {
                    let outline: Vec<(f64, f64)> =
                        run.iter().map(|&(x, lo, _)| (x, lo)).chain(run.iter().rev().map(|&(x, _, hi)| (x, hi))).collect();
                    chart.draw_series(std::iter::once(Polygon::new(outline, rgb(s.color).mix(BAND_ALPHA).filled())))?;
                }
            }
        }
        let to_px = |&(x, y): &(f64, f64)| {
            let (px, py) = chart.backend_coord(&(x, y));
            (px - base_x, py - base_y)
        };
        let (dash, gap) = (0.75 * f, 0.45 * f);
        for s in &self.series {
            for run in s.points.split(|&(x, y)| !finite(x, y)) {
                let pts: Vec<(i32, i32)> = run.iter().map(to_px).collect();
                let style = if pts.len() == 1 { Style::Solid } else { s.style };
                stroke(area, &pts, s.color, line_width, style, dash, gap)?;
            }
        }
        // frame around the data area (plotters draws only the left and bottom axes)
        let (l, t, r, b) = (axes.left - 1, axes.top - 1, axes.right + 1, axes.bottom + 1);
        area.draw(&PathElement::new(vec![(l, t), (r, t), (r, b), (l, b), (l, t)], rgb(FRAME)))?;
        if !entries.is_empty() {
            let x0 = (axes.left + axes.right) / 2 - lay.width as i32 / 2;
            let x0 = x0.clamp(pad as i32, (w - pad - lay.width).max(pad) as i32);
            let y0 = h as i32 - (lay.height + pad / 2) as i32;
            legend::draw(area, &entries, &lay, (x0, y0), legend_px, line_width)?;
        }
        Ok(Some(axes))
    }
}

/// Tile `plots` row by row into a grid `cols` wide, each drawn at `cell_w` x `cell_h`.
pub fn grid_of(plots: &[LinePlot], cols: usize, cell_w: u32, cell_h: u32) -> RgbImage {
    let cols = cols.max(1);
    let rows = plots.len().div_ceil(cols).max(1);
    let mut img = RgbImage::from_pixel((cols as u32 * cell_w).max(1), (rows as u32 * cell_h).max(1), Rgb(WHITE));
    draw_into(&mut img, |root| {
        for (i, p) in plots.iter().enumerate() {
            let (x, y) = ((i % cols) as u32 * cell_w, (i / cols) as u32 * cell_h);
            p.draw_on(&root.clone().shrink((x, y), (cell_w, cell_h)))?;
        }
        Ok(())
    });
    img
}

#[cfg(test)]
mod tests {
    use super::super::{render_with_legend, save_png, StyledPath, BLUE, MAGENTA, ORANGE, PURPLE, TEAL, YELLOW};
    use super::*;

    fn near(img: &RgbImage, p: (f64, f64), r: i64, c: Color) -> bool {
        let (cx, cy) = (p.0.floor() as i64, p.1.floor() as i64);
        (cy - r..=cy + r).any(|y| {
            (cx - r..=cx + r)
                .any(|x| x >= 0 && y >= 0 && x < img.width() as i64 && y < img.height() as i64 && img.get_pixel(x as u32, y as u32).0 == c)
        })
    }

    fn count_where(img: &RgbImage, x0: i32, y0: i32, x1: i32, y1: i32, f: impl Fn(Color) -> bool) -> usize {
        (y0..y1).flat_map(|y| (x0..x1).map(move |x| (x, y))).filter(|&(x, y)| f(img.get_pixel(x as u32, y as u32).0)).count()
    }

    fn count(img: &RgbImage, x0: i32, y0: i32, x1: i32, y1: i32, c: Color) -> usize {
        count_where(img, x0, y0, x1, y1, |p| p == c)
    }

    /// Text pixels: the ink colour where a glyph covers a pixel fully, lighter at its edges.
    fn ink(img: &RgbImage, x0: i32, y0: i32, x1: i32, y1: i32) -> usize {
        count_where(img, x0, y0, x1, y1, super::super::tests::is_ink)
    }

    #[test]
    fn tick_labels_carry_the_decimals_the_step_needs() {
        assert_eq!(format_ticks(&[-1.0, -0.5, 0.0, 0.5]), ["-1.0", "-0.5", "0.0", "0.5"]);
        assert_eq!(format_ticks(&[0.0, 50.0, 100.0]), ["0", "50", "100"]);
        assert_eq!(format_ticks(&[0.0, 0.02 * 3.0, 0.12]), ["0.00", "0.06", "0.12"]);
        assert_eq!(format_ticks(&[0.0, 2e6, 4e6]), ["0", "2e6", "4e6"]);
        assert_eq!(format_ticks(&[1e-4, 1.5e-4]), ["1e-4", "1.5e-4"]);
        assert_eq!(format_ticks(&[-1e-17, 1.0]), ["0", "1"]);
        // plotters' ticks: multiples of 1, 2 or 5 times a power of ten inside the range
        assert_eq!(ticks_for((0.0, 7.3), 5), [0.0, 2.0, 4.0, 6.0]);
        assert_eq!(ticks_for((-365.0, 7665.0), 6), [0.0, 2000.0, 4000.0, 6000.0]);
        let labels = format_ticks(&ticks_for((0.013, 0.0871), 4));
        assert_eq!(labels, ["0.02", "0.04", "0.06", "0.08"]);
        assert_eq!(label_of(&[0.0, 0.5], &labels[..2], 0.5), "0.04");
        assert_eq!(label_of(&[0.0, 0.5], &labels[..2], 7.0), "7");
    }

    #[test]
    fn series_lands_on_the_axis_mapping() {
        let p = LinePlot::new("t", "x", "y").with_series(Series::new("", BLUE, vec![(0.0, 0.0), (10.0, 10.0)]));
        let (img, ax) = p.draw_with_axes(480, 480);
        let ax = ax.unwrap();
        assert_eq!(ax.font_px, 19.0);
        assert_eq!((ax.x_range, ax.y_range), ((-0.5, 10.5), (-0.5, 10.5)));
        assert_eq!(ax.x_ticks, [0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        // the data area fills most of the image
        assert!(ax.left > 20 && ax.left < 100 && ax.right > 440 && ax.right < 479, "{ax:?}");
        assert!(ax.top > 20 && ax.top < 60 && ax.bottom > 380 && ax.bottom < 460, "{ax:?}");
        for t in [0.0, 1.0, 2.5, 5.0, 7.5, 9.0, 10.0] {
            assert!(near(&img, ax.to_px(t, t), 1, BLUE), "no line at {t}");
        }
        for (x, y) in [(8.0, 2.0), (2.0, 8.0), (5.0, 3.0)] {
            assert!(!near(&img, ax.to_px(x, y), 4, BLUE), "line at {x},{y}");
        }
        // frame just outside the data area, all four sides
        let (mx, my) = (((ax.left + ax.right) / 2) as u32, ((ax.top + ax.bottom) / 2) as u32);
        assert_eq!(img.get_pixel(ax.left as u32 - 1, my).0, FRAME);
        assert_eq!(img.get_pixel(ax.right as u32 + 1, my).0, FRAME);
        assert_eq!(img.get_pixel(mx, ax.top as u32 - 1).0, FRAME);
        assert_eq!(img.get_pixel(mx, ax.bottom as u32 + 1).0, FRAME);
        // a grid line at every x tick inside the data area
        for &t in &ax.x_ticks[1..] {
            let x = ax.to_px(t, 0.0).0.floor() as u32;
            assert_eq!(img.get_pixel(x, ax.top as u32 + 3).0, GRID, "tick {t}");
        }
        // tick labels: ink below the frame and left of it, inside the image; title above
        assert!(ink(&img, ax.left, ax.bottom + 2, ax.right, 480) > 50);
        assert!(ink(&img, 0, ax.top, ax.left - 1, ax.bottom) > 50);
        assert!(ink(&img, 0, 0, 480, ax.top - 1) > 10);
    }

    #[test]
    fn non_finite_points_leave_gaps() {
        let pts = vec![(0.0, 0.0), (1.0, 1.0), (2.0, f64::NAN), (3.0, 3.0), (f64::INFINITY, 3.5), (4.0, 4.0), (5.0, 5.0)];
        let p = LinePlot::new("", "", "").with_series(Series::new("", ORANGE, pts));
        let (img, ax) = p.draw_with_axes(400, 400);
        let ax = ax.unwrap();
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
        assert_eq!(p.draw_with_axes(300, 200).1.unwrap().x_range, (0.0, 1.0));
        for (w, h) in [(300, 200), (40, 30), (1, 1), (0, 0)] {
            let img = p.draw(w, h);
            assert_eq!(img.dimensions(), (w.max(1), h.max(1)));
        }
        assert!(p.draw_with_axes(40, 30).1.is_none(), "too small for axes");
        assert_eq!(LinePlot::default().draw(50, 50).dimensions(), (50, 50));
    }

    #[test]
    fn constant_and_single_point_series() {
        let p = LinePlot::new("", "", "").with_series(Series::new("", TEAL, (0..=10).map(|i| (i as f64, 5.0)).collect()));
        let (img, ax) = p.draw_with_axes(400, 300);
        let ax = ax.unwrap();
        assert_eq!(ax.y_range, (4.5, 5.5));
        assert!(ax.y_ticks.len() >= 2 && ax.y_ticks.iter().all(|t| (4.5..=5.5).contains(t)), "{:?}", ax.y_ticks);
        assert!(near(&img, ax.to_px(5.0, 5.0), 1, TEAL));
        let p = LinePlot::new("", "", "").with_series(Series::new("", PURPLE, vec![(3.0, 0.0)]));
        let (img, ax) = p.draw_with_axes(400, 300);
        let ax = ax.unwrap();
        assert_eq!(ax.y_range, (-0.5, 0.5));
        assert!((ax.x_range.0 - 2.7).abs() < 1e-12 && (ax.x_range.1 - 3.3).abs() < 1e-12);
        let (cx, cy) = ax.to_px(3.0, 0.0);
        assert_eq!(img.get_pixel(cx as u32, cy as u32).0, PURPLE);
    }

    #[test]
    fn band_is_shaded_between_lo_and_hi() {
        let p = LinePlot::new("", "", "")
            .with_series(Series::new("", BLUE, vec![(0.0, 5.0), (10.0, 5.0)]).with_band(vec![(0.0, 0.0, 10.0), (10.0, 2.0, 8.0)]));
        let (img, ax) = p.draw_with_axes(400, 300);
        let ax = ax.unwrap();
        let at = |x: f64, y: f64| {
            let (px, py) = ax.to_px(x, y);
            img.get_pixel(px as u32, py as u32).0
        };
        // BAND_ALPHA of the colour over white, to within plotters' integer rounding
        let shade = |c: [u8; 3]| (0..3).all(|k| (c[k] as f64 - (255.0 * (1.0 - BAND_ALPHA) + BLUE[k] as f64 * BAND_ALPHA)).abs() <= 1.0);
        assert!(shade(at(1.1, 8.7)), "{:?}", at(1.1, 8.7)); // inside: hi at x=1.1 is 9.78
        assert!(shade(at(9.1, 3.1)));
        assert!(shade(at(5.0, 2.0)));
        assert_eq!(at(9.1, 8.6), WHITE); // above hi(9.1) = 8.18
        assert_eq!(at(5.0, 0.8), WHITE); // below lo(5) = 1
        assert!(near(&img, ax.to_px(5.1, 5.0), 1, BLUE));
    }

    #[test]
    fn legend_sits_below_the_axes_and_lists_every_named_series() {
        let long = "training episodes (mean, undiscounted)";
        let p = LinePlot::new("Return", "episodes", "return")
            .with_series(Series::new(long, PURPLE, vec![(0.0, 10.0), (10.0, 0.0)]))
            .with_series(Series::new("greedy (discounted)", BLUE, vec![(0.0, 0.0), (10.0, 1.0)]))
            .with_series(Series::new("value-iteration optimum", TEAL, vec![(0.0, 10.0), (10.0, 10.0)]).dashed())
            .with_series(Series::new("", ORANGE, vec![(0.0, 5.0), (10.0, 5.0)]));
        for (w, h) in [(560, 400), (320, 240), (1200, 800)] {
            let (img, ax) = p.draw_with_axes(w, h);
            let ax = ax.unwrap();
            // the strip under the x-axis label holds a sample of each named series
            let strip_top = ax.bottom + 2 * ax.font_px as i32;
            let in_strip = |c: Color| count(&img, 0, strip_top, w as i32, h as i32, c);
            assert!(in_strip(PURPLE) > 10 && in_strip(BLUE) > 10 && in_strip(TEAL) > 10, "{w}x{h}");
            assert_eq!(in_strip(ORANGE), 0, "unnamed series listed at {w}x{h}");
            assert!(ink(&img, 0, strip_top, w as i32, h as i32) > 100);
            // nothing touches the image edges: no text clipped
            let edge = (0..w).flat_map(|x| [(x, 0), (x, h - 1)]).chain((0..h).flat_map(|y| [(0, y), (w - 1, y)]));
            assert!(edge.into_iter().all(|(x, y)| img.get_pixel(x, y).0 == WHITE), "{w}x{h}");
            // the legend covers no data: no ink inside the data area
            assert_eq!(ink(&img, ax.left, ax.top, ax.right + 1, ax.bottom + 1), 0);
        }
    }

    #[test]
    fn x_tick_labels_never_overlap() {
        for (lo, hi) in [(0.0, 7.3), (0.0, 30000.0), (-123456.0, 987654.0), (0.001, 0.0123), (1e6, 3e7), (-2.5, -2.4)] {
            for w in [160, 240, 400, 640, 1200] {
                let p = LinePlot::new("", "", "").with_series(Series::new("", BLUE, vec![(lo, 0.0), (hi, 1.0)]));
                let ax = p.draw_with_axes(w, 300).1.unwrap();
                let labels = format_ticks(&ax.x_ticks);
                assert!(!labels.is_empty());
                for k in 1..ax.x_ticks.len() {
                    let d = ax.to_px(ax.x_ticks[k], 0.0).0 - ax.to_px(ax.x_ticks[k - 1], 0.0).0;
                    let need = (text_width(&labels[k], ax.font_px) + text_width(&labels[k - 1], ax.font_px)) as f64 / 2.0;
                    assert!(d >= need + ax.font_px, "{lo}..{hi} at {w}: {labels:?}");
                }
            }
        }
    }

    fn curves() -> Vec<LinePlot> {
        let eps: Vec<f64> = (0..300).map(|i| i as f64 * 100.0).collect();
        let len = |e: f64| 40.0 + 60.0 * (-e / 4000.0).exp() + 3.0 * (e * 0.0037).sin();
        let pts = |f: &dyn Fn(f64) -> f64| eps.iter().map(|&e| (e, f(e))).collect::<Vec<_>>();
        let span = |v: f64| vec![(0.0, v), (29900.0, v)];
        vec![
            LinePlot::new("Path length per episode", "episodes", "path length (steps / cells)")
                .with_series(Series::new("training episodes (mean steps)", PURPLE, pts(&|e| len(e) + 8.0)))
                .with_series(Series::new("greedy path length", BLUE, pts(&len)))
                .with_series(Series::new("A* optimum", ORANGE, span(38.0)).dashed()),
            LinePlot::new("Return", "episodes", "return")
                .with_series(Series::new("training episodes (mean, undiscounted)", PURPLE, pts(&|e| -150.0 + 0.004 * e)))
                .with_series(Series::new("greedy (discounted)", BLUE, pts(&|e| -100.0 + 0.003 * e)))
                .with_series(Series::new("value-iteration optimum", TEAL, span(-8.0)).dashed()),
            LinePlot::new("Loss", "episodes", "TD loss (scaled rewards)").with_series(Series::new(
                "mean loss",
                MAGENTA,
                pts(&|e| 0.002 * (-e / 5000.0).exp()),
            )),
            LinePlot::new("Mean Q", "episodes", "mean max Q (reward units)")
                .with_series(Series::new("mean max_a Q", BLUE, pts(&|e| -20.0 + 12.0 * (1.0 - (-e / 8000.0).exp()))))
                .with_series(Series::new("V*(start)", TEAL, span(-8.0)).dashed()),
        ]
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
        assert!(count(&img, 200, 80, 300, 160, WHITE) == 100 * 80, "empty sixth cell");
        assert_eq!(grid_of(&[], 0, 10, 10).dimensions(), (10, 10));
    }

    /// Sample figures: `GRIDNAV_PLOT_DEMO_DIR=/tmp/render-samples cargo test --release --lib
    /// render::plot::tests::samples` writes a map with three paths and a legend, a 2x2 grid
    /// of training curves and a band plot there.
    #[test]
    fn samples() {
        use crate::map::{Grid, Pos};
        let grid = grid_of(&curves(), 2, 560, 400);
        assert_eq!(grid.dimensions(), (1120, 800));
        let mut g = Grid::new(20, 20);
        for (x, y) in [
            (3, 2),
            (4, 2),
            (9, 3),
            (9, 4),
            (9, 5),
            (9, 6),
            (9, 7),
            (9, 8),
            (14, 12),
            (15, 12),
            (5, 14),
            (5, 15),
            (16, 5),
            (2, 9),
            (12, 17),
        ] {
            g.set_blocked(Pos::new(x, y), true);
        }
        let diag: Vec<Pos> = (0..20).map(|i| Pos::new(i, i)).collect();
        // a learner's path that dithers (turns back twice) before it heads off
        let dither = [(0, 0), (1, 1), (2, 1), (3, 1), (4, 0), (4, 1), (5, 1), (6, 0), (5, 1), (6, 1)].map(|(x, y)| Pos::new(x, y));
        let around: Vec<Pos> =
            dither.into_iter().chain((7..=10).map(|x| Pos::new(x, 1))).chain((2..20).map(|y| Pos::new(10 + (y - 1).min(9), y))).collect();
        let low: Vec<Pos> = (0..20).map(|y| Pos::new(0, y)).chain((1..20).map(|x| Pos::new(x, 19))).collect();
        let paths = [
            ("GRU-DDQN (greedy)", StyledPath { cells: around, color: BLUE, style: Style::Solid }),
            ("A* shortest", StyledPath { cells: diag, color: ORANGE, style: Style::Dashed }),
            ("reward optimum (clearance)", StyledPath { cells: low, color: TEAL, style: Style::Dashed }),
        ];
        let map = render_with_legend(&g, Some(Pos::new(0, 0)), Some(Pos::new(19, 19)), &paths, 24);
        assert_eq!(map.width(), 480);
        let steps: Vec<f64> = (1..=20).map(|i| i as f64 * 10000.0).collect();
        let curve = |k: f64| steps.iter().map(|&s| (s, 15.2 + 6.0 * (-s / k).exp())).collect::<Vec<_>>();
        let band = |k: f64| steps.iter().map(|&s| (s, 14.8 + 5.0 * (-s / k).exp(), 15.8 + 8.0 * (-s / k).exp())).collect::<Vec<_>>();
        let bands = LinePlot::new("paper-10x10-20", "environment steps", "greedy path length")
            .with_series(Series::new("DDQN", YELLOW, curve(60000.0)).with_band(band(60000.0)).dashed())
            .with_series(Series::new("GRU-DDQN", BLUE, curve(30000.0)).with_band(band(30000.0)))
            .with_series(Series::new("A* optimum", ORANGE, vec![(10000.0, 15.2), (200000.0, 15.2)]).dashed())
            .draw(640, 420);
        if let Ok(dir) = std::env::var("GRIDNAV_PLOT_DEMO_DIR") {
            let dir = std::path::Path::new(&dir);
            std::fs::create_dir_all(dir).unwrap();
            save_png(&map, &dir.join("map-legend.png")).unwrap();
            save_png(&grid, &dir.join("curves.png")).unwrap();
            save_png(&bands, &dir.join("band.png")).unwrap();
            save_png(&curves()[1].draw(320, 240), &dir.join("curve-small.png")).unwrap();
        }
    }
}
