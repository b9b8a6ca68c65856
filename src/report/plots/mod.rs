//! PNG plots of a run, drawn with `plotters` (bitmap backend, `ab_glyph` text). One file per
//! figure:
//!
//! * [`error_and_twist()`] (`error_twist.rs`): commanded twist and error norm against time
//!   (paper Fig. 3 right, Fig. 9);
//! * [`projection_plane()`] (`projection_plane.rs`): the error trajectory on the plane
//!   `(‖e_N‖, ‖e_I‖)` over a cloud of random rigid displacements, with the undesired
//!   equilibria `ρ_x` (paper Fig. 1, Fig. 3 left);
//! * [`image_plane()`] (`image_plane.rs`): feature trajectories in pixels with the swept FoV
//!   region, the union of the ellipses (42) along the centroid segment (38) (paper Figs. 6–7).
//!
//! Shared pieces: axis ranges and tick labels in `axes.rs`, the legend strips in `legend.rs`,
//! the clipper in [`super::clip`]; this file holds the public API, the font, the palette and
//! the one `render` entry that writes every PNG.
//!
//! Text needs a TrueType font, read at run time from the system (DejaVu Sans, Liberation Sans
//! or Noto Sans, the first found); without one every plot returns [`ReportError::Plot`].
//! Each PNG goes through the one atomic writer ([`crate::atomic`]), so an interrupted run never
//! leaves a truncated image under the final name.

mod axes;
mod error_twist;
mod image_plane;
mod legend;
mod projection_plane;
mod series;
#[cfg(test)]
mod tests;

use super::ReportError;
use crate::fov::PixelEllipse;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::fmt::Display;
use std::path::Path;
use std::sync::OnceLock;

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult = Result<(), String>;

/// The font family name every text style of this module uses.
const FONT: &str = "sans-serif";
/// TrueType fonts tried in order; the first that exists and parses is registered.
const FONT_CANDIDATES: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/noto/NotoSans-Regular.ttf",
];

/// Blank band above the title of every plot (px).
const TOP_MARGIN: u32 = 8;
const TITLE_SIZE: f64 = 26.0;
const DESC_SIZE: f64 = 18.0;
const TICK_SIZE: f64 = 15.0;
const LEGEND_SIZE: f64 = 16.0;

// Colours (a colour-blind-friendly "tab10"-like palette).
const C_RED: RGBColor = RGBColor(214, 39, 40);
const C_GREEN: RGBColor = RGBColor(44, 160, 44);
const C_BLUE: RGBColor = RGBColor(31, 119, 180);
const C_GRID: RGBColor = RGBColor(232, 232, 232);
const C_GRID_BOLD: RGBColor = RGBColor(200, 200, 200);
const C_ZERO: RGBColor = RGBColor(120, 120, 120);
const C_CLOUD: RGBColor = RGBColor(190, 190, 190);
const C_EQUILIBRIUM: RGBColor = RGBColor(150, 40, 40);
const C_ORANGE_EDGE: RGBColor = RGBColor(215, 110, 0);
const C_TARGET: RGBColor = RGBColor(0, 128, 64);
const C_OTHER_PHASE: RGBColor = RGBColor(128, 128, 128);
/// Shading of the FoV-recovery time span (phase 1).
const PHASE1_SHADE: RGBAColor = RGBAColor(255, 160, 40, 0.20);
/// Spans where the vision front end holds (no features, zero twist).
const HOLD_SHADE: RGBAColor = RGBAColor(110, 110, 140, 0.22);
/// Fill of the swept sphere projection in the image plane.
const SWEPT_FILL: RGBAColor = RGBAColor(255, 165, 60, 0.35);

