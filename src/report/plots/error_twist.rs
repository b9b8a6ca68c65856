//! Figure "error and twist" ([`super::error_and_twist`]): commanded twist and error norm
//! against time, paper Fig. 3 (right) / Fig. 9 style. Top panel: linear velocities and `‖e‖`
//! on a right axis; bottom panel: angular velocities; FoV-recovery (phase 1) spans shaded, and
//! the spans where the front end holds (no features, zero twist) shaded grey.

use super::axes::{extent, pad_range, tick_formatter, zero_based};
use super::legend::{draw_legend, entry, legend_height, Entry, Glyph};
use super::{
    draw_runs, ok, plot_err, render, runs, s, titled, Area, DrawResult, C_BLUE, C_GREEN, C_GRID,
    C_GRID_BOLD, C_RED, C_ZERO, DESC_SIZE, FONT, HOLD_SHADE, PHASE1_SHADE, TICK_SIZE,
};
use crate::report::ReportError;
use crate::trace::{Sample, TrackState};
use plotters::prelude::*;
use std::path::Path;

/// Commanded twist and error norm against time (paper Fig. 3 right, Fig. 9), ~1200×900 px.
///
/// Top panel: linear velocities `vx, vy, vz` (cm/s, left axis) and `‖e‖` (right axis, mm when
/// the largest error is below 0.1 m, m otherwise). Bottom panel: angular velocities
/// `ωx, ωy, ωz` (deg/s). The time spans in FoV recovery (phase 1) are shaded in both panels.
/// Non-finite values are skipped (lines are broken there). Errors if no sample has a finite `t`.
pub fn error_and_twist(path: &Path, samples: &[Sample], title: &str) -> Result<(), ReportError> {
    let samples: Vec<&Sample> = samples.iter().filter(|s| ok(s.t)).collect();
    if samples.is_empty() {
        return Err(plot_err(path, "no samples with a finite time to plot"));
    }
    render(path, (1200, 900), |root| {
        draw_error_and_twist(root, &samples, title)
    })
}

