//! Figure "image plane" ([`super::image_plane`]): feature trajectories in pixels, paper Fig. 6
//! (and Fig. 7) style, over the swept FoV region — the union of the FoV ellipses (42) along
//! the centroid segment (38) — filled in translucent orange, with the initial and target
//! ellipses dashed and the image border in black. Square pixels, 1000 px wide; the height
//! follows the view.

use super::axes::tick_formatter;
use super::legend::{draw_legend, entry, legend_height, Entry, Glyph};
use super::{
    ellipse_ok, ensure_font, ok, plot_err, render, s, titled, Area, DrawResult, C_BLUE, C_GRID,
    C_ORANGE_EDGE, C_OTHER_PHASE, C_RED, C_TARGET, DESC_SIZE, FONT, SWEPT_FILL, TICK_SIZE,
    TITLE_SIZE, TOP_MARGIN,
};
use crate::camera::Intrinsics;
use crate::fov::PixelEllipse;
use crate::report::clip::Rect;
use crate::report::ReportError;
use crate::trace::FeatureTrack;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

/// Feature trajectories in the image plane (paper Figs. 6–7), pixel coordinates with `u` to
/// the right and `v` down, square pixels, 1000 px wide.
///
/// The image rectangle `[0, width] × [0, height]` is drawn as a black border with some padding
/// around it (features may leave the image; the view is limited to one image size beyond each
/// side). The union of `swept` is filled in semi-transparent light orange; `initial` is
/// outlined dashed orange and `target` dashed green. Each track is a polyline, red in phase 1
/// and blue in phase 2, with a cross at its first point and a square at its target pixel.
/// Errors if there is nothing to draw (no finite track point and no ellipse).
pub fn image_plane(
    path: &Path,
    k: &Intrinsics,
    tracks: &[FeatureTrack],
    swept: &[PixelEllipse],
    initial: Option<PixelEllipse>,
    target: Option<PixelEllipse>,
    title: &str,
) -> Result<(), ReportError> {
    if k.width == 0 || k.height == 0 {
        return Err(plot_err(
            path,
            format!("image size {}×{} is empty", k.width, k.height),
        ));
    }
    let any_point = tracks
        .iter()
        .any(|t| t.points.iter().any(|p| ok(p.0) && ok(p.1)));
    let any_ellipse = swept
        .iter()
        .chain(initial.iter())
        .chain(target.iter())
        .any(ellipse_ok);
    if !any_point && !any_ellipse {
        return Err(plot_err(
            path,
            "no feature track point and no ellipse to plot",
        ));
    }
    ensure_font().map_err(|m| plot_err(path, m))?;
    let entries = image_entries(k, tracks, swept, initial, target);
    let legend_h = legend_height(&entries, IMG_PNG_W).map_err(|m| plot_err(path, m))?;
    let title_h = if title.trim().is_empty() {
        0
    } else {
        // As `DrawingArea::titled` lays it out: the text plus min(h/2, 5) px above and below.
        let (_, th) = (FONT, TITLE_SIZE)
            .into_font()
            .box_size(title)
            .map_err(|e| plot_err(path, e))?;
        th + 2 * (th / 2).min(5)
    };
    let layout = ImageLayout::new(k, tracks, swept, initial, target, title_h + legend_h);
    render(path, layout.png_size, |root| {
        draw_image_plane(
            root, &layout, &entries, k, tracks, swept, initial, target, title,
        )
    })
}

const IMG_PNG_W: u32 = 1000;
const IMG_Y_AREA: u32 = 75;
const IMG_X_AREA: u32 = 55;
const IMG_MARGIN: u32 = 12;

/// The view rectangle and PNG size of an image-plane plot (square pixels).
struct ImageLayout {
    view: Rect,
    png_size: (u32, u32),
    plot_w: u32,
    plot_h: u32,
}

