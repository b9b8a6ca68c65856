//! Readers for ViSP's RGB-D tracking sequences in `visp-images-data` (`mbt-depth/`).
//!
//! * `castel/`: 30 real frames from an Intel SR300: `castel/image_NNNN.pgm` (grey, 640×480),
//!   `castel/depth_image_NNNN.bin` (ViSP's raw depth dump, depth sensor 640×480), colour
//!   intrinsics in `chateau.xml`, depth intrinsics in `chateau_depth.xml` (no distortion, as
//!   ViSP's `tutorial-mb-generic-tracker-rgbd` uses them), `depth_M_color.txt` (`X_d = T X_c`).
//!   Depth unit 0.000124986647 m (the SR300 value hard-coded in that tutorial). No timestamps
//!   in the data: frames are taken at 30 fps (the SR300's rate; an assumption).
//! * `Castle-simu/`: 40 simulated frames: `Images/Image_NNNN.pgm`, `Depth/Depth_NNNN.bin`,
//!   `CameraPose/Camera_NNN.txt` (ground truth `cMo`, 4×4), `Config/chateau*.xml`. The depth
//!   camera sits at `depth_M_color = [I | (−0.05, 0, 0)]` and the depth unit is 0.000030518 m,
//!   both as in ViSP's `testGenericTrackerDepth.cpp` (they are not in the data files). World =
//!   the object frame, so `world_from_cam = cMo⁻¹`. Frames taken at 30 fps (assumption).

use super::{
    manifest_err, validate_frames, DepthEncoding, FrameMeta, Mat4, Sequence, SequenceFormat,
};
use super::{rigid_from_mat4, DatasetError};
use crate::camera::Intrinsics;
use crate::geometry::Rigid;
use crate::imageio::read_grey;
use nalgebra::{Matrix3, Vector3};
use std::path::{Path, PathBuf};

pub const CASTEL_DEPTH_SCALE: f64 = 0.000124986647;
pub const CASTLE_SIMU_DEPTH_SCALE: f64 = 0.000030518;
/// Frame rate assumed for both sequences (they carry no timestamps).
pub const VISP_FPS: f64 = 30.0;

/// Read ViSP's raw depth dump: u32 LE height, u32 LE width, then u16 LE row-major.
pub fn read_depth_bin(path: &Path) -> Result<(Vec<u16>, u32, u32), String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read depth: {e}"))?;
    if bytes.len() < 8 {
        return Err(format!(
            "truncated ViSP depth file: {} bytes, no header",
            bytes.len()
        ));
    }
    let h = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
    let w = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
    let n = w as usize * h as usize;
    if w == 0 || h == 0 || w > 1 << 14 || h > 1 << 14 || bytes.len() != 8 + 2 * n {
        return Err(format!(
            "corrupt ViSP depth file: header says {w}×{h}, file has {} bytes (expected {})",
            bytes.len(),
            8 + 2 * n
        ));
    }
    let data = bytes[8..]
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect();
    Ok((data, w, h))
}

/// Parse the `<camera>` block of a ViSP tracker XML (`px, py, u0, v0`).
fn xml_camera(path: &Path, width: u32, height: u32) -> Result<Intrinsics, DatasetError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| manifest_err(path, format!("cannot read: {e}")))?;
    let cam = text
        .split("<camera>")
        .nth(1)
        .and_then(|s| s.split("</camera>").next())
        .ok_or_else(|| manifest_err(path, "no <camera> block"))?;
    let field = |name: &str| -> Result<f64, DatasetError> {
        let open = format!("<{name}>");
        let close = format!("</{name}>");
        let v = cam
            .split(&open)
            .nth(1)
            .and_then(|s| s.split(&close).next())
            .ok_or_else(|| manifest_err(path, format!("<camera> has no <{name}>")))?;
        v.trim()
            .parse::<f64>()
            .map_err(|_| manifest_err(path, format!("<{name}> is not a number: '{}'", v.trim())))
    };
    Intrinsics::new(
        field("px")?,
        field("py")?,
        field("u0")?,
        field("v0")?,
        width,
        height,
    )
    .map_err(|e| manifest_err(path, e.to_string()))
}

/// A whitespace-separated 4×4 matrix file.
fn read_mat4(path: &Path) -> Result<Mat4, DatasetError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| manifest_err(path, format!("cannot read: {e}")))?;
    let vals: Vec<f64> = text
        .split_whitespace()
        .map(|s| {
            s.parse::<f64>()
                .map_err(|_| manifest_err(path, format!("'{s}' is not a number")))
        })
        .collect::<Result<_, _>>()?;
    if vals.len() != 16 {
        return Err(manifest_err(
            path,
            format!("expected 16 numbers (a 4×4 matrix), found {}", vals.len()),
        ));
    }
    let mut m = [[0.0; 4]; 4];
    for (i, v) in vals.iter().enumerate() {
        m[i / 4][i % 4] = *v;
    }
    Ok(m)
}

