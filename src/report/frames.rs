//! "Camera view" key frames and videos of a visual-servoing run, drawn with OpenCV
//! (`opencv` crate over the system OpenCV 4.x: `imgproc`, `imgcodecs`, `videoio`).
//!
//! * [`render_overlay`] draws an [`Overlay`] over the 8-bit grey camera image and returns the
//!   BGR pixels: the swept field-of-view region as a translucent orange fill, the FoV wrapping
//!   ellipse (42) of the current features (orange) and of the target features (green), for each
//!   tracked feature a thin yellow line from its current pixel (cyan dot) to its target pixel
//!   (green square), the features dropped this frame as red crosses, the caption in a dark box
//!   at the top-left and a small legend at the bottom-left.
//! * [`write_keyframe`] writes that image as a PNG; [`VideoSink`] appends it to an MJPG `.avi`
//!   (OpenCV's built-in AVI/MJPEG writer, which needs no external codec).
//!
//! Every file goes through the one atomic writer ([`crate::atomic`]): an interrupted run never
//! leaves a truncated file under the final name. OpenCV failures become [`ReportError::Plot`],
//! file system failures [`ReportError::Io`] (or [`ReportError::Image`] for PNG files). Inputs are validated: nothing here panics on bad data,
//! and non-finite or far out-of-image coordinates are skipped or clipped.
//!
//! The Hershey fonts of OpenCV only have ASCII glyphs: captions are transliterated
//! (`‖e‖` → `|e|`, `−` → `-`, `ω` → `w`, ...; any other non-ASCII character becomes `?`).

use super::ReportError;
use crate::atomic::AtomicFile;
use crate::fov::PixelEllipse;
use crate::imageio::encode_png;
#[cfg(test)]
use crate::imageio::ImageError;
use opencv::core::{self, Mat, Point, Scalar, Size, Vector};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// What to draw over one camera image.
#[derive(Debug, Clone, Copy)]
pub struct Overlay<'a> {
    /// 8-bit grey camera image, row-major, `stride` bytes per row.
    pub grey: &'a [u8],
    pub width: u32,
    pub height: u32,
    pub stride: u32,
    /// `(id, u, v)` of the tracked features in the control (pixels).
    pub tracked: &'a [(u64, f64, f64)],
    /// `(id, u*, v*)` target pixels of the same ids.
    pub target: &'a [(u64, f64, f64)],
    /// `(u, v)` of the features dropped this frame.
    pub dropped: &'a [(f64, f64)],
    /// FoV wrapping ellipse (42) of the current features.
    pub current_ellipse: Option<PixelEllipse>,
    /// FoV wrapping ellipse of the target features.
    pub target_ellipse: Option<PixelEllipse>,
    /// Swept FoV region (union of ellipses), drawn as a translucent fill.
    pub swept: &'a [PixelEllipse],
    /// Caption at the top-left, e.g. `"t = 3.20 s  ‖e‖ = 0.1234 m  n = 37  phase 2"`;
    /// `'\n'` starts a new line.
    pub caption: &'a str,
}

/// Largest image side [`render_overlay`] draws: OpenCV's drawing code keeps coordinates in
/// 16.16 fixed point, so larger images would overflow.
pub const MAX_DRAW_SIDE: u32 = 16_384;

// Colours, BGR.
const ORANGE: Scalar = Scalar::new(0.0, 140.0, 255.0, 0.0);
const SWEPT_FILL: Scalar = Scalar::new(0.0, 150.0, 255.0, 0.0);
const GREEN: Scalar = Scalar::new(40.0, 215.0, 40.0, 0.0);
const YELLOW: Scalar = Scalar::new(0.0, 230.0, 255.0, 0.0);
const CYAN: Scalar = Scalar::new(255.0, 210.0, 0.0, 0.0);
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
const CLIP_MARGIN: f64 = 32.0;
const FONT: i32 = imgproc::FONT_HERSHEY_SIMPLEX;

// ---------------------------------------------------------------------------------------------
// Public API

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

/// An MJPG `.avi` video of rendered overlays, written to a temporary beside the target
/// ([`crate::atomic`]) and given its final name by [`VideoSink::finish`]. A sink dropped
/// without `finish` removes its temporary, so an incomplete video is never presented as
/// complete.
pub struct VideoSink {
    writer: videoio::VideoWriter,
    path: PathBuf,
    tmp: AtomicFile,
    width: u32,
    height: u32,
    frames: u64,
}

