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

/// Largest width or height accepted in a ViSP depth file (16384 px: far beyond any depth sensor;
/// a larger header is corruption, and would ask for gigabytes).
pub const MAX_VISP_DEPTH_SIDE: u32 = 1 << 14;

/// Read ViSP's raw depth dump: u32 LE height, u32 LE width, then u16 LE row-major.
pub fn read_depth_bin(path: &Path) -> Result<(Vec<u16>, u32, u32), String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read depth: {e}"))?;
    parse_depth_bin(&bytes)
}

/// Parse ViSP's raw depth dump (see [`read_depth_bin`]). The header's size is checked before
/// any arithmetic that could wrap: both sides in 1..=[`MAX_VISP_DEPTH_SIDE`], and the payload
/// size `8 + 2·w·h` computed with checked arithmetic (a header of 0xFFFFFFFF × 0xFFFFFFFF
/// wrapped it).
pub fn parse_depth_bin(bytes: &[u8]) -> Result<(Vec<u16>, u32, u32), String> {
    if bytes.len() < 8 {
        return Err(format!(
            "truncated ViSP depth file: {} bytes, no header",
            bytes.len()
        ));
    }
    let h = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
    let w = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
    if w == 0 || h == 0 || w > MAX_VISP_DEPTH_SIDE || h > MAX_VISP_DEPTH_SIDE {
        return Err(format!(
            "corrupt ViSP depth file: header says {w}×{h} pixels (width and height must be 1 to {MAX_VISP_DEPTH_SIDE}); the file has {} bytes",
            bytes.len()
        ));
    }
    let expected = (w as usize)
        .checked_mul(h as usize)
        .and_then(|n| n.checked_mul(2))
        .and_then(|n| n.checked_add(8));
    if expected != Some(bytes.len()) {
        return Err(format!(
            "corrupt ViSP depth file: header says {w}×{h}, file has {} bytes (expected {})",
            bytes.len(),
            expected.map_or_else(
                || "more than this machine can address".to_string(),
                |n| n.to_string()
            )
        ));
    }
    let data = bytes[8..]
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect();
    Ok((data, w, h))
}

/// Parse the `<camera>` block of a ViSP tracker XML (`px, py, u0, v0`, no distortion) into the
/// intrinsics of a `width × height` camera. The first `<camera>` element anywhere in the
/// document is used; its fields must each appear once.
pub fn parse_camera_xml(text: &str, width: u32, height: u32) -> Result<Intrinsics, String> {
    let doc = roxmltree::Document::parse(text).map_err(|e| format!("not valid XML: {e}"))?;
    let cam = doc
        .descendants()
        .find(|n| n.has_tag_name("camera"))
        .ok_or("no <camera> block")?;
    let field = |name: &str| -> Result<f64, String> {
        let mut found = cam.children().filter(|n| n.has_tag_name(name));
        let node = found
            .next()
            .ok_or_else(|| format!("<camera> has no <{name}>"))?;
        if found.next().is_some() {
            return Err(format!("<camera> has more than one <{name}>"));
        }
        let text = node.text().unwrap_or("").trim();
        let v = text
            .parse::<f64>()
            .map_err(|_| format!("<{name}> is not a number: '{text}'"))?;
        if !v.is_finite() {
            return Err(format!("<{name}> is not finite: '{text}'"));
        }
        Ok(v)
    };
    Intrinsics::new(
        field("px")?,
        field("py")?,
        field("u0")?,
        field("v0")?,
        width,
        height,
    )
    .map_err(|e| e.to_string())
}

/// Read a ViSP tracker XML's camera (see [`parse_camera_xml`]).
pub fn read_camera_xml(path: &Path, width: u32, height: u32) -> Result<Intrinsics, DatasetError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| manifest_err(path, format!("cannot read: {e}")))?;
    parse_camera_xml(&text, width, height).map_err(|e| manifest_err(path, e))
}

/// Parse a whitespace-separated 4×4 matrix (row-major, 16 finite numbers). Whether it is a
/// rigid transform is checked by [`rigid_from_mat4`].
pub fn parse_mat4(text: &str) -> Result<Mat4, String> {
    let mut m = [[0.0; 4]; 4];
    let mut n = 0;
    for s in text.split_whitespace() {
        let v = s
            .parse::<f64>()
            .map_err(|_| format!("'{s}' is not a number"))?;
        if !v.is_finite() {
            return Err(format!(
                "entry ({}, {}) '{s}' is not finite",
                n / 4 + 1,
                n % 4 + 1
            ));
        }
        if n < 16 {
            m[n / 4][n % 4] = v;
        }
        n += 1;
    }
    if n != 16 {
        return Err(format!("expected 16 numbers (a 4×4 matrix), found {n}"));
    }
    Ok(m)
}

