//! Frame sources: where RGB-D frames come from (the simulator, a recorded sequence, a camera).
//! Every source delivers the same [`SourceFrame`]: an 8-bit grey image of the colour camera,
//! the depth registered to it in metres, the source's frame number and time stamp, and the
//! ground-truth pose when the source knows it. The closed-loop runner reads any source the same
//! way; a source that moves with the command (the simulated camera) takes it in
//! [`FrameSource::command`].

use crate::camera::Intrinsics;
use crate::depth_image::DepthImage;
use crate::geometry::Rigid;
use thiserror::Error;

#[cfg(feature = "realsense")]
pub mod realsense;
#[cfg(feature = "ros2")]
pub mod ros2;

#[derive(Debug, Error)]
pub enum SourceError {
    /// The source cannot be opened or read (missing file, no device, bad recording).
    #[error("{0}")]
    Open(String),
    /// A frame that cannot be used (wrong size, corrupt).
    #[error("{0}")]
    Frame(String),
    /// No frame within the source's timeout (a camera that stopped delivering).
    #[error("{0}")]
    Timeout(String),
}

/// ITU-R BT.601 luma in the fixed-point form of OpenCV 4.6's `cvtColor` RGB→GREY for 8-bit
/// images: `Y = (9798 R + 19235 G + 3735 B + 2¹⁴) >> 15` (0.299, 0.587, 0.114 times 2¹⁵, rounded
/// so that they sum to 2¹⁵; the 14-bit form 4899/9617/1868 that OpenCV's docs suggest differs on
/// some pixels, e.g. pure blue 250 → 29 instead of cvtColor's 28).
/// The RealSense source converts with it; colour PNGs, bags and ROS 2 images go through
/// `cvtColor` itself ([`crate::imageio::grey_from_colour`]), which gives the same grey bit for bit
/// (tested below), so every source turns colour grey by one rule.
pub fn luma(r: u8, g: u8, b: u8) -> u8 {
    ((9798 * r as u32 + 19235 * g as u32 + 3735 * b as u32 + (1 << 14)) >> 15) as u8
}

/// What a source is, fixed for its lifetime.
#[derive(Debug, Clone)]
pub struct SourceInfo {
    /// Colour camera intrinsics (the depth is registered to this camera).
    pub colour: Intrinsics,
    /// Metres per unit of the raw depth (informative: frames carry metres).
    pub depth_scale: f64,
    /// For messages and summaries, e.g. `realsense:123456789012`, `playback:run.db3`.
    pub description: String,
}

/// One RGB-D frame.
#[derive(Debug, Clone)]
pub struct SourceFrame {
    /// The source's own frame number (gaps are dropped frames).
    pub number: u64,
    /// Time stamp (s) on the source's clock.
    pub stamp: f64,
    /// 8-bit grey, packed rows, `colour.width × colour.height`.
    pub grey: Vec<u8>,
    /// Depth registered to the colour camera, metres, 0 = no measurement.
    pub depth: DepthImage,
    /// Ground truth `world_from_cam`, when the source knows it.
    pub world_from_cam: Option<Rigid>,
}

impl SourceFrame {
    /// Check the frame against the source's camera: sizes must match.
    pub fn check(&self, k: &Intrinsics) -> Result<(), SourceError> {
        let n = k.width as usize * k.height as usize;
        if self.grey.len() != n || self.depth.width != k.width || self.depth.height != k.height {
            return Err(SourceError::Frame(format!(
                "frame {}: image {} bytes and depth {}×{}, the camera is {}×{}",
                self.number,
                self.grey.len(),
                self.depth.width,
                self.depth.height,
                k.width,
                k.height
            )));
        }
        Ok(())
    }
}

/// A stream of RGB-D frames.
pub trait FrameSource {
    fn info(&self) -> &SourceInfo;
    /// The next frame, `Ok(None)` at the end of the stream (end of a recording). A live camera
    /// blocks until a frame arrives or its timeout passes ([`SourceError::Timeout`]).
    fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError>;
    /// The twist commanded from the last frame (camera frame, m/s and rad/s). A simulated
    /// camera moves with it; recordings and real cameras ignore it (the robot sink moves the
    /// robot).
    fn command(&mut self, _twist: &[f64; 6]) -> Result<(), SourceError> {
        Ok(())
    }
}

#[cfg(all(test, feature = "vision"))]
mod tests {
    use super::luma;
    use crate::imageio::{grey_from_colour, ChannelOrder};
    use proptest::prelude::*;

    proptest! {
        /// `luma` is OpenCV's `cvtColor` RGB→GREY, bit for bit.
        #[test]
        fn luma_is_opencvs_cvtcolor(px in proptest::collection::vec(any::<u8>(), 3..3 * 64)) {
            let n = px.len() / 3;
            let rgb = &px[..3 * n];
            let cv = grey_from_colour(rgb, n as u32, 1, ChannelOrder::Rgb, "test").unwrap();
            let ours: Vec<u8> = rgb.chunks_exact(3).map(|p| luma(p[0], p[1], p[2])).collect();
            prop_assert_eq!(ours, cv);
        }
    }

    /// Exhaustively: all 2²⁴ colours, as one 4096 × 4096 image.
    #[test]
    fn luma_is_cvtcolor_on_every_colour() {
        let px: Vec<u8> = (0u32..1 << 24)
            .flat_map(|c| [(c >> 16) as u8, (c >> 8) as u8, c as u8])
            .collect();
        let cv = grey_from_colour(&px, 4096, 4096, ChannelOrder::Rgb, "test").unwrap();
        let bad = px
            .chunks_exact(3)
            .zip(&cv)
            .filter(|(p, g)| luma(p[0], p[1], p[2]) != **g)
            .count();
        assert_eq!(bad, 0, "{bad} of 2^24 colours differ from cvtColor");
    }
}