/// Time spans `[t_start, t_end]` where `pred` holds; a span ends at the first later sample.
fn spans_where(samples: &[&Sample], pred: impl Fn(&Sample) -> bool) -> Vec<(f64, f64)> {
    let mut spans = Vec::new();
    let mut start: Option<f64> = None;
    for s in samples {
        match (pred(s), start) {
            (true, None) => start = Some(s.t),
            (false, Some(a)) => {
                spans.push((a, s.t));
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(a), Some(last)) = (start, samples.last()) {
        spans.push((a, last.t));
    }
    spans
}

/// What both panels draw, computed once from the samples.
struct Panels {
    /// Time range and its tick formatter (shared, so that both time axes line up).
    t: (f64, f64),
    /// `vx, vy, vz` (cm/s) and `ωx, ωy, ωz` (deg/s), each as runs of finite points.
    lin: Vec<Vec<Vec<(f64, f64)>>>,
    ang: Vec<Vec<Vec<(f64, f64)>>>,
    /// `‖e‖` in `e_unit`, with a gap while holding.
    err: Vec<Vec<(f64, f64)>>,
    e_unit: &'static str,
    /// FoV-recovery (phase 1) and holding spans, widened to be visible.
    spans: Vec<(f64, f64)>,
    holds: Vec<(f64, f64)>,
}

const N_X: usize = 12;
const N_Y: usize = 8;
// Shared horizontal layout, so that both time axes line up.
const Y_AREA: u32 = 80;
const RIGHT_AREA: u32 = 80;
const COLOURS: [RGBColor; 3] = [C_RED, C_GREEN, C_BLUE];

impl Panels {
    fn new(samples: &[&Sample]) -> Self {
        let (t_lo, t_hi) = extent(samples.iter().map(|s| s.t)).unwrap_or((0.0, 1.0));
        let (t0, t1) = if t_hi - t_lo > 1e-12 {
            (t_lo, t_hi)
        } else {
            pad_range(t_lo, t_hi, 0.0, 0.5)
        };
        let lin = (0..3)
            .map(|k| runs(samples.iter().map(|s| Some((s.t, s.twist[k] * 100.0)))))
            .collect();
        let ang = (3..6)
            .map(|k| runs(samples.iter().map(|s| Some((s.t, s.twist[k].to_degrees())))))
            .collect();
        let e_max = extent(samples.iter().map(|s| s.error_norm)).map(|(_, hi)| hi);
        let (e_scale, e_unit) = match e_max {
            Some(m) if m >= 0.1 => (1.0, "m"),
            _ => (1000.0, "mm"),
        };
        // No error while holding (no features): the curve has a gap there.
        let err =
            runs(samples.iter().map(|s| {
                (s.state != TrackState::Holding).then_some((s.t, s.error_norm * e_scale))
            }));
        let widen = |v: Vec<(f64, f64)>| -> Vec<(f64, f64)> {
            v.into_iter()
                .map(|(a, b)| {
                    if b - a < 2e-3 * (t1 - t0) {
                        (a, a + 2e-3 * (t1 - t0))
                    } else {
                        (a, b)
                    }
                })
                .collect()
        };
        Panels {
            t: (t0, t1),
            lin,
            ang,
            err,
            e_unit,
            spans: widen(spans_where(samples, |s| s.phase == 1)),
            holds: widen(spans_where(samples, |s| s.state == TrackState::Holding)),
        }
    }

    /// The legend of the top (linear) or bottom (angular) panel.
    fn legend(&self, angular: bool) -> Vec<Entry> {
        let names = if angular {
            ["ωx", "ωy", "ωz"]
        } else {
            ["vx", "vy", "vz"]
        };
        let mut entries: Vec<Entry> = names
            .iter()
            .zip(COLOURS)
            .map(|(n, c)| entry(Glyph::Line(c, 2), *n))
            .collect();
        if !angular {
            entries.push(entry(
                Glyph::Line(BLACK, 2),
                format!("‖e‖ ({}, right axis)", self.e_unit),
            ));
        }
        if !self.spans.is_empty() {
            entries.push(entry(
                Glyph::Fill(PHASE1_SHADE, RGBColor(240, 170, 90)),
                "FoV recovery (phase 1)",
            ));
        }
        if !self.holds.is_empty() {
            entries.push(entry(
                Glyph::Fill(HOLD_SHADE, RGBColor(150, 150, 165)),
                "holding (< 3 features, zero twist)",
            ));
        }
        entries
    }

    /// The secondary (right) axis range of `‖e‖`, from 0.
    fn error_range(&self) -> (f64, f64) {
        zero_based(
            self.err
                .iter()
                .flatten()
                .map(|p| p.1)
                .fold(None, |a: Option<f64>, v| Some(a.map_or(v, |a| a.max(v)))),
            0.06,
            1.0,
        )
    }
}

fn draw_error_and_twist(root: &Area, samples: &[&Sample], title: &str) -> DrawResult {
    let p = Panels::new(samples);
    let body = titled(root, title)?;
    let panels = body.split_evenly((2, 1));
    let (top, bottom) = match panels.as_slice() {
        [a, b] => (a, b),
        _ => return Err("cannot split the drawing area".into()),
    };
    let (w, _) = top.dim_in_pixel();
    for (angular, panel) in [(false, top), (true, bottom)] {
        let entries = p.legend(angular);
        let lh = legend_height(&entries, w)?;
        let (leg, plot) = panel.split_vertically(lh);
        draw_legend(&leg, &entries)?;
        draw_panel(&plot, &p, angular)?;
    }
    Ok(())
}

/// One panel: its axes, the shaded spans, the zero line, the three twist components and, on
/// the top panel, `‖e‖` on the right axis.
fn draw_panel(plot: &Area, p: &Panels, angular: bool) -> DrawResult {
    let (t0, t1) = p.t;
    let t_fmt = tick_formatter(t1 - t0, N_X);
    let series = if angular { &p.ang } else { &p.lin };
    let (y_lo, y_hi) = extent(series.iter().flatten().flatten().map(|p| p.1)).unwrap_or((0.0, 0.0));
    let (y0, y1) = pad_range(y_lo.min(0.0), y_hi.max(0.0), 0.06, 1.0);
    let y_fmt = tick_formatter(y1 - y0, N_Y);
    let y_desc = if angular {
        "angular velocity (deg/s)"
    } else {
        "linear velocity (cm/s)"
    };

    let mut builder = ChartBuilder::on(plot);
    builder
        .margin_left(10)
        .margin_right(10)
        .margin_top(8)
        .margin_bottom(6)
        .x_label_area_size(if angular { 50 } else { 32 })
        .y_label_area_size(Y_AREA)
        .right_y_label_area_size(RIGHT_AREA);
    let (e0, e1) = p.error_range();
    let e_fmt = tick_formatter(e1 - e0, N_Y);
    let mut chart = builder
        .build_cartesian_2d(t0..t1, y0..y1)
        .map_err(s)?
        .set_secondary_coord(t0..t1, e0..e1);

    let mut mesh = chart.configure_mesh();
    mesh.x_labels(N_X)
        .y_labels(N_Y)
        .x_label_formatter(&t_fmt)
        .y_label_formatter(&y_fmt)
        .y_desc(y_desc)
        .label_style((FONT, TICK_SIZE))
        .axis_desc_style((FONT, DESC_SIZE))
        .light_line_style(C_GRID)
        .bold_line_style(C_GRID_BOLD)
        .max_light_lines(1);
    if angular {
        mesh.x_desc("time (s)");
    }
    mesh.draw().map_err(s)?;
    if !angular {
        chart
            .configure_secondary_axes()
            .y_labels(N_Y)
            .y_label_formatter(&e_fmt)
            .y_desc(format!("error norm ‖e‖ ({})", p.e_unit))
            .label_style((FONT, TICK_SIZE))
            .axis_desc_style((FONT, DESC_SIZE))
            .draw()
            .map_err(s)?;
    }

    for (spans, shade) in [(&p.spans, PHASE1_SHADE), (&p.holds, HOLD_SHADE)] {
        chart
            .draw_series(
                spans
                    .iter()
                    .map(|&(a, b)| Rectangle::new([(a, y0), (b, y1)], shade.filled())),
            )
            .map_err(s)?;
    }
    if y0 < 0.0 && y1 > 0.0 {
        chart
            .draw_series(LineSeries::new(
                [(t0, 0.0), (t1, 0.0)],
                C_ZERO.stroke_width(1),
            ))
            .map_err(s)?;
    }
    for (runs_k, colour) in series.iter().zip(COLOURS) {
        draw_runs(&mut chart, runs_k, colour, 2)?;
    }
    if !angular {
        for r in &p.err {
            if r.len() == 1 {
                chart
                    .draw_secondary_series(std::iter::once(Circle::new(r[0], 3, BLACK.filled())))
                    .map_err(s)?;
            } else {
                chart
                    .draw_secondary_series(LineSeries::new(
                        r.iter().copied(),
                        BLACK.stroke_width(2),
                    ))
                    .map_err(s)?;
            }
        }
    }
    Ok(())
}
