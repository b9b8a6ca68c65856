//! Writing a vs3d sequence.

use super::manifest::{mat4_from_rigid, FrameEntry, Manifest, TargetEntry};
use super::{DatasetError, DEPTH_SCALE_MM, FORMAT_NAME, FORMAT_VERSION, MANIFEST};
use crate::camera::Intrinsics;
use crate::geometry::Rigid;
use crate::imageio::{write_grey_png, write_u16_png, ImageError};
use std::path::{Path, PathBuf};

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

/// Check that `dir` can receive a new recording: it does not exist yet, or it is an empty
/// directory. A recording is never written over anything: over an older recording it would
/// leave that one's frames (and `expected/`) beside the new ones, over a source dataset it
/// would rewrite what is being read. (Replay can clean its `--out` because it owns three fixed
/// names there; a recording owns a whole directory.) [`SequenceWriter::create`] applies it;
/// call it early to refuse before anything else is started.
pub fn check_new_recording_dir(dir: &Path) -> Result<(), DatasetError> {
    let refuse = |msg: String| DatasetError::Write {
        path: dir.display().to_string(),
        msg,
    };
    let entries = match std::fs::read_dir(dir) {
        Ok(rd) => rd,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => {
            let why = crate::inputs::check(dir, crate::inputs::Expect::Dir)
                .err()
                .unwrap_or_else(|| e.to_string());
            return Err(refuse(format!(
                "{why}: a recording needs a new or empty directory"
            )));
        }
    };
    let mut names: Vec<String> = entries
        .flatten()
        .map(|e| {
            let n = e.file_name().to_string_lossy().into_owned();
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                format!("{n}/")
            } else {
                n
            }
        })
        .collect();
    if names.is_empty() {
        return Ok(());
    }
    names.sort();
    let shown = if names.len() > 5 {
        format!("{}, … ({} entries)", names[..5].join(", "), names.len())
    } else {
        names.join(", ")
    };
    let what = if names.iter().any(|n| n == MANIFEST) {
        "it holds a sequence"
    } else {
        "it is not empty"
    };
    Err(refuse(format!(
        "{what} ({shown}); a recording goes into a new or empty directory so that nothing of another recording or dataset is mixed into it: choose another directory, or remove this one first"
    )))
}

/// Writes a vs3d sequence frame by frame; the manifest is written by [`SequenceWriter::finish`]
/// (a complete recording) or [`SequenceWriter::finish_incomplete`] (one that stopped early)
/// only, so a recording that was never finished leaves no `sequence.json` (not a readable
/// dataset).
pub struct SequenceWriter {
    root: PathBuf,
    manifest: Manifest,
}

