//! [`VideoSink`]: rendered overlays appended to an MJPG `.avi` through OpenCV's `videoio`,
//! written to a temporary beside the target and renamed by [`VideoSink::finish`].

use super::overlay::render_mat;
use super::{check_draw_size, cv, plot_err, Overlay, ReportError};
use crate::atomic::AtomicFile;
use opencv::core::Size;
use opencv::prelude::*;
use opencv::videoio;
use std::path::{Path, PathBuf};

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