impl ImageLayout {
    fn new(
        k: &Intrinsics,
        tracks: &[FeatureTrack],
        swept: &[PixelEllipse],
        initial: Option<PixelEllipse>,
        target: Option<PixelEllipse>,
        extra_h: u32,
    ) -> Self {
        let (w, h) = (f64::from(k.width), f64::from(k.height));
        let mut r = Rect {
            x0: 0.0,
            x1: w,
            y0: 0.0,
            y1: h,
        };
        let mut grow = |u: f64, v: f64| {
            if ok(u) && ok(v) {
                r.x0 = r.x0.min(u);
                r.x1 = r.x1.max(u);
                r.y0 = r.y0.min(v);
                r.y1 = r.y1.max(v);
            }
        };
        for t in tracks {
            for p in &t.points {
                grow(p.0, p.1);
            }
            if let Some(p) = t.target {
                grow(p.0, p.1);
            }
        }
        for e in swept
            .iter()
            .chain(initial.iter())
            .chain(target.iter())
            .filter(|e| ellipse_ok(e))
        {
            grow(e.u - e.ru, e.v - e.rv);
            grow(e.u + e.ru, e.v + e.rv);
        }
        // Never more than one image size beyond each side: far-away points are clipped.
        let limit = Rect {
            x0: -w,
            x1: 2.0 * w,
            y0: -h,
            y1: 2.0 * h,
        };
        let pad = 0.04 * w.max(h);
        let view = Rect {
            x0: r.x0.max(limit.x0) - pad,
            x1: r.x1.min(limit.x1) + pad,
            y0: r.y0.max(limit.y0) - pad,
            y1: r.y1.min(limit.y1) + pad,
        };
        let (vw, vh) = (view.x1 - view.x0, view.y1 - view.y0);
        // Plotting area: full width unless the view is very tall.
        let max_plot_w = f64::from(IMG_PNG_W - IMG_Y_AREA - 2 * IMG_MARGIN - 20);
        let max_plot_h = 1100.0;
        let scale = (max_plot_w / vw).min(max_plot_h / vh);
        let plot_w = (vw * scale).round().max(1.0) as u32;
        let plot_h = (vh * scale).round().max(1.0) as u32;
        let png_h = TOP_MARGIN + extra_h + plot_h + IMG_X_AREA + 2 * IMG_MARGIN + 4;
        ImageLayout {
            view,
            png_size: (IMG_PNG_W, png_h),
            plot_w,
            plot_h,
        }
    }
}

/// Points of an ellipse outline (closed).
fn ellipse_outline(e: &PixelEllipse) -> Vec<(f64, f64)> {
    const N: usize = 240;
    (0..=N)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / N as f64;
            (e.u + e.ru * a.cos(), e.v + e.rv * a.sin())
        })
        .collect()
}

/// A polyline of one phase of a feature track.
type Piece = (u8, Vec<(f64, f64)>);

/// Polylines of one track split by phase, with the phase of each; a segment into a point
/// belongs to that point's phase.
fn track_pieces(points: &[(f64, f64, u8)]) -> Vec<Piece> {
    let mut out: Vec<Piece> = Vec::new();
    let mut prev: Option<(f64, f64)> = None;
    for &(u, v, ph) in points {
        if !(ok(u) && ok(v)) {
            prev = None;
            continue;
        }
        match (out.last_mut(), prev) {
            (Some((p, line)), Some(_)) if *p == ph => line.push((u, v)),
            (_, Some(q)) => out.push((ph, vec![q, (u, v)])),
            (_, None) => out.push((ph, vec![(u, v)])),
        }
        prev = Some((u, v));
    }
    out
}

fn phase_colour(phase: u8) -> RGBColor {
    match phase {
        1 => C_RED,
        2 => C_BLUE,
        _ => C_OTHER_PHASE,
    }
}

/// Legend entries of the image-plane plot, for what is present.
fn image_entries(
    k: &Intrinsics,
    tracks: &[FeatureTrack],
    swept: &[PixelEllipse],
    initial: Option<PixelEllipse>,
    target: Option<PixelEllipse>,
) -> Vec<Entry> {
    let pieces: Vec<Piece> = tracks
        .iter()
        .flat_map(|t| track_pieces(&t.points))
        .collect();
    let has_phase = |ph: u8| pieces.iter().any(|(p, line)| *p == ph && line.len() >= 2);
    let swept: Vec<&PixelEllipse> = swept.iter().filter(|e| ellipse_ok(e)).collect();
    let initial = initial.filter(ellipse_ok);
    let target = target.filter(ellipse_ok);
    let mut entries = vec![entry(
        Glyph::Line(BLACK, 2),
        format!("image {}×{} px", k.width, k.height),
    )];
    if !swept.is_empty() {
        entries.push(entry(
            Glyph::Fill(SWEPT_FILL, RGBColor(240, 170, 90)),
            "swept sphere projection",
        ));
    }
    if initial.is_some() {
        entries.push(entry(Glyph::Dashed(C_ORANGE_EDGE, 2), "initial ellipse"));
    }
    if target.is_some() {
        entries.push(entry(Glyph::Dashed(C_TARGET, 2), "target ellipse"));
    }
    if has_phase(1) {
        entries.push(entry(Glyph::Line(C_RED, 2), "phase 1: FoV recovery"));
    }
    if has_phase(2) {
        entries.push(entry(Glyph::Line(C_BLUE, 2), "phase 2: control law (9)"));
    }
    if pieces
        .iter()
        .any(|(p, line)| !(1..=2).contains(p) && line.len() >= 2)
    {
        entries.push(entry(Glyph::Line(C_OTHER_PHASE, 2), "other phase"));
    }
    if tracks
        .iter()
        .any(|t| t.points.iter().any(|p| ok(p.0) && ok(p.1)))
    {
        entries.push(entry(Glyph::Cross(BLACK), "initial feature"));
    }
    if tracks
        .iter()
        .any(|t| t.target.is_some_and(|p| ok(p.0) && ok(p.1)))
    {
        entries.push(entry(Glyph::Square(C_TARGET), "target feature"));
    }

    entries
}

