//! Moving obstacles in pictures (issue 14): a map's movers drawn as their paths, one colour per
//! mover ([`MOVER_COLORS`]) with each mover's cell at t = 0 marked ([`render_with_movers`]), and
//! an animated GIF of a robot among the movers, one frame per step t ([`frames`], [`save_gif`]):
//! the map, the goal, the robot's trail so far, the movers at t and the robot at t.

use super::{draw_into, draw_map, fit_scale, stroke, Color, Style, StyledPath, BLUE, FREE, GOAL, START};
use crate::map::{Grid, Mode, Movers, Pos};
use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, Rgb, RgbImage};
use std::path::Path;

/// Colours of the movers, mover i in `MOVER_COLORS[i % 8]`: apart from the robot paths'
/// [`super::PALETTE`] and the start and goal markers.
pub const MOVER_COLORS: [Color; 8] = [
    [140, 86, 40],   // brown
    [0, 180, 230],   // sky
    [120, 150, 0],   // olive
    [250, 130, 190], // pink
    [110, 110, 110], // grey
    [205, 160, 95],  // tan
    [175, 140, 225], // lavender
    [40, 40, 110],   // navy
];

/// The robot in a GIF frame (a filled square on its cell).
pub const ROBOT: Color = [10, 30, 110];
/// The robot's trail in a GIF frame.
pub const TRAIL: Color = BLUE;

/// Frame delay of the GIFs the commands write, in milliseconds.
pub const GIF_DELAY_MS: u32 = 200;

/// Largest side of a GIF frame in pixels: the scale is lowered to stay under it.
pub const MAX_GIF_SIDE: u32 = 1024;

/// Mover i's colour.
pub fn mover_color(i: usize) -> Color {
    MOVER_COLORS[i % MOVER_COLORS.len()]
}

/// The paths the movers walk, to draw in their colours: the path cells in order, a loop closed
/// back to its first cell.
pub(super) fn mover_paths(movers: &Movers) -> Vec<StyledPath> {
    movers
        .movers()
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let mut cells = m.path().to_vec();
            if m.mode() == Mode::Loop && cells.len() > 1 {
                cells.push(cells[0]);
            }
            StyledPath { cells, color: mover_color(i), style: Style::Solid }
        })
        .collect()
}

/// [`super::render`] with the movers: each mover's path as a line in its colour under the
/// robot `paths`, and its cell at t = 0 as a filled square in its colour.
pub fn render_with_movers(
    grid: &Grid,
    movers: &Movers,
    start: Option<Pos>,
    goal: Option<Pos>,
    paths: &[StyledPath],
    scale: u32,
) -> RgbImage {
    let s = fit_scale(grid, scale);
    let (w, h) = ((grid.width() as u32 * s).max(1), (grid.height() as u32 * s).max(1));
    let mut img = RgbImage::from_pixel(w, h, Rgb(FREE));
    draw_into(&mut img, |area| draw_map(area, grid, Some(movers), start, goal, paths, s as i32));
    img
}

/// Legend entries naming the movers: "mover 1 (bounce, period 24)", in their colours.
pub fn mover_legend(movers: &Movers) -> Vec<(String, Color, Style)> {
    movers
        .movers()
        .iter()
        .enumerate()
        .map(|(i, m)| (format!("mover {} ({}, period {})", i + 1, m.mode().name(), m.period()), mover_color(i), Style::Solid))
        .collect()
}

/// Fill cell `p` of a frame at `s` pixels per cell, leaving `inset` pixels of the cell on each
/// side, with exact pixel writes (no blending, so the GIF palette holds the colour exactly).
fn fill_cell(img: &mut RgbImage, p: Pos, s: u32, inset: u32, c: Color) {
    let (x0, y0) = (p.x * s + inset, p.y * s + inset);
    for y in y0..(p.y + 1) * s - inset {
        for x in x0..(p.x + 1) * s - inset {
            img.put_pixel(x, y, Rgb(c));
        }
    }
}

