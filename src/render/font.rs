//! A small built-in bitmap font: 5x7 glyphs (caps height 7 rows, lowercase x-height 5 rows)
//! with up to 2 descender rows below the baseline, drawn at an integer pixel scale.
//!
//! Each glyph in [`GLYPHS`] is a string of rows separated by spaces, `#` = ink, `.` = blank;
//! rows 0..7 sit on the caps box (row 6 is the baseline row), rows 7 and 8 (optional) are
//! descenders (g, j, p, q, y, comma, semicolon, underscore). Every glyph advances
//! [`ADVANCE`] columns (5 ink + 1 spacing). Characters without a glyph draw as a box.

use super::Color;
use image::{Rgb, RgbImage};

/// Glyph ink width in font pixels.
pub const GLYPH_W: u32 = 5;
/// Caps height in font pixels (rows above and including the baseline row).
pub const GLYPH_H: u32 = 7;
/// Descender rows below the baseline.
pub const DESCENT: u32 = 2;
/// Horizontal advance per character in font pixels (glyph + 1 column of spacing).
pub const ADVANCE: u32 = 6;

/// Glyph used for characters missing from [`GLYPHS`].
const UNKNOWN: &str = "##### #...# #...# #...# #...# #...# #####";

#[rustfmt::skip]
const GLYPHS: &[(char, &str)] = &[
    (' ', "..... ..... ..... ..... ..... ..... ....."),
    ('0', ".###. #...# #..## #.#.# ##..# #...# .###."),
    ('1', "..#.. .##.. ..#.. ..#.. ..#.. ..#.. .###."),
    ('2', ".###. #...# ....# ...#. ..#.. .#... #####"),
    ('3', "##### ...#. ..#.. ...#. ....# #...# .###."),
    ('4', "...#. ..##. .#.#. #..#. ##### ...#. ...#."),
    ('5', "##### #.... ####. ....# ....# #...# .###."),
    ('6', "..##. .#... #.... ####. #...# #...# .###."),
    ('7', "##### ....# ...#. ..#.. .#... .#... .#..."),
    ('8', ".###. #...# #...# .###. #...# #...# .###."),
    ('9', ".###. #...# #...# .#### ....# ...#. .##.."),
    ('A', ".###. #...# #...# ##### #...# #...# #...#"),
    ('B', "####. #...# #...# ####. #...# #...# ####."),
    ('C', ".###. #...# #.... #.... #.... #...# .###."),
    ('D', "###.. #..#. #...# #...# #...# #..#. ###.."),
    ('E', "##### #.... #.... ####. #.... #.... #####"),
    ('F', "##### #.... #.... ####. #.... #.... #...."),
    ('G', ".###. #...# #.... #.### #...# #...# .####"),
    ('H', "#...# #...# #...# ##### #...# #...# #...#"),
    ('I', ".###. ..#.. ..#.. ..#.. ..#.. ..#.. .###."),
    ('J', "..### ...#. ...#. ...#. ...#. #..#. .##.."),
    ('K', "#...# #..#. #.#.. ##... #.#.. #..#. #...#"),
    ('L', "#.... #.... #.... #.... #.... #.... #####"),
    ('M', "#...# ##.## #.#.# #.#.# #...# #...# #...#"),
    ('N', "#...# #...# ##..# #.#.# #..## #...# #...#"),
    ('O', ".###. #...# #...# #...# #...# #...# .###."),
    ('P', "####. #...# #...# ####. #.... #.... #...."),
    ('Q', ".###. #...# #...# #...# #.#.# #..#. .##.#"),
    ('R', "####. #...# #...# ####. #.#.. #..#. #...#"),
    ('S', ".#### #.... #.... .###. ....# ....# ####."),
    ('T', "##### ..#.. ..#.. ..#.. ..#.. ..#.. ..#.."),
    ('U', "#...# #...# #...# #...# #...# #...# .###."),
    ('V', "#...# #...# #...# #...# #...# .#.#. ..#.."),
    ('W', "#...# #...# #...# #.#.# #.#.# #.#.# .#.#."),
    ('X', "#...# #...# .#.#. ..#.. .#.#. #...# #...#"),
    ('Y', "#...# #...# .#.#. ..#.. ..#.. ..#.. ..#.."),
    ('Z', "##### ....# ...#. ..#.. .#... #.... #####"),
    ('a', "..... ..... .###. ....# .#### #...# .####"),
    ('b', "#.... #.... #.##. ##..# #...# #...# ####."),
    ('c', "..... ..... .###. #.... #.... #...# .###."),
    ('d', "....# ....# .##.# #..## #...# #...# .####"),
    ('e', "..... ..... .###. #...# ##### #.... .###."),
    ('f', "..##. .#..# .#... ###.. .#... .#... .#..."),
    ('g', "..... ..... .#### #...# #...# #...# .#### ....# .###."),
    ('h', "#.... #.... #.##. ##..# #...# #...# #...#"),
    ('i', "..#.. ..... .##.. ..#.. ..#.. ..#.. .###."),
    ('j', "...#. ..... ..##. ...#. ...#. ...#. ...#. #..#. .##.."),
    ('k', "#.... #.... #..#. #.#.. ##... #.#.. #..#."),
    ('l', ".##.. ..#.. ..#.. ..#.. ..#.. ..#.. .###."),
    ('m', "..... ..... ##.#. #.#.# #.#.# #...# #...#"),
    ('n', "..... ..... #.##. ##..# #...# #...# #...#"),
    ('o', "..... ..... .###. #...# #...# #...# .###."),
    ('p', "..... ..... ####. #...# #...# #...# ####. #.... #...."),
    ('q', "..... ..... .#### #...# #...# #...# .#### ....# ....#"),
    ('r', "..... ..... #.##. ##..# #.... #.... #...."),
    ('s', "..... ..... .#### #.... .###. ....# ####."),
    ('t', ".#... .#... ###.. .#... .#... .#..# ..##."),
    ('u', "..... ..... #...# #...# #...# #..## .##.#"),
    ('v', "..... ..... #...# #...# #...# .#.#. ..#.."),
    ('w', "..... ..... #...# #...# #.#.# #.#.# .#.#."),
    ('x', "..... ..... #...# .#.#. ..#.. .#.#. #...#"),
    ('y', "..... ..... #...# #...# #...# #...# .#### ....# .###."),
    ('z', "..... ..... ##### ...#. ..#.. .#... #####"),
    ('.', "..... ..... ..... ..... ..... .##.. .##.."),
    (',', "..... ..... ..... ..... ..... .##.. .##.. ..#.. .#..."),
    ('-', "..... ..... ..... .#### ..... ..... ....."),
    ('+', "..... ..#.. ..#.. ##### ..#.. ..#.. ....."),
    ('_', "..... ..... ..... ..... ..... ..... ..... #####"),
    (':', "..... .##.. .##.. ..... .##.. .##.. ....."),
    (';', "..... .##.. .##.. ..... ..... .##.. .##.. ..#.. .#..."),
    ('/', "..... ....# ...#. ..#.. .#... #.... ....."),
    ('\\', "..... #.... .#... ..#.. ...#. ....# ....."),
    ('(', "...#. ..#.. .#... .#... .#... ..#.. ...#."),
    (')', ".#... ..#.. ...#. ...#. ...#. ..#.. .#..."),
    ('[', ".###. .#... .#... .#... .#... .#... .###."),
    (']', ".###. ...#. ...#. ...#. ...#. ...#. .###."),
    ('%', "##... ##..# ...#. ..#.. .#... #..## ...##"),
    ('=', "..... ..... ##### ..... ##### ..... ....."),
    ('*', "..... ..#.. #.#.# .###. #.#.# ..#.. ....."),
    ('#', ".#.#. .#.#. ##### .#.#. ##### .#.#. .#.#."),
    ('<', "...#. ..#.. .#... #.... .#... ..#.. ...#."),
    ('>', ".#... ..#.. ...#. ....# ...#. ..#.. .#..."),
    ('\'', "..#.. ..#.. .#... ..... ..... ..... ....."),
    ('"', ".#.#. .#.#. .#.#. ..... ..... ..... ....."),
    ('!', "..#.. ..#.. ..#.. ..#.. ..#.. ..... ..#.."),
    ('?', ".###. #...# ....# ...#. ..#.. ..... ..#.."),
    ('|', "..#.. ..#.. ..#.. ..#.. ..#.. ..#.. ..#.."),
    ('&', ".##.. #..#. #.#.. .#... #.#.# #..#. .##.#"),
    ('~', "..... ..... .#... #.#.# ...#. ..... ....."),
    ('±', "..#.. ..#.. ##### ..#.. ..#.. ..... #####"),
];