/// Read a 4×4 matrix file (see [`parse_mat4`]).
pub fn read_mat4(path: &Path) -> Result<Mat4, DatasetError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| manifest_err(path, format!("cannot read: {e}")))?;
    parse_mat4(&text).map_err(|e| manifest_err(path, e))
}

/// A rigid transform from a 4×4 matrix file.
pub fn read_pose(path: &Path) -> Result<Rigid, DatasetError> {
    rigid_from_mat4(&read_mat4(path)?).map_err(|e| manifest_err(path, e))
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

/// The numbered files of one kind in a ViSP sequence: `dir/{prefix}N{suffix}`, N written with
/// `digits` digits (0 = as many as the image's number has).
struct Numbered<'a> {
    dir: &'a Path,
    prefix: &'a str,
    suffix: &'a str,
    digits: usize,
    what: &'a str,
}

impl Numbered<'_> {
    fn path(&self, n: u64, image_digits: &str) -> PathBuf {
        let num = if self.digits == 0 {
            image_digits.to_string()
        } else {
            format!("{n:0w$}", w = self.digits)
        };
        self.dir
            .join(format!("{}{num}{}", self.prefix, self.suffix))
    }
}

/// Check that a ViSP sequence's frames are complete: the images are numbered without gaps
/// (ViSP's sequences have no dropped frames, so a gap is a deleted or renamed file), every image
/// has each of its companion files (depth, pose), and no companion file is left without its
/// image (a deleted image, e.g. the last one, would otherwise move the default target silently).
/// Errors name the frame and the file.
fn check_complete(
    images: &[(u64, String)],
    image: &Numbered,
    companions: &[Numbered],
) -> Result<(), DatasetError> {
    let frame = |n: u64, p: &Path, msg: String| DatasetError::Frame {
        what: format!("frame {n}"),
        path: p.display().to_string(),
        msg,
    };
    for w in images.windows(2) {
        if w[1].0 != w[0].0 + 1 {
            let n = w[0].0 + 1;
            return Err(frame(
                n,
                &image.path(n, &format!("{n:0w$}", w = w[0].1.len())),
                format!(
                    "missing: the {}s go from {} to {} with frame {n} missing (a ViSP sequence has no gaps: restore the file, or replay a copy without the frames after the gap)",
                    image.what, images[0].0, images[images.len() - 1].0
                ),
            ));
        }
    }
    for c in companions {
        for (n, digits) in images {
            let p = c.path(*n, digits);
            crate::inputs::check(&p, crate::inputs::Expect::File).map_err(|e| {
                frame(
                    *n,
                    &p,
                    format!(
                        "{e} (the {} of {})",
                        c.what,
                        image.path(*n, digits).display()
                    ),
                )
            })?;
        }
        if let Ok(found) = numbered(c.dir, c.prefix, c.suffix) {
            if let Some((n, _)) = found
                .iter()
                .find(|(n, _)| !images.iter().any(|(m, _)| m == n))
            {
                let digits = images.first().map_or(4, |(_, d)| d.len());
                let img = image.path(*n, &format!("{n:0digits$}"));
                return Err(frame(
                    *n,
                    &img,
                    format!(
                        "missing: frame {n} has its {} ({}) but no {}; restore the {} (or remove the {} too)",
                        c.what,
                        c.path(*n, &format!("{n:0digits$}")).display(),
                        image.what,
                        image.what,
                        c.what
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Open `mbt-depth/castel`.
pub fn open_castel(dir: &Path) -> Result<Sequence, DatasetError> {
    let seq_dir = dir.join("castel");
    let imgs = numbered(&seq_dir, "image_", ".pgm")?;
    check_complete(
        &imgs,
        &Numbered {
            dir: &seq_dir,
            prefix: "image_",
            suffix: ".pgm",
            digits: 0,
            what: "image",
        },
        &[Numbered {
            dir: &seq_dir,
            prefix: "depth_image_",
            suffix: ".bin",
            digits: 0,
            what: "depth file",
        }],
    )?;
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
    let colour = read_camera_xml(&dir.join("chateau.xml"), w, h)?;
    let kd = read_camera_xml(&dir.join("chateau_depth.xml"), dw, dh)?;
    let mp = dir.join("depth_M_color.txt");
    let depth_from_colour = read_pose(&mp)?;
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
        bag: None,
        incomplete: None,
    })
}

/// Open `mbt-depth/Castle-simu`.
pub fn open_castle_simu(dir: &Path) -> Result<Sequence, DatasetError> {
    let (images, depth, poses) = (
        dir.join("Images"),
        dir.join("Depth"),
        dir.join("CameraPose"),
    );
    let imgs = numbered(&images, "Image_", ".pgm")?;
    check_complete(
        &imgs,
        &Numbered {
            dir: &images,
            prefix: "Image_",
            suffix: ".pgm",
            digits: 0,
            what: "image",
        },
        &[
            Numbered {
                dir: &depth,
                prefix: "Depth_",
                suffix: ".bin",
                digits: 0,
                what: "depth file",
            },
            Numbered {
                dir: &poses,
                prefix: "Camera_",
                suffix: ".txt",
                digits: 3,
                what: "ground-truth pose",
            },
        ],
    )?;
    let mut frames = Vec::with_capacity(imgs.len());
    for (i, (n, digits)) in imgs.iter().enumerate() {
        let pose_path: PathBuf = poses.join(format!("Camera_{n:03}.txt"));
        let c_m_o = read_pose(&pose_path)?;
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
    let colour = read_camera_xml(&dir.join("Config").join("chateau.xml"), w, h)?;
    let kd = read_camera_xml(&dir.join("Config").join("chateau_depth.xml"), dw, dh)?;
    let depth_from_colour = Rigid::new(Matrix3::identity(), Vector3::new(-0.05, 0.0, 0.0));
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
        bag: None,
        incomplete: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const XML: &str = r#"<?xml version="1.0"?>
<conf>
  <klt><quality>0.01</quality></klt>
  <camera>
    <px>615.1674804688</px>
    <py> 615.1675415039 </py>
    <u0>312.1889953613</u0>
    <v0>243.4373779297</v0>
  </camera>
</conf>"#;

    #[test]
    fn camera_xml_valid() {
        let k = parse_camera_xml(XML, 640, 480).unwrap();
        assert_eq!(
            (k.fx, k.fy, k.cx, k.cy),
            (
                615.1674804688,
                615.1675415039,
                312.1889953613,
                243.4373779297
            )
        );
        assert_eq!((k.width, k.height), (640, 480));
        // Comments and attributes do not confuse it.
        let x = XML.replace("<camera>", "<!-- <px>1</px> --><camera name=\"c\">");
        assert_eq!(parse_camera_xml(&x, 640, 480).unwrap().fx, 615.1674804688);
    }

    #[test]
    fn camera_xml_missing_tags() {
        let e = parse_camera_xml("<conf><klt/></conf>", 640, 480).unwrap_err();
        assert_eq!(e, "no <camera> block");
        let e =
            parse_camera_xml(&XML.replace("<u0>312.1889953613</u0>", ""), 640, 480).unwrap_err();
        assert_eq!(e, "<camera> has no <u0>");
        let x = XML.replace("<v0>", "<v0>1</v0><v0>");
        assert!(parse_camera_xml(&x, 640, 480)
            .unwrap_err()
            .contains("more than one <v0>"));
        // Not well-formed: unclosed tag, empty file.
        assert!(parse_camera_xml(&XML.replace("</camera>", ""), 640, 480)
            .unwrap_err()
            .starts_with("not valid XML"));
        assert!(parse_camera_xml("", 640, 480)
            .unwrap_err()
            .starts_with("not valid XML"));
    }

    #[test]
    fn camera_xml_non_numeric() {
        let e = parse_camera_xml(&XML.replace("615.1674804688", "six"), 640, 480).unwrap_err();
        assert_eq!(e, "<px> is not a number: 'six'");
        let e = parse_camera_xml(&XML.replace("<py> 615.1675415039 </py>", "<py/>"), 640, 480)
            .unwrap_err();
        assert_eq!(e, "<py> is not a number: ''");
        let e = parse_camera_xml(&XML.replace("312.1889953613", "NaN"), 640, 480).unwrap_err();
        assert!(e.contains("not finite"), "{e}");
        let e = parse_camera_xml(&XML.replace("615.1674804688", "1e999"), 640, 480).unwrap_err();
        assert!(e.contains("not finite"), "{e}");
        // Negative focal length, zero size: rejected by the intrinsics.
        assert!(parse_camera_xml(&XML.replace("615.1674804688", "-615"), 640, 480).is_err());
        assert!(parse_camera_xml(XML, 0, 480).is_err());
    }

    fn depth_header(h: u32, w: u32) -> Vec<u8> {
        let mut b = h.to_le_bytes().to_vec();
        b.extend(w.to_le_bytes());
        b
    }

    /// Regression (issue #20): a header of 0xFFFFFFFF × 0xFFFFFFFF wrapped `8 + 2·w·h`.
    #[test]
    fn depth_header_of_huge_sides_is_a_clear_error() {
        let e = parse_depth_bin(&depth_header(u32::MAX, u32::MAX)).unwrap_err();
        assert_eq!(
            e,
            "corrupt ViSP depth file: header says 4294967295×4294967295 pixels (width and height must be 1 to 16384); the file has 8 bytes"
        );
        let e = parse_depth_bin(&depth_header(0, 4)).unwrap_err();
        assert!(e.contains("header says 4×0 pixels"), "{e}");
        // In range but the wrong payload size.
        let mut b = depth_header(2, 3);
        b.extend([0u8; 10]);
        assert_eq!(
            parse_depth_bin(&b).unwrap_err(),
            "corrupt ViSP depth file: header says 3×2, file has 18 bytes (expected 20)"
        );
        b.extend([1u8, 0]);
        assert_eq!(parse_depth_bin(&b).unwrap(), (vec![0, 0, 0, 0, 0, 1], 3, 2));
    }

    proptest::proptest! {
        /// Any header over any payload: an error or an image of exactly the header's size,
        /// never a panic (overflow checks are on in the test build).
        #[test]
        fn depth_headers_never_panic(
            h in proptest::prop_oneof![proptest::prelude::any::<u32>(), 0u32..20, proptest::strategy::Just(u32::MAX)],
            w in proptest::prop_oneof![proptest::prelude::any::<u32>(), 0u32..20, proptest::strategy::Just(u32::MAX)],
            payload in 0usize..1000,
        ) {
            let mut b = depth_header(h, w);
            b.extend(std::iter::repeat_n(7u8, payload));
            match parse_depth_bin(&b) {
                Ok((d, ww, hh)) => {
                    proptest::prop_assert_eq!((ww, hh), (w, h));
                    proptest::prop_assert_eq!(d.len() as u64, w as u64 * h as u64);
                }
                Err(e) => proptest::prop_assert!(e.starts_with("corrupt ViSP depth file") || e.starts_with("truncated"), "{}", e),
            }
        }
    }

    const POSE: &str = "0 -1 0 0.1\n1 0 0 -0.2\n0 0 1 0.5\n0 0 0 1\n";

    #[test]
    fn mat4_valid() {
        let m = parse_mat4(POSE).unwrap();
        assert_eq!(m[0], [0.0, -1.0, 0.0, 0.1]);
        assert_eq!(m[3], [0.0, 0.0, 0.0, 1.0]);
        let r = rigid_from_mat4(&m).unwrap();
        assert_eq!(*r.trans(), Vector3::new(0.1, -0.2, 0.5));
        // Any whitespace layout, ViSP's 10-digit rotations.
        let m = parse_mat4("1.0000000000 0 0 0   0 0.9999999999 0 0\t0 0 1 0 0 0 0 1").unwrap();
        assert!(rigid_from_mat4(&m).is_ok());
    }

    #[test]
    fn mat4_wrong_count_or_non_numeric() {
        assert_eq!(
            parse_mat4("").unwrap_err(),
            "expected 16 numbers (a 4×4 matrix), found 0"
        );
        assert!(parse_mat4(&POSE[..POSE.len() - 3])
            .unwrap_err()
            .contains("found 15"));
        assert!(parse_mat4(&format!("{POSE} 1"))
            .unwrap_err()
            .contains("found 17"));
        assert_eq!(
            parse_mat4(&POSE.replace("0.1", "0,1")).unwrap_err(),
            "'0,1' is not a number"
        );
        assert!(parse_mat4(&POSE.replace("0.5", "nan"))
            .unwrap_err()
            .contains("entry (3, 4) 'nan' is not finite"));
        assert!(parse_mat4(&POSE.replace("-0.2", "1e400"))
            .unwrap_err()
            .contains("not finite"));
    }

    #[test]
    fn mat4_non_rotation_is_rejected_as_pose() {
        let scaled = parse_mat4(&POSE.replace("-1 0 0.1", "-2 0 0.1")).unwrap();
        assert!(rigid_from_mat4(&scaled)
            .unwrap_err()
            .contains("not a rotation"));
        let reflection = parse_mat4("1 0 0 0 0 1 0 0 0 0 -1 0 0 0 0 1").unwrap();
        assert!(rigid_from_mat4(&reflection)
            .unwrap_err()
            .contains("det R = -1"));
        let bad_row = parse_mat4(&POSE.replace("0 0 0 1", "0 0 1 1")).unwrap();
        assert!(rigid_from_mat4(&bad_row).unwrap_err().contains("last row"));
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("pose.txt");
        std::fs::write(&p, "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1").unwrap();
        assert!(read_pose(&p).is_ok());
        std::fs::write(&p, "2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1").unwrap();
        let e = read_pose(&p).unwrap_err().to_string();
        assert!(
            e.contains("pose.txt") && e.contains("not a rotation"),
            "{e}"
        );
        assert!(read_pose(&d.path().join("missing.txt"))
            .unwrap_err()
            .to_string()
            .contains("cannot read"));
    }
}
