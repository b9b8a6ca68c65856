//! Figure "xy chart" ([`xy_chart`]): several named series against one x axis (lines, dashed
//! lines, markers or histogram bars), optionally on a log₁₀ y axis, with labelled vertical
//! reference lines. Used by the `paper` report for the multi-run figures (‖e‖(t) of the Fig. 4
//! starts with their inflection points, the basin's time distribution, the λ·dt sweep).

use super::axes::{extent, pad_range, tick_formatter};
use super::legend::{draw_legend, entry, legend_height, Entry, Glyph};
use super::{
    ok, plot_err, render, s, titled, Area, DrawResult, C_EQUILIBRIUM, C_GRID, C_GRID_BOLD,
    DESC_SIZE, FONT, LEGEND_SIZE, SERIES, TICK_SIZE,
};
use crate::report::ReportError;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SeriesStyle {
    /// A polyline of this width (px).
    Line(u32),
    /// A dashed polyline.
    Dashed,
    /// Filled circles (e.g. inflection points on a line of the same colour).
    Markers,
    /// Histogram bars `[x, x + width] × [0, y]`.
    Bars { width: f64 },
}

/// One named series; `colour` indexes the shared series palette.
#[derive(Debug, Clone)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub style: SeriesStyle,
    pub colour: usize,
}

/// A chart: axes descriptions with units, the series, an optional log₁₀ y axis and vertical
/// reference lines `(label, x)`.
#[derive(Debug, Clone)]
pub struct Chart {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub series: Vec<Series>,
    pub log_y: bool,
    pub vlines: Vec<(String, f64)>,
    pub size: (u32, u32),
}

/// Draw `chart` into the PNG `path`. Non-finite points (and y ≤ 0 on a log axis) are skipped;
/// errors if no series has a plottable point.
pub fn xy_chart(path: &Path, chart: &Chart) -> Result<(), ReportError> {
    let tf = |y: f64| {
        if chart.log_y {
            (y > 0.0).then(|| y.log10())
        } else {
            Some(y)
        }
    };
    let data: Vec<Vec<(f64, f64)>> = chart
        .series
        .iter()
        .map(|s| {
            s.points
                .iter()
                .filter_map(|&(x, y)| tf(y).map(|y| (x, y)))
                .filter(|p| ok(p.0) && ok(p.1))
                .collect()
        })
        .collect();
    if data.iter().all(Vec::is_empty) {
        return Err(plot_err(path, "no plottable point in any series"));
    }
    render(path, chart.size, |root| draw(root, chart, &data))
}

const N_X: usize = 10;
const N_Y: usize = 8;

/// The plotted x and y ranges (y in log₁₀ units on a log axis): the data, the bars' right
/// edges and the reference lines, padded; a linear axis of positive data or bars starts at 0.
fn ranges(chart: &Chart, data: &[Vec<(f64, f64)>]) -> ((f64, f64), (f64, f64)) {
    let bars_right = chart
        .series
        .iter()
        .zip(data)
        .flat_map(|(s, d)| match s.style {
            SeriesStyle::Bars { width } => d.iter().map(|p| p.0 + width).collect::<Vec<_>>(),
            _ => Vec::new(),
        });
    let xs = data
        .iter()
        .flatten()
        .map(|p| p.0)
        .chain(bars_right)
        .chain(chart.vlines.iter().map(|v| v.1));
    let (xl, xh) = extent(xs).unwrap_or((0.0, 1.0));
    let has_bars = chart
        .series
        .iter()
        .any(|s| matches!(s.style, SeriesStyle::Bars { .. }));
    let (yl, yh) = extent(data.iter().flatten().map(|p| p.1)).unwrap_or((0.0, 1.0));
    let yl = if has_bars && !chart.log_y {
        yl.min(0.0)
    } else {
        yl
    };
    let x = pad_range(xl, xh, 0.03, 0.5);
    let y = if chart.log_y {
        // Bars on a log axis start one decade below the smallest, so a bar of the smallest
        // value still has a height.
        let lo = if has_bars {
            yl.floor() - 1.0
        } else {
            yl.floor()
        };
        (lo.min(yh - 1.0), yh.ceil().max(yl + 1.0))
    } else {
        let (a, b) = pad_range(yl, yh, 0.06, 0.5);
        (if yl >= 0.0 { a.max(0.0) } else { a }, b)
    };
    (x, y)
}

/// The legend: one entry per labelled series, drawn as the series is.
fn legend(chart: &Chart) -> Vec<Entry> {
    chart
        .series
        .iter()
        .filter(|s| !s.label.is_empty())
        .map(|s| {
            let c = SERIES[s.colour % SERIES.len()];
            let g = match s.style {
                SeriesStyle::Line(w) => Glyph::Line(c, w),
                SeriesStyle::Dashed => Glyph::Dashed(c, 2),
                SeriesStyle::Markers => Glyph::Circle(c),
                SeriesStyle::Bars { .. } => Glyph::Fill(c.mix(0.6), c),
            };
            entry(g, s.label.clone())
        })
        .collect()
}

