//! The on-disk manifest (`sequence.json`): its types, parsing and validation into a
//! [`Sequence`], and the 4×4 row-major matrix ↔ rigid transform conversions.

use super::{
    frame_err, manifest_err, validate_frames, DatasetError, DepthEncoding, FrameMeta, Sequence,
    SequenceFormat, FORMAT_NAME, FORMAT_VERSION, MANIFEST,
};
use crate::camera::Intrinsics;
use crate::geometry::Rigid;
use crate::numfmt::Num;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use std::path::{Component, Path, PathBuf};

pub type Mat4 = [[f64; 4]; 4];

/// Bounds of `depth_scale` (metres per 16-bit unit): a unit of 1 nm still reaches 65 µm, one
/// of 1 m already 65 km; beyond, depths underflow to zero or overflow `f32` to infinity.
pub const MIN_DEPTH_SCALE: f64 = 1e-9;
pub const MAX_DEPTH_SCALE: f64 = 1.0;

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
    /// False for a recording that stopped early (the run it recorded failed or was
    /// interrupted): its frames end where the run ended. Manifests written before this field
    /// existed have none and are complete.
    pub complete: bool,
    /// Why an incomplete recording stopped.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stop_reason: Option<String>,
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
    #[serde(default)]
    complete: Option<bool>,
    #[serde(default)]
    stop_reason: Option<String>,
}

/// `world_from_cam`-style 4×4 row-major → rigid transform, checking the last row and that the
/// rotation block is a rotation.
pub fn rigid_from_mat4(m: &Mat4) -> Result<Rigid, String> {
    if !m.iter().flatten().all(|x| x.is_finite()) {
        return Err("pose has non-finite entries".into());
    }
    if m[3] != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!(
            "pose last row is [{}, {}, {}, {}], expected [0, 0, 0, 1]",
            Num(m[3][0]),
            Num(m[3][1]),
            Num(m[3][2]),
            Num(m[3][3])
        ));
    }
    let rot = Matrix3::new(
        m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
    );
    crate::geometry::check_rotation(&rot).map_err(|e| format!("pose rotation block: {e}"))?;
    Ok(Rigid::new(rot, Vector3::new(m[0][3], m[1][3], m[2][3])))
}