/// Frame numbers `N` of files `dir/{prefix}N{suffix}` (N all digits), sorted.
fn numbered(dir: &Path, prefix: &str, suffix: &str) -> Result<Vec<(u64, String)>, DatasetError> {
    let rd = std::fs::read_dir(dir).map_err(|e| manifest_err(dir, format!("cannot list: {e}")))?;
    let mut out = Vec::new();
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if let Some(num) = name
            .strip_prefix(prefix)
            .and_then(|s| s.strip_suffix(suffix))
        {
            if !num.is_empty() && num.bytes().all(|b| b.is_ascii_digit()) {
                if let Ok(n) = num.parse::<u64>() {
                    out.push((n, num.to_string()));
                }
            }
        }
    }
    out.sort();
    if out.is_empty() {
        return Err(manifest_err(dir, format!("no {prefix}NNNN{suffix} files")));
    }
    Ok(out)
}

fn image_size(path: &Path) -> Result<(u32, u32), DatasetError> {
    read_grey(path)
        .map(|(_, w, h)| (w, h))
        .map_err(|e| DatasetError::Frame {
            what: "first frame".into(),
            path: path.display().to_string(),
            msg: format!("cannot read image: {e}"),
        })
}

fn depth_size(path: &Path) -> Result<(u32, u32), DatasetError> {
    read_depth_bin(path)
        .map(|(_, w, h)| (w, h))
        .map_err(|e| DatasetError::Frame {
            what: "first frame".into(),
            path: path.display().to_string(),
            msg: e,
        })
}

/// Open `mbt-depth/castel`.
pub fn open_castel(dir: &Path) -> Result<Sequence, DatasetError> {
    let seq_dir = dir.join("castel");
    let imgs = numbered(&seq_dir, "image_", ".pgm")?;
    let frames: Vec<FrameMeta> = imgs
        .iter()
        .enumerate()
        .map(|(i, (n, digits))| FrameMeta {
            index: *n,
            t: i as f64 / VISP_FPS,
            rgb: seq_dir.join(format!("image_{digits}.pgm")),
            depth: seq_dir.join(format!("depth_image_{digits}.bin")),
            world_from_cam: None,
            twist: None,
        })
        .collect();
    validate_frames(&seq_dir, &frames)?;
    let (w, h) = image_size(&frames[0].rgb)?;
    let (dw, dh) = depth_size(&frames[0].depth)?;
    let colour = xml_camera(&dir.join("chateau.xml"), w, h)?;
    let kd = xml_camera(&dir.join("chateau_depth.xml"), dw, dh)?;
    let mp = dir.join("depth_M_color.txt");
    let depth_from_colour = rigid_from_mat4(&read_mat4(&mp)?).map_err(|e| manifest_err(&mp, e))?;
    Ok(Sequence {
        root: dir.to_path_buf(),
        format: SequenceFormat::VispCastel,
        colour,
        depth_sensor: Some((kd, depth_from_colour)),
        depth_scale: CASTEL_DEPTH_SCALE,
        depth_encoding: DepthEncoding::VispBin,
        fps: VISP_FPS,
        target: None,
        frames,
        recording: None,
    })
}

/// Open `mbt-depth/Castle-simu`.
pub fn open_castle_simu(dir: &Path) -> Result<Sequence, DatasetError> {
    let imgs = numbered(&dir.join("Images"), "Image_", ".pgm")?;
    let mut frames = Vec::with_capacity(imgs.len());
    for (i, (n, digits)) in imgs.iter().enumerate() {
        let pose_path: PathBuf = dir.join("CameraPose").join(format!("Camera_{n:03}.txt"));
        if !pose_path.is_file() {
            return Err(DatasetError::Frame {
                what: format!("frame {n}"),
                path: pose_path.display().to_string(),
                msg: "missing file (ground-truth pose)".into(),
            });
        }
        let c_m_o =
            rigid_from_mat4(&read_mat4(&pose_path)?).map_err(|e| manifest_err(&pose_path, e))?;
        frames.push(FrameMeta {
            index: *n,
            t: i as f64 / VISP_FPS,
            rgb: dir.join("Images").join(format!("Image_{digits}.pgm")),
            depth: dir.join("Depth").join(format!("Depth_{digits}.bin")),
            world_from_cam: Some(c_m_o.inverse()),
            twist: None,
        });
    }
    validate_frames(dir, &frames)?;
    let (w, h) = image_size(&frames[0].rgb)?;
    let (dw, dh) = depth_size(&frames[0].depth)?;
    let colour = xml_camera(&dir.join("Config").join("chateau.xml"), w, h)?;
    let kd = xml_camera(&dir.join("Config").join("chateau_depth.xml"), dw, dh)?;
    let depth_from_colour = Rigid {
        rot: Matrix3::identity(),
        trans: Vector3::new(-0.05, 0.0, 0.0),
    };
    Ok(Sequence {
        root: dir.to_path_buf(),
        format: SequenceFormat::VispCastleSimu,
        colour,
        depth_sensor: Some((kd, depth_from_colour)),
        depth_scale: CASTLE_SIMU_DEPTH_SCALE,
        depth_encoding: DepthEncoding::VispBin,
        fps: VISP_FPS,
        target: None,
        frames,
        recording: None,
    })
}
