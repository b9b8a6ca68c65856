//! Figure "projection plane" ([`super::projection_plane`]): the error trajectory on the plane
//! `(‖e_N‖, ‖e_I‖)`, paper Fig. 1 / Fig. 3 (left) style, over a grey cloud of random rigid
//! displacements, with the undesired equilibria `ρ_x` as labelled dashed verticals.

use super::axes::{extent, tick_formatter, zero_based};
use super::legend::{draw_legend, entry, legend_height, Entry, Glyph, LEGEND_ROW_H};
use super::{
    draw_runs, ok, plot_err, render, runs, s, titled, Area, DrawResult, C_BLUE, C_CLOUD, C_DARK,
    C_EQUILIBRIUM, C_GRID, C_GRID_BOLD, DESC_SIZE, FONT, LEGEND_SIZE, SERIES, TICK_SIZE,
};
use crate::report::ReportError;
use crate::trace::Sample;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// The error trajectory on the plane `(‖e_N‖, ‖e_I‖)` (paper Fig. 1, Fig. 3 left), 1000×800 px.
///
/// `cloud` holds `(‖e_N‖, ‖e_I‖)` of random rigid displacements (light grey dots);
/// `equilibria` holds `(name, ‖ê_x‖)` drawn as labelled vertical dashed lines. Both axes start
/// at 0 and include cloud, trajectory and lines. Errors if no sample has finite norms.
pub fn projection_plane(
    path: &Path,
    samples: &[Sample],
    equilibria: &[(String, f64)],
    cloud: &[(f64, f64)],
    title: &str,
) -> Result<(), ReportError> {
    let traj = trajectory(samples);
    if !traj.iter().any(Option::is_some) {
        return Err(plot_err(
            path,
            "no samples with finite ‖e_N‖, ‖e_I‖ to plot",
        ));
    }
    let series = [Trajectory {
        label: "error trajectory".into(),
        colour: C_BLUE,
        points: traj,
    }];
    render(path, (1000, 800), |root| {
        draw_projection_plane(root, &series, equilibria, cloud, title)
    })
}

/// Several error trajectories on the plane `(‖e_N‖, ‖e_I‖)` (paper Fig. 3 left: experiment
/// and simulation; Fig. 4 left), each `(label, samples)` in its own colour with start circle
/// and end triangle; with no trajectory at all it is paper Fig. 1 (the cloud and the lines).
/// Errors if there is nothing plottable (no finite trajectory point and no cloud).
pub fn projection_plane_multi(
    path: &Path,
    runs_: &[(String, &[Sample])],
    equilibria: &[(String, f64)],
    cloud: &[(f64, f64)],
    title: &str,
) -> Result<(), ReportError> {
    let series: Vec<Trajectory> = runs_
        .iter()
        .enumerate()
        .map(|(i, (label, samples))| Trajectory {
            label: label.clone(),
            colour: SERIES[i % SERIES.len()],
            points: trajectory(samples),
        })
        .collect();
    let any_traj = series.iter().any(|t| t.points.iter().any(Option::is_some));
    if !any_traj && !cloud.iter().any(|p| ok(p.0) && ok(p.1)) {
        return Err(plot_err(path, "no trajectory and no cloud to plot"));
    }
    render(path, (1000, 800), |root| {
        draw_projection_plane(root, &series, equilibria, cloud, title)
    })
}

struct Trajectory {
    label: String,
    colour: RGBColor,
    points: Vec<Option<(f64, f64)>>,
}

fn trajectory(samples: &[Sample]) -> Vec<Option<(f64, f64)>> {
    samples
        .iter()
        .map(|s| (ok(s.e_n_norm) && ok(s.e_i_norm)).then_some((s.e_n_norm, s.e_i_norm)))
        .collect()
}

type Plot<'a> = ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

const N_X: usize = 10;
const N_Y: usize = 8;

