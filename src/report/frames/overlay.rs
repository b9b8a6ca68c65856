//! Drawing of one key frame: the grey camera image turned BGR, the swept FoV fill, the FoV
//! ellipses (42), feature markers and segments, caption and legend boxes, through OpenCV's
//! `imgproc` with sub-pixel fixed-point coordinates. Everything is clipped first by the
//! shared [`Rect`] clipper (the image grown by `CLIP_MARGIN`).

use super::{check_draw_size, cv, plot_err, Overlay, ReportError};
use crate::fov::PixelEllipse;
use crate::imageio::encode_png;
use crate::report::clip::Rect;
use opencv::core::{self, Mat, Point, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use std::collections::HashMap;
use std::path::Path;

// Colours, BGR.
const ORANGE: Scalar = Scalar::new(0.0, 140.0, 255.0, 0.0);
const SWEPT_FILL: Scalar = Scalar::new(0.0, 150.0, 255.0, 0.0);
const GREEN: Scalar = Scalar::new(40.0, 215.0, 40.0, 0.0);
const YELLOW: Scalar = Scalar::new(0.0, 230.0, 255.0, 0.0);
const CYAN: Scalar = Scalar::new(255.0, 210.0, 0.0, 0.0);
const MAGENTA: Scalar = Scalar::new(255.0, 60.0, 230.0, 0.0);
const RED: Scalar = Scalar::new(30.0, 30.0, 255.0, 0.0);
const DARK: Scalar = Scalar::new(20.0, 20.0, 20.0, 0.0);
const WHITE: Scalar = Scalar::new(245.0, 245.0, 245.0, 0.0);

/// Opacity of the swept-region fill.
const SWEPT_ALPHA: f64 = 0.30;
/// Brightness kept under the caption and legend boxes.
const BOX_KEEP: f64 = 0.25;
/// Sub-pixel bits passed to the OpenCV drawing calls.
const SHIFT: i32 = 4;
const ONE: f64 = (1 << SHIFT) as f64;
/// Geometry is clipped to the image grown by this margin (px), beyond any stroke width.
/// Draw `o` over its grey image; returns BGR 8-bit pixels, `width * height * 3` bytes, no padding.
pub fn render_overlay(o: &Overlay) -> Result<Vec<u8>, ReportError> {
    let label = "camera view";
    let mat = render_mat(o, label)?;
    Ok(mat.data_bytes().map_err(cv(label))?.to_vec())
}

/// Render `o` and write it as a PNG at `path` (atomically).
pub fn write_keyframe(path: &Path, o: &Overlay) -> Result<(), ReportError> {
    let label = path.display().to_string();
    let mat = render_mat(o, &label)?;
    let png = encode_png(&mat, &label)?;
    Ok(crate::imageio::write_file(path, &png)?)
}

const CLIP_MARGIN: f64 = 32.0;
const FONT: i32 = imgproc::FONT_HERSHEY_SIMPLEX;

pub(super) fn render_mat(o: &Overlay, label: &str) -> Result<Mat, ReportError> {
    let (w, h) = (o.width, o.height);
    check_draw_size(w, h, label)?;
    if o.stride < w {
        return Err(plot_err(label, format!("stride {} < width {w}", o.stride)));
    }
    let need = (o.stride as usize)
        .checked_mul(h as usize - 1)
        .and_then(|n| n.checked_add(w as usize))
        .ok_or_else(|| plot_err(label, "image size overflows"))?;
    if o.grey.len() < need {
        return Err(plot_err(
            label,
            format!(
                "grey buffer has {} bytes, {w}x{h} with stride {} needs {need}",
                o.grey.len(),
                o.stride
            ),
        ));
    }

    // Grey → BGR.
    let mut img =
        Mat::new_rows_cols_with_default(h as i32, w as i32, core::CV_8UC3, Scalar::all(0.0))
            .map_err(cv(label))?;
    {
        let dst = img.data_bytes_mut().map_err(cv(label))?;
        for (row, out) in dst.chunks_exact_mut(w as usize * 3).enumerate() {
            let start = row * o.stride as usize;
            for (px, &g) in out
                .chunks_exact_mut(3)
                .zip(&o.grey[start..start + w as usize])
            {
                px.fill(g);
            }
        }
    }

    let mut d = Drawer::new(&mut img, label, w, h);

    // Swept region: every ellipse filled opaque into a copy, blended back once, so that
    // overlapping ellipses do not stack up.
    let swept: Vec<Vec<Pt>> = o
        .swept
        .iter()
        .filter_map(|e| d.ellipse_polygon(e))
        .collect();
    if !swept.is_empty() {
        let mut layer = d.img.try_clone().map_err(cv(label))?;
        for poly in &swept {
            let pts = to_cv(poly);
            imgproc::fill_convex_poly(&mut layer, &pts, SWEPT_FILL, imgproc::LINE_AA, SHIFT)
                .map_err(cv(label))?;
        }
        let mut out = Mat::default();
        core::add_weighted(
            &*d.img,
            1.0 - SWEPT_ALPHA,
            &layer,
            SWEPT_ALPHA,
            0.0,
            &mut out,
            -1,
        )
        .map_err(cv(label))?;
        *d.img = out;
    }

    let stroke = d.px(2.0).max(1.0).round() as i32;
    if let Some(e) = &o.target_ellipse {
        d.ellipse_outline(e, GREEN, stroke)?;
    }
    if let Some(e) = &o.current_ellipse {
        d.ellipse_outline(e, ORANGE, stroke)?;
    }

    let targets: HashMap<u64, (f64, f64)> =
        o.target.iter().map(|&(id, u, v)| (id, (u, v))).collect();
    for &(id, u, v) in o.tracked {
        if let Some(&(tu, tv)) = targets.get(&id) {
            d.segment(Pt::new(u, v), Pt::new(tu, tv), YELLOW, 1)?;
        }
    }
    for &(_, u, v) in o.target {
        d.square(Pt::new(u, v), d.px(5.0), GREEN, stroke)?;
    }
    let reacquired: std::collections::HashSet<u64> = o.reacquired.iter().copied().collect();
    let mut n_new = 0;
    for &(id, u, v) in o.tracked {
        let new = reacquired.contains(&id);
        n_new += usize::from(new);
        d.dot(Pt::new(u, v), d.px(4.0), if new { MAGENTA } else { CYAN })?;
    }
    for &(u, v) in o.dropped {
        d.cross(Pt::new(u, v), d.px(5.0), RED, stroke)?;
    }

    d.caption(o.caption)?;

    let mut legend = Vec::new();
    if o.tracked.len() > n_new {
        legend.push((Icon::Dot(CYAN), "current"));
    }
    if n_new > 0 {
        legend.push((Icon::Dot(MAGENTA), "re-acquired"));
    }
    if !o.target.is_empty() {
        legend.push((Icon::Square(GREEN), "target"));
    }
    if !o.dropped.is_empty() {
        legend.push((Icon::Cross(RED), "dropped"));
    }
    if o.current_ellipse.is_some() {
        legend.push((Icon::Stroke(ORANGE), "FoV ellipse"));
    }
    if o.target_ellipse.is_some() {
        legend.push((Icon::Stroke(GREEN), "target FoV"));
    }
    if !swept.is_empty() {
        legend.push((Icon::Fill(SWEPT_FILL), "swept FoV"));
    }
    d.legend(&legend)?;
    Ok(img)
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Pt {
    pub(super) x: f64,
    pub(super) y: f64,
}

impl Pt {
    pub(super) fn new(x: f64, y: f64) -> Self {
        Pt { x, y }
    }
    fn finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }
    /// Fixed-point OpenCV point (only for coordinates already inside the clip box).
    fn cv(self) -> Point {
        Point::new((self.x * ONE).round() as i32, (self.y * ONE).round() as i32)
    }
}

fn to_cv(poly: &[Pt]) -> Vector<Point> {
    poly.iter().map(|p| p.cv()).collect()
}

/// The part of segment `a b` inside `clip` (Liang–Barsky, [`Rect::clip_segment`]); `None`
/// for non-finite end points.
pub(super) fn clip_segment(clip: &Rect, a: Pt, b: Pt) -> Option<(Pt, Pt)> {
    if !a.finite() || !b.finite() {
        return None;
    }
    clip.clip_segment((a.x, a.y), (b.x, b.y))
        .map(|(p, q)| (Pt::new(p.0, p.1), Pt::new(q.0, q.1)))
}

/// `poly` (closed) clipped to `clip` (Sutherland–Hodgman, [`Rect::clip_polygon`]); empty if
/// nothing is left.
pub(super) fn clip_polygon(clip: &Rect, poly: &[Pt]) -> Vec<Pt> {
    let pts: Vec<(f64, f64)> = poly.iter().map(|p| (p.x, p.y)).collect();
    clip.clip_polygon(&pts)
        .into_iter()
        .map(|(x, y)| Pt::new(x, y))
        .collect()
}

#[derive(Debug, Clone, Copy)]
enum Icon {
    Dot(Scalar),
    Square(Scalar),
    Cross(Scalar),
    Stroke(Scalar),
    Fill(Scalar),
}

/// Drawing helpers over one BGR image: clipping, fixed-point coordinates, sizes that grow
/// with the image.
struct Drawer<'m> {
    img: &'m mut Mat,
    label: &'m str,
    w: u32,
    h: u32,
    clip: Rect,
    /// Size scale: 1 for a 480-px short side.
    scale: f64,
}