/// One frame per step of `robot` (its cell at t = 0, 1, ...; a stay repeats the cell): frame t
/// shows the map, the start (the robot's first cell) and `goal`, the trail robot\[0..=t\], the
/// movers at step t (filled squares in their colours) and the robot at t (a square in
/// [`ROBOT`]). `scale` pixels per cell, lowered so no side exceeds [`MAX_GIF_SIDE`]. An empty
/// `robot` gives one frame of the map and the movers at t = 0. Frames are `[robot.len()]`, each
/// W * s by H * s pixels.
pub fn frames(grid: &Grid, movers: Option<&Movers>, robot: &[Pos], goal: Option<Pos>, scale: u32) -> Vec<RgbImage> {
    let longest = grid.width().max(grid.height()).max(1) as u32;
    let s = fit_scale(grid, scale.min((MAX_GIF_SIDE / longest).max(1)));
    let base = super::render(grid, None, None, &[], s);
    let marker = (s / 6).max(1);
    let body = if s >= 4 { (s / 8).max(1) } else { 0 };
    let width = super::path_width(s);
    let centre = |p: &Pos| ((p.x * s + s / 2) as i32, (p.y * s + s / 2) as i32);
    (0..robot.len().max(1))
        .map(|t| {
            let mut img = base.clone();
            if t > 0 {
                let trail: Vec<(i32, i32)> = robot[..=t].iter().map(centre).collect();
                draw_into(&mut img, |area| stroke(area, &trail, TRAIL, width, Style::Solid, 0.0, 0.0));
            }
            if let Some(&p) = robot.first() {
                fill_cell(&mut img, p, s, marker, START);
            }
            if let Some(g) = goal {
                fill_cell(&mut img, g, s, marker, GOAL);
            }
            if let Some(m) = movers {
                for (i, p) in m.positions(t as u32).into_iter().enumerate() {
                    fill_cell(&mut img, p, s, body, mover_color(i));
                }
            }
            if let Some(&p) = robot.get(t) {
                fill_cell(&mut img, p, s, body + marker / 2, ROBOT);
            }
            img
        })
        .collect()
}

