//! The data model of an opened sequence (any format): calibration, per-frame metadata, the
//! pixels of one frame, and the checks every reader applies to its frames. The readers
//! (`manifest`, `visp`, `tum`, `bag`) build a [`Sequence`]; `reader` picks the reader and loads
//! the frames.

use super::bag::Bag;
use super::{frame_err, manifest_err, DatasetError};
use crate::camera::Intrinsics;
use crate::depth_image::DepthImage;
use crate::geometry::Rigid;
use crate::numfmt::Num;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// How a depth file is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthEncoding {
    /// 16-bit grey PNG.
    Png,
    /// ViSP's raw dump: u32 LE height, u32 LE width, then height·width u16 LE, row-major.
    VispBin,
    /// `sensor_msgs/msg/Image` messages in a rosbag2 bag (`16UC1` mm or `32FC1` m).
    RosImage,
}

/// Which reader produced a sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum SequenceFormat {
    /// vs3d's own (`sequence.json`).
    Vs3d,
    /// ViSP `mbt-depth/castel` (real SR300 frames, separate depth sensor).
    VispCastel,
    /// ViSP `mbt-depth/Castle-simu` (simulated, ground-truth poses).
    VispCastleSimu,
    /// A rosbag2 recording with MCAP storage (a directory with `metadata.yaml`, or one `.mcap`
    /// file) of realsense2_camera's colour, aligned depth and camera info topics.
    Rosbag2,
    /// The TUM RGB-D benchmark format: `rgb.txt`, `depth.txt`, optional `groundtruth.txt`,
    /// and the intrinsics in `camera.yaml` (fx, fy, cx, cy, width, height[, depth_factor]).
    Tum,
}

/// One frame's files and metadata (no pixels). In a bag, `rgb` and `depth` name the MCAP
/// files holding the frame's messages, and `index` is the pair's number (see [`super::bag`]).
#[derive(Debug, Clone)]
pub struct FrameMeta {
    pub index: u64,
    pub t: f64,
    pub rgb: PathBuf,
    pub depth: PathBuf,
    pub world_from_cam: Option<Rigid>,
    pub twist: Option<[f64; 6]>,
}

/// An opened sequence: calibration and the per-frame metadata; pixels are read on demand.
#[derive(Debug, Clone)]
pub struct Sequence {
    pub root: PathBuf,
    pub format: SequenceFormat,
    pub colour: Intrinsics,
    /// Separate depth sensor: intrinsics and `depth_from_colour`.
    pub depth_sensor: Option<(Intrinsics, Rigid)>,
    pub depth_scale: f64,
    pub depth_encoding: DepthEncoding,
    pub fps: f64,
    pub target: Option<FrameMeta>,
    pub frames: Vec<FrameMeta>,
    pub recording: Option<serde_json::Value>,
    /// A rosbag2 bag: its index, through which [`Sequence::load`] reads the frames.
    pub bag: Option<Arc<Bag>>,
    /// `Some(why it stopped)` for a vs3d recording marked incomplete (`"complete": false` in
    /// its manifest: the recorded run stopped early); `None` for a complete one.
    pub incomplete: Option<String>,
}

/// One frame's pixels: grey image (colour camera size) and depth in metres registered into
/// the colour frame.
#[derive(Debug, Clone)]
pub struct LoadedFrame {
    pub index: u64,
    pub t: f64,
    pub grey: Vec<u8>,
    pub depth: DepthImage,
    pub world_from_cam: Option<Rigid>,
    pub twist: Option<[f64; 6]>,
}

/// Check the per-frame metadata: strictly increasing indices and times, existing files.
pub(crate) fn validate_frames(root: &Path, frames: &[FrameMeta]) -> Result<(), DatasetError> {
    if frames.is_empty() {
        return Err(manifest_err(root, "the sequence has no frames"));
    }
    for (i, f) in frames.iter().enumerate() {
        let what = format!("frame {}", f.index);
        if !f.t.is_finite() {
            return Err(manifest_err(
                root,
                format!("{what}: timestamp {} is not finite", Num(f.t)),
            ));
        }
        if i > 0 {
            let p = &frames[i - 1];
            if f.index <= p.index {
                return Err(manifest_err(
                    root,
                    format!("{what}: index not increasing (follows frame {})", p.index),
                ));
            }
            if f.t <= p.t {
                return Err(manifest_err(root, format!("{what}: timestamp {} s is not after frame {}'s {} s (timestamps must increase)", Num(f.t), p.index, Num(p.t))));
            }
        }
        for p in [&f.rgb, &f.depth] {
            crate::inputs::check(p, crate::inputs::Expect::File)
                .map_err(|e| frame_err(&what, p, e))?;
        }
    }
    Ok(())
}
