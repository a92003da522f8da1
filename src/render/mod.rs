//! Off-screen path PNGs: free cells white, obstacles black, critical cells lightly shaded,
//! start green, goal red, each path a coloured polyline through cell centres, solid or dashed
//! (as the paper's Figs. 6/7).

pub mod font;
pub mod plot;

use crate::map::{AreaType, Grid, Pos, Preset, RewardField};
use image::{Rgb, RgbImage};
use std::path::Path;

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
const CRITICAL: Color = [255, 228, 214];
const GRID_LINE: Color = [215, 215, 215];
const START: Color = [20, 170, 60];
const GOAL: Color = [220, 30, 30];

/// Largest image side in pixels; `scale` is reduced for big maps to stay under it.
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// Draw `grid` with its critical zone, `start`/`goal` markers and `paths`, `scale` pixels per cell.
pub fn render(grid: &Grid, start: Option<Pos>, goal: Option<Pos>, paths: &[StyledPath], scale: u32) -> RgbImage {
    let longest = grid.width().max(grid.height()) as u32;
    let s = scale.clamp(1, (MAX_IMAGE_SIDE / longest).max(1));
    let (w, h) = (grid.width() as u32 * s, grid.height() as u32 * s);
    let mut img = RgbImage::from_pixel(w, h, Rgb(FREE));
    // area types do not depend on the reward constants
    let field = RewardField::new(grid, &Preset::Clearance.params());
    for y in 0..grid.height() {
        for x in 0..grid.width() {
            let c = match field.area[y * grid.width() + x] {
                AreaType::Obstacle => OBSTACLE,
                AreaType::Critical => CRITICAL,
                _ => FREE,
            };
            fill_rect(&mut img, x as u32 * s, y as u32 * s, s, s, c);
        }
    }
    if s >= 6 {
        for x in 0..=grid.width() as u32 {
            fill_rect(&mut img, (x * s).min(w - 1), 0, 1, h, GRID_LINE);
        }
        for y in 0..=grid.height() as u32 {
            fill_rect(&mut img, 0, (y * s).min(h - 1), w, 1, GRID_LINE);
        }
        // obstacles over the grid lines
        for y in 0..grid.height() {
            for x in 0..grid.width() {
                if grid.is_blocked(Pos::new(x as u32, y as u32)) {
                    fill_rect(&mut img, x as u32 * s, y as u32 * s, s, s, OBSTACLE);
                }
            }
        }
    }
    let thickness = (s as f32 / 7.0).max(1.0);
    for path in paths {
        draw_polyline(&mut img, &path.cells, s, path.color, path.style, thickness);
    }
    // markers on top of the paths
    let marker = |img: &mut RgbImage, p: Pos, c: Color| {
        let m = (s / 6).max(1);
        fill_rect(img, p.x * s + m, p.y * s + m, s - 2 * m, s - 2 * m, c);
    };
    if let Some(p) = start {
        marker(&mut img, p, START);
    }
    if let Some(p) = goal {
        marker(&mut img, p, GOAL);
    }
    img
}

fn fill_rect(img: &mut RgbImage, x0: u32, y0: u32, w: u32, h: u32, c: Color) {
    for y in y0..(y0 + h).min(img.height()) {
        for x in x0..(x0 + w).min(img.width()) {
            img.put_pixel(x, y, Rgb(c));
        }
    }
}

fn stamp(img: &mut RgbImage, cx: f32, cy: f32, r: f32, c: Color) {
    let (x0, x1) = ((cx - r).floor().max(0.0) as u32, (cx + r).ceil() as u32);
    let (y0, y1) = ((cy - r).floor().max(0.0) as u32, (cy + r).ceil() as u32);
    for y in y0..=y1.min(img.height().saturating_sub(1)) {
        for x in x0..=x1.min(img.width().saturating_sub(1)) {
            let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
            if dx * dx + dy * dy <= r * r {
                img.put_pixel(x, y, Rgb(c));
            }
        }
    }
}