impl<'m> Drawer<'m> {
    fn new(img: &'m mut Mat, label: &'m str, w: u32, h: u32) -> Self {
        let clip = Rect {
            x0: -CLIP_MARGIN,
            x1: w as f64 + CLIP_MARGIN,
            y0: -CLIP_MARGIN,
            y1: h as f64 + CLIP_MARGIN,
        };
        let scale = (w.min(h) as f64 / 480.0).clamp(0.5, 4.0);
        Drawer {
            img,
            label,
            w,
            h,
            clip,
            scale,
        }
    }

    /// `v` pixels at a 480-px short side, scaled to this image.
    fn px(&self, v: f64) -> f64 {
        v * self.scale
    }

    /// The ellipse as a polygon fine enough to be smooth (sag below ~1/4 px), clipped to the
    /// box; `None` for invalid or invisible ellipses.
    fn ellipse_polygon(&self, e: &PixelEllipse) -> Option<Vec<Pt>> {
        let ok = |x: f64| x.is_finite();
        if !(ok(e.u) && ok(e.v) && ok(e.ru) && ok(e.rv)) || e.ru <= 0.0 || e.rv <= 0.0 {
            return None;
        }
        let c = &self.clip;
        if e.u + e.ru < c.x0 || e.u - e.ru > c.x1 || e.v + e.rv < c.y0 || e.v - e.rv > c.y1 {
            return None;
        }
        let r = e.ru.max(e.rv);
        let n = (std::f64::consts::PI * (2.0 * r).sqrt())
            .ceil()
            .clamp(24.0, 8192.0) as usize;
        let poly: Vec<Pt> = (0..n)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / n as f64;
                Pt::new(e.u + e.ru * a.cos(), e.v + e.rv * a.sin())
            })
            .collect();
        let clipped = clip_polygon(&self.clip, &poly);
        (!clipped.is_empty()).then_some(clipped)
    }

    fn ellipse_outline(
        &mut self,
        e: &PixelEllipse,
        color: Scalar,
        thickness: i32,
    ) -> Result<(), ReportError> {
        if let Some(poly) = self.ellipse_polygon(e) {
            self.closed_polyline(to_cv(&poly), color, thickness)?;
        }
        Ok(())
    }

    /// One closed, anti-aliased outline through `pts` (sub-pixel coordinates).
    fn closed_polyline(
        &mut self,
        pts: Vector<Point>,
        color: Scalar,
        thickness: i32,
    ) -> Result<(), ReportError> {
        let mut polys = Vector::<Vector<Point>>::new();
        polys.push(pts);
        imgproc::polylines(
            self.img,
            &polys,
            true,
            color,
            thickness,
            imgproc::LINE_AA,
            SHIFT,
        )
        .map_err(cv(self.label))
    }

    fn segment(&mut self, a: Pt, b: Pt, color: Scalar, thickness: i32) -> Result<(), ReportError> {
        if let Some((a, b)) = clip_segment(&self.clip, a, b) {
            imgproc::line(
                self.img,
                a.cv(),
                b.cv(),
                color,
                thickness,
                imgproc::LINE_AA,
                SHIFT,
            )
            .map_err(cv(self.label))?;
        }
        Ok(())
    }

    /// A marker centred at `p` is drawn only if `p` is finite and inside the clip box.
    fn visible(&self, p: Pt) -> bool {
        p.finite() && self.clip.contains((p.x, p.y))
    }

    fn dot(&mut self, p: Pt, r: f64, color: Scalar) -> Result<(), ReportError> {
        if !self.visible(p) {
            return Ok(());
        }
        let rf = (r * ONE).round() as i32;
        let ro = ((r + 1.0) * ONE).round() as i32;
        imgproc::circle(
            self.img,
            p.cv(),
            ro,
            DARK,
            imgproc::FILLED,
            imgproc::LINE_AA,
            SHIFT,
        )
        .map_err(cv(self.label))?;
        imgproc::circle(
            self.img,
            p.cv(),
            rf,
            color,
            imgproc::FILLED,
            imgproc::LINE_AA,
            SHIFT,
        )
        .map_err(cv(self.label))
    }

    fn square(
        &mut self,
        p: Pt,
        half: f64,
        color: Scalar,
        thickness: i32,
    ) -> Result<(), ReportError> {
        if !self.visible(p) {
            return Ok(());
        }
        let corners = [(-half, -half), (half, -half), (half, half), (-half, half)];
        let pts = corners
            .iter()
            .map(|&(dx, dy)| Pt::new(p.x + dx, p.y + dy).cv())
            .collect();
        self.closed_polyline(pts, color, thickness)
    }

    fn cross(
        &mut self,
        p: Pt,
        half: f64,
        color: Scalar,
        thickness: i32,
    ) -> Result<(), ReportError> {
        if !self.visible(p) {
            return Ok(());
        }
        for (dx, dy) in [(half, half), (half, -half)] {
            let (a, b) = (Pt::new(p.x - dx, p.y - dy), Pt::new(p.x + dx, p.y + dy));
            self.segment(a, b, color, thickness)?;
        }
        Ok(())
    }

    fn text_size(
        &self,
        text: &str,
        scale: f64,
        thickness: i32,
    ) -> Result<(i32, i32, i32), ReportError> {
        let mut baseline = 0;
        let s = imgproc::get_text_size(text, FONT, scale, thickness, &mut baseline)
            .map_err(cv(self.label))?;
        Ok((s.width, s.height, baseline))
    }

    fn text(
        &mut self,
        text: &str,
        x: i32,
        baseline_y: i32,
        scale: f64,
        thickness: i32,
    ) -> Result<(), ReportError> {
        imgproc::put_text(
            self.img,
            text,
            Point::new(x, baseline_y),
            FONT,
            scale,
            WHITE,
            thickness,
            imgproc::LINE_AA,
            false,
        )
        .map_err(cv(self.label))
    }

    /// Darken `[x, x+w) × [y, y+h)` (clamped to the image) to `BOX_KEEP` of its brightness.
    fn shade(&mut self, x: i32, y: i32, w: i32, h: i32) -> Result<(), ReportError> {
        let (iw, ih) = (self.w as i64, self.h as i64);
        let x0 = (x as i64).clamp(0, iw) as usize;
        let x1 = (x as i64 + w as i64).clamp(0, iw) as usize;
        let y0 = (y as i64).clamp(0, ih) as usize;
        let y1 = (y as i64 + h as i64).clamp(0, ih) as usize;
        let row_bytes = self.w as usize * 3;
        let data = self.img.data_bytes_mut().map_err(cv(self.label))?;
        for row in data.chunks_exact_mut(row_bytes).take(y1).skip(y0) {
            for b in &mut row[x0 * 3..x1 * 3] {
                *b = (*b as f64 * BOX_KEEP).round() as u8;
            }
        }
        Ok(())
    }

    /// The caption lines in a dark box at the top-left, shrunk to fit the width.
    fn caption(&mut self, caption: &str) -> Result<(), ReportError> {
        let lines: Vec<String> = caption
            .split('\n')
            .map(ascii_text)
            .map(|l| l.trim_end().to_string())
            .collect();
        let last = lines.iter().rposition(|l| !l.trim().is_empty());
        let Some(last) = last else { return Ok(()) };
        let lines = &lines[..=last];

        let margin = self.px(8.0).round() as i32;
        let pad = self.px(7.0).round() as i32;
        let thickness = self.px(1.2).round().max(1.0) as i32;
        let mut scale = self.px(0.6);
        let avail = self.w as i32 - 2 * (margin + pad);
        let widest = lines
            .iter()
            .map(|l| self.text_size(l, scale, thickness).map(|s| s.0))
            .try_fold(0, |m, w| w.map(|w| m.max(w)))?;
        if widest > avail && widest > 0 {
            scale *= (avail.max(1) as f64 / widest as f64).max(0.2);
        }
        let (_, th, base) = self.text_size("Ag|", scale, thickness)?;
        let line_h = th + base + self.px(5.0).round() as i32;
        // At most the lines that fit in the top 60 % of the image (the legend is at the bottom).
        let room = (0.6 * self.h as f64 - (margin + 2 * pad) as f64) / line_h.max(1) as f64;
        let lines = &lines[..lines.len().min(room.floor().max(1.0) as usize)];
        let widest = lines
            .iter()
            .map(|l| self.text_size(l, scale, thickness).map(|s| s.0))
            .try_fold(0, |m, w| w.map(|w| m.max(w)))?;
        let box_h = pad * 2 + line_h * lines.len() as i32 - self.px(5.0).round() as i32;
        self.shade(margin, margin, widest + 2 * pad, box_h)?;
        for (i, l) in lines.iter().enumerate() {
            let y = margin + pad + th + i as i32 * line_h;
            self.text(l, margin + pad, y, scale, thickness)?;
        }
        Ok(())
    }

    /// A one- or multi-row legend in a dark box at the bottom-left.
    fn legend(&mut self, items: &[(Icon, &str)]) -> Result<(), ReportError> {
        if items.is_empty() {
            return Ok(());
        }
        let margin = self.px(8.0).round() as i32;
        let pad = self.px(6.0).round() as i32;
        let scale = self.px(0.45);
        let thickness = 1;
        let icon = self.px(14.0).round() as i32;
        let gap = self.px(5.0).round() as i32;
        let spacing = self.px(14.0).round() as i32;
        let (_, th, base) = self.text_size("Ag", scale, thickness)?;
        let row_h = th.max(icon) + base;
        let avail = self.w as i32 - 2 * (margin + pad);

        // Flow layout: (x offset, row) of each item.
        let mut placed = Vec::with_capacity(items.len());
        let (mut x, mut row, mut widest) = (0, 0, 0);
        for &(ic, text) in items {
            let tw = self.text_size(text, scale, thickness)?.0;
            let item_w = icon + gap + tw;
            if x > 0 && x + item_w > avail {
                x = 0;
                row += 1;
            }
            placed.push((ic, text, x, row));
            widest = widest.max(x + item_w);
            x += item_w + spacing;
        }
        let rows = row + 1;
        let row_step = row_h + self.px(4.0).round() as i32;
        let box_h = 2 * pad + rows * row_step - self.px(4.0).round() as i32;
        let box_y = self.h as i32 - margin - box_h;
        if box_y < 0 {
            return Ok(()); // image too small for a legend
        }
        self.shade(margin, box_y, widest + 2 * pad, box_h)?;
        for (ic, text, x, row) in placed {
            let left = (margin + pad + x) as f64;
            let top = (box_y + pad + row * row_step) as f64;
            let cy = top + (th as f64) / 2.0 + 1.0;
            let cx = left + icon as f64 / 2.0;
            let half = icon as f64 / 2.0;
            match ic {
                Icon::Dot(c) => self.dot(Pt::new(cx, cy), self.px(4.0), c)?,
                Icon::Square(c) => self.square(Pt::new(cx, cy), self.px(5.0), c, 2)?,
                Icon::Cross(c) => self.cross(Pt::new(cx, cy), self.px(5.0), c, 2)?,
                Icon::Stroke(c) => {
                    self.segment(Pt::new(left, cy), Pt::new(left + 2.0 * half, cy), c, 2)?
                }
                Icon::Fill(c) => {
                    let r = self.px(5.0);
                    let pts: Vector<Point> = [(-half, -r), (half, -r), (half, r), (-half, r)]
                        .iter()
                        .map(|&(dx, dy)| Pt::new(cx + dx, cy + dy).cv())
                        .collect();
                    imgproc::fill_convex_poly(self.img, &pts, c, imgproc::LINE_AA, SHIFT)
                        .map_err(cv(self.label))?;
                }
            }
            self.text(
                text,
                margin + pad + x + icon + gap,
                (top as i32) + th,
                scale,
                thickness,
            )?;
        }
        Ok(())
    }
}

