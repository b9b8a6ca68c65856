//! The vision front end between the camera and the law: match the target image to the current
//! one (`vpKeyPoint`), keep the 3D pairs that agree on one rigid motion (RANSAC), track them frame
//! to frame (`vpKltOpencv`) with stable ids, and look up their depth. Used by the simulator, by
//! replay and by live mode alike.
//!
//! - [`depth`], [`ransac`], [`tracks`] are pure Rust over nalgebra (no ViSP): depth lookup with
//!   validity rules, RANSAC rigid consistency of matched 3D pairs, the per-frame feature book.
//! - [`tracker`] (feature `vision`) drives ViSP's matcher and KLT tracker through the bridge.

pub mod anchor;
/// The depth image moved down to [`crate::depth_image`] (every source produces one); this name
/// stays for the front end's own lookups.
pub use crate::depth_image as depth;
pub mod ransac;
#[cfg(feature = "vision")]
pub mod tracker;
pub mod tracks;

use thiserror::Error;

/// How a start's error begins when the first image itself gives fewer than
/// [`BLIND_KEYPOINTS`] keypoints where it has depth: a covered lens, a black, uniform or too dark
/// image, or no surface in the depth range. The hint is then to check the camera, not to move
/// it (the views sharing too little of the scene is another error).
pub const BLIND_START: &str = "the initial image shows nothing to match";

/// Fewer keypoints than this in the first image (where it has depth, every detector together)
/// is a camera that sees nothing ([`BLIND_START`]).
pub const BLIND_KEYPOINTS: usize = 10;

/// Errors of the front end.
#[derive(Debug, Error)]
pub enum FrontendError {
    /// Bad settings or a frame the front end cannot use.
    #[error("{0}")]
    Invalid(String),
    /// Matching found no usable set of pairs.
    #[error("{0}")]
    Matching(String),
    #[cfg(feature = "vision")]
    #[error(transparent)]
    Vision(#[from] crate::vision::VisionError),
}
