//! Legends shared by map figures and line plots: per entry a short line sample in the entry's
//! colour and style (over a band patch for a series with a band) and its name; entries side by
//! side, wrapping into rows no wider than the room given, so a legend never runs off its image.

use super::{rgb, stroke, text, text_width, Area, Color, Drawn, Style, INK};
use plotters::prelude::Rectangle;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::Color as _;

/// Opacity of a band (mean +- std) and of its legend patch.
pub(crate) const BAND_ALPHA: f64 = 0.22;

/// One legend entry.
pub(crate) struct Entry<'a> {
    pub name: &'a str,
    pub color: Color,
    pub style: Style,
    /// Whether to draw a band patch behind the line sample.
    pub band: bool,
}

/// Where each entry of a legend goes.
pub(crate) struct Layout {
    /// Top-left corner of each entry's row cell, relative to the legend's top-left corner.
    pub spots: Vec<(i32, i32)>,
    /// Size of the whole legend in pixels.
    pub width: u32,
    pub height: u32,
}

/// Length of a line sample at font size `px`.
fn sample_len(px: f64) -> f64 {
    2.2 * px
}

fn row_height(px: f64) -> f64 {
    1.5 * px
}

/// Entries left to right at font size `px`, starting a new row where the next entry would
/// pass `max_width`; an entry wider than `max_width` gets a row of its own (so `max_width` 0
/// gives one entry per row and the width of the widest).
pub(crate) fn layout(entries: &[Entry], max_width: u32, px: f64) -> Layout {
    let (gap, spacing) = (0.4 * px, 1.2 * px);
    let (mut x, mut y, mut width) = (0.0f64, 0.0f64, 0.0f64);
    let mut spots = Vec::with_capacity(entries.len());
    for e in entries {
        let w = sample_len(px) + gap + text_width(e.name, px) as f64;
        if x > 0.0 && x + w > max_width as f64 {
            x = 0.0;
            y += row_height(px);
        }
        spots.push((x.round() as i32, y.round() as i32));
        width = width.max(x + w);
        x += w + spacing;
    }
    let height = if entries.is_empty() { 0.0 } else { y + row_height(px) };
    Layout { spots, width: width.ceil() as u32, height: height.ceil() as u32 }
}

/// Draw `entries` as laid out by [`layout`] with its top-left corner at `origin`, line
/// samples `line_width` pixels thick.
pub(crate) fn draw(area: &Area, entries: &[Entry], lay: &Layout, origin: (i32, i32), px: f64, line_width: u32) -> Drawn<()> {
    let sample = sample_len(px).round() as i32;
    let label = text(px, INK).pos(Pos::new(HPos::Left, VPos::Top));
    for (e, &(dx, dy)) in entries.iter().zip(&lay.spots) {
        let x = origin.0 + dx;
        let mid = origin.1 + dy + (row_height(px) / 2.0).round() as i32;
        if e.band {
            let half = (0.4 * px).round() as i32;
            area.draw(&Rectangle::new([(x, mid - half), (x + sample, mid + half)], rgb(e.color).mix(BAND_ALPHA).filled()))?;
        }
        stroke(area, &[(x, mid), (x + sample, mid)], e.color, line_width, e.style, 0.55 * px, 0.35 * px)?;
        // plotters' ab_glyph text puts the baseline half a size below a top-anchored point;
        // this offset centres lower-case and capital letters on the sample line
        let y = mid - (0.22 * px).round() as i32;
        area.draw_text(e.name, &label, (x + sample + (0.4 * px).round() as i32, y))?;
    }
    Ok(())
}