fn glyph(c: char) -> &'static str {
    GLYPHS.iter().find(|g| g.0 == c).map_or(UNKNOWN, |g| g.1)
}

/// Whether `c` has its own glyph (otherwise it draws as a box).
pub fn has_glyph(c: char) -> bool {
    GLYPHS.iter().any(|g| g.0 == c)
}

/// Width in pixels of `text` at `scale`: character count * [`ADVANCE`] * scale (the last
/// character's spacing column included).
pub fn text_width(text: &str, scale: u32) -> u32 {
    text.chars().count() as u32 * ADVANCE * scale
}

/// Caps height in pixels at `scale` ([`GLYPH_H`] * scale); descenders reach
/// [`DESCENT`] * scale further down.
pub fn text_height(scale: u32) -> u32 {
    GLYPH_H * scale
}

/// Calls `f(col, row)` for every ink pixel of `text` in unscaled font pixels, `col` counted
/// from the left edge of the first glyph, `row` from the top of the caps box.
fn for_each_ink(text: &str, mut f: impl FnMut(u32, u32)) {
    for (i, c) in text.chars().enumerate() {
        for (row, bits) in glyph(c).split(' ').enumerate() {
            for (col, b) in bits.bytes().enumerate() {
                if b == b'#' {
                    f(i as u32 * ADVANCE + col as u32, row as u32);
                }
            }
        }
    }
}