type Plot<'a> = ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn draw(root: &Area, chart: &Chart, data: &[Vec<(f64, f64)>]) -> DrawResult {
    let ((x0, x1), (y0, y1)) = ranges(chart, data);
    let x_fmt = tick_formatter(x1 - x0, N_X);
    let y_lin = tick_formatter(y1 - y0, N_Y);
    let log_y = chart.log_y;
    // On a log axis label at most ~10 decades (every `stride`-th).
    let stride = (((y1 - y0) / 10.0).ceil() as i64).max(1);
    let y_fmt = move |v: &f64| {
        if log_y {
            let e = v.round();
            if (v - e).abs() < 1e-9 && (e as i64).rem_euclid(stride) == 0 {
                format!("1e{}", e as i64)
            } else {
                String::new()
            }
        } else {
            y_lin(v)
        }
    };
    let body = titled(root, &chart.title)?;
    let (w, _) = body.dim_in_pixel();
    let entries = legend(chart);
    let plot = if entries.is_empty() {
        body.clone()
    } else {
        let lh = legend_height(&entries, w)?;
        let (leg, plot) = body.split_vertically(lh);
        draw_legend(&leg, &entries)?;
        plot
    };
    let y_steps = if log_y {
        ((y1 - y0).round() as usize + 1).max(2)
    } else {
        N_Y
    };
    let mut c = ChartBuilder::on(&plot)
        .margin_left(10)
        .margin_right(30)
        .margin_top(8)
        .margin_bottom(6)
        .x_label_area_size(55)
        .y_label_area_size(85)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(s)?;
    c.configure_mesh()
        .x_labels(N_X)
        .y_labels(y_steps)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_desc(chart.x_desc.as_str())
        .y_desc(chart.y_desc.as_str())
        .label_style((FONT, TICK_SIZE))
        .axis_desc_style((FONT, DESC_SIZE))
        .light_line_style(C_GRID)
        .bold_line_style(C_GRID_BOLD)
        .max_light_lines(1)
        .draw()
        .map_err(s)?;
    let base = if log_y { y0 } else { 0.0f64.max(y0) };
    for (ser, d) in chart.series.iter().zip(data) {
        draw_one(&mut c, ser, d, base)?;
    }
    draw_vlines(&mut c, &chart.vlines, (y0, y1))
}

/// One series in its style; bars stand on `base`.
fn draw_one(c: &mut Plot<'_>, ser: &Series, d: &[(f64, f64)], base: f64) -> DrawResult {
    let col = SERIES[ser.colour % SERIES.len()];
    match ser.style {
        SeriesStyle::Line(w) => {
            c.draw_series(LineSeries::new(d.iter().copied(), col.stroke_width(w)))
                .map_err(s)?;
        }
        SeriesStyle::Dashed => {
            c.draw_series(DashedLineSeries::new(
                d.iter().copied(),
                8,
                6,
                col.stroke_width(2),
            ))
            .map_err(s)?;
        }
        SeriesStyle::Markers => {
            c.draw_series(d.iter().map(|&p| Circle::new(p, 6, col.filled())))
                .map_err(s)?;
            c.draw_series(d.iter().map(|&p| Circle::new(p, 6, BLACK.stroke_width(1))))
                .map_err(s)?;
        }
        SeriesStyle::Bars { width } => {
            c.draw_series(
                d.iter().map(|&(x, y)| {
                    Rectangle::new([(x, base), (x + width, y)], col.mix(0.6).filled())
                }),
            )
            .map_err(s)?;
            c.draw_series(
                d.iter().map(|&(x, y)| {
                    Rectangle::new([(x, base), (x + width, y)], col.stroke_width(1))
                }),
            )
            .map_err(s)?;
        }
    }
    Ok(())
}

/// The labelled vertical reference lines over `(y0, y1)`, labels stacked at the top.
fn draw_vlines(c: &mut Plot<'_>, vlines: &[(String, f64)], (y0, y1): (f64, f64)) -> DrawResult {
    let font = (FONT, LEGEND_SIZE).into_font();
    for (i, (label, x)) in vlines.iter().enumerate() {
        c.draw_series(DashedLineSeries::new(
            [(*x, y0), (*x, y1)],
            8,
            6,
            C_EQUILIBRIUM.stroke_width(2),
        ))
        .map_err(s)?;
        let style = TextStyle::from(font.clone())
            .color(&C_EQUILIBRIUM)
            .pos(Pos::new(HPos::Left, VPos::Top));
        c.draw_series(std::iter::once(
            EmptyElement::at((*x, y1)) + Text::new(label.clone(), (5, 6 + 22 * i as i32), style),
        ))
        .map_err(s)?;
    }
    Ok(())
}