impl std::fmt::Debug for VideoSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoSink")
            .field("path", &self.path)
            .field("tmp", &self.tmp.tmp_path())
            .field("width", &self.width)
            .field("height", &self.height)
            .field("frames", &self.frames)
            .finish()
    }
}

impl VideoSink {
    /// Open an MJPG/AVI writer for `width × height` frames at `fps`. `path` should end in
    /// `.avi`. Fails if the parameters are invalid or OpenCV cannot open the writer (for
    /// instance, the folder does not exist).
    pub fn create(path: &Path, fps: f64, width: u32, height: u32) -> Result<Self, ReportError> {
        let label = path.display().to_string();
        if !(fps.is_finite() && fps > 0.0 && fps <= 1000.0) {
            return Err(plot_err(
                &label,
                format!("invalid frame rate {fps} (want 0 < fps <= 1000)"),
            ));
        }
        check_draw_size(width, height, &label)?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            if !dir.is_dir() {
                return Err(plot_err(
                    &label,
                    format!(
                        "cannot open a video writer: folder {} does not exist",
                        dir.display()
                    ),
                ));
            }
        }
        let tmp = AtomicFile::create(path)
            .map_err(|e| plot_err(&label, format!("cannot open a video writer: {e}")))?;
        let tmp_s = tmp
            .tmp_path()
            .to_str()
            .ok_or_else(|| plot_err(&label, "video path is not valid UTF-8"))?;
        let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').map_err(cv(&label))?;
        let size = Size::new(width as i32, height as i32);
        // OpenCV's own AVI/MJPEG writer first (no external codec needed), then any backend.
        let mut last_err = String::from("the writer did not open");
        for backend in [videoio::CAP_OPENCV_MJPEG, videoio::CAP_ANY] {
            match videoio::VideoWriter::new_with_backend(tmp_s, backend, fourcc, fps, size, true) {
                Ok(w) => {
                    if w.is_opened().unwrap_or(false) {
                        return Ok(VideoSink {
                            writer: w,
                            path: path.to_path_buf(),
                            tmp,
                            width,
                            height,
                            frames: 0,
                        });
                    }
                }
                Err(e) => last_err = e.to_string(),
            }
        }
        let shown = tmp.tmp_path().display().to_string();
        drop(tmp);
        Err(plot_err(
            &label,
            format!("cannot open an MJPG/AVI video writer for {} ({last_err}); does the folder exist and is it writable?", shown),
        ))
    }

    /// Render `o` and append it as the next frame; its size must be the sink's.
    pub fn push(&mut self, o: &Overlay) -> Result<(), ReportError> {
        let label = self.path.display().to_string();
        if o.width != self.width || o.height != self.height {
            return Err(plot_err(
                &label,
                format!(
                    "frame is {}x{}, the video is {}x{}",
                    o.width, o.height, self.width, self.height
                ),
            ));
        }
        let mat = render_mat(o, &label)?;
        self.writer.write(&mat).map_err(cv(&label))?;
        self.frames += 1;
        Ok(())
    }

    /// Frames pushed so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// The final path of the video.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Close the video and rename it to its final name. A video without frames is an error
    /// (and its temporary file is removed).
    pub fn finish(mut self) -> Result<(), ReportError> {
        let label = self.path.display().to_string();
        self.writer.release().map_err(cv(&label))?;
        if self.frames == 0 {
            return Err(plot_err(&label, "video has no frames"));
        }
        let io = |source| ReportError::Io {
            path: label.clone(),
            source,
        };
        let len = std::fs::metadata(self.tmp.tmp_path()).map_err(io)?.len();
        if len == 0 {
            return Err(plot_err(
                &label,
                format!(
                    "video writer produced an empty file {}",
                    self.tmp.tmp_path().display()
                ),
            ));
        }
        self.tmp.commit().map_err(io)
    }
}

// ---------------------------------------------------------------------------------------------
// Errors and files

fn plot_err(label: &str, msg: impl Into<String>) -> ReportError {
    ReportError::Plot {
        path: label.to_string(),
        msg: msg.into(),
    }
}