pub fn mat4_from_rigid(r: &Rigid) -> Mat4 {
    let (a, t) = (&r.rot(), &r.trans());
    [
        [a[(0, 0)], a[(0, 1)], a[(0, 2)], t.x],
        [a[(1, 0)], a[(1, 1)], a[(1, 2)], t.y],
        [a[(2, 0)], a[(2, 1)], a[(2, 2)], t.z],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// A manifest file path (`what`'s `field`, e.g. frame 3's `rgb`) resolved against the dataset
/// directory: it must be a non-empty relative path that stays inside the directory (no root,
/// no drive prefix, no `..` component).
pub fn entry_path(
    dir: &Path,
    mpath: &Path,
    what: &str,
    field: &str,
    rel: &str,
) -> Result<PathBuf, DatasetError> {
    let bad = |why: &str| {
        manifest_err(
            mpath,
            format!("{what}: {field} path '{rel}' {why}; file paths must be relative to the dataset directory and stay inside it"),
        )
    };
    if rel.is_empty() {
        return Err(bad("is empty"));
    }
    let p = Path::new(rel);
    if p.is_absolute() || p.has_root() {
        return Err(bad("is absolute"));
    }
    for c in p.components() {
        match c {
            Component::ParentDir => return Err(bad("leaves the dataset directory ('..')")),
            Component::Prefix(_) | Component::RootDir => return Err(bad("is absolute")),
            Component::CurDir | Component::Normal(_) => {}
        }
    }
    Ok(dir.join(p))
}

pub(super) fn open_native(dir: &Path) -> Result<Sequence, DatasetError> {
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
    if !(MIN_DEPTH_SCALE..=MAX_DEPTH_SCALE).contains(&raw.depth_scale) {
        return Err(manifest_err(
            &mpath,
            format!(
                "depth_scale must be in [{MIN_DEPTH_SCALE:e}, {MAX_DEPTH_SCALE}] m per unit, got {}",
                Num(raw.depth_scale)
            ),
        ));
    }
    if !(raw.fps.is_finite() && raw.fps > 0.0) {
        return Err(manifest_err(
            &mpath,
            format!("fps must be > 0, got {}", Num(raw.fps)),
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
            rgb: entry_path(dir, &mpath, &label, "rgb", &f.rgb)?,
            depth: entry_path(dir, &mpath, &label, "depth", &f.depth)?,
            world_from_cam: pose(&f.pose, &label)?,
            twist: f.twist,
        });
    }
    let t: TargetEntry = serde_json::from_value(raw.target)
        .map_err(|e| manifest_err(&mpath, format!("target: {e}")))?;
    let target = FrameMeta {
        index: u64::MAX,
        t: 0.0,
        rgb: entry_path(dir, &mpath, "target", "rgb", &t.rgb)?,
        depth: entry_path(dir, &mpath, "target", "depth", &t.depth)?,
        world_from_cam: pose(&t.pose, "target")?,
        twist: None,
    };
    for p in [&target.rgb, &target.depth] {
        crate::inputs::check(p, crate::inputs::Expect::File)
            .map_err(|e| frame_err("target", p, e))?;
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
        bag: None,
        // No `complete` (older manifests): complete.
        incomplete: match raw.complete {
            Some(false) => Some(
                raw.stop_reason
                    .unwrap_or_else(|| "no reason recorded".to_string()),
            ),
            _ => None,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mat4_round_trip_and_checks() {
        let r = Rigid::new(
            crate::geometry::rotation_from_axis_angle(&Vector3::new(0.3, -1.0, 0.2), 1.1).unwrap(),
            Vector3::new(0.1, -0.2, 0.3),
        );
        let back = rigid_from_mat4(&mat4_from_rigid(&r)).unwrap();
        assert!(
            (back.rot() - r.rot()).abs().max() < 1e-15 && (back.trans() - r.trans()).norm() < 1e-15
        );
        let mut m = mat4_from_rigid(&r);
        m[0][0] *= 1.1;
        assert!(rigid_from_mat4(&m).unwrap_err().contains("not a rotation"));
        let mut m = mat4_from_rigid(&r);
        m[3][0] = 1.0;
        assert!(rigid_from_mat4(&m).is_err());
    }

    /// A minimal manifest with one frame (files exist but are empty: opening checks only
    /// their presence).
    fn write_seq(dir: &Path, frame_rgb: &str, target_depth: &str) -> PathBuf {
        for f in [
            "rgb/000000.png",
            "depth/000000.png",
            "target/rgb.png",
            "target/depth.png",
        ] {
            let p = dir.join(f);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, b"").unwrap();
        }
        let m = serde_json::json!({
            "format": FORMAT_NAME, "version": FORMAT_VERSION,
            "colour": {"fx": 600.0, "fy": 600.0, "cx": 320.0, "cy": 240.0, "width": 640, "height": 480},
            "depth_scale": 0.001, "fps": 15.0,
            "target": {"rgb": "target/rgb.png", "depth": target_depth},
            "frames": [{"index": 0, "t": 0.0, "rgb": frame_rgb, "depth": "depth/000000.png"}]
        });
        std::fs::write(dir.join(MANIFEST), m.to_string()).unwrap();
        dir.to_path_buf()
    }

    fn open_err(frame_rgb: &str, target_depth: &str) -> String {
        let d = tempfile::tempdir().unwrap();
        let dir = write_seq(&d.path().join("seq"), frame_rgb, target_depth);
        open_native(&dir).unwrap_err().to_string()
    }

    #[test]
    fn relative_paths_inside_the_directory_are_accepted() {
        let d = tempfile::tempdir().unwrap();
        let dir = write_seq(d.path(), "./rgb/000000.png", "target/depth.png");
        let s = open_native(&dir).unwrap();
        assert_eq!(s.frames[0].rgb, dir.join("rgb/000000.png"));
    }

    #[test]
    fn absolute_frame_path_is_rejected() {
        let e = open_err("/etc/passwd", "target/depth.png");
        assert!(
            e.contains("frame 0 (entry 0): rgb path '/etc/passwd' is absolute"),
            "{e}"
        );
    }

    #[test]
    fn parent_dir_frame_path_is_rejected() {
        // The file exists (the manifest's directory is `seq/`, the file is beside it), so only
        // the path check stops it.
        let d = tempfile::tempdir().unwrap();
        let dir = write_seq(&d.path().join("seq"), "rgb/000000.png", "target/depth.png");
        std::fs::write(d.path().join("outside.png"), b"").unwrap();
        let m = std::fs::read_to_string(dir.join(MANIFEST))
            .unwrap()
            .replace("\"rgb/000000.png\"", "\"rgb/../../outside.png\"");
        std::fs::write(dir.join(MANIFEST), m).unwrap();
        let e = open_native(&dir).unwrap_err().to_string();
        assert!(e.contains("frame 0 (entry 0): rgb path 'rgb/../../outside.png' leaves the dataset directory ('..')"), "{e}");
    }

    #[test]
    fn target_paths_are_checked_too() {
        let e = open_err("rgb/000000.png", "../target/depth.png");
        assert!(
            e.contains("target: depth path '../target/depth.png' leaves the dataset directory"),
            "{e}"
        );
        let e = open_err("rgb/000000.png", "/tmp/depth.png");
        assert!(
            e.contains("target: depth path '/tmp/depth.png' is absolute"),
            "{e}"
        );
        let e = open_err("", "target/depth.png");
        assert!(e.contains("rgb path '' is empty"), "{e}");
    }
}
