//! Recorded RGB-D sequences: the on-disk format, a writer, a streaming reader with validation,
//! depth registration into the colour frame, and readers for ViSP's `mbt-depth` sequences.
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

pub mod register;
pub mod replay;
pub mod visp;

use crate::camera::Intrinsics;
use crate::frontend::depth::DepthImage;
use crate::geometry::Rigid;
use crate::imageio::{read_grey, read_u16, write_grey_png, write_u16_png, ImageError};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

pub const MANIFEST: &str = "sequence.json";
pub const FORMAT_NAME: &str = "vs3d-sequence";
pub const FORMAT_VERSION: u32 = 1;
/// Depth unit written by vs3d: 1 mm (the RealSense default depth unit; the D435i's own
/// quantisation at 0.5 m is about 1 mm, so nothing is lost).
pub const DEPTH_SCALE_MM: f64 = 0.001;
/// A pose's rotation block must be orthonormal to this tolerance (‖RᵀR − I‖∞); text files with
/// 10 significant digits (ViSP's) are at ~1e-9.
const ROTATION_TOL: f64 = 1e-4;

pub type Mat4 = [[f64; 4]; 4];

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

/// A separate depth sensor.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DepthSensor {
    pub intrinsics: Intrinsics,
    /// `X_depth = T X_colour`, 4×4 row-major.
    pub depth_from_colour: Mat4,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TargetEntry {
    pub rgb: String,
    pub depth: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<Mat4>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FrameEntry {
    pub index: u64,
    pub t: f64,
    pub rgb: String,
    pub depth: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<Mat4>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub twist: Option<[f64; 6]>,
}

/// The manifest as written.
#[derive(Debug, Clone, Serialize)]
pub struct Manifest {
    pub format: String,
    pub version: u32,
    pub colour: Intrinsics,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth: Option<DepthSensor>,
    pub depth_scale: f64,
    pub fps: f64,
    pub target: TargetEntry,
    pub frames: Vec<FrameEntry>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<serde_json::Value>,
}

/// The manifest as read: frames and target kept raw so that their errors name the frame.
#[derive(Debug, Deserialize)]
struct RawManifest {
    format: String,
    version: u32,
    colour: Intrinsics,
    #[serde(default)]
    depth: Option<DepthSensor>,
    depth_scale: f64,
    fps: f64,
    target: serde_json::Value,
    frames: Vec<serde_json::Value>,
    #[serde(default)]
    recording: Option<serde_json::Value>,
}

/// `world_from_cam`-style 4×4 row-major → rigid transform, checking the last row and that the
/// rotation block is a rotation.
pub fn rigid_from_mat4(m: &Mat4) -> Result<Rigid, String> {
    if !m.iter().flatten().all(|x| x.is_finite()) {
        return Err("pose has non-finite entries".into());
    }
    if m[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!(
            "pose last row is {:?}, expected [0, 0, 0, 1]",
            m[3]
        ));
    }
    let rot = Matrix3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    );
    let dev = (rot.transpose() * rot - Matrix3::identity()).abs().max();
    if dev > ROTATION_TOL || rot.determinant() < 0.0 {
        return Err(format!(
            "pose rotation block is not a rotation (‖RᵀR − I‖ = {dev:.2e}, det = {:.4})",
            rot.determinant()
        ));
    }
    Ok(Rigid {
        rot,
        trans: Vector3::new(m[0][3], m[1][3], m[2][3]),
    })
}