/// `map_err` adapter for OpenCV errors.
fn cv(label: &str) -> impl Fn(opencv::Error) -> ReportError + '_ {
    move |e| plot_err(label, format!("OpenCV: {e}"))
}

fn check_draw_size(w: u32, h: u32, label: &str) -> Result<(), ReportError> {
    if w == 0 || h == 0 || w > MAX_DRAW_SIDE || h > MAX_DRAW_SIDE {
        return Err(plot_err(
            label,
            format!("invalid image size {w}x{h} (each side 1..={MAX_DRAW_SIDE})"),
        ));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Rendering

fn render_mat(o: &Overlay, label: &str) -> Result<Mat, ReportError> {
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
    for &(_, u, v) in o.tracked {
        d.dot(Pt::new(u, v), d.px(4.0), CYAN)?;
    }
    for &(u, v) in o.dropped {
        d.cross(Pt::new(u, v), d.px(5.0), RED, stroke)?;
    }

    d.caption(o.caption)?;

    let mut legend = Vec::new();
    if !o.tracked.is_empty() {
        legend.push((Icon::Dot(CYAN), "current"));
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
struct Pt {
    x: f64,
    y: f64,
}

impl Pt {
    fn new(x: f64, y: f64) -> Self {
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

/// Axis-aligned clip box.
#[derive(Debug, Clone, Copy)]
struct Clip {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
}

impl Clip {
    fn rect(&self) -> super::plots::Rect {
        super::plots::Rect {
            x0: self.x0,
            x1: self.x1,
            y0: self.y0,
            y1: self.y1,
        }
    }

    fn contains(&self, p: Pt) -> bool {
        self.rect().contains((p.x, p.y))
    }

    /// The part of segment `a b` inside the box (Liang–Barsky, shared with the plots).
    fn segment(&self, a: Pt, b: Pt) -> Option<(Pt, Pt)> {
        if !a.finite() || !b.finite() {
            return None;
        }
        self.rect()
            .clip_segment((a.x, a.y), (b.x, b.y))
            .map(|(p, q)| (Pt::new(p.0, p.1), Pt::new(q.0, q.1)))
    }

    /// Sutherland–Hodgman: `poly` (closed) clipped to the box; empty if nothing is left.
    fn polygon(&self, poly: &[Pt]) -> Vec<Pt> {
        let mut out: Vec<Pt> = poly.to_vec();
        for side in 0..4 {
            if out.is_empty() {
                break;
            }
            let inside = |p: Pt| match side {
                0 => p.x >= self.x0,
                1 => p.x <= self.x1,
                2 => p.y >= self.y0,
                _ => p.y <= self.y1,
            };
            let cut = |a: Pt, b: Pt| match side {
                0 => lerp_x(a, b, self.x0),
                1 => lerp_x(a, b, self.x1),
                2 => lerp_y(a, b, self.y0),
                _ => lerp_y(a, b, self.y1),
            };
            let input = std::mem::take(&mut out);
            let mut prev = input[input.len() - 1];
            for &cur in &input {
                match (inside(prev), inside(cur)) {
                    (true, true) => out.push(cur),
                    (true, false) => out.push(cut(prev, cur)),
                    (false, true) => {
                        out.push(cut(prev, cur));
                        out.push(cur);
                    }
                    (false, false) => {}
                }
                prev = cur;
            }
        }
        if out.len() < 3 {
            out.clear();
        }
        out
    }
}

fn lerp_x(a: Pt, b: Pt, x: f64) -> Pt {
    let t = if b.x != a.x {
        (x - a.x) / (b.x - a.x)
    } else {
        0.0
    };
    Pt::new(x, a.y + t * (b.y - a.y))
}

fn lerp_y(a: Pt, b: Pt, y: f64) -> Pt {
    let t = if b.y != a.y {
        (y - a.y) / (b.y - a.y)
    } else {
        0.0
    };
    Pt::new(a.x + t * (b.x - a.x), y)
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
    clip: Clip,
    /// Size scale: 1 for a 480-px short side.
    scale: f64,
}

impl<'m> Drawer<'m> {
    fn new(img: &'m mut Mat, label: &'m str, w: u32, h: u32) -> Self {
        let clip = Clip {
            x0: -CLIP_MARGIN,
            y0: -CLIP_MARGIN,
            x1: w as f64 + CLIP_MARGIN,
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
        let clipped = self.clip.polygon(&poly);
        (!clipped.is_empty()).then_some(clipped)
    }

    fn ellipse_outline(
        &mut self,
        e: &PixelEllipse,
        color: Scalar,
        thickness: i32,
    ) -> Result<(), ReportError> {
        if let Some(poly) = self.ellipse_polygon(e) {
            let mut pts = Vector::<Vector<Point>>::new();
            pts.push(to_cv(&poly));
            imgproc::polylines(
                self.img,
                &pts,
                true,
                color,
                thickness,
                imgproc::LINE_AA,
                SHIFT,
            )
            .map_err(cv(self.label))?;
        }
        Ok(())
    }

    fn segment(&mut self, a: Pt, b: Pt, color: Scalar, thickness: i32) -> Result<(), ReportError> {
        if let Some((a, b)) = self.clip.segment(a, b) {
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
        p.finite() && self.clip.contains(p)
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
        let mut pts = Vector::<Vector<Point>>::new();
        pts.push(
            corners
                .iter()
                .map(|&(dx, dy)| Pt::new(p.x + dx, p.y + dy).cv())
                .collect(),
        );
        imgproc::polylines(
            self.img,
            &pts,
            true,
            color,
            thickness,
            imgproc::LINE_AA,
            SHIFT,
        )
        .map_err(cv(self.label))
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
fn ascii_text(s: &str) -> String {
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

// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;

    const W: u32 = 640;
    const H: u32 = 480;

    fn gradient(w: u32, h: u32) -> Vec<u8> {
        (0..h)
            .flat_map(|y| (0..w).map(move |x| (40 + (x * 150 / w) + (y * 50 / h)) as u8))
            .collect()
    }

    struct Scene {
        grey: Vec<u8>,
        tracked: Vec<(u64, f64, f64)>,
        target: Vec<(u64, f64, f64)>,
        dropped: Vec<(f64, f64)>,
        swept: Vec<PixelEllipse>,
    }

    /// A 6 × 5 grid of features whose targets are a shrunk, shifted copy; frame `k` of `n`
    /// moves the current features part of the way.
    fn scene(k: usize, n: usize) -> Scene {
        let s = k as f64 / n.max(1) as f64;
        let mut tracked = Vec::new();
        let mut target = Vec::new();
        for i in 0..6 {
            for j in 0..5 {
                let id = (i * 5 + j) as u64;
                let (tu, tv) = (250.0 + 28.0 * i as f64, 170.0 + 28.0 * j as f64);
                let (u0, v0) = (
                    90.0 + 60.0 * i as f64 + 8.0 * j as f64,
                    110.0 + 55.0 * j as f64 - 6.0 * i as f64,
                );
                tracked.push((id, u0 + s * (tu - u0), v0 + s * (tv - v0)));
                target.push((id, tu, tv));
            }
        }
        let swept = (0..8)
            .map(|i| PixelEllipse {
                u: 260.0 + 12.0 * i as f64,
                v: 235.0 - 5.0 * i as f64,
                ru: 230.0 - 12.0 * i as f64,
                rv: 170.0 - 8.0 * i as f64,
            })
            .collect();
        Scene {
            grey: gradient(W, H),
            tracked,
            target,
            dropped: vec![(520.0, 90.0), (600.0, 400.0)],
            swept,
        }
    }

    fn overlay<'a>(s: &'a Scene, caption: &'a str) -> Overlay<'a> {
        Overlay {
            grey: &s.grey,
            width: W,
            height: H,
            stride: W,
            tracked: &s.tracked,
            target: &s.target,
            dropped: &s.dropped,
            current_ellipse: Some(PixelEllipse {
                u: 250.0,
                v: 225.0,
                ru: 215.0,
                rv: 165.0,
            }),
            target_ellipse: Some(PixelEllipse {
                u: 320.0,
                v: 226.0,
                ru: 110.0,
                rv: 85.0,
            }),
            swept: &s.swept,
            caption,
        }
    }

    fn dir_names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    fn bgr(img: &[u8], u: usize, v: usize) -> [u8; 3] {
        let i = (v * W as usize + u) * 3;
        [img[i], img[i + 1], img[i + 2]]
    }

    #[test]
    fn keyframe_png_round_trip_and_colours() {
        let dir = tempfile::tempdir().unwrap();
        let s = scene(0, 1);
        let o = overlay(&s, "t = 3.20 s  ‖e‖ = 0.1234 m  n = 37  phase 2");
        let path = dir.path().join("key.png");
        write_keyframe(&path, &o).unwrap();
        assert_eq!(
            dir_names(dir.path()),
            vec!["key.png"],
            "temporary file left behind"
        );
        let (g, w, h) = crate::imageio::read_grey(&path).unwrap();
        assert_eq!((w, h, g.len()), (W, H, (W * H) as usize));
        if let Some(out) = std::env::var_os("VS3D_FRAMES_DEMO_DIR") {
            std::fs::copy(&path, Path::new(&out).join("keyframe.png")).unwrap();
        }

        let img = render_overlay(&o).unwrap();
        assert_eq!(img.len(), (W * H * 3) as usize);
        // A tracked feature is a cyan dot.
        let (_, u, v) = s.tracked[7];
        let [b, g, r] = bgr(&img, u.round() as usize, v.round() as usize);
        assert!(b > 200 && g > 150 && r < 60, "dot colour {:?}", [b, g, r]);
        // Inside the swept region, away from any marker: orange tint over the grey.
        let grey = s.grey[(380 * W + 300) as usize];
        let [b, g, r] = bgr(&img, 300, 380);
        assert!(
            r > b + 40 && r >= grey && b < grey,
            "swept tint {:?} over {grey}",
            [b, g, r]
        );
        // Outside every ellipse and box: the grey image.
        let grey = s.grey[(20 * W + 630) as usize];
        assert_eq!(bgr(&img, 630, 20), [grey; 3]);
        // The caption box is dark, with light text.
        let boxed = (10..30)
            .flat_map(|v| (10..200).map(move |u| (u, v)))
            .map(|(u, v)| bgr(&img, u, v)[1]);
        let (lo, hi) = boxed.fold((255, 0), |(lo, hi), x| (lo.min(x), hi.max(x)));
        assert!(lo < 40 && hi > 180, "caption box range {lo}..{hi}");
    }

    fn bare<'a>(grey: &'a [u8], swept: &'a [PixelEllipse]) -> Overlay<'a> {
        Overlay {
            grey,
            width: W,
            height: H,
            stride: W,
            tracked: &[],
            target: &[],
            dropped: &[],
            current_ellipse: None,
            target_ellipse: None,
            swept,
            caption: "",
        }
    }

    #[test]
    fn swept_overlaps_do_not_darken() {
        let grey = vec![128u8; (W * H) as usize];
        let one = [PixelEllipse {
            u: 320.0,
            v: 240.0,
            ru: 100.0,
            rv: 80.0,
        }];
        let many = [one[0]; 5];
        let a = render_overlay(&bare(&grey, &one)).unwrap();
        let b = render_overlay(&bare(&grey, &many)).unwrap();
        assert_eq!(bgr(&a, 320, 240), bgr(&b, 320, 240));
        assert_ne!(bgr(&a, 320, 240), [128; 3]);
        assert_eq!(bgr(&a, 10, 10), [128; 3]);
    }

    #[test]
    fn colour_png_reads_as_grey() {
        let dir = tempfile::tempdir().unwrap();
        let s = scene(0, 1);
        let bgr_img = render_overlay(&overlay(&s, "colour")).unwrap();
        let m = Mat::new_rows_cols_with_bytes::<core::Vec3b>(H as i32, W as i32, &bgr_img).unwrap();
        let path = dir.path().join("colour.png");
        std::fs::write(&path, encode_png(&m, "t").unwrap()).unwrap();
        let (g, w, h) = crate::imageio::read_grey(&path).unwrap();
        assert_eq!((w, h, g.len()), (W, H, (W * H) as usize));
        // Plain background keeps its grey level through BGR -> grey.
        assert_eq!(g[(20 * W + 630) as usize], s.grey[(20 * W + 630) as usize]);
    }

    #[test]
    fn video_is_written_and_renamed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.avi");
        let mut sink = VideoSink::create(&path, 10.0, W, H).unwrap();
        for k in 0..10 {
            let s = scene(k, 9);
            let cap = format!(
                "t = {:.2} s  ‖e‖ = {:.4} m  n = 30  phase 2",
                k as f64 * 0.1,
                0.2 * (1.0 - k as f64 / 9.0)
            );
            sink.push(&overlay(&s, &cap)).unwrap();
        }
        assert_eq!(sink.frames(), 10);
        // A frame of the wrong size is refused.
        let small = vec![0u8; 100];
        let bad = Overlay {
            grey: &small,
            width: 10,
            height: 10,
            stride: 10,
            tracked: &[],
            target: &[],
            dropped: &[],
            current_ellipse: None,
            target_ellipse: None,
            swept: &[],
            caption: "",
        };
        assert!(sink.push(&bad).is_err());
        assert_eq!(
            dir_names(dir.path()).len(),
            1,
            "one temporary while writing"
        );
        assert!(!path.exists());
        sink.finish().unwrap();
        let len = std::fs::metadata(&path).unwrap().len();
        assert!(len > 10_000, "video is {len} bytes");
        assert_eq!(dir_names(dir.path()), vec!["run.avi"]);
        let head = std::fs::read(&path).unwrap();
        assert_eq!(&head[0..4], b"RIFF");
        assert_eq!(&head[8..12], b"AVI ");
        // Decode it back: 10 frames of the right size.
        let mut cap =
            videoio::VideoCapture::from_file(path.to_str().unwrap(), videoio::CAP_ANY).unwrap();
        assert!(cap.is_opened().unwrap());
        let mut frame = Mat::default();
        let mut n = 0;
        while cap.read(&mut frame).unwrap() {
            assert_eq!(
                (frame.cols(), frame.rows(), frame.channels()),
                (W as i32, H as i32, 3)
            );
            if n == 5 {
                if let Some(out) = std::env::var_os("VS3D_FRAMES_DEMO_DIR") {
                    std::fs::write(
                        Path::new(&out).join("video_frame5.png"),
                        encode_png(&frame, "t").unwrap(),
                    )
                    .unwrap();
                }
            }
            n += 1;
        }
        assert_eq!(n, 10);
    }

    #[test]
    fn unfinished_video_leaves_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cut.avi");
        {
            let mut sink = VideoSink::create(&path, 25.0, W, H).unwrap();
            let s = scene(0, 1);
            sink.push(&overlay(&s, "x")).unwrap();
        }
        assert!(
            dir_names(dir.path()).is_empty(),
            "{:?}",
            dir_names(dir.path())
        );
        // No frames at all: an error, and no file.
        let empty = dir.path().join("empty.avi");
        let sink = VideoSink::create(&empty, 25.0, 64, 48).unwrap();
        assert!(sink.finish().is_err());
        assert!(dir_names(dir.path()).is_empty());
    }

    #[test]
    fn video_writer_errors_are_clear() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no/such/folder/run.avi");
        let e = VideoSink::create(&path, 10.0, W, H).unwrap_err();
        assert!(e.to_string().contains("cannot open"), "{e}");
        assert!(VideoSink::create(&dir.path().join("a.avi"), f64::NAN, W, H).is_err());
        assert!(VideoSink::create(&dir.path().join("a.avi"), 10.0, 0, H).is_err());
    }

    #[test]
    fn keyframe_into_missing_folder_is_an_io_error() {
        let dir = tempfile::tempdir().unwrap();
        // Writing into a missing folder.
        let s = scene(0, 1);
        assert!(matches!(
            write_keyframe(&dir.path().join("no/key.png"), &overlay(&s, "")),
            Err(ReportError::Image(ImageError::Io { .. }))
        ));
    }

    #[test]
    fn bad_inputs_are_errors_and_odd_geometry_is_skipped() {
        let s = scene(0, 1);
        let o = overlay(&s, "");
        assert!(render_overlay(&Overlay { stride: W - 1, ..o }).is_err());
        assert!(render_overlay(&Overlay {
            grey: &s.grey[..s.grey.len() - 1],
            ..o
        })
        .is_err());
        assert!(render_overlay(&Overlay { width: 0, ..o }).is_err());
        assert!(render_overlay(&Overlay {
            width: MAX_DRAW_SIDE + 1,
            stride: MAX_DRAW_SIDE + 1,
            ..o
        })
        .is_err());
        // Padded rows: stride > width, last row short.
        let (w, h, stride) = (100u32, 50u32, 128u32);
        let padded = vec![90u8; (stride * (h - 1) + w) as usize];
        let p = Overlay {
            grey: &padded,
            width: w,
            height: h,
            stride,
            ..o
        };
        assert_eq!(render_overlay(&p).unwrap().len(), (w * h * 3) as usize);

        let cap = "\u{1F600} ω·λ ‖e‖ ≤ 1e-3\ttab\u{7}\n\nsecond line — very long ".repeat(8);
        let nan = f64::NAN;
        let inf = f64::INFINITY;
        let tracked = [
            (1, nan, 10.0),
            (2, inf, -inf),
            (3, 1e300, -1e300),
            (4, 100.0, 100.0),
        ];
        let target = [
            (1, 10.0, 10.0),
            (2, 1e12, 5.0),
            (3, 20.0, 20.0),
            (4, -1e9, 3e9),
        ];
        let dropped = [(nan, nan), (1e40, 0.0), (-5.0, -5.0)];
        let swept = [
            PixelEllipse {
                u: nan,
                v: 0.0,
                ru: 10.0,
                rv: 10.0,
            },
            PixelEllipse {
                u: 320.0,
                v: 240.0,
                ru: 1e9,
                rv: 1e9,
            },
            PixelEllipse {
                u: 1e7,
                v: 240.0,
                ru: 1e7 - 100.0,
                rv: 3e6,
            },
            PixelEllipse {
                u: 320.0,
                v: 240.0,
                ru: -5.0,
                rv: 10.0,
            },
            PixelEllipse {
                u: 320.0,
                v: 240.0,
                ru: 0.0,
                rv: 0.0,
            },
        ];
        let weird = Overlay {
            tracked: &tracked,
            target: &target,
            dropped: &dropped,
            swept: &swept,
            current_ellipse: Some(PixelEllipse {
                u: -1e15,
                v: 1e15,
                ru: 1e16,
                rv: 1e16,
            }),
            target_ellipse: Some(PixelEllipse {
                u: inf,
                v: 0.0,
                ru: 1.0,
                rv: 1.0,
            }),
            caption: &cap,
            ..o
        };
        assert_eq!(render_overlay(&weird).unwrap().len(), (W * H * 3) as usize);
        if let Some(out) = std::env::var_os("VS3D_FRAMES_DEMO_DIR") {
            write_keyframe(&Path::new(&out).join("weird.png"), &weird).unwrap();
        }
        // Tiny image: no legend room, still fine.
        let tiny = vec![0u8; 4];
        let t = Overlay {
            grey: &tiny,
            width: 2,
            height: 2,
            stride: 2,
            ..weird
        };
        assert_eq!(render_overlay(&t).unwrap().len(), 12);
    }

    #[test]
    fn clipping() {
        let c = Clip {
            x0: 0.0,
            y0: 0.0,
            x1: 10.0,
            y1: 10.0,
        };
        assert_eq!(
            c.segment(Pt::new(-5.0, 5.0), Pt::new(15.0, 5.0)),
            Some((Pt::new(0.0, 5.0), Pt::new(10.0, 5.0)))
        );
        assert_eq!(c.segment(Pt::new(-5.0, -5.0), Pt::new(-1.0, 20.0)), None);
        assert_eq!(
            c.segment(Pt::new(2.0, 2.0), Pt::new(3.0, 4.0)),
            Some((Pt::new(2.0, 2.0), Pt::new(3.0, 4.0)))
        );
        let big = [
            Pt::new(-100.0, -100.0),
            Pt::new(100.0, -100.0),
            Pt::new(100.0, 100.0),
            Pt::new(-100.0, 100.0),
        ];
        let clipped = c.polygon(&big);
        assert_eq!(clipped.len(), 4);
        assert!(clipped.iter().all(|p| c.contains(*p)));
        let away = [
            Pt::new(20.0, 20.0),
            Pt::new(30.0, 20.0),
            Pt::new(30.0, 30.0),
        ];
        assert!(c.polygon(&away).is_empty());
    }

    #[test]
    fn captions_become_ascii() {
        assert_eq!(
            ascii_text("t = 3.20 s  ‖e‖ = 0.1234 m  n = 37  phase 2"),
            "t = 3.20 s  |e| = 0.1234 m  n = 37  phase 2"
        );
        assert_eq!(ascii_text("−1 ≤ ω\t✓"), "-1 <= w ?");
        assert!(ascii_text("\u{1F600}é").is_ascii());
    }
}
