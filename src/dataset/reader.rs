//! Opening a sequence (any format) and reading its frames, with validation.

use super::{frame_err, manifest, manifest_err, register, visp, DatasetError, MANIFEST};
use crate::camera::Intrinsics;
use crate::frontend::depth::DepthImage;
use crate::geometry::Rigid;
use crate::imageio::{read_grey, read_u16};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// How a depth file is encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthEncoding {
    /// 16-bit grey PNG.
    Png,
    /// ViSP's raw dump: u32 LE height, u32 LE width, then height·width u16 LE, row-major.
    VispBin,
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
}

/// One frame's files and metadata (no pixels).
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

impl Sequence {
    /// Open `dir`: the given format, or detected (a `sequence.json`, or ViSP's file layout).
    pub fn open(dir: &Path, format: Option<SequenceFormat>) -> Result<Sequence, DatasetError> {
        if !dir.is_dir() {
            return Err(manifest_err(dir, "not a directory"));
        }
        let format = match format {
            Some(f) => f,
            None => detect(dir).ok_or_else(|| manifest_err(dir, format!("no {MANIFEST} and not a ViSP mbt-depth sequence (castel/ or Images/+Depth/+CameraPose/); pass --format")))?,
        };
        match format {
            SequenceFormat::Vs3d => manifest::open_native(dir),
            SequenceFormat::VispCastel => visp::open_castel(dir),
            SequenceFormat::VispCastleSimu => visp::open_castle_simu(dir),
        }
    }

    /// Read one frame (`what` names it in errors).
    pub fn load(&self, meta: &FrameMeta, what: &str) -> Result<LoadedFrame, DatasetError> {
        let k = &self.colour;
        let (grey, w, h) = read_grey(&meta.rgb)
            .map_err(|e| frame_err(what, &meta.rgb, format!("cannot read image: {e}")))?;
        if (w, h) != (k.width, k.height) {
            return Err(frame_err(
                what,
                &meta.rgb,
                format!(
                    "image is {w}×{h}, the colour camera is {}×{}",
                    k.width, k.height
                ),
            ));
        }
        let (raw, dw, dh) = match self.depth_encoding {
            DepthEncoding::Png => read_u16(&meta.depth)
                .map_err(|e| frame_err(what, &meta.depth, format!("cannot read depth: {e}")))?,
            DepthEncoding::VispBin => {
                visp::read_depth_bin(&meta.depth).map_err(|e| frame_err(what, &meta.depth, e))?
            }
        };
        let (ew, eh) = match &self.depth_sensor {
            Some((kd, _)) => (kd.width, kd.height),
            None => (k.width, k.height),
        };
        if (dw, dh) != (ew, eh) {
            return Err(frame_err(
                what,
                &meta.depth,
                format!(
                    "depth image is {dw}×{dh}, expected {ew}×{eh} ({})",
                    if self.depth_sensor.is_some() {
                        "the depth sensor's size"
                    } else {
                        "the colour image's size"
                    }
                ),
            ));
        }
        let depth = DepthImage::from_u16(dw, dh, &raw, self.depth_scale)
            .map_err(|e| frame_err(what, &meta.depth, e.to_string()))?;
        let depth = match &self.depth_sensor {
            Some((kd, depth_from_colour)) => {
                register::register_depth(&depth, kd, k, depth_from_colour)
            }
            None => depth,
        };
        Ok(LoadedFrame {
            index: meta.index,
            t: meta.t,
            grey,
            depth,
            world_from_cam: meta.world_from_cam,
            twist: meta.twist,
        })
    }

    /// The frame with manifest index `index`.
    pub fn frame_by_index(&self, index: u64) -> Option<&FrameMeta> {
        self.frames.iter().find(|f| f.index == index)
    }
}

/// Detect the format of a directory.
pub fn detect(dir: &Path) -> Option<SequenceFormat> {
    if dir.join(MANIFEST).is_file() {
        Some(SequenceFormat::Vs3d)
    } else if dir.join("castel").is_dir() && dir.join("depth_M_color.txt").is_file() {
        Some(SequenceFormat::VispCastel)
    } else if dir.join("Images").is_dir()
        && dir.join("Depth").is_dir()
        && dir.join("CameraPose").is_dir()
    {
        Some(SequenceFormat::VispCastleSimu)
    } else {
        None
    }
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
                format!("{what}: timestamp {} is not finite", f.t),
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
                return Err(manifest_err(root, format!("{what}: timestamp {} s is not after frame {}'s {} s (timestamps must increase)", f.t, p.index, p.t)));
            }
        }
        for p in [&f.rgb, &f.depth] {
            if !p.is_file() {
                return Err(frame_err(&what, p, "missing file"));
            }
        }
    }
    Ok(())
}
