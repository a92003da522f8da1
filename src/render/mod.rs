//! Off-screen figures drawn with `plotters` into `image::RgbImage`s. This file: path PNGs (free
//! cells white, obstacles black, critical cells faintly tinted, start green, goal red, each path
//! a coloured polyline through cell centres, solid or dashed, as the paper's Figs. 6/7), with an
//! optional legend strip below the map; a map's moving obstacles drawn as their paths, and
//! animated GIFs of a robot among them, are in [`anim`]. Line plots are in [`plot`].
//!
//! Text uses DejaVu Sans, compiled into the binary (`assets/DejaVuSans.ttf`, licence beside it)
//! and handed to plotters' `ab_glyph` renderer. Plotters' other font path (`ttf`: font-kit and
//! fontconfig) looks fonts up on the machine at run time, so a fresh CI machine without fonts or
//! fontconfig would draw no text or fail; bytes built into the binary draw the same everywhere.

pub mod anim;
mod legend;
pub mod plot;

pub use anim::{mover_legend, render_with_movers, save_gif, MOVER_COLORS};

use crate::map::{AreaType, Grid, Movers, Pos, Preset, RewardField};
use image::{Rgb, RgbImage};
use plotters::coord::Shift;
use plotters::prelude::{BitMapBackend, Circle, DrawingArea, IntoDrawingArea, PathElement, Rectangle};
use plotters::style::{register_font, Color as _, FontStyle, IntoFont, RGBColor, ShapeStyle, TextStyle};
use std::path::Path;
use std::sync::Once;

pub type Color = [u8; 3];

pub const BLUE: Color = [31, 90, 230];
pub const YELLOW: Color = [235, 180, 0];
pub const ORANGE: Color = [240, 110, 20];
pub const PURPLE: Color = [150, 60, 190];
pub const TEAL: Color = [0, 150, 140];
pub const MAGENTA: Color = [215, 40, 140];

/// Colours given to paths in order when the caller does not choose.
pub const PALETTE: [Color; 6] = [BLUE, ORANGE, YELLOW, PURPLE, TEAL, MAGENTA];

/// Line style of a path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    Solid,
    Dashed,
}

/// A path to draw: cells from start to goal, its colour and style.
#[derive(Clone, Debug)]
pub struct StyledPath {
    pub cells: Vec<Pos>,
    pub color: Color,
    pub style: Style,
}

const FREE: Color = [255, 255, 255];
const OBSTACLE: Color = [0, 0, 0];
/// Critical cells (next to obstacles) cover most of a cluttered map, so their tint is faint:
/// lighter than the grid lines, and the paths above it keep their full contrast.
const CRITICAL: Color = [255, 246, 240];
const GRID_LINE: Color = [215, 215, 215];
const START: Color = [20, 170, 60];
const GOAL: Color = [220, 30, 30];
const INK: Color = [30, 30, 30];

/// Largest image side in pixels; `scale` is reduced for big maps to stay under it.
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// The embedded text font (DejaVu Sans, Bitstream Vera licence: `assets/DejaVuSans-LICENSE.txt`).
static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
/// The family name the font is registered under; plotters' own defaults use it too.
const FAMILY: &str = "sans-serif";

/// What drawing returns; drawing into a memory buffer fails only on a font error.
type Drawn<T> = Result<T, Box<dyn std::error::Error>>;
/// A drawing area over an `RgbImage` (pixel coordinates, origin top left).
type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Text style of `px` pixels in `color`; registers the embedded font on first use.
fn text(px: f64, color: Color) -> TextStyle<'static> {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        if register_font(FAMILY, FontStyle::Normal, FONT).is_err() {
            panic!("the embedded font assets/DejaVuSans.ttf does not parse");
        }
    });
    (FAMILY, px).into_font().color(&rgb(color))
}

/// Width in pixels of `s` in the embedded font at `px` pixels.
fn text_width(s: &str, px: f64) -> u32 {
    text(px, INK).font.box_size(s).unwrap_or_else(|e| panic!("measuring text failed: {e}")).0
}

fn rgb(c: Color) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// Run `f` on a drawing area over `img`. Drawing into memory with the embedded font cannot
/// fail unless this module has a bug, so a failure panics with plotters' message.
fn draw_into<T>(img: &mut RgbImage, f: impl FnOnce(&Area) -> Drawn<T>) -> T {
    let dims = img.dimensions();
    let root = BitMapBackend::with_buffer(img.as_mut(), dims).into_drawing_area();
    f(&root).unwrap_or_else(|e| panic!("drawing a figure failed: {e}"))
}

