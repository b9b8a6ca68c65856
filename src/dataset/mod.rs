//! Recorded RGB-D sequences: the on-disk format, a writer, a streaming reader with validation,
//! depth registration into the colour frame, and readers for ViSP's `mbt-depth` sequences and
//! the TUM RGB-D benchmark format ([`tum`]).
//!
//! # The vs3d format
//! A dataset is a directory:
//! ```text
//! sequence.json          the manifest (below)
//! rgb/NNNNNN.png         8-bit grey (or colour, converted to grey on reading)
//! depth/NNNNNN.png       16-bit, `depth_scale` metres per unit (vs3d writes 1 mm units), 0 = none
//! target/rgb.png, target/depth.png
//! ```
//! ```json
//! { "format": "vs3d-sequence", "version": 1,
//!   "colour": {"fx": 611.7, "fy": 611.8, "cx": 314.7, "cy": 246.5, "width": 640, "height": 480},
//!   "depth": {"intrinsics": {...}, "depth_from_colour": [[1,0,0,-0.025],[0,1,0,0],[0,0,1,0],[0,0,0,1]]},
//!   "depth_scale": 0.001, "fps": 15,
//!   "target": {"rgb": "target/rgb.png", "depth": "target/depth.png", "pose": [[...4x4...]]},
//!   "frames": [{"index": 0, "t": 0.0, "rgb": "rgb/000000.png", "depth": "depth/000000.png",
//!               "pose": [[...]], "twist": [vx, vy, vz, wx, wy, wz]}, ...],
//!   "recording": {...free-form: how it was made...} }
//! ```
//! `depth` is present only when depth comes from a separate sensor; its images then have the
//! depth sensor's size and are registered into the colour frame on reading (see [`register`]).
//! `depth_from_colour` maps colour-frame points to depth-frame points, `X_d = T X_c` (ViSP's
//! `depth_M_color`). Poses are `world_from_cam` 4×4 row-major (`X_world = T X_cam`), twists the
//! commanded camera body twists (m/s, rad/s). Frame `index` values must strictly increase (a
//! gap is a dropped frame, reported by replay), and so must `t`.
pub mod bag;
pub mod manifest;
pub mod reader;
pub mod register;
pub mod replay;
pub mod sequence;
pub mod source;
pub mod tum;
pub mod visp;
pub mod writer;

pub use manifest::{
    mat4_from_rigid, rigid_from_mat4, DepthSensor, FrameEntry, Manifest, Mat4, TargetEntry,
};
pub use reader::detect;
pub(crate) use sequence::validate_frames;
pub use sequence::{DepthEncoding, FrameMeta, LoadedFrame, Sequence, SequenceFormat};
pub use writer::{depth_to_u16, SequenceWriter};

use std::path::Path;
use thiserror::Error;

pub const MANIFEST: &str = "sequence.json";
pub const FORMAT_NAME: &str = "vs3d-sequence";
pub const FORMAT_VERSION: u32 = 1;
/// Depth unit written by vs3d: 1 mm (the RealSense default depth unit; the D435i's own
/// quantisation at 0.5 m is about 1 mm, so nothing is lost).
pub const DEPTH_SCALE_MM: f64 = 0.001;

#[derive(Debug, Error)]
pub enum DatasetError {
    /// A problem with the manifest or the directory as a whole.
    #[error("{path}: {msg}")]
    Manifest { path: String, msg: String },
    /// A problem with one frame's file (`what` is "frame 12" or "target").
    #[error("{what}: {path}: {msg}")]
    Frame {
        what: String,
        path: String,
        msg: String,
    },
    #[error("cannot write {path}: {msg}")]
    Write { path: String, msg: String },
}

fn manifest_err(path: &Path, msg: impl Into<String>) -> DatasetError {
    DatasetError::Manifest {
        path: path.display().to_string(),
        msg: msg.into(),
    }
}
fn frame_err(what: &str, path: &Path, msg: impl Into<String>) -> DatasetError {
    DatasetError::Frame {
        what: what.to_string(),
        path: path.display().to_string(),
        msg: msg.into(),
    }
}

/// Frames per second of `n` frames spanning `span` seconds (first to last stamp); `None` when
/// that is undefined (fewer than 2 frames, a zero or non-finite span). The one rule of the
/// readers (bags, TUM) and of `live servo --record`.
pub fn fps_from_span(n: usize, span: f64) -> Option<f64> {
    (n >= 2 && span.is_finite() && span > 0.0).then(|| (n - 1) as f64 / span)
}
