//! "Camera view" key frames and videos of a visual-servoing run, drawn with OpenCV
//! (`opencv` crate over the system OpenCV 4.x: `imgproc`, `imgcodecs`, `videoio`).
//!
//! * [`render_overlay`] draws an [`Overlay`] over the 8-bit grey camera image and returns the
//!   BGR pixels: the swept field-of-view region as a translucent orange fill, the FoV wrapping
//!   ellipse (42) of the current features (orange) and of the target features (green), for each
//!   tracked feature a thin yellow line from its current pixel (cyan dot) to its target pixel
//!   (green square; re-acquired features are magenta dots), the features dropped this frame as
//!   red crosses, the caption in a dark box
//!   at the top-left and a small legend at the bottom-left.
//! * [`write_keyframe`] writes that image as a PNG; [`VideoSink`] appends it to an MJPG `.avi`
//!   (OpenCV's built-in AVI/MJPEG writer, which needs no external codec).
//!
//! Files: this one holds the API and the input checks, `overlay.rs` the drawing (OpenCV calls,
//! fixed-point coordinates, caption and legend boxes), `video.rs` the [`VideoSink`]. Geometry
//! is clipped by the clipper shared with the plots ([`super::clip`]).
//!
//! Every file goes through the one atomic writer ([`crate::atomic`]): an interrupted run never
//! leaves a truncated file under the final name. OpenCV failures become [`ReportError::Plot`],
//! file system failures [`ReportError::Io`] (or [`ReportError::Image`] for PNG files). Inputs are validated: nothing here panics on bad data,
//! and non-finite or far out-of-image coordinates are skipped or clipped.
//!
//! The Hershey fonts of OpenCV only have ASCII glyphs: captions are transliterated
//! (`‖e‖` → `|e|`, `−` → `-`, `ω` → `w`, ...; any other non-ASCII character becomes `?`).

mod overlay;
#[cfg(test)]
mod tests;
mod video;

pub use overlay::{render_overlay, write_keyframe};
pub use video::VideoSink;

use super::ReportError;
use crate::fov::PixelEllipse;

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
    /// Ids among `tracked` that came from a re-acquisition (drawn magenta, not cyan).
    pub reacquired: &'a [u64],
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

// ---------------------------------------------------------------------------------------------
// Public API

// ---------------------------------------------------------------------------------------------
// Errors and checks

pub(super) fn plot_err(label: &str, msg: impl Into<String>) -> ReportError {
    ReportError::Plot {
        path: label.to_string(),
        msg: msg.into(),
    }
}

/// `map_err` adapter for OpenCV errors.
pub(super) fn cv(label: &str) -> impl Fn(opencv::Error) -> ReportError + '_ {
    move |e| plot_err(label, format!("OpenCV: {e}"))
}

pub(super) fn check_draw_size(w: u32, h: u32, label: &str) -> Result<(), ReportError> {
    if w == 0 || h == 0 || w > MAX_DRAW_SIDE || h > MAX_DRAW_SIDE {
        return Err(plot_err(
            label,
            format!("invalid image size {w}x{h} (each side 1..={MAX_DRAW_SIDE})"),
        ));
    }
    Ok(())
}