impl SequenceWriter {
    /// Start a recording in `dir`, which must not exist yet or be empty (see
    /// [`check_new_recording_dir`]).
    pub fn create(
        dir: &Path,
        colour: Intrinsics,
        fps: f64,
        recording: Option<serde_json::Value>,
    ) -> Result<Self, DatasetError> {
        check_new_recording_dir(dir)?;
        let werr = |p: &Path, e: std::io::Error| DatasetError::Write {
            path: p.display().to_string(),
            msg: e.to_string(),
        };
        for sub in ["rgb", "depth", "target"] {
            let p = dir.join(sub);
            std::fs::create_dir_all(&p).map_err(|e| werr(&p, e))?;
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
            complete: true,
            stop_reason: None,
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

    /// The frame rate written to the manifest (e.g. measured from the stamps at the end);
    /// ignored unless finite and > 0.
    pub fn set_fps(&mut self, fps: f64) {
        if fps.is_finite() && fps > 0.0 {
            self.manifest.fps = fps;
        }
    }

    /// Write the manifest of a recording that stopped early (the run failed or was
    /// interrupted after the frames written): `"complete": false` and `"stop_reason":
    /// reason`. Replay and regress of it then report an incomplete run (exit 3), never a
    /// complete one. Returns the manifest's path.
    pub fn finish_incomplete(mut self, reason: &str) -> Result<PathBuf, DatasetError> {
        self.manifest.complete = false;
        self.manifest.stop_reason = Some(reason.to_string());
        self.write_manifest()
    }

    /// Write the manifest of a complete recording (`"complete": true`), atomically; returns
    /// its path.
    pub fn finish(mut self) -> Result<PathBuf, DatasetError> {
        self.manifest.complete = true;
        self.manifest.stop_reason = None;
        self.write_manifest()
    }

    fn write_manifest(self) -> Result<PathBuf, DatasetError> {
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

    fn k() -> Intrinsics {
        Intrinsics::new(500.0, 500.0, 2.0, 1.5, 4, 3).unwrap()
    }

    fn record(dir: &Path, frames: u64) -> SequenceWriter {
        let mut w = SequenceWriter::create(dir, k(), 15.0, None).unwrap();
        w.write_target(&[0; 12], &[0.5; 12], None).unwrap();
        for i in 0..frames {
            w.push(i, i as f64 / 15.0, &[9; 12], &[0.5; 12], None, None)
                .unwrap();
        }
        w
    }

    /// Regression (issue #20): a recording over an older one left its frames (and
    /// `expected/`) behind; now the directory must be new or empty.
    #[test]
    fn recording_over_a_non_empty_directory_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let seq = d.path().join("seq");
        record(&seq, 3).finish().unwrap();
        std::fs::create_dir(seq.join("expected")).unwrap();
        let e = SequenceWriter::create(&seq, k(), 15.0, None)
            .err()
            .unwrap()
            .to_string();
        assert_eq!(
            e,
            format!("cannot write {}: it holds a sequence (depth/, expected/, rgb/, sequence.json, target/); a recording goes into a new or empty directory so that nothing of another recording or dataset is mixed into it: choose another directory, or remove this one first", seq.display())
        );
        // Nothing was touched.
        assert!(seq.join("rgb/000002.png").is_file() && seq.join(MANIFEST).is_file());
        // Any other content is refused too; an empty or new directory is fine.
        let other = d.path().join("other");
        std::fs::create_dir(&other).unwrap();
        std::fs::write(other.join("notes.txt"), "x").unwrap();
        let e = check_new_recording_dir(&other).unwrap_err().to_string();
        assert!(e.contains("it is not empty (notes.txt)"), "{e}");
        std::fs::remove_file(other.join("notes.txt")).unwrap();
        assert!(check_new_recording_dir(&other).is_ok());
        assert!(check_new_recording_dir(&d.path().join("new")).is_ok());
        let e = check_new_recording_dir(&seq.join(MANIFEST))
            .unwrap_err()
            .to_string();
        assert!(e.contains("a regular file, not a directory"), "{e}");
    }

    /// `finish` marks a recording complete, `finish_incomplete` incomplete with its reason, and
    /// a manifest without the field (written before it existed) reads as complete.
    #[test]
    fn incomplete_recordings_are_marked() {
        let d = tempfile::tempdir().unwrap();
        let (a, b) = (d.path().join("a"), d.path().join("b"));
        let m = record(&a, 2).finish().unwrap();
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&m).unwrap()).unwrap();
        assert_eq!(v["complete"], true);
        assert!(v.get("stop_reason").is_none());
        assert_eq!(
            crate::dataset::Sequence::open(&a, None).unwrap().incomplete,
            None
        );
        let mut w = record(&b, 2);
        w.set_fps(7.5);
        let m = w.finish_incomplete("tracking lost at frame 2").unwrap();
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&m).unwrap()).unwrap();
        assert_eq!(v["complete"], false);
        assert_eq!(v["stop_reason"], "tracking lost at frame 2");
        assert_eq!(v["fps"], 7.5);
        let s = crate::dataset::Sequence::open(&b, None).unwrap();
        assert_eq!(s.incomplete.as_deref(), Some("tracking lost at frame 2"));
        assert_eq!(s.frames.len(), 2);
        // An older manifest: no `complete`, no `stop_reason`.
        let o = v.as_object_mut().unwrap();
        o.remove("complete");
        o.remove("stop_reason");
        std::fs::write(&m, v.to_string()).unwrap();
        assert_eq!(
            crate::dataset::Sequence::open(&b, None).unwrap().incomplete,
            None
        );
    }

    #[test]
    fn depth_quantisation() {
        let q = depth_to_u16(&[0.0, 0.5004, f32::NAN, 70.0, -1.0, 0.0004], 0.001);
        assert_eq!(q, vec![0, 500, 0, 0, 0, 0]);
    }
}
