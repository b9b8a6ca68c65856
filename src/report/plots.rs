//! PNG plots of a run, drawn with `plotters` (bitmap backend, `ab_glyph` text):
//!
//! * [`error_and_twist`]: commanded twist and error norm against time (paper Fig. 3 right, Fig. 9);
//! * [`projection_plane`]: the error trajectory on the plane `(‖e_N‖, ‖e_I‖)` over a cloud of
//!   random rigid displacements, with the undesired equilibria `ρ_x` (paper Fig. 1, Fig. 3 left);
//! * [`image_plane`]: feature trajectories in pixels with the swept sphere projection
//!   (paper Figs. 6–7).
//!
//! Text needs a TrueType font, read at run time from the system (DejaVu Sans, Liberation Sans
//! or Noto Sans, the first found); without one every plot returns [`ReportError::Plot`].
//! Each PNG goes through the one atomic writer ([`crate::atomic`]), so an interrupted run never
//! leaves a truncated image under the final name.

use super::ReportError;
use crate::camera::Intrinsics;
use crate::fov::PixelEllipse;
use crate::trace::{FeatureTrack, Sample};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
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
/// Fill of the swept sphere projection in the image plane.
const SWEPT_FILL: RGBAColor = RGBAColor(255, 165, 60, 0.35);

/// Values beyond this magnitude are treated like NaN (they would break axis ranges).
const MAX_ABS: f64 = 1e15;

// ------------------------------------------------------------------------------------------
// Public API
// ------------------------------------------------------------------------------------------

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
    let traj: Vec<Option<(f64, f64)>> = samples
        .iter()
        .map(|s| (ok(s.e_n_norm) && ok(s.e_i_norm)).then_some((s.e_n_norm, s.e_i_norm)))
        .collect();
    if !traj.iter().any(Option::is_some) {
        return Err(plot_err(
            path,
            "no samples with finite ‖e_N‖, ‖e_I‖ to plot",
        ));
    }
    render(path, (1000, 800), |root| {
        draw_projection_plane(root, &traj, equilibria, cloud, title)
    })
}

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

/// Min and max of the plottable values, if any.
fn extent(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| ok(*v))
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// Widen `[lo, hi]` by `frac` of its width on both sides; a (near) zero-width range becomes
/// `centre ± max(10 % of |centre|, min_half)`.
fn pad_range(lo: f64, hi: f64, frac: f64, min_half: f64) -> (f64, f64) {
    let w = hi - lo;
    let scale = lo.abs().max(hi.abs());
    if w < 1e-12 || w <= 1e-9 * scale {
        let c = 0.5 * (lo + hi);
        let h = (0.1 * c.abs()).max(min_half);
        (c - h, c + h)
    } else {
        (lo - frac * w, hi + frac * w)
    }
}

/// `[0, max·(1 + frac)]`, with a default top when there is no positive value.
fn zero_based(hi: Option<f64>, frac: f64, default_hi: f64) -> (f64, f64) {
    match hi {
        Some(h) if h > 1e-12 => (0.0, h * (1.0 + frac)),
        _ => (0.0, default_hi),
    }
}

/// Tick-label formatter for an axis spanning `span` with about `n` ticks: enough decimals for
/// the tick step, trailing zeros trimmed, no `-0`.
fn tick_formatter(span: f64, n: usize) -> impl Fn(&f64) -> String {
    let step = (span.abs() / n.max(1) as f64).max(1e-300);
    let decimals = (-step.log10()).ceil().clamp(0.0, 9.0) as usize + 1;
    let tiny = step * 1e-3;
    move |v: &f64| {
        let v = if v.abs() < tiny { 0.0 } else { *v };
        let mut t = format!("{v:.decimals$}");
        if t.contains('.') {
            while t.ends_with('0') {
                t.pop();
            }
            if t.ends_with('.') {
                t.pop();
            }
        }
        if t == "-0" {
            t = "0".into();
        }
        t
    }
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

/// Axis-aligned data rectangle `[x0, x1] × [y0, y1]` (x0 ≤ x1, y0 ≤ y1); also the clip box
/// of the key-frame overlays (`report::frames`).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Rect {
    pub(crate) x0: f64,
    pub(crate) x1: f64,
    pub(crate) y0: f64,
    pub(crate) y1: f64,
}