const C_DARK: RGBColor = RGBColor(60, 60, 60);
/// Colours of the series of multi-run figures, in order.
const SERIES: [RGBColor; 7] = [
    C_BLUE,
    C_RED,
    C_GREEN,
    RGBColor(200, 0, 200),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

/// Values beyond this magnitude are treated like NaN (they would break axis ranges).
const MAX_ABS: f64 = 1e15;
// ------------------------------------------------------------------------------------------
// Public API
// ------------------------------------------------------------------------------------------

pub use error_twist::error_and_twist;
pub use image_plane::image_plane;
pub use projection_plane::{projection_plane, projection_plane_multi};
pub use series::{xy_chart, Chart, Series, SeriesStyle};

// ------------------------------------------------------------------------------------------
// Common machinery
// ------------------------------------------------------------------------------------------

static FONT_STATE: OnceLock<Result<(), String>> = OnceLock::new();

/// Register the first usable system TrueType font as `sans-serif`, once per process.
fn ensure_font() -> Result<(), String> {
    FONT_STATE
        .get_or_init(|| {
            for candidate in FONT_CANDIDATES {
                let Ok(bytes) = std::fs::read(candidate) else { continue };
                // plotters keeps `&'static` font data: leak it (once per process).
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(FONT, FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
            Err(format!(
                "no usable TrueType font found (tried {}); install the Debian package `fonts-dejavu-core`",
                FONT_CANDIDATES.join(", ")
            ))
        })
        .clone()
}

fn plot_err(path: &Path, msg: impl Display) -> ReportError {
    ReportError::Plot {
        path: path.display().to_string(),
        msg: msg.to_string(),
    }
}

/// Error-to-string, for `map_err` on plotters results.
fn s<E: Display>(e: E) -> String {
    e.to_string()
}

/// Render a PNG of `size` through `draw` into a temporary file, then rename it to `path`
/// ([`crate::atomic`]).
fn render<F>(path: &Path, size: (u32, u32), draw: F) -> Result<(), ReportError>
where
    F: FnOnce(&Area) -> DrawResult,
{
    ensure_font().map_err(|m| plot_err(path, m))?;
    crate::atomic::write_with(path, |tmp| -> DrawResult {
        let root = BitMapBackend::new(tmp, size).into_drawing_area();
        root.fill(&WHITE).map_err(s)?;
        draw(&root.margin(TOP_MARGIN, 0, 0, 0))?;
        root.present().map_err(s)
    })
    .map_err(|e| match e {
        crate::atomic::WithError::Io(source) => ReportError::Io {
            path: path.display().to_string(),
            source,
        },
        crate::atomic::WithError::Fill(msg) => plot_err(path, msg),
    })
}

/// The area under `title` (the whole area for an empty title).
fn titled<'a>(root: &Area<'a>, title: &str) -> Result<Area<'a>, String> {
    if title.trim().is_empty() {
        Ok(root.clone())
    } else {
        root.titled(title, (FONT, TITLE_SIZE)).map_err(s)
    }
}

/// A plottable number: finite and not absurdly large.
fn ok(v: f64) -> bool {
    v.is_finite() && v.abs() < MAX_ABS
}

fn ellipse_ok(e: &PixelEllipse) -> bool {
    ok(e.u) && ok(e.v) && ok(e.ru) && ok(e.rv) && e.ru > 0.0 && e.rv > 0.0
}

/// Split a sequence into runs of plottable points (broken at `None`).
fn runs(points: impl IntoIterator<Item = Option<(f64, f64)>>) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for p in points {
        match p {
            Some(p) if ok(p.0) && ok(p.1) => cur.push(p),
            _ => {
                if !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                }
            }
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}
/// Draw polylines (a single point as a dot) in the primary coordinates of `chart`.
fn draw_runs<'a, CT>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, CT>,
    runs: &[Vec<(f64, f64)>],
    colour: RGBColor,
    width: u32,
) -> DrawResult
where
    CT: CoordTranslate<From = (f64, f64)>,
{
    for r in runs {
        if r.len() == 1 {
            chart
                .draw_series(std::iter::once(Circle::new(r[0], 3, colour.filled())))
                .map_err(s)?;
        } else {
            chart
                .draw_series(LineSeries::new(
                    r.iter().copied(),
                    colour.stroke_width(width),
                ))
                .map_err(s)?;
        }
    }
    Ok(())
}
