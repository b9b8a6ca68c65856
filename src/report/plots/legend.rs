//! Legend strips, drawn outside the plotting area so that they never cover data: rows of
//! glyph + label centred in the strip, wrapped to its width.

use super::{s, Area, DrawResult, FONT, LEGEND_SIZE};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

#[derive(Clone, Copy)]
pub(super) enum Glyph {
    Line(RGBColor, u32),
    Dashed(RGBColor, u32),
    Fill(RGBAColor, RGBColor),
    Dot(RGBColor),
    Circle(RGBColor),
    Triangle(RGBColor),
    Square(RGBColor),
    Cross(RGBColor),
}

pub(super) struct Entry {
    glyph: Glyph,
    label: String,
}

pub(super) fn entry(glyph: Glyph, label: impl Into<String>) -> Entry {
    Entry {
        glyph,
        label: label.into(),
    }
}

const GLYPH_W: i32 = 30;
const GLYPH_GAP: i32 = 7;
const ITEM_GAP: i32 = 26;
pub(super) const LEGEND_ROW_H: i32 = 24;
const LEGEND_PAD: i32 = 6;

/// Rows of `(entry index, item width)` fitting `width` pixels.
fn legend_rows(entries: &[Entry], width: u32) -> Result<Vec<Vec<(usize, i32)>>, String> {
    let font = (FONT, LEGEND_SIZE).into_font();
    let max_w = width as i32 - 2 * LEGEND_PAD;
    let mut rows: Vec<Vec<(usize, i32)>> = Vec::new();
    let mut row_w = 0;
    for (i, e) in entries.iter().enumerate() {
        let (tw, _) = font.box_size(&e.label).map_err(s)?;
        let w = GLYPH_W + GLYPH_GAP + tw as i32;
        let needed = if row_w == 0 { w } else { row_w + ITEM_GAP + w };
        match rows.last_mut() {
            Some(row) if needed <= max_w => {
                row.push((i, w));
                row_w = needed;
            }
            _ => {
                rows.push(vec![(i, w)]);
                row_w = w;
            }
        }
    }
    Ok(rows)
}

/// Height in pixels of the legend strip for `entries` at `width`.
pub(super) fn legend_height(entries: &[Entry], width: u32) -> Result<u32, String> {
    let rows = legend_rows(entries, width)?;
    Ok(if rows.is_empty() {
        0
    } else {
        (rows.len() as i32 * LEGEND_ROW_H + 2 * LEGEND_PAD) as u32
    })
}

/// Draw `entries` centred in rows on `area`.
pub(super) fn draw_legend(area: &Area, entries: &[Entry]) -> DrawResult {
    let (w, _) = area.dim_in_pixel();
    let rows = legend_rows(entries, w)?;
    let text_style = TextStyle::from((FONT, LEGEND_SIZE).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Center));
    for (r, row) in rows.iter().enumerate() {
        let row_w: i32 =
            row.iter().map(|(_, iw)| iw).sum::<i32>() + ITEM_GAP * (row.len() as i32 - 1);
        let mut x = ((w as i32 - row_w) / 2).max(LEGEND_PAD);
        let cy = LEGEND_PAD + r as i32 * LEGEND_ROW_H + LEGEND_ROW_H / 2;
        for &(i, iw) in row {
            let e = &entries[i];
            draw_glyph(area, e.glyph, x, cy)?;
            area.draw(&Text::new(
                e.label.as_str(),
                (x + GLYPH_W + GLYPH_GAP, cy),
                text_style.clone(),
            ))
            .map_err(s)?;
            x += iw + ITEM_GAP;
        }
    }
    Ok(())
}

fn draw_glyph(area: &Area, glyph: Glyph, x: i32, cy: i32) -> DrawResult {
    let mid = (x + GLYPH_W / 2, cy);
    match glyph {
        Glyph::Line(c, w) => area.draw(&PathElement::new(
            vec![(x, cy), (x + GLYPH_W, cy)],
            c.stroke_width(w),
        )),
        Glyph::Dashed(c, w) => {
            for k in 0..3 {
                let x0 = x + k * 12;
                area.draw(&PathElement::new(
                    vec![(x0, cy), (x0 + 7, cy)],
                    c.stroke_width(w),
                ))
                .map_err(s)?;
            }
            Ok(())
        }
        Glyph::Fill(fill, edge) => {
            area.draw(&Rectangle::new(
                [(x, cy - 7), (x + GLYPH_W, cy + 7)],
                fill.filled(),
            ))
            .map_err(s)?;
            area.draw(&Rectangle::new(
                [(x, cy - 7), (x + GLYPH_W, cy + 7)],
                edge.stroke_width(1),
            ))
        }
        Glyph::Dot(c) => area.draw(&Circle::new(mid, 2, c.filled())),
        Glyph::Circle(c) => area.draw(&Circle::new(mid, 6, c.stroke_width(2))),
        Glyph::Triangle(c) => area.draw(&TriangleMarker::new(mid, 7, c.filled())),
        Glyph::Square(c) => area.draw(&Rectangle::new(
            [(mid.0 - 5, cy - 5), (mid.0 + 5, cy + 5)],
            c.stroke_width(2),
        )),
        Glyph::Cross(c) => area.draw(&Cross::new(mid, 5, c.stroke_width(2))),
    }
    .map_err(s)
}
