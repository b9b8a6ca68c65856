//! vs3d — visual servoing with 3D point features from an RGB-D camera, after
//! M. Costanzo, G. De Maria, C. Natale, A. Russo, *Stability and Convergence Analysis of 3D
//! Feature-Based Visual Servoing*, IEEE RA-L 2022.
//!
//! The core (`geometry`, `linalg`, `camera`, `features`, `control`, `analysis`, `fov`, `trace`, the pure
//! parts of `frontend` and the geometric `sim`) depends on nalgebra only and builds without
//! ViSP (`--no-default-features`). `vision` is the one module that sees C++ (the `cxx` bridge to
//! ViSP/OpenCV); `imageio`, `dataset`, `frontend::tracker`, `sim::vision` and `report::frames`
//! need it. See README.md, "Layout", for the whole map.

// The command line lives in the library so that the Python package (python/) runs the same
// functions as the `vs3d` binary; `cli` names this crate `vs3d::…` as the binary did.
extern crate self as vs3d;

pub mod analysis;
pub mod atomic;
pub mod camera;
#[doc(hidden)]
pub mod cli;
pub mod control;
#[cfg(feature = "vision")]
pub mod dataset;
pub mod depth_image;
pub mod features;
pub mod fov;
pub mod frontend;
pub mod geometry;
#[cfg(feature = "vision")]
pub mod imageio;
pub mod inputs;
pub mod linalg;
#[cfg(feature = "vision")]
pub mod live;
pub mod numfmt;
pub mod report;
pub mod robot;
pub mod ros;
#[cfg(feature = "vision")]
pub mod runner;
pub mod sim;
pub mod source;
pub mod step;
pub mod trace;
#[cfg(feature = "vision")]
pub mod vision;