#[allow(clippy::too_many_arguments)]
fn draw_image_plane(
    root: &Area,
    layout: &ImageLayout,
    entries: &[Entry],
    k: &Intrinsics,
    tracks: &[FeatureTrack],
    swept: &[PixelEllipse],
    initial: Option<PixelEllipse>,
    target: Option<PixelEllipse>,
    title: &str,
) -> DrawResult {
    let view = layout.view;
    let (w, h) = (f64::from(k.width), f64::from(k.height));
    let swept: Vec<PixelEllipse> = swept.iter().copied().filter(ellipse_ok).collect();
    let initial = initial.filter(ellipse_ok);
    let target = target.filter(ellipse_ok);
    let pieces: Vec<Vec<Piece>> = tracks.iter().map(|t| track_pieces(&t.points)).collect();

    let body = titled(root, title)?;
    let (bw, bh) = body.dim_in_pixel();
    let lh = legend_height(entries, bw)?;
    let chart_h = IMG_MARGIN * 2 + layout.plot_h + IMG_X_AREA;
    let chart_w = IMG_MARGIN * 2 + layout.plot_w + IMG_Y_AREA;
    let (chart_area, rest) = body.split_vertically(chart_h.min(bh));
    let (leg, _) = rest.split_vertically(lh);
    // Centre the chart horizontally (it is narrower than the PNG only for tall views).
    let side = bw.saturating_sub(chart_w);
    let chart_area = chart_area.margin(0, 0, side / 2, side - side / 2);

    let mut chart = ChartBuilder::on(&chart_area)
        .margin(IMG_MARGIN)
        .x_label_area_size(IMG_X_AREA)
        .y_label_area_size(IMG_Y_AREA)
        .build_cartesian_2d(view.x0..view.x1, view.y1..view.y0)
        .map_err(s)?;
    let n_x = 10;
    let n_y = ((10.0 * (view.y1 - view.y0) / (view.x1 - view.x0)).round() as usize).clamp(4, 14);
    let x_fmt = tick_formatter(view.x1 - view.x0, n_x);
    let y_fmt = tick_formatter(view.y1 - view.y0, n_y);
    chart
        .configure_mesh()
        .x_labels(n_x)
        .y_labels(n_y)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_desc("u (px)")
        .y_desc("v (px)")
        .label_style((FONT, TICK_SIZE))
        .axis_desc_style((FONT, DESC_SIZE))
        .light_line_style(RGBColor(242, 242, 242))
        .bold_line_style(C_GRID)
        .max_light_lines(1)
        .draw()
        .map_err(s)?;

    fill_ellipse_union(&chart, view, &swept, SWEPT_FILL)?;

    let polyline = |chart: &mut ChartContext<'_, BitMapBackend<'_>, _>,
                    pts: &[(f64, f64)],
                    style: ShapeStyle,
                    dashed: bool|
     -> DrawResult {
        for piece in view.clip_polyline(pts) {
            if piece.len() < 2 {
                continue;
            }
            if dashed {
                chart
                    .draw_series(DashedLineSeries::new(piece, 9, 6, style))
                    .map_err(s)?;
            } else {
                chart
                    .draw_series(LineSeries::new(piece, style))
                    .map_err(s)?;
            }
        }
        Ok(())
    };

    polyline(
        &mut chart,
        &[(0.0, 0.0), (w, 0.0), (w, h), (0.0, h), (0.0, 0.0)],
        BLACK.stroke_width(2),
        false,
    )?;
    if let Some(e) = initial {
        polyline(
            &mut chart,
            &ellipse_outline(&e),
            C_ORANGE_EDGE.stroke_width(2),
            true,
        )?;
    }
    if let Some(e) = target {
        polyline(
            &mut chart,
            &ellipse_outline(&e),
            C_TARGET.stroke_width(2),
            true,
        )?;
    }
    for track in &pieces {
        for (phase, line) in track {
            if line.len() >= 2 {
                polyline(
                    &mut chart,
                    line,
                    phase_colour(*phase).stroke_width(2),
                    false,
                )?;
            }
        }
    }
    // Markers last, so that they stay visible over the lines.
    let markers_in_view = |p: (f64, f64)| view.contains(p);
    chart
        .draw_series(
            tracks
                .iter()
                .filter_map(|t| {
                    t.points
                        .iter()
                        .find(|p| ok(p.0) && ok(p.1))
                        .map(|p| (p.0, p.1))
                })
                .filter(|p| markers_in_view(*p))
                .map(|p| Cross::new(p, 5, BLACK.stroke_width(2))),
        )
        .map_err(s)?;
    chart
        .draw_series(
            tracks
                .iter()
                .filter_map(|t| t.target)
                .filter(|p| ok(p.0) && ok(p.1) && markers_in_view(*p))
                .map(|p| {
                    EmptyElement::at(p)
                        + Rectangle::new([(-5, -5), (5, 5)], C_TARGET.stroke_width(2))
                }),
        )
        .map_err(s)?;

    draw_legend(&leg, entries)
}