pub fn mat4_from_rigid(r: &Rigid) -> Mat4 {
    let (a, t) = (&r.rot, &r.trans);
    [
        [a[(0, 0)], a[(0, 1)], a[(0, 2)], t.x],
        [a[(1, 0)], a[(1, 1)], a[(1, 2)], t.y],
        [a[(2, 0)], a[(2, 1)], a[(2, 2)], t.z],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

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
            SequenceFormat::Vs3d => open_native(dir),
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

fn open_native(dir: &Path) -> Result<Sequence, DatasetError> {
    let mpath = dir.join(MANIFEST);
    let text = std::fs::read_to_string(&mpath)
        .map_err(|e| manifest_err(&mpath, format!("cannot read: {e}")))?;
    let raw: RawManifest =
        serde_json::from_str(&text).map_err(|e| manifest_err(&mpath, e.to_string()))?;
    if raw.format != FORMAT_NAME {
        return Err(manifest_err(
            &mpath,
            format!("format is '{}', expected '{FORMAT_NAME}'", raw.format),
        ));
    }
    if raw.version != FORMAT_VERSION {
        return Err(manifest_err(
            &mpath,
            format!(
                "version {} is not supported (this vs3d reads version {FORMAT_VERSION})",
                raw.version
            ),
        ));
    }
    raw.colour
        .validate()
        .map_err(|e| manifest_err(&mpath, format!("colour: {e}")))?;
    if !(raw.depth_scale.is_finite() && raw.depth_scale > 0.0) {
        return Err(manifest_err(
            &mpath,
            format!(
                "depth_scale must be > 0 m per unit, got {}",
                raw.depth_scale
            ),
        ));
    }
    if !(raw.fps.is_finite() && raw.fps > 0.0) {
        return Err(manifest_err(
            &mpath,
            format!("fps must be > 0, got {}", raw.fps),
        ));
    }
    let depth_sensor = match &raw.depth {
        Some(d) => {
            d.intrinsics
                .validate()
                .map_err(|e| manifest_err(&mpath, format!("depth.intrinsics: {e}")))?;
            Some((
                d.intrinsics,
                rigid_from_mat4(&d.depth_from_colour)
                    .map_err(|e| manifest_err(&mpath, format!("depth.depth_from_colour: {e}")))?,
            ))
        }
        None => None,
    };
    let pose = |p: &Option<Mat4>, what: &str| -> Result<Option<Rigid>, DatasetError> {
        p.as_ref()
            .map(|m| rigid_from_mat4(m).map_err(|e| manifest_err(&mpath, format!("{what}: {e}"))))
            .transpose()
    };
    let mut frames = Vec::with_capacity(raw.frames.len());
    for (i, v) in raw.frames.into_iter().enumerate() {
        let label = match v.get("index").and_then(|x| x.as_u64()) {
            Some(ix) => format!("frame {ix} (entry {i})"),
            None => format!("frame entry {i}"),
        };
        let f: FrameEntry =
            serde_json::from_value(v).map_err(|e| manifest_err(&mpath, format!("{label}: {e}")))?;
        frames.push(FrameMeta {
            index: f.index,
            t: f.t,
            rgb: dir.join(&f.rgb),
            depth: dir.join(&f.depth),
            world_from_cam: pose(&f.pose, &label)?,
            twist: f.twist,
        });
    }
    let t: TargetEntry = serde_json::from_value(raw.target)
        .map_err(|e| manifest_err(&mpath, format!("target: {e}")))?;
    let target = FrameMeta {
        index: u64::MAX,
        t: 0.0,
        rgb: dir.join(&t.rgb),
        depth: dir.join(&t.depth),
        world_from_cam: pose(&t.pose, "target")?,
        twist: None,
    };
    for p in [&target.rgb, &target.depth] {
        if !p.is_file() {
            return Err(frame_err("target", p, "missing file"));
        }
    }
    validate_frames(&mpath, &frames)?;
    Ok(Sequence {
        root: dir.to_path_buf(),
        format: SequenceFormat::Vs3d,
        colour: raw.colour,
        depth_sensor,
        depth_scale: raw.depth_scale,
        depth_encoding: DepthEncoding::Png,
        fps: raw.fps,
        target: Some(target),
        frames,
        recording: raw.recording,
    })
}

/// Depth in metres → 16-bit units of `scale` metres; no measurement (0, non-finite) and
/// values beyond the 16-bit range become 0 (no measurement).
pub fn depth_to_u16(depth_m: &[f32], scale: f64) -> Vec<u16> {
    depth_m
        .iter()
        .map(|&z| {
            let u = (z as f64 / scale).round();
            if z.is_finite() && z > 0.0 && u >= 1.0 && u <= u16::MAX as f64 {
                u as u16
            } else {
                0
            }
        })
        .collect()
}

/// Writes a vs3d sequence frame by frame; the manifest is written by [`SequenceWriter::finish`]
/// only, so an interrupted recording leaves no `sequence.json` (not a readable dataset).
pub struct SequenceWriter {
    root: PathBuf,
    manifest: Manifest,
}

impl SequenceWriter {
    pub fn create(
        dir: &Path,
        colour: Intrinsics,
        fps: f64,
        recording: Option<serde_json::Value>,
    ) -> Result<Self, DatasetError> {
        let werr = |p: &Path, e: std::io::Error| DatasetError::Write {
            path: p.display().to_string(),
            msg: e.to_string(),
        };
        for sub in ["rgb", "depth", "target"] {
            let p = dir.join(sub);
            std::fs::create_dir_all(&p).map_err(|e| werr(&p, e))?;
        }
        let m = dir.join(MANIFEST);
        if m.exists() {
            std::fs::remove_file(&m).map_err(|e| werr(&m, e))?;
        }
        let manifest = Manifest {
            format: FORMAT_NAME.into(),
            version: FORMAT_VERSION,
            colour,
            depth: None,
            depth_scale: DEPTH_SCALE_MM,
            fps,
            target: TargetEntry {
                rgb: "target/rgb.png".into(),
                depth: "target/depth.png".into(),
                pose: None,
            },
            frames: Vec::new(),
            recording,
        };
        Ok(SequenceWriter {
            root: dir.to_path_buf(),
            manifest,
        })
    }

    fn write_pair(
        &self,
        rgb: &str,
        depth: &str,
        grey: &[u8],
        depth_m: &[f32],
    ) -> Result<(), DatasetError> {
        let k = &self.manifest.colour;
        let werr = |p: &Path, e: ImageError| DatasetError::Write {
            path: p.display().to_string(),
            msg: e.to_string(),
        };
        let p = self.root.join(rgb);
        write_grey_png(&p, grey, k.width, k.height).map_err(|e| werr(&p, e))?;
        let p = self.root.join(depth);
        write_u16_png(
            &p,
            &depth_to_u16(depth_m, self.manifest.depth_scale),
            k.width,
            k.height,
        )
        .map_err(|e| werr(&p, e))
    }

    pub fn write_target(
        &mut self,
        grey: &[u8],
        depth_m: &[f32],
        world_from_cam: Option<&Rigid>,
    ) -> Result<(), DatasetError> {
        let (r, d) = (
            self.manifest.target.rgb.clone(),
            self.manifest.target.depth.clone(),
        );
        self.write_pair(&r, &d, grey, depth_m)?;
        self.manifest.target.pose = world_from_cam.map(mat4_from_rigid);
        Ok(())
    }

    /// Write frame `index` (indices and times must increase).
    pub fn push(
        &mut self,
        index: u64,
        t: f64,
        grey: &[u8],
        depth_m: &[f32],
        world_from_cam: Option<&Rigid>,
        twist: Option<[f64; 6]>,
    ) -> Result<(), DatasetError> {
        let rgb = format!("rgb/{index:06}.png");
        let depth = format!("depth/{index:06}.png");
        self.write_pair(&rgb, &depth, grey, depth_m)?;
        self.manifest.frames.push(FrameEntry {
            index,
            t,
            rgb,
            depth,
            pose: world_from_cam.map(mat4_from_rigid),
            twist,
        });
        Ok(())
    }

    /// Write the manifest (atomically); returns its path.
    pub fn finish(self) -> Result<PathBuf, DatasetError> {
        let p = self.root.join(MANIFEST);
        let werr = |msg: String| DatasetError::Write {
            path: p.display().to_string(),
            msg,
        };
        let text = serde_json::to_string_pretty(&self.manifest).map_err(|e| werr(e.to_string()))?;
        crate::atomic::write(&p, text.as_bytes()).map_err(|e| werr(e.to_string()))?;
        Ok(p)
    }

    pub fn frames_written(&self) -> usize {
        self.manifest.frames.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mat4_round_trip_and_checks() {
        let r = Rigid {
            rot: crate::geometry::rotation_from_axis_angle(&Vector3::new(0.3, -1.0, 0.2), 1.1)
                .unwrap(),
            trans: Vector3::new(0.1, -0.2, 0.3),
        };
        let back = rigid_from_mat4(&mat4_from_rigid(&r)).unwrap();
        assert!((back.rot - r.rot).abs().max() < 1e-15 && (back.trans - r.trans).norm() < 1e-15);
        let mut m = mat4_from_rigid(&r);
        m[0][0] *= 1.1;
        assert!(rigid_from_mat4(&m).unwrap_err().contains("not a rotation"));
        let mut m = mat4_from_rigid(&r);
        m[3][0] = 1.0;
        assert!(rigid_from_mat4(&m).is_err());
    }

    #[test]
    fn depth_quantisation() {
        let q = depth_to_u16(&[0.0, 0.5004, f32::NAN, 70.0, -1.0, 0.0004], 0.001);
        assert_eq!(q, vec![0, 500, 0, 0, 0, 0]);
    }
}