/// Transliterate `s` to printable ASCII for the Hershey fonts.
pub(super) fn ascii_text(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        let rep: &str = match c {
            ' '..='~' => {
                out.push(c);
                continue;
            }
            '\u{300}'..='\u{36f}' => "", // combining marks
            '‖' | '∥' | '│' | '¦' => "|",
            '−' | '–' | '—' | '‐' | '‑' => "-",
            '×' => "x",
            '·' | '•' | '⋅' => ".",
            '…' => "...",
            '≤' => "<=",
            '≥' => ">=",
            '≠' => "!=",
            '≈' | '∼' => "~",
            '±' => "+/-",
            '→' => "->",
            '←' => "<-",
            '°' => " deg",
            'µ' | 'μ' => "u",
            '²' => "^2",
            '³' => "^3",
            '⁺' => "+",
            'ᵀ' => "^T",
            '‘' | '’' | '′' => "'",
            '“' | '”' | '″' => "\"",
            'α' => "alpha",
            'β' => "beta",
            'γ' => "gamma",
            'δ' => "delta",
            'Δ' => "Delta",
            'ε' => "eps",
            'θ' => "theta",
            'λ' => "lambda",
            'ρ' => "rho",
            'σ' => "sigma",
            'ω' => "w",
            'Ω' => "W",
            c if c.is_whitespace() || c.is_control() => " ",
            _ => "?",
        };
        out.push_str(rep);
    }
    out
}