/// A line through `points` (pixels), `width` thick, solid or dashed with `dash`-long dashes and
/// `gap`-long gaps measured along the line (so dashes run on over corners); a single point is a
/// dot. Segments are drawn one by one: plotters fills a whole thick polyline as one polygon,
/// which leaves holes where a path turns back on itself. Lines 3 px and wider are drawn with a
/// round brush (discs along the line, so round joins and caps): plotters' thick segments have
/// integer corners, which makes a 4 px diagonal come out under 3 px wide.
fn stroke(area: &Area, points: &[(i32, i32)], color: Color, width: u32, style: Style, dash: f64, gap: f64) -> Drawn<()> {
    let shape = ShapeStyle { color: rgb(color).to_rgba(), filled: true, stroke_width: width.min(2) };
    // brush radius: discs 2r + 1 across, as wide as plotters' segments of `width` (width + 1 rows)
    let r = width.div_ceil(2);
    if let [p] = points {
        return Ok(area.draw(&Circle::new(*p, r + 1, shape))?);
    }
    let points: Vec<(f64, f64)> = points.iter().map(|&(x, y)| (x as f64, y as f64)).collect();
    for piece in pieces(&points, style, dash, gap) {
        for w in piece.windows(2) {
            let (a, b) = (w[0], w[1]);
            if width < 3 {
                let ends = vec![(a.0.round() as i32, a.1.round() as i32), (b.0.round() as i32, b.1.round() as i32)];
                area.draw(&PathElement::new(ends, shape))?;
                continue;
            }
            let n = (b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil().max(1.0) as i32;
            for k in 0..=n {
                let t = k as f64 / n as f64;
                let p = ((a.0 + t * (b.0 - a.0)).round() as i32, (a.1 + t * (b.1 - a.1)).round() as i32);
                area.draw(&Circle::new(p, r, shape))?;
            }
        }
    }
    Ok(())
}

/// The drawn pieces of a polyline: all of it, or for [`Style::Dashed`] its dashes, `dash`
/// long with `gap` between, measured along the line.
fn pieces(points: &[(f64, f64)], style: Style, dash: f64, gap: f64) -> Vec<Vec<(f64, f64)>> {
    if style == Style::Solid || points.len() < 2 || dash <= 0.0 || gap <= 0.0 {
        return vec![points.to_vec()];
    }
    let mut out = Vec::new();
    let mut piece = vec![points[0]];
    // in a dash or a gap, and how much of it is left
    let (mut on, mut left) = (true, dash);
    for w in points.windows(2) {
        let (mut a, b) = (w[0], w[1]);
        let mut len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
        while len >= left {
            let t = left / len;
            a = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
            if on {
                piece.push(a);
                out.push(std::mem::take(&mut piece));
            } else {
                piece = vec![a];
            }
            len -= left;
            on = !on;
            left = if on { dash } else { gap };
        }
        left -= len;
        if on {
            piece.push(b);
        }
    }
    if on && piece.len() >= 2 {
        out.push(piece);
    }
    out
}

/// Draw `grid` with its critical zone, `start`/`goal` markers and `paths`, `scale` pixels per
/// cell. The image is exactly `scale` times the grid size unless that exceeds
/// [`MAX_IMAGE_SIDE`].
pub fn render(grid: &Grid, start: Option<Pos>, goal: Option<Pos>, paths: &[StyledPath], scale: u32) -> RgbImage {
    let s = fit_scale(grid, scale);
    let (w, h) = ((grid.width() as u32 * s).max(1), (grid.height() as u32 * s).max(1));
    let mut img = RgbImage::from_pixel(w, h, Rgb(FREE));
    draw_into(&mut img, |area| draw_map(area, grid, None, start, goal, paths, s as i32));
    img
}

/// The scale [`render`] uses for `grid` at `scale` pixels per cell.
fn fit_scale(grid: &Grid, scale: u32) -> u32 {
    let longest = grid.width().max(grid.height()).max(1) as u32;
    scale.clamp(1, (MAX_IMAGE_SIDE / longest).max(1))
}

/// The map, then the movers' paths (when given, see [`anim`]), the robot paths, the movers'
/// cells at t = 0, and the start and goal markers on top.
fn draw_map(
    area: &Area,
    grid: &Grid,
    movers: Option<&Movers>,
    start: Option<Pos>,
    goal: Option<Pos>,
    paths: &[StyledPath],
    s: i32,
) -> Drawn<()> {
    let (w, h) = (grid.width() as i32 * s, grid.height() as i32 * s);
    // a filled rectangle covers columns x0..x1 and rows y0..y1, end exclusive
    let fill = |x0: i32, y0: i32, x1: i32, y1: i32, c: Color| area.draw(&Rectangle::new([(x0, y0), (x1, y1)], rgb(c).filled()));
    let cell = |x: usize, y: usize, c: Color| fill(x as i32 * s, y as i32 * s, (x as i32 + 1) * s, (y as i32 + 1) * s, c);
    // area types do not depend on the reward constants
    let field = RewardField::new(grid, &Preset::Clearance.params());
    for y in 0..grid.height() {
        for x in 0..grid.width() {
            if field.area[y * grid.width() + x] == AreaType::Critical {
                cell(x, y, CRITICAL)?;
            }
        }
    }
    if s >= 6 {
        for x in 0..=grid.width() as i32 {
            let x = (x * s).min(w - 1);
            fill(x, 0, x + 1, h, GRID_LINE)?;
        }
        for y in 0..=grid.height() as i32 {
            let y = (y * s).min(h - 1);
            fill(0, y, w, y + 1, GRID_LINE)?;
        }
    }
    for y in 0..grid.height() {
        for x in 0..grid.width() {
            if grid.is_blocked(Pos::new(x as u32, y as u32)) {
                cell(x, y, OBSTACLE)?;
            }
        }
    }
    let width = path_width(s as u32);
    let centres = |p: &StyledPath| p.cells.iter().map(|c| (c.x as i32 * s + s / 2, c.y as i32 * s + s / 2)).collect::<Vec<_>>();
    let (dash, gap) = (1.2 * s as f64, 0.6 * s as f64);
    let mover_paths = movers.map(anim::mover_paths).unwrap_or_default();
    for p in &mover_paths {
        stroke(area, &centres(p), p.color, width, p.style, dash, gap)?;
    }
    // a white casing under every path first, so paths stand out from obstacles and grid lines
    // without hiding each other
    if s >= 8 {
        for p in paths {
            stroke(area, &centres(p), FREE, width + 2, p.style, dash, gap)?;
        }
    }
    for p in paths {
        stroke(area, &centres(p), p.color, width, p.style, dash, gap)?;
    }
    // markers on top of the paths: each mover's cell at t = 0, then the start and goal
    let m = (s / 6).max(1);
    for (i, mv) in movers.map(|m| m.movers()).unwrap_or_default().iter().enumerate() {
        let p = mv.position(0);
        let (x, y) = (p.x as i32 * s, p.y as i32 * s);
        fill(x + m, y + m, x + s - m, y + s - m, anim::mover_color(i))?;
    }
    for (p, c) in [(start, START), (goal, GOAL)] {
        if let Some(p) = p {
            let (x, y) = (p.x as i32 * s, p.y as i32 * s);
            fill(x + m, y + m, x + s - m, y + s - m, c)?;
        }
    }
    Ok(())
}

/// Line width of a path at `s` pixels per cell.
fn path_width(s: u32) -> u32 {
    (s as f64 / 6.0).round().max(1.0) as u32
}

/// Font size of the legend strip under a map image `width` pixels wide.
fn map_legend_px(width: u32) -> f64 {
    (width as f64 / 30.0).round().clamp(11.0, 32.0)
}

/// The map image with a legend strip added below it (nothing covers the map): one entry per
/// `(name, colour, style)`, a line sample and the name, entries side by side in rows as wide as
/// the image. The image is widened when a single entry is wider than it.
pub fn with_legend_below(img: &RgbImage, entries: &[(String, Color, Style)]) -> RgbImage {
    if entries.is_empty() {
        return img.clone();
    }
    let items: Vec<legend::Entry> =
        entries.iter().map(|(n, c, st)| legend::Entry { name: n, color: *c, style: *st, band: false }).collect();
    let px = map_legend_px(img.width());
    let pad = (px * 0.6).round() as u32;
    let line = (px / 5.0).round().max(2.0) as u32;
    // widest single entry decides the smallest width
    let widest = legend::layout(&items, 0, px).width;
    let width = img.width().max(widest + 2 * pad);
    let lay = legend::layout(&items, width - 2 * pad, px);
    let mut out = RgbImage::from_pixel(width, img.height() + lay.height + 2 * pad, Rgb(FREE));
    image::imageops::overlay(&mut out, img, 0, 0);
    let top = (img.height() + pad) as i32;
    draw_into(&mut out, |area| legend::draw(area, &items, &lay, (pad as i32, top), px, line));
    out
}

/// [`render`] with a legend strip below the map naming each path (see [`with_legend_below`]);
/// paths with an empty name are drawn but left out of the legend.
pub fn render_with_legend<S: AsRef<str>>(
    grid: &Grid,
    start: Option<Pos>,
    goal: Option<Pos>,
    paths: &[(S, StyledPath)],
    scale: u32,
) -> RgbImage {
    let styled: Vec<StyledPath> = paths.iter().map(|(_, p)| p.clone()).collect();
    let entries: Vec<(String, Color, Style)> =
        paths.iter().filter(|(name, _)| !name.as_ref().is_empty()).map(|(name, p)| (name.as_ref().to_string(), p.color, p.style)).collect();
    with_legend_below(&render(grid, start, goal, &styled, scale), &entries)
}

/// Write `img` as a PNG atomically (temp file + rename).
pub fn save_png(img: &RgbImage, path: &Path) -> Result<(), image::ImageError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".{}.tmp.png", std::process::id()));
    let tmp = std::path::PathBuf::from(tmp);
    img.save_with_format(&tmp, image::ImageFormat::Png)?;
    std::fs::rename(&tmp, path).map_err(image::ImageError::IoError)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Dark grey text pixels (anti-aliased edges are lighter).
    pub(crate) fn is_ink(c: Color) -> bool {
        c.iter().all(|&v| v < 110)
    }

    #[test]
    fn colours_land_where_the_cells_are() {
        let mut g = Grid::new(6, 4);
        g.set_blocked(Pos::new(3, 0), true);
        let cells = vec![Pos::new(0, 3), Pos::new(1, 3), Pos::new(2, 2), Pos::new(3, 2)];
        let path = StyledPath { cells, color: BLUE, style: Style::Solid };
        let img = render(&g, Some(Pos::new(0, 3)), Some(Pos::new(5, 3)), &[path], 20);
        assert_eq!(img.dimensions(), (120, 80));
        let px = |x: u32, y: u32| img.get_pixel(x, y).0;
        // whole cells: (3,0) is black from corner to corner
        for (x, y) in [(61, 1), (70, 10), (79, 19)] {
            assert_eq!(px(x, y), OBSTACLE, "{x},{y}");
        }
        assert_eq!(px(50, 10), CRITICAL); // (2,0) next to it
        assert_eq!(px(110, 10), CRITICAL); // (5,0) two cells from the obstacle
        assert_eq!(px(10, 10), FREE); // (0,0) three cells away
        assert_eq!(px(40, 0), GRID_LINE); // cell edge
        assert_eq!(px(110, 70), GOAL); // inside the (5,3) marker
        assert_eq!(px(101, 61), FREE); // the marker leaves a margin of the cell
        assert_eq!(px(10, 70), START);
        // segments through the cell centres: (0,3)->(1,3) at y = 70, (1,3)->(2,2) diagonal,
        // (2,2)->(3,2) at y = 50
        assert_eq!(px(25, 70), BLUE);
        assert_eq!(px(40, 60), BLUE);
        assert_ne!(px(25, 60), BLUE);
        // the line is path_width(20) = 3 px: a round brush 5 px across about row 50, in a white
        // casing 1 px wide over the critical tint
        assert_eq!(path_width(20), 3);
        let column: Vec<Color> = (46..=54).map(|y| px(65, y)).collect();
        assert_eq!(column, [CRITICAL, FREE, BLUE, BLUE, BLUE, BLUE, BLUE, FREE, CRITICAL]);
        // as wide on a diagonal: (1,3)->(2,2) crosses row 60 at x = 40, 5 px across is 7 px
        // along a row
        assert!((37..=43).all(|x| px(x, 60) == BLUE), "{:?}", (34..=46).map(|x| px(x, 60)).collect::<Vec<_>>());
        // scale shrinks to keep big maps under the size limit
        let big = Grid::new(1000, 10);
        assert_eq!(render(&big, None, None, &[], 24).dimensions(), (8000, 80));
    }

    #[test]
    fn dashes_run_along_the_line_over_corners() {
        let line = [(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)];
        let d = pieces(&line, Style::Dashed, 4.0, 2.0);
        let want: [&[(f64, f64)]; 4] =
            [&[(0.0, 0.0), (4.0, 0.0)], &[(6.0, 0.0), (10.0, 0.0)], &[(10.0, 2.0), (10.0, 6.0)], &[(10.0, 8.0), (10.0, 10.0)]];
        assert_eq!(d.len(), want.len(), "{d:?}");
        for (got, want) in d.iter().zip(want) {
            assert_eq!(got.len(), want.len(), "{d:?}");
            assert!(got.iter().zip(want).all(|(a, b)| (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9), "{d:?}");
        }
        // a dash over the corner keeps the corner point
        let d = pieces(&line, Style::Dashed, 12.0, 3.0);
        assert_eq!(d[0], [(0.0, 0.0), (10.0, 0.0), (10.0, 2.0)]);
        assert_eq!(pieces(&line, Style::Solid, 4.0, 2.0), [line.to_vec()]);
    }

    #[test]
    fn a_path_that_turns_back_is_drawn_whole() {
        // (0,1) -> (3,1) -> (1,1) -> (1,0) -> (2,1): overlapping and reversing segments
        let g = Grid::new(4, 2);
        let cells = vec![
            Pos::new(0, 1),
            Pos::new(1, 1),
            Pos::new(2, 1),
            Pos::new(3, 1),
            Pos::new(2, 1),
            Pos::new(1, 1),
            Pos::new(1, 0),
            Pos::new(2, 1),
        ];
        let img = render(&g, None, None, &[StyledPath { cells, color: BLUE, style: Style::Solid }], 30);
        // every pixel of the centre line of row 1 between the first and last centre is blue
        assert!((15..=105).all(|x| img.get_pixel(x, 45).0 == BLUE));
        assert!((15..=45).all(|y| img.get_pixel(45, y).0 == BLUE));
    }

    #[test]
    fn dashed_paths_have_gaps_along_their_length() {
        let g = Grid::new(10, 1);
        let cells: Vec<Pos> = (0..10).map(|x| Pos::new(x, 0)).collect();
        let dashed = render(&g, None, None, &[StyledPath { cells: cells.clone(), color: ORANGE, style: Style::Dashed }], 10);
        let solid = render(&g, None, None, &[StyledPath { cells, color: ORANGE, style: Style::Solid }], 10);
        let on = |img: &RgbImage| (5..95).filter(|&x| img.get_pixel(x, 5).0 == ORANGE).count();
        assert_eq!(on(&solid), 90);
        // dashes 12 px, gaps 6 px: two thirds of the length
        let n = on(&dashed);
        assert!((55..=65).contains(&n), "{n} of 90 dashed pixels");
    }

    #[test]
    fn legend_strip_names_every_path_below_the_map() {
        let mut g = Grid::new(12, 8);
        g.set_blocked(Pos::new(5, 4), true);
        let a = StyledPath { cells: (0..12).map(|x| Pos::new(x, 1)).collect(), color: BLUE, style: Style::Solid };
        let b = StyledPath { cells: (0..12).map(|x| Pos::new(x, 6)).collect(), color: TEAL, style: Style::Dashed };
        let c = StyledPath { cells: (0..8).map(|y| Pos::new(2, y)).collect(), color: PURPLE, style: Style::Solid };
        let map = render(&g, Some(Pos::new(0, 1)), Some(Pos::new(11, 6)), &[a.clone(), b.clone(), c.clone()], 30);
        let img =
            render_with_legend(&g, Some(Pos::new(0, 1)), Some(Pos::new(11, 6)), &[("A*", a), ("reward optimum (VI)", b), ("", c)], 30);
        let (w, h) = img.dimensions();
        assert_eq!(w, 360);
        assert!(h > 240 + 20, "strip below the map: {h}");
        // the map is unchanged above the strip
        assert!(map.enumerate_pixels().all(|(x, y, p)| img.get_pixel(x, y) == p));
        let strip = |c: Color| (240..h).flat_map(|y| (0..w).map(move |x| (x, y))).filter(|&(x, y)| img.get_pixel(x, y).0 == c).count();
        assert!(strip(BLUE) > 20 && strip(TEAL) > 20, "samples of the named paths");
        assert_eq!(strip(PURPLE), 0, "the unnamed path has no entry");
        let dark = (240..h).flat_map(|y| (0..w).map(move |x| (x, y))).filter(|&(x, y)| is_ink(img.get_pixel(x, y).0)).count();
        assert!(dark > 100, "names in dark ink: {dark}");
        // nothing drawn at the very edges of the strip (nothing clipped)
        for x in 0..w {
            assert_eq!(img.get_pixel(x, h - 1).0, FREE);
        }
        for y in 240..h {
            assert_eq!((img.get_pixel(0, y).0, img.get_pixel(w - 1, y).0), (FREE, FREE));
        }
        // no entries: the map as it is; an entry wider than the map widens the image
        assert_eq!(with_legend_below(&map, &[]), map);
        let tiny = render(&Grid::new(2, 2), None, None, &[], 8);
        let wide = with_legend_below(&tiny, &[("a long legend entry".to_string(), BLUE, Style::Solid)]);
        assert!(wide.width() > 100 && wide.height() > 16);
    }
}
