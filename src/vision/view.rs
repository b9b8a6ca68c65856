//! [`Viewer`]: an OpenCV highgui window (`cv::imshow` / `cv::waitKey`) for `live servo --view`.
//!
//! highgui needs a display: [`Viewer::open`] refuses to start without `DISPLAY` or
//! `WAYLAND_DISPLAY` (GTK would otherwise abort the process), so a headless run gets an error
//! that says what to do instead of a crash.

use super::ffi::bridge as ffi;
use super::{non_null, VisionError};

/// What the user did in the window since the last frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewEvent {
    /// Nothing (or a key without a meaning).
    None,
    /// `q`, `Q` or Esc was pressed, or the window was closed.
    Quit,
}

/// One window, shown and polled from the thread that opened it.
pub struct Viewer {
    inner: cxx::UniquePtr<ffi::Viewer>,
}

/// Whether a display server is named in the environment.
pub fn display_available() -> bool {
    ["DISPLAY", "WAYLAND_DISPLAY"]
        .iter()
        .any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()))
}

impl Viewer {
    /// Open a window titled `title`.
    pub fn open(title: &str) -> Result<Self, VisionError> {
        if !display_available() {
            return Err(VisionError::InvalidArgument(
                "--view needs a display, and neither DISPLAY nor WAYLAND_DISPLAY is set: run \
                 without --view (the status line goes to standard error), or under xvfb-run"
                    .into(),
            ));
        }
        Ok(Viewer {
            inner: non_null(ffi::new_viewer(title)?, "Viewer")?,
        })
    }

    /// Show a packed BGR image (`width · height · 3` bytes) and poll the window.
    pub fn show(&mut self, bgr: &[u8], width: u32, height: u32) -> Result<ViewEvent, VisionError> {
        let need = width as usize * height as usize * 3;
        if width == 0 || height == 0 || bgr.len() != need {
            return Err(VisionError::InvalidArgument(format!(
                "the view needs {width}×{height}×3 = {need} bytes of BGR, got {}",
                bgr.len()
            )));
        }
        let key = self.inner.pin_mut().show(bgr, width, height)?;
        if !self.inner.is_open()? {
            return Ok(ViewEvent::Quit);
        }
        Ok(match key & 0xff {
            _ if key < 0 => ViewEvent::None,
            0x1b => ViewEvent::Quit,
            k if k == b'q' as i32 || k == b'Q' as i32 => ViewEvent::Quit,
            _ => ViewEvent::None,
        })
    }
}