impl Rect {
    pub(crate) fn contains(&self, p: (f64, f64)) -> bool {
        p.0 >= self.x0 && p.0 <= self.x1 && p.1 >= self.y0 && p.1 <= self.y1
    }

    /// Liang–Barsky: the part of segment `a–b` inside the rectangle.
    pub(crate) fn clip_segment(
        &self,
        a: (f64, f64),
        b: (f64, f64),
    ) -> Option<((f64, f64), (f64, f64))> {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let mut t0: f64 = 0.0;
        let mut t1: f64 = 1.0;
        for (p, q) in [
            (-dx, a.0 - self.x0),
            (dx, self.x1 - a.0),
            (-dy, a.1 - self.y0),
            (dy, self.y1 - a.1),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
                if t0 > t1 {
                    return None;
                }
            }
        }
        Some((
            (a.0 + t0 * dx, a.1 + t0 * dy),
            (a.0 + t1 * dx, a.1 + t1 * dy),
        ))
    }

    /// The parts of a polyline inside the rectangle, as separate polylines. Lines are clipped
    /// before drawing because plotters neither clips to the plotting area nor copes with
    /// pixel coordinates near the `i32` range.
    fn clip_polyline(&self, line: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
        let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
        let mut cur: Vec<(f64, f64)> = Vec::new();
        if line.len() == 1 {
            if self.contains(line[0]) {
                out.push(vec![line[0]]);
            }
            return out;
        }
        for w in line.windows(2) {
            match self.clip_segment(w[0], w[1]) {
                Some((a, b)) => {
                    let continues = cur.last().is_some_and(|l| {
                        (l.0 - a.0).abs() <= 1e-9 * (1.0 + l.0.abs())
                            && (l.1 - a.1).abs() <= 1e-9 * (1.0 + l.1.abs())
                    });
                    if !continues {
                        if !cur.is_empty() {
                            out.push(std::mem::take(&mut cur));
                        }
                        cur.push(a);
                    }
                    cur.push(b);
                }
                None => {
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
}

// ------------------------------------------------------------------------------------------
// Legend strips (drawn outside the plotting area, so they never cover data)
// ------------------------------------------------------------------------------------------

#[derive(Clone, Copy)]
enum Glyph {
    Line(RGBColor, u32),
    Dashed(RGBColor, u32),
    Fill(RGBAColor, RGBColor),
    Dot(RGBColor),
    Circle(RGBColor),
    Triangle(RGBColor),
    Square(RGBColor),
    Cross(RGBColor),
}

struct Entry {
    glyph: Glyph,
    label: String,
}

fn entry(glyph: Glyph, label: impl Into<String>) -> Entry {
    Entry {
        glyph,
        label: label.into(),
    }
}

const GLYPH_W: i32 = 30;
const GLYPH_GAP: i32 = 7;
const ITEM_GAP: i32 = 26;
const LEGEND_ROW_H: i32 = 24;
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
fn legend_height(entries: &[Entry], width: u32) -> Result<u32, String> {
    let rows = legend_rows(entries, width)?;
    Ok(if rows.is_empty() {
        0
    } else {
        (rows.len() as i32 * LEGEND_ROW_H + 2 * LEGEND_PAD) as u32
    })
}

/// Draw `entries` centred in rows on `area`.
fn draw_legend(area: &Area, entries: &[Entry]) -> DrawResult {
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

// ------------------------------------------------------------------------------------------
// error_and_twist
// ------------------------------------------------------------------------------------------

/// Time spans `[t_start, t_end]` where `phase == 1`; a span ends at the first later sample.
fn phase1_spans(samples: &[&Sample]) -> Vec<(f64, f64)> {
    let mut spans = Vec::new();
    let mut start: Option<f64> = None;
    for s in samples {
        match (s.phase == 1, start) {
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

fn draw_error_and_twist(root: &Area, samples: &[&Sample], title: &str) -> DrawResult {
    const N_X: usize = 12;
    const N_Y: usize = 8;
    let (t_lo, t_hi) = extent(samples.iter().map(|s| s.t)).unwrap_or((0.0, 1.0));
    let (t0, t1) = if t_hi - t_lo > 1e-12 {
        (t_lo, t_hi)
    } else {
        pad_range(t_lo, t_hi, 0.0, 0.5)
    };
    let t_fmt = tick_formatter(t1 - t0, N_X);

    let lin: Vec<Vec<Vec<(f64, f64)>>> = (0..3)
        .map(|k| runs(samples.iter().map(|s| Some((s.t, s.twist[k] * 100.0)))))
        .collect();
    let ang: Vec<Vec<Vec<(f64, f64)>>> = (3..6)
        .map(|k| runs(samples.iter().map(|s| Some((s.t, s.twist[k].to_degrees())))))
        .collect();
    let e_max = extent(samples.iter().map(|s| s.error_norm)).map(|(_, hi)| hi);
    let (e_scale, e_unit) = match e_max {
        Some(m) if m >= 0.1 => (1.0, "m"),
        _ => (1000.0, "mm"),
    };
    let err = runs(samples.iter().map(|s| Some((s.t, s.error_norm * e_scale))));
    let spans: Vec<(f64, f64)> = phase1_spans(samples)
        .into_iter()
        .map(|(a, b)| {
            if b - a < 2e-3 * (t1 - t0) {
                (a, a + 2e-3 * (t1 - t0))
            } else {
                (a, b)
            }
        })
        .collect();

    let body = titled(root, title)?;
    let panels = body.split_evenly((2, 1));
    let (top, bottom) = match panels.as_slice() {
        [a, b] => (a, b),
        _ => return Err("cannot split the drawing area".into()),
    };
    let (w, _) = top.dim_in_pixel();

    let names_lin = ["vx", "vy", "vz"];
    let names_ang = ["ωx", "ωy", "ωz"];
    let colours = [C_RED, C_GREEN, C_BLUE];

    // Shared horizontal layout, so that both time axes line up.
    const Y_AREA: u32 = 80;
    const RIGHT_AREA: u32 = 80;

    for (panel_idx, panel) in [top, bottom].into_iter().enumerate() {
        let angular = panel_idx == 1;
        let series = if angular { &ang } else { &lin };
        let names = if angular { names_ang } else { names_lin };
        let mut entries: Vec<Entry> = names
            .iter()
            .zip(colours)
            .map(|(n, c)| entry(Glyph::Line(c, 2), *n))
            .collect();
        if !angular {
            entries.push(entry(
                Glyph::Line(BLACK, 2),
                format!("‖e‖ ({e_unit}, right axis)"),
            ));
        }
        if !spans.is_empty() {
            entries.push(entry(
                Glyph::Fill(PHASE1_SHADE, RGBColor(240, 170, 90)),
                "FoV recovery (phase 1)",
            ));
        }
        let lh = legend_height(&entries, w)?;
        let (leg, plot) = panel.split_vertically(lh);
        draw_legend(&leg, &entries)?;

        let (y_lo, y_hi) =
            extent(series.iter().flatten().flatten().map(|p| p.1)).unwrap_or((0.0, 0.0));
        let (y0, y1) = pad_range(y_lo.min(0.0), y_hi.max(0.0), 0.06, 1.0);
        let y_fmt = tick_formatter(y1 - y0, N_Y);
        let y_desc = if angular {
            "angular velocity (deg/s)"
        } else {
            "linear velocity (cm/s)"
        };

        let mut builder = ChartBuilder::on(&plot);
        builder
            .margin_left(10)
            .margin_right(10)
            .margin_top(8)
            .margin_bottom(6)
            .x_label_area_size(if angular { 50 } else { 32 })
            .y_label_area_size(Y_AREA)
            .right_y_label_area_size(RIGHT_AREA);
        let (e0, e1) = zero_based(
            err.iter()
                .flatten()
                .map(|p| p.1)
                .fold(None, |a: Option<f64>, v| Some(a.map_or(v, |a| a.max(v)))),
            0.06,
            1.0,
        );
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
                .y_desc(format!("error norm ‖e‖ ({e_unit})"))
                .label_style((FONT, TICK_SIZE))
                .axis_desc_style((FONT, DESC_SIZE))
                .draw()
                .map_err(s)?;
        }

        chart
            .draw_series(
                spans
                    .iter()
                    .map(|&(a, b)| Rectangle::new([(a, y0), (b, y1)], PHASE1_SHADE.filled())),
            )
            .map_err(s)?;
        if y0 < 0.0 && y1 > 0.0 {
            chart
                .draw_series(LineSeries::new(
                    [(t0, 0.0), (t1, 0.0)],
                    C_ZERO.stroke_width(1),
                ))
                .map_err(s)?;
        }
        for (runs_k, colour) in series.iter().zip(colours) {
            draw_runs(&mut chart, runs_k, colour, 2)?;
        }
        if !angular {
            for r in &err {
                if r.len() == 1 {
                    chart
                        .draw_secondary_series(std::iter::once(Circle::new(
                            r[0],
                            3,
                            BLACK.filled(),
                        )))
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
    }
    Ok(())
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

// ------------------------------------------------------------------------------------------
// projection_plane
// ------------------------------------------------------------------------------------------

fn draw_projection_plane(
    root: &Area,
    traj: &[Option<(f64, f64)>],
    equilibria: &[(String, f64)],
    cloud: &[(f64, f64)],
    title: &str,
) -> DrawResult {
    const N_X: usize = 10;
    const N_Y: usize = 8;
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
    let lines = runs(traj.iter().copied());
    let pts = || lines.iter().flatten().chain(cloud.iter());
    let x_max = extent(pts().map(|p| p.0).chain(eqs.iter().map(|e| e.1))).map(|e| e.1);
    let y_max = extent(pts().map(|p| p.1)).map(|e| e.1);
    let (x0, x1) = zero_based(x_max, 0.06, 1.0);
    let (y0, y1) = zero_based(y_max, 0.08, 1.0);
    let x_fmt = tick_formatter(x1 - x0, N_X);
    let y_fmt = tick_formatter(y1 - y0, N_Y);

    let body = titled(root, title)?;
    let (w, _) = body.dim_in_pixel();
    let mut entries = Vec::new();
    if !cloud.is_empty() {
        entries.push(entry(Glyph::Dot(C_CLOUD), "random rigid displacements"));
    }
    entries.push(entry(Glyph::Line(C_BLUE, 2), "error trajectory"));
    entries.push(entry(Glyph::Circle(C_BLUE), "start"));
    entries.push(entry(Glyph::Triangle(C_BLUE), "end"));
    if !eqs.is_empty() {
        entries.push(entry(
            Glyph::Dashed(C_EQUILIBRIUM, 2),
            "undesired equilibria ‖ê_x‖",
        ));
    }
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

    // Equilibria: dashed verticals, labels staggered so that close lines stay readable.
    let label_font = (FONT, LEGEND_SIZE).into_font();
    let (px_range, _) = chart.plotting_area().get_pixel_range();
    let mut sorted: Vec<(&str, f64)> = eqs.clone();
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

    draw_runs(&mut chart, &lines, C_BLUE, 2)?;
    if let Some(&start) = lines.first().and_then(|r| r.first()) {
        chart
            .draw_series(std::iter::once(Circle::new(
                start,
                7,
                C_BLUE.stroke_width(2),
            )))
            .map_err(s)?;
    }
    if let Some(&end) = lines.last().and_then(|r| r.last()) {
        chart
            .draw_series(std::iter::once(TriangleMarker::new(
                end,
                8,
                C_BLUE.filled(),
            )))
            .map_err(s)?;
    }
    Ok(())
}

// ------------------------------------------------------------------------------------------
// image_plane
// ------------------------------------------------------------------------------------------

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

// ------------------------------------------------------------------------------------------
// Tests
// ------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// Directory for the PNGs: `VS3D_PLOT_DIR` if set (kept, for looking at them), else a
    /// temporary directory.
    fn out_dir() -> (Option<tempfile::TempDir>, PathBuf) {
        match std::env::var_os("VS3D_PLOT_DIR") {
            Some(d) => {
                let d = PathBuf::from(d);
                std::fs::create_dir_all(&d).expect("create VS3D_PLOT_DIR");
                (None, d)
            }
            None => {
                let t = tempfile::tempdir().expect("tempdir");
                let p = t.path().to_path_buf();
                (Some(t), p)
            }
        }
    }

    fn assert_png(path: &Path, min_bytes: u64) {
        let meta = std::fs::metadata(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            meta.len() > min_bytes,
            "{} is only {} bytes",
            path.display(),
            meta.len()
        );
        let mut sig = [0u8; 8];
        use std::io::Read;
        std::fs::File::open(path)
            .and_then(|mut f| f.read_exact(&mut sig))
            .expect("read PNG");
        assert_eq!(&sig, b"\x89PNG\r\n\x1a\n");
        let dir = path.parent().expect("plot has a folder");
        let leftovers: Vec<_> = std::fs::read_dir(dir)
            .expect("list plot folder")
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
            .collect();
        assert!(
            leftovers.is_empty(),
            "temporary file left behind: {leftovers:?}"
        );
    }

    /// A synthetic run: phase 1 (pure translation) up to t = 2 s, then an exponential
    /// convergence with a rotation.
    fn synthetic_samples() -> Vec<Sample> {
        let dt = 0.02;
        (0..=600)
            .map(|i| {
                let t = i as f64 * dt;
                let phase = if t < 2.0 { 1 } else { 2 };
                let decay = (-(t - 2.0).max(0.0) / 2.5).exp();
                let e = 0.35 * decay + 0.02 * (1.0 - t / 12.0).max(0.0);
                let twist = if phase == 1 {
                    [
                        0.01 * (1.0 - t / 2.0),
                        -0.006 * (1.0 - t / 2.0),
                        0.004,
                        0.0,
                        0.0,
                        0.0,
                    ]
                } else {
                    [
                        0.02 * decay,
                        -0.01 * decay * (t * 1.3).cos(),
                        -0.015 * decay,
                        0.1 * decay,
                        -0.05 * decay,
                        0.2 * decay * (t * 0.7).sin(),
                    ]
                };
                Sample {
                    t,
                    error_norm: e,
                    e_i_norm: e * (0.2 + 0.6 * (1.0 - decay)).min(0.9),
                    e_n_norm: e * (1.0 - (0.2 + 0.6 * (1.0 - decay)).min(0.9).powi(2)).sqrt(),
                    twist,
                    visible: 30,
                    n_features: 30,
                    phase,
                }
            })
            .collect()
    }

    fn synthetic_cloud() -> Vec<(f64, f64)> {
        // Deterministic pseudo-random points under a curved boundary.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..4000)
            .filter_map(|_| {
                let n = 0.6 * next();
                let i = 0.8 * next();
                (i < 0.8 * (1.0 - (n / 0.6).powi(2)).sqrt() + 0.05).then_some((n, i))
            })
            .collect()
    }

    fn k() -> Intrinsics {
        Intrinsics {
            fx: 600.0,
            fy: 600.0,
            cx: 320.0,
            cy: 240.0,
            width: 640,
            height: 480,
        }
    }

    fn synthetic_tracks() -> Vec<FeatureTrack> {
        (0..12)
            .map(|i| {
                let a = i as f64 / 12.0 * std::f64::consts::TAU;
                let start = (620.0 + 90.0 * a.cos(), 120.0 + 70.0 * a.sin());
                let mid = (470.0 + 90.0 * a.cos(), 200.0 + 70.0 * a.sin());
                let goal = (
                    320.0 + 60.0 * (a + 0.8).cos(),
                    250.0 + 60.0 * (a + 0.8).sin(),
                );
                let mut points = Vec::new();
                for j in 0..=40 {
                    let g = j as f64 / 40.0;
                    points.push((
                        start.0 + g * (mid.0 - start.0),
                        start.1 + g * (mid.1 - start.1),
                        1,
                    ));
                }
                for j in 1..=80 {
                    let g = j as f64 / 80.0;
                    let bend = 30.0 * (g * std::f64::consts::PI).sin();
                    points.push((
                        mid.0 + g * (goal.0 - mid.0) + bend,
                        mid.1 + g * (goal.1 - mid.1) - bend,
                        2,
                    ));
                }
                if i == 3 {
                    points.insert(60, (f64::NAN, 1.0, 2));
                }
                FeatureTrack {
                    id: i,
                    points,
                    target: Some(goal),
                }
            })
            .collect()
    }

    fn swept() -> (Vec<PixelEllipse>, PixelEllipse, PixelEllipse) {
        let a = PixelEllipse {
            u: 620.0,
            v: 120.0,
            ru: 130.0,
            rv: 130.0,
        };
        let b = PixelEllipse {
            u: 320.0,
            v: 250.0,
            ru: 100.0,
            rv: 100.0,
        };
        let sw = (0..=40)
            .map(|i| {
                let g = i as f64 / 40.0;
                PixelEllipse {
                    u: a.u + g * (b.u - a.u),
                    v: a.v + g * (b.v - a.v),
                    ru: a.ru + g * (b.ru - a.ru),
                    rv: a.rv + g * (b.rv - a.rv),
                }
            })
            .collect();
        (sw, a, b)
    }

    #[test]
    fn error_and_twist_writes_png() {
        let (_keep, dir) = out_dir();
        let p = dir.join("error_and_twist.png");
        let mut samples = synthetic_samples();
        samples[300].twist[1] = f64::NAN;
        samples[310].error_norm = f64::INFINITY;
        error_and_twist(&p, &samples, "Velocities and error norm (synthetic)").expect("plot");
        assert_png(&p, 20_000);
    }

    #[test]
    fn projection_plane_writes_png() {
        let (_keep, dir) = out_dir();
        let p = dir.join("projection_plane.png");
        let eq = vec![
            ("ρa".to_string(), 0.42),
            ("ρb".to_string(), 0.55),
            ("ρc".to_string(), 0.565),
        ];
        projection_plane(
            &p,
            &synthetic_samples(),
            &eq,
            &synthetic_cloud(),
            "Error on the plane (‖e_N‖, ‖e_I‖) (synthetic)",
        )
        .expect("plot");
        assert_png(&p, 20_000);
    }

    #[test]
    fn image_plane_writes_png() {
        let (_keep, dir) = out_dir();
        let p = dir.join("image_plane.png");
        let (sw, a, b) = swept();
        image_plane(
            &p,
            &k(),
            &synthetic_tracks(),
            &sw,
            Some(a),
            Some(b),
            "Image plane (synthetic)",
        )
        .expect("plot");
        assert_png(&p, 20_000);
    }

    /// Fig. 7-left-like: a portrait image, no recovery phase, features leaving the image,
    /// an initial ellipse partly outside; the velocities have spikes and the errors are small.
    #[test]
    fn variants_write_png() {
        let (_keep, dir) = out_dir();
        let k = Intrinsics {
            fx: 500.0,
            fy: 500.0,
            cx: 240.0,
            cy: 320.0,
            width: 480,
            height: 640,
        };
        let tracks: Vec<FeatureTrack> = (0..8)
            .map(|i| {
                let a = i as f64 / 8.0 * std::f64::consts::TAU;
                let points = (0..=60)
                    .map(|j| {
                        let g = j as f64 / 60.0;
                        let bulge = 260.0 * (g * std::f64::consts::PI).sin();
                        (
                            60.0 + 50.0 * a.cos() + g * 180.0 - bulge,
                            80.0 + 50.0 * a.sin() + g * 240.0,
                            2,
                        )
                    })
                    .collect();
                FeatureTrack {
                    id: i,
                    points,
                    target: Some((240.0 + 50.0 * a.cos(), 320.0 + 50.0 * a.sin())),
                }
            })
            .collect();
        let init = PixelEllipse {
            u: 60.0,
            v: 80.0,
            ru: 90.0,
            rv: 90.0,
        };
        let goal = PixelEllipse {
            u: 240.0,
            v: 320.0,
            ru: 80.0,
            rv: 80.0,
        };
        let p = dir.join("image_plane_portrait.png");
        image_plane(
            &p,
            &k,
            &tracks,
            &[init, goal],
            Some(init),
            Some(goal),
            "Portrait image, features leaving the FoV",
        )
        .expect("plot");
        assert_png(&p, 20_000);

        let samples: Vec<Sample> = synthetic_samples()
            .into_iter()
            .map(|mut s| {
                s.phase = 2;
                s.error_norm *= 0.01;
                s.e_i_norm *= 0.01;
                s.e_n_norm *= 0.01;
                if (s.t - 0.8).abs() < 0.05 {
                    s.twist[0] = -0.05;
                    s.twist[5] = 1.0;
                }
                s
            })
            .collect();
        let p = dir.join("error_and_twist_spikes.png");
        error_and_twist(&p, &samples, "Small error, velocity spikes, no recovery").expect("plot");
        assert_png(&p, 20_000);
        let p = dir.join("projection_plane_small.png");
        projection_plane(
            &p,
            &samples,
            &[("ρc".into(), 0.0031)],
            &[],
            "Small errors, no cloud",
        )
        .expect("plot");
        assert_png(&p, 10_000);
    }

    #[test]
    fn edge_cases() {
        let (_keep, dir) = out_dir();
        // Empty input is an error, not a panic, and leaves no file.
        let p = dir.join("empty.png");
        assert!(matches!(
            error_and_twist(&p, &[], "x"),
            Err(ReportError::Plot { .. })
        ));
        assert!(matches!(
            projection_plane(&p, &[], &[], &[], "x"),
            Err(ReportError::Plot { .. })
        ));
        assert!(matches!(
            image_plane(&p, &k(), &[], &[], None, None, "x"),
            Err(ReportError::Plot { .. })
        ));
        assert!(!p.exists());

        // A single all-zero sample.
        let zero = Sample {
            t: 0.0,
            error_norm: 0.0,
            e_i_norm: 0.0,
            e_n_norm: 0.0,
            twist: [0.0; 6],
            visible: 0,
            n_features: 0,
            phase: 2,
        };
        let p1 = dir.join("single_twist.png");
        error_and_twist(&p1, &[zero], "").expect("plot");
        assert_png(&p1, 5_000);
        let p2 = dir.join("single_plane.png");
        projection_plane(
            &p2,
            &[zero],
            &[("ρa".into(), f64::NAN)],
            &[],
            "single all-zero sample",
        )
        .expect("plot");
        assert_png(&p2, 5_000);

        // A feature far outside the image and a degenerate ellipse: clipped, no panic.
        let far = FeatureTrack {
            id: 0,
            points: vec![(100.0, 100.0, 1), (1e9, -1e9, 2), (f64::NAN, 0.0, 2)],
            target: Some((f64::INFINITY, 0.0)),
        };
        let p3 = dir.join("far.png");
        let bad = PixelEllipse {
            u: 0.0,
            v: 0.0,
            ru: 0.0,
            rv: f64::NAN,
        };
        image_plane(
            &p3,
            &k(),
            &[far],
            &[bad],
            None,
            Some(PixelEllipse {
                u: 320.0,
                v: 240.0,
                ru: 50.0,
                rv: 50.0,
            }),
            "far away",
        )
        .expect("plot");
        assert_png(&p3, 5_000);

        // A missing directory maps to an error.
        let p4 = dir.join("no/such/dir/x.png");
        assert!(error_and_twist(&p4, &[zero], "x").is_err());
    }

    #[test]
    fn clip_polyline_splits_at_the_border() {
        let r = Rect {
            x0: 0.0,
            x1: 10.0,
            y0: 0.0,
            y1: 10.0,
        };
        let pieces = r.clip_polyline(&[(5.0, 5.0), (15.0, 5.0), (15.0, 7.0), (5.0, 7.0)]);
        assert_eq!(pieces.len(), 2);
        assert_eq!(pieces[0], vec![(5.0, 5.0), (10.0, 5.0)]);
        assert_eq!(pieces[1], vec![(10.0, 7.0), (5.0, 7.0)]);
        assert!(r.clip_polyline(&[(-1.0, -1.0), (-2.0, 20.0)]).is_empty());
    }

    #[test]
    fn tick_labels_are_trimmed() {
        let f = tick_formatter(4.0, 8);
        assert_eq!(f(&0.5), "0.5");
        assert_eq!(f(&2.0), "2");
        assert_eq!(f(&-1e-9), "0");
    }
}