/// A polyline through cell centres; dashed lines alternate 1.2-cell dashes and 0.6-cell gaps
/// along the arc length, so dashes are continuous over corners.
fn draw_polyline(img: &mut RgbImage, cells: &[Pos], s: u32, c: Color, style: Style, thickness: f32) {
    let centre = |p: Pos| ((p.x as f32 + 0.5) * s as f32, (p.y as f32 + 0.5) * s as f32);
    let (dash, gap) = (1.2 * s as f32, 0.6 * s as f32);
    let mut arc = 0.0f32;
    let r = thickness / 2.0 + 0.5;
    if cells.len() == 1 {
        let (x, y) = centre(cells[0]);
        stamp(img, x, y, r, c);
    }
    for w in cells.windows(2) {
        let (ax, ay) = centre(w[0]);
        let (bx, by) = centre(w[1]);
        let len = ((bx - ax).powi(2) + (by - ay).powi(2)).sqrt();
        let steps = (len * 2.0).ceil().max(1.0) as u32;
        for k in 0..=steps {
            let t = k as f32 / steps as f32;
            let along = arc + t * len;
            if style == Style::Dashed && along % (dash + gap) > dash {
                continue;
            }
            stamp(img, ax + t * (bx - ax), ay + t * (by - ay), r, c);
        }
        arc += len;
    }
}

/// Draw a legend box in a corner of a map image: the top-right one unless it would hide path
/// or marker pixels (anything but free, obstacle, critical and grid-line colours) and another
/// corner (top-left, bottom-right, bottom-left, in that order) hides fewer. Solid white
/// background, grey edge, one row per entry with a short line sample in the entry's colour
/// and style, then its name. Text scale 1 up to about 270 px on the short side, then one
/// more per 180 px; a box larger than the image is clipped.
pub fn draw_legend(img: &mut RgbImage, entries: &[(String, Color, Style)]) {
    if entries.is_empty() {
        return;
    }
    let items: Vec<plot::LegendItem> =
        entries.iter().map(|(n, c, st)| plot::LegendItem { name: n, color: *c, style: *st, band: false }).collect();
    let s = ((img.width().min(img.height()) as f64 / 180.0).round() as u32).max(1);
    let (w, h) = plot::legend_size(&items, s);
    let (w, h) = (w as i64, h as i64);
    let margin = 2 * s as i64 + 2;
    let (iw, ih) = (img.width() as i64, img.height() as i64);
    let (xr, yb) = ((iw - w - margin).max(0), (ih - h - margin).max(0));
    let background = [FREE, OBSTACLE, CRITICAL, GRID_LINE];
    let hidden = |x0: i64, y0: i64| {
        let mut n = 0usize;
        for y in y0..(y0 + h).min(ih) {
            for x in x0..(x0 + w).min(iw) {
                n += !background.contains(&img.get_pixel(x as u32, y as u32).0) as usize;
            }
        }
        n
    };
    let mut best = (usize::MAX, 0, 0);
    for (x, y) in [(xr, margin), (margin, margin), (xr, yb), (margin, yb)] {
        let n = hidden(x, y);
        if n < best.0 {
            best = (n, x, y);
        }
        if n == 0 {
            break;
        }
    }
    plot::draw_legend_box(img, best.1, best.2, &items, s, 1.0 + s as f32, 1.0);
}