fn draw_projection_plane(
    root: &Area,
    series: &[Trajectory],
    equilibria: &[(String, f64)],
    cloud: &[(f64, f64)],
    title: &str,
) -> DrawResult {
    let cloud: Vec<(f64, f64)> = cloud
        .iter()
        .copied()
        .filter(|p| ok(p.0) && ok(p.1))
        .collect();
    let eqs: Vec<(&str, f64)> = equilibria
        .iter()
        .filter(|e| ok(e.1))
        .map(|e| (e.0.as_str(), e.1))
        .collect();
    let lines: Vec<Vec<Vec<(f64, f64)>>> = series
        .iter()
        .map(|t| runs(t.points.iter().copied()))
        .collect();
    let pts = || lines.iter().flatten().flatten().chain(cloud.iter());
    let x_max = extent(pts().map(|p| p.0).chain(eqs.iter().map(|e| e.1))).map(|e| e.1);
    let y_max = extent(pts().map(|p| p.1)).map(|e| e.1);
    let (x0, x1) = zero_based(x_max, 0.06, 1.0);
    let (y0, y1) = zero_based(y_max, 0.08, 1.0);
    let x_fmt = tick_formatter(x1 - x0, N_X);
    let y_fmt = tick_formatter(y1 - y0, N_Y);

    let body = titled(root, title)?;
    let (w, _) = body.dim_in_pixel();
    let entries = legend(series, !cloud.is_empty(), !eqs.is_empty());
    let lh = legend_height(&entries, w)?;
    let (leg, plot) = body.split_vertically(lh);
    draw_legend(&leg, &entries)?;

    let mut chart = ChartBuilder::on(&plot)
        .margin_left(10)
        .margin_right(30)
        .margin_top(8)
        .margin_bottom(6)
        .x_label_area_size(55)
        .y_label_area_size(85)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(s)?;
    chart
        .configure_mesh()
        .x_labels(N_X)
        .y_labels(N_Y)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .x_desc("‖e_N‖ (m)")
        .y_desc("‖e_I‖ (m)")
        .label_style((FONT, TICK_SIZE))
        .axis_desc_style((FONT, DESC_SIZE))
        .light_line_style(C_GRID)
        .bold_line_style(C_GRID_BOLD)
        .max_light_lines(1)
        .draw()
        .map_err(s)?;

    chart
        .draw_series(
            cloud.iter().map(|&p| {
                EmptyElement::at(p) + Rectangle::new([(-1, -1), (1, 1)], C_CLOUD.filled())
            }),
        )
        .map_err(s)?;
    draw_equilibria(&mut chart, &eqs, (y0, y1))?;
    for (t, lines) in series.iter().zip(&lines) {
        draw_trajectory(&mut chart, t.colour, lines)?;
    }
    Ok(())
}

/// The legend: the cloud, each trajectory, the start/end markers and the equilibria, each
/// when drawn.
fn legend(series: &[Trajectory], cloud: bool, equilibria: bool) -> Vec<Entry> {
    let mut entries = Vec::new();
    if cloud {
        entries.push(entry(Glyph::Dot(C_CLOUD), "random rigid displacements"));
    }
    for t in series {
        entries.push(entry(Glyph::Line(t.colour, 2), t.label.clone()));
    }
    if !series.is_empty() {
        let c = if series.len() == 1 {
            series[0].colour
        } else {
            C_DARK
        };
        entries.push(entry(Glyph::Circle(c), "start"));
        entries.push(entry(Glyph::Triangle(c), "end"));
    }
    if equilibria {
        entries.push(entry(
            Glyph::Dashed(C_EQUILIBRIUM, 2),
            "undesired equilibria ‖ê_x‖",
        ));
    }
    entries
}

/// Equilibria: dashed verticals, labels staggered so that close lines stay readable.
fn draw_equilibria(chart: &mut Plot<'_>, eqs: &[(&str, f64)], (y0, y1): (f64, f64)) -> DrawResult {
    let label_font = (FONT, LEGEND_SIZE).into_font();
    let (px_range, _) = chart.plotting_area().get_pixel_range();
    let mut sorted: Vec<(&str, f64)> = eqs.to_vec();
    sorted.sort_by(|a, b| a.1.total_cmp(&b.1));
    let mut row_right: Vec<i32> = Vec::new();
    for (name, x) in sorted {
        chart
            .draw_series(DashedLineSeries::new(
                [(x, y0), (x, y1)],
                8,
                6,
                C_EQUILIBRIUM.stroke_width(2),
            ))
            .map_err(s)?;
        let (tw, _) = label_font.box_size(name).map_err(s)?;
        let tw = tw as i32;
        let px = chart.plotting_area().map_coordinate(&(x, y1)).0;
        let right_side = px + 5 + tw <= px_range.end;
        let (left, right) = if right_side {
            (px + 5, px + 5 + tw)
        } else {
            (px - 5 - tw, px - 5)
        };
        let row = row_right
            .iter()
            .position(|&r| r + 6 < left)
            .unwrap_or(row_right.len());
        if row == row_right.len() {
            row_right.push(right);
        } else {
            row_right[row] = right;
        }
        let dx = if right_side { 5 } else { -5 };
        let anchor = if right_side { HPos::Left } else { HPos::Right };
        let style = TextStyle::from(label_font.clone())
            .color(&C_EQUILIBRIUM)
            .pos(Pos::new(anchor, VPos::Top));
        chart
            .draw_series(std::iter::once(
                EmptyElement::at((x, y1))
                    + Text::new(
                        name.to_string(),
                        (dx, 6 + row as i32 * (LEGEND_ROW_H - 2)),
                        style,
                    ),
            ))
            .map_err(s)?;
    }
    Ok(())
}

/// One trajectory's runs, a circle at its start and a triangle at its end.
fn draw_trajectory(
    chart: &mut Plot<'_>,
    colour: RGBColor,
    lines: &[Vec<(f64, f64)>],
) -> DrawResult {
    draw_runs(chart, lines, colour, 2)?;
    if let Some(&start) = lines.first().and_then(|r| r.first()) {
        chart
            .draw_series(std::iter::once(Circle::new(
                start,
                7,
                colour.stroke_width(2),
            )))
            .map_err(s)?;
    }
    if let Some(&end) = lines.last().and_then(|r| r.last()) {
        chart
            .draw_series(std::iter::once(TriangleMarker::new(
                end,
                8,
                colour.filled(),
            )))
            .map_err(s)?;
    }
    Ok(())
}