/// Write `frames` as an animated GIF that loops forever, `delay_ms` per frame (GIF keeps 10 ms
/// steps) and the last frame held four times as long, atomically (temp file + rename). Frames
/// with at most 256 colours (those of [`frames`]) keep their colours exactly.
pub fn save_gif(frames: &[RgbImage], delay_ms: u32, path: &Path) -> Result<(), image::ImageError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".{}.tmp.gif", std::process::id()));
    let tmp = std::path::PathBuf::from(tmp);
    let write = || -> Result<(), image::ImageError> {
        let file = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        let mut enc = GifEncoder::new_with_speed(file, 10);
        enc.set_repeat(Repeat::Infinite)?;
        let last = frames.len().saturating_sub(1);
        enc.encode_frames(frames.iter().enumerate().map(|(i, f)| {
            let ms = if i == last { delay_ms.saturating_mul(4) } else { delay_ms };
            Frame::from_parts(image::DynamicImage::ImageRgb8(f.clone()).into_rgba8(), 0, 0, Delay::from_numer_denom_ms(ms, 1))
        }))
    };
    match write() {
        Ok(()) => std::fs::rename(&tmp, path).map_err(image::ImageError::IoError),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::Mover;
    use image::codecs::gif::GifDecoder;
    use image::AnimationDecoder;

    fn cells(v: &[(u32, u32)]) -> Vec<Pos> {
        v.iter().map(|&(x, y)| Pos::new(x, y)).collect()
    }

    fn two_movers(g: &Grid) -> Movers {
        let a = Mover::new(g, Mode::Bounce, 0, cells(&[(1, 4), (2, 4), (3, 4), (4, 4)])).unwrap();
        let b = Mover::new(g, Mode::Loop, 1, cells(&[(6, 0), (7, 0), (7, 1), (6, 1)])).unwrap();
        Movers::new(vec![a, b]).unwrap()
    }

    #[test]
    fn gif_has_one_frame_per_step_with_the_movers_where_they_are() {
        let mut g = Grid::new(8, 6);
        g.set_blocked(Pos::new(4, 2), true);
        let movers = two_movers(&g);
        let robot = cells(&[(0, 0), (1, 0), (2, 1), (3, 1), (3, 1), (4, 1)]);
        let goal = Pos::new(5, 1);
        let dir = std::env::temp_dir().join(format!("gridnav-gif-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("walk.gif");
        let fr = frames(&g, Some(&movers), &robot, Some(goal), 20);
        save_gif(&fr, 120, &file).unwrap();
        let dec = GifDecoder::new(std::io::BufReader::new(std::fs::File::open(&file).unwrap())).unwrap();
        let got = dec.into_frames().collect_frames().unwrap();
        assert_eq!(got.len(), robot.len());
        let px = |t: usize, p: Pos| got[t].buffer().get_pixel(p.x * 20 + 10, p.y * 20 + 10).0;
        for (t, f) in got.iter().enumerate() {
            assert_eq!(f.buffer().dimensions(), (160, 120));
            let ms = f.delay().numer_denom_ms();
            assert_eq!(ms.0 / ms.1, if t == robot.len() - 1 { 480 } else { 120 });
            // every mover at its own cell of step t, in its colour, exactly
            for (i, m) in movers.movers().iter().enumerate() {
                assert_eq!(px(t, m.position(t as u32))[..3], mover_color(i), "mover {i} at t = {t}");
            }
            assert_eq!(px(t, robot[t])[..3], ROBOT, "robot at t = {t}");
            assert_eq!(px(t, goal)[..3], GOAL);
            assert_eq!(px(t, Pos::new(4, 2))[..3], [0, 0, 0]);
        }
        // the bounce goes (1,4) (2,4) (3,4) (4,4) (3,4) (2,4): at t = 3 its first cell is empty
        // again, and the loop's t = 0 cell (7, 0) is free at t = 1 (it went on to (7, 1))
        assert_eq!(px(3, Pos::new(1, 4))[..3], [255, 255, 255]);
        assert_eq!(px(1, Pos::new(7, 0))[..3], [255, 255, 255]);
        // the trail: at t = 2 the centre between (0,0) and (1,0) is blue, at t = 0 it is not
        let trail = |t: usize| got[t].buffer().get_pixel(20, 10).0;
        assert_eq!((trail(0)[..3] == TRAIL, trail(2)[..3] == TRAIL), (false, true));
        // no movers, no robot cells: one frame of the map
        assert_eq!(frames(&g, None, &[], None, 20).len(), 1);
        // frames of a big map are scaled down
        assert_eq!(frames(&Grid::new(200, 100), None, &cells(&[(0, 0)]), None, 24)[0].dimensions(), (1000, 500));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn render_draws_each_movers_path_and_its_first_cell() {
        let mut g = Grid::new(8, 6);
        g.set_blocked(Pos::new(4, 2), true);
        let movers = two_movers(&g);
        let plain = super::super::render(&g, Some(Pos::new(0, 0)), Some(Pos::new(7, 5)), &[], 20);
        let img = render_with_movers(&g, &movers, Some(Pos::new(0, 0)), Some(Pos::new(7, 5)), &[], 20);
        assert_eq!(img.dimensions(), plain.dimensions());
        assert_ne!(img, plain);
        let px = |x: u32, y: u32| img.get_pixel(x, y).0;
        // the t = 0 cells: the bounce's (1, 4), the loop's entry 1 (7, 0)
        assert_eq!(px(30, 90), mover_color(0));
        assert_eq!(px(150, 10), mover_color(1));
        // the paths: halfway between (2,4) and (3,4); the loop's closing step (6,1) -> (6,0)
        assert_eq!(px(60, 90), mover_color(0));
        assert_eq!(px(130, 20), mover_color(1));
        // the rest of the map is as without movers
        assert_eq!((px(10, 10), plain.get_pixel(10, 10).0), (START, START));
        assert_eq!(img.get_pixel(90, 50), plain.get_pixel(90, 50));
        let legend = mover_legend(&movers);
        assert_eq!(legend[0].0, "mover 1 (bounce, period 6)");
        assert_eq!(legend[1], ("mover 2 (loop, period 4)".to_string(), mover_color(1), Style::Solid));
    }
}
