//! The feature pipeline between the camera and the law, in pure Rust (no ViSP): depth lookup
//! with validity rules, RANSAC rigid-consistency of matched 3D pairs, and the per-frame set
//! of tracked features with stable ids.

pub mod depth;
pub mod ransac;
pub mod tracks;
