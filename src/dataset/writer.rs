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

    /// The frame rate written to the manifest (e.g. measured from the stamps at the end).
    pub fn set_fps(&mut self, fps: f64) {
        if fps.is_finite() && fps > 0.0 {
            self.manifest.fps = fps;
        }
    }

    /// As [`SequenceWriter::finish`], for a recording that stopped early (TEMPORARY: replaced
    /// by the manifest's own `complete` field).
    pub fn finish_incomplete(mut self, reason: &str) -> Result<PathBuf, DatasetError> {
        let rec = self
            .manifest
            .recording
            .get_or_insert_with(|| serde_json::json!({}));
        if let Some(o) = rec.as_object_mut() {
            o.insert("complete".into(), false.into());
            o.insert("stop_reason".into(), reason.into());
        }
        self.finish()
    }

    pub fn frames_written(&self) -> usize {
        self.manifest.frames.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_quantisation() {
        let q = depth_to_u16(&[0.0, 0.5004, f32::NAN, 70.0, -1.0, 0.0004], 0.001);
        assert_eq!(q, vec![0, 500, 0, 0, 0, 0]);
    }
}
