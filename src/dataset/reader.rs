//! Opening a sequence (any format) and reading its frames, with validation.

use super::bag::{Bag, BagTopics};
use super::sequence::{
    validate_frames, DepthEncoding, FrameMeta, LoadedFrame, Sequence, SequenceFormat,
};
use super::{frame_err, manifest, manifest_err, register, tum, visp, DatasetError, MANIFEST};
use crate::depth_image::DepthImage;
use crate::imageio::{read_grey, read_u16};
use std::path::Path;
use std::sync::Arc;

impl Sequence {
    /// Open `dir`: the given format, or detected (a `sequence.json`, ViSP's file layout, a
    /// rosbag2 bag, or a TUM RGB-D sequence's `rgb.txt` and `depth.txt`). A bag is read with realsense2_camera's default topics.
    pub fn open(dir: &Path, format: Option<SequenceFormat>) -> Result<Sequence, DatasetError> {
        Sequence::open_with(dir, format, &BagTopics::default())
    }

    /// As [`Sequence::open`], with the topics to read from a bag.
    pub fn open_with(
        dir: &Path,
        format: Option<SequenceFormat>,
        topics: &BagTopics,
    ) -> Result<Sequence, DatasetError> {
        // A directory, or (a single-file bag) a regular file; each other case in its own words.
        let as_dir = crate::inputs::check(dir, crate::inputs::Expect::Dir);
        if let Err(e) = &as_dir {
            let bag_file = matches!(format, None | Some(SequenceFormat::Rosbag2));
            if !bag_file || crate::inputs::check(dir, crate::inputs::Expect::File).is_err() {
                return Err(manifest_err(dir, e.clone()));
            }
        }
        let format = match format {
            Some(f) => f,
            None => detect(dir).ok_or_else(|| manifest_err(dir, format!("no {MANIFEST}, not a ViSP mbt-depth sequence (castel/ or Images/+Depth/+CameraPose/) and not a rosbag2 bag ({} or an MCAP file) and not a TUM RGB-D sequence (rgb.txt and depth.txt); pass --format", super::bag::METADATA)))?,
        };
        match format {
            SequenceFormat::Vs3d => manifest::open_native(dir),
            SequenceFormat::VispCastel => visp::open_castel(dir),
            SequenceFormat::VispCastleSimu => visp::open_castle_simu(dir),
            SequenceFormat::Rosbag2 => open_bag(dir, topics),
            SequenceFormat::Tum => tum::open_tum(dir),
        }
    }

    /// Read one frame (`what` names it in errors).
    pub fn load(&self, meta: &FrameMeta, what: &str) -> Result<LoadedFrame, DatasetError> {
        if let Some(bag) = &self.bag {
            let k = usize::try_from(meta.index).unwrap_or(usize::MAX);
            let (grey, depth) = bag.load(k, what)?;
            return Ok(LoadedFrame {
                index: meta.index,
                t: meta.t,
                grey,
                depth,
                world_from_cam: None,
                twist: None,
            });
        }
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
            DepthEncoding::RosImage => {
                return Err(frame_err(
                    what,
                    &meta.depth,
                    "a bag's frame without the bag",
                ))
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

/// Detect the format of a directory (or, for a bag, a file).
pub fn detect(dir: &Path) -> Option<SequenceFormat> {
    if super::bag::is_bag(dir) {
        Some(SequenceFormat::Rosbag2)
    } else if dir.join(MANIFEST).is_file() {
        Some(SequenceFormat::Vs3d)
    } else if dir.join("castel").is_dir() && dir.join("depth_M_color.txt").is_file() {
        Some(SequenceFormat::VispCastel)
    } else if dir.join("Images").is_dir()
        && dir.join("Depth").is_dir()
        && dir.join("CameraPose").is_dir()
    {
        Some(SequenceFormat::VispCastleSimu)
    } else if tum::is_tum(dir) {
        Some(SequenceFormat::Tum)
    } else {
        None
    }
}

/// A rosbag2 bag as a sequence: frame K is colour/depth pair K, no target, no poses.
fn open_bag(path: &Path, topics: &BagTopics) -> Result<Sequence, DatasetError> {
    let bag = Bag::open(path, topics)?;
    let frames: Vec<FrameMeta> = (0..bag.len())
        .map(|k| {
            let (rgb, depth) = bag.paths(k);
            FrameMeta {
                index: k as u64,
                t: bag.t(k),
                rgb: rgb.to_path_buf(),
                depth: depth.to_path_buf(),
                world_from_cam: None,
                twist: None,
            }
        })
        .collect();
    validate_frames(path, &frames)?;
    let span = frames.last().map_or(0.0, |f| f.t);
    Ok(Sequence {
        root: path.to_path_buf(),
        format: SequenceFormat::Rosbag2,
        colour: bag.colour,
        depth_sensor: None,
        depth_scale: bag.depth_scale,
        depth_encoding: DepthEncoding::RosImage,
        fps: crate::dataset::fps_from_span(frames.len(), span).unwrap_or(0.0),
        target: None,
        frames,
        recording: None,
        bag: Some(Arc::new(bag)),
        incomplete: None,
    })
}