/// Fill the union of `ellipses` with one translucent colour (each pixel blended once, so the
/// overlaps do not darken), clipped to the plotting area of `chart`.
fn fill_ellipse_union<'a>(
    chart: &ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    view: Rect,
    ellipses: &[PixelEllipse],
    colour: RGBAColor,
) -> DrawResult {
    if ellipses.is_empty() {
        return Ok(());
    }
    let area = chart.plotting_area();
    let (xr, yr) = area.get_pixel_range();
    // The data → backend-pixel map is affine: recover it from the view corners.
    let (a, b) = ((view.x0, view.y0), (view.x1, view.y1));
    let (pa, pb) = (area.map_coordinate(&a), area.map_coordinate(&b));
    let ax = f64::from(pb.0 - pa.0) / (b.0 - a.0);
    let ay = f64::from(pb.1 - pa.1) / (b.1 - a.1);
    if !(ax.is_finite() && ay.is_finite()) || ax == 0.0 || ay == 0.0 {
        return Ok(());
    }
    let (bx, by) = (f64::from(pa.0) - ax * a.0, f64::from(pa.1) - ay * a.1);
    // Draw in pixels relative to the plotting area's top-left corner.
    let pixels = area.strip_coord_spec();
    let (ox, oy) = area.get_base_pixel();
    let style = colour.filled();
    let mut spans: Vec<(i32, i32)> = Vec::new();
    for py in yr.start..yr.end {
        let v = (f64::from(py) + 0.5 - by) / ay;
        spans.clear();
        for e in ellipses {
            let dv = (v - e.v) / e.rv;
            if dv.abs() >= 1.0 {
                continue;
            }
            let hu = e.ru * (1.0 - dv * dv).sqrt();
            let (x0, x1) = ((e.u - hu) * ax + bx, (e.u + hu) * ax + bx);
            let (x0, x1) = (x0.min(x1), x0.max(x1));
            let x0 = (x0.round() as i32).max(xr.start);
            let x1 = (x1.round() as i32).min(xr.end);
            if x0 < x1 {
                spans.push((x0, x1));
            }
        }
        spans.sort_unstable();
        let mut merged: Option<(i32, i32)> = None;
        for &(x0, x1) in spans.iter() {
            merged = match merged {
                Some((m0, m1)) if x0 <= m1 => Some((m0, m1.max(x1))),
                Some(m) => {
                    pixels
                        .draw(&Rectangle::new(
                            [(m.0 - ox, py - oy), (m.1 - ox, py + 1 - oy)],
                            style,
                        ))
                        .map_err(s)?;
                    Some((x0, x1))
                }
                None => Some((x0, x1)),
            };
        }
        if let Some(m) = merged {
            pixels
                .draw(&Rectangle::new(
                    [(m.0 - ox, py - oy), (m.1 - ox, py + 1 - oy)],
                    style,
                ))
                .map_err(s)?;
        }
    }
    Ok(())
}