/// The map image with a legend strip added below it (nothing covers the map); text at scale 1
/// for images under 400 px wide, else 2.
pub fn with_legend_below(img: &RgbImage, entries: &[(String, Color, Style)]) -> RgbImage {
    if entries.is_empty() {
        return img.clone();
    }
    let items: Vec<plot::LegendItem> =
        entries.iter().map(|(n, c, st)| plot::LegendItem { name: n, color: *c, style: *st, band: false }).collect();
    let s = if img.width() < 400 { 1 } else { 2 };
    let (w, h) = plot::legend_size(&items, s);
    let margin = 4 * s;
    let mut out = RgbImage::from_pixel(img.width().max(w + 2 * margin), img.height() + h + 2 * margin, Rgb(FREE));
    image::imageops::overlay(&mut out, img, 0, 0);
    plot::draw_legend_box(&mut out, margin as i64, (img.height() + margin) as i64, &items, s, 1.0 + s as f32, 1.0);
    out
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

    #[test]
    fn colours_land_where_the_cells_are() {
        let mut g = Grid::new(6, 4);
        g.set_blocked(Pos::new(3, 0), true);
        let path = StyledPath { cells: vec![Pos::new(0, 3), Pos::new(1, 3), Pos::new(2, 2)], color: BLUE, style: Style::Solid };
        let img = render(&g, Some(Pos::new(0, 3)), Some(Pos::new(5, 3)), &[path], 20);
        assert_eq!(img.dimensions(), (120, 80));
        let px = |x: u32, y: u32| img.get_pixel(x, y).0;
        assert_eq!(px(70, 10), OBSTACLE); // (3,0)
        assert_eq!(px(50, 10), CRITICAL); // (2,0) next to it
        assert_eq!(px(110, 70), GOAL); // centre of (5,3) marker? corner area of the cell
        assert_eq!(px(30, 70), BLUE); // segment (0,3)->(1,3) through centres at y = 70
        assert_eq!(px(110, 10), CRITICAL); // (5,0) two cells from the obstacle
    }

    #[test]
    fn legend_draws_each_entry_in_a_free_corner() {
        let g = Grid::new(12, 8);
        let before = render(&g, None, None, &[], 30);
        let mut img = before.clone();
        let entries = vec![
            ("A*".to_string(), BLUE, Style::Solid),
            ("ACO".to_string(), TEAL, Style::Solid),
            ("GRU-DDQN".to_string(), ORANGE, Style::Dashed),
        ];
        draw_legend(&mut img, &entries);
        let (w, h) = img.dimensions();
        // left half and bottom half untouched
        for (x, y, p) in img.enumerate_pixels() {
            if x < w / 2 || y > h / 2 {
                assert_eq!(p, before.get_pixel(x, y), "changed at {x},{y}");
            }
        }
        let rows_of = |c: Color| -> Vec<u32> {
            (0..h).filter(|&y| (0..w).any(|x| img.get_pixel(x, y).0 == c)).collect()
        };
        let (b, t, o) = (rows_of(BLUE), rows_of(TEAL), rows_of(ORANGE));
        assert!(!b.is_empty() && !t.is_empty() && !o.is_empty());
        assert!(b.last() < t.first() && t.last() < o.first(), "entries in order, one row each");
        let runs = |c: Color, y: u32| {
            let xs: Vec<u32> = (0..w).filter(|&x| img.get_pixel(x, y).0 == c).collect();
            1 + xs.windows(2).filter(|p| p[1] != p[0] + 1).count()
        };
        assert_eq!(runs(BLUE, b[0]), 1); // solid sample
        assert!(runs(ORANGE, o[0]) >= 2); // dashed sample
        // names in dark ink on the white box
        let ink = img.pixels().filter(|p| p.0 == [30, 30, 30]).count();
        assert!(ink > 100);
        draw_legend(&mut img, &[]); // no-op
        // a goal marker under the top-right corner moves the legend to the top-left
        let mut moved = render(&g, None, Some(Pos::new(11, 0)), &[], 30);
        draw_legend(&mut moved, &entries);
        assert_eq!(moved.get_pixel(345, 15).0, GOAL);
        assert!((0..w / 2).any(|x| moved.get_pixel(x, b[0]).0 == BLUE));
        let mut tiny = RgbImage::new(5, 5);
        draw_legend(&mut tiny, &entries); // clipped, no panic
    }
}