fn put_block(img: &mut RgbImage, x: i64, y: i64, s: u32, color: Color) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    for py in y.max(0)..(y + s as i64).min(h) {
        for px in x.max(0)..(x + s as i64).min(w) {
            img.put_pixel(px as u32, py as u32, Rgb(color));
        }
    }
}

/// Draw `text` with the top-left corner of its caps box at (`x`, `y`), each font pixel a
/// `scale` x `scale` block (scale 0 is taken as 1). Pixels outside the image are clipped.
pub fn draw_text(img: &mut RgbImage, x: i32, y: i32, text: &str, color: Color, scale: u32) {
    let s = scale.max(1);
    for_each_ink(text, |col, row| {
        put_block(img, x as i64 + (col * s) as i64, y as i64 + (row * s) as i64, s, color);
    });
}

/// Draw `text` rotated 90 degrees counter-clockwise (reading bottom to top, as a y-axis
/// label). Its box has its top-left corner at (`x`, `y`), is
/// `(GLYPH_H + DESCENT) * scale` wide and `text_width(text, scale)` tall; the glyph tops
/// face the left edge of the box.
pub fn draw_text_up(img: &mut RgbImage, x: i32, y: i32, text: &str, color: Color, scale: u32) {
    let s = scale.max(1);
    let len = text_width(text, 1);
    for_each_ink(text, |col, row| {
        put_block(img, x as i64 + (row * s) as i64, y as i64 + ((len - 1 - col) * s) as i64, s, color);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    const BLACK: Color = [0, 0, 0];

    fn ink(img: &RgbImage) -> Vec<(u32, u32)> {
        img.enumerate_pixels().filter(|p| p.2 .0 == BLACK).map(|p| (p.0, p.1)).collect()
    }

    #[test]
    fn every_glyph_is_well_formed_and_required_chars_exist() {
        for &(c, g) in GLYPHS {
            let rows: Vec<&str> = g.split(' ').collect();
            assert!((7..=9).contains(&rows.len()), "{c:?} has {} rows", rows.len());
            for r in rows {
                assert!(r.len() == 5 && r.bytes().all(|b| b == b'#' || b == b'.'), "{c:?} row {r:?}");
            }
        }
        let required = "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz .,-+_:/()%=*#<>[]'\"";
        for c in required.chars() {
            assert!(has_glyph(c), "missing {c:?}");
        }
        // distinct shapes for all letters and digits
        let alnum: Vec<&str> = required.chars().filter(|c| c.is_alphanumeric()).map(glyph).collect();
        for i in 0..alnum.len() {
            for j in 0..i {
                assert_ne!(alnum[i], alnum[j], "glyphs {i} and {j} are identical");
            }
        }
        assert!(!has_glyph('@'));
    }

    #[test]
    fn width_is_count_times_advance() {
        assert_eq!(text_width("", 3), 0);
        assert_eq!(text_width("Loss", 1), 4 * ADVANCE);
        assert_eq!(text_width("GRU-DDQN 1.5", 2), 12 * ADVANCE * 2);
        assert_eq!(text_width("±", 1), ADVANCE); // counted by chars, not bytes
        assert_eq!(text_height(3), 21);
    }

    #[test]
    fn scaled_glyph_pixels_land_in_blocks() {
        // 'L' = left column plus bottom row; at scale 2 from (3, 4)
        let mut img = RgbImage::from_pixel(30, 30, Rgb([255, 255, 255]));
        draw_text(&mut img, 3, 4, "L", BLACK, 2);
        let px = ink(&img);
        assert_eq!(px.len(), (7 + 4) * 4); // 11 ink font pixels of 2x2
        assert!(px.iter().all(|&(x, y)| (3..13).contains(&x) && (4..18).contains(&y)));
        assert_eq!(img.get_pixel(3, 4).0, BLACK); // top of the stem
        assert_eq!(img.get_pixel(12, 17).0, BLACK); // right end of the foot
        assert_eq!(img.get_pixel(12, 4).0, [255, 255, 255]);
        // unknown char draws the box outline: 5 + 5 + 2 * 5 = 20 font pixels
        let mut img = RgbImage::from_pixel(10, 10, Rgb([255, 255, 255]));
        draw_text(&mut img, 0, 0, "@", BLACK, 1);
        assert_eq!(ink(&img).len(), 20);
    }

    #[test]
    fn clipping_and_rotation() {
        let mut img = RgbImage::from_pixel(8, 8, Rgb([255, 255, 255]));
        draw_text(&mut img, -3, -3, "Hello, world", BLACK, 2); // clipped, no panic
        draw_text(&mut img, 100, 100, "x", BLACK, 1);
        // rotated 'L': the stem runs along the bottom... of the box: stem (col 0) becomes the
        // bottom row, foot (row 6) becomes the right column
        let mut img = RgbImage::from_pixel(20, 20, Rgb([255, 255, 255]));
        draw_text_up(&mut img, 0, 0, "L", BLACK, 1);
        let px = ink(&img);
        assert_eq!(px.len(), 11);
        assert!(px.iter().all(|&(x, y)| x < GLYPH_H && y < ADVANCE));
        for row in 0..7 {
            assert_eq!(img.get_pixel(row, ADVANCE - 1).0, BLACK); // stem along the bottom
        }
        for col in 0..5 {
            assert_eq!(img.get_pixel(6, ADVANCE - 1 - col).0, BLACK); // foot on the right
        }
    }
}
