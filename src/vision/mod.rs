//! The vision bridge: safe Rust wrappers over ViSP 3.5 / OpenCV 4.6 (cargo feature `vision`).
//!
//! This is the only module that sees C++ (through the cxx bridge in `vision/ffi.rs`); everything
//! it hands out is plain Rust data. Five thin wrappers, each owning one ViSP object:
//!
//! | Rust                  | ViSP                                   | what for                          |
//! |-----------------------|----------------------------------------|-----------------------------------|
//! | [`KeypointMatcher`]   | `vpKeyPoint` (ORB/FAST/SIFT/AKAZE)      | match the current image to the target image |
//! | [`KltTracker`]        | `vpKltOpencv`                           | track points with stable ids      |
//! | [`SimCamera`]         | `vpSimulatorCamera`                     | integrate a camera twist          |
//! | [`SceneRenderer`]     | `vpImageSimulator` + z-buffer           | grey + depth frames of a textured scene |
//! | [`ServoReference`]    | `vpServo` + n × `vpFeaturePoint3D`      | reference law for parity/benches  |
//!
//! plus [`vp_exponential_map`] (`vpExponentialMap::direct`).
//!
//! Conventions: images are 8-bit grey, row-major, with an explicit stride ([`GreyImage`]), and
//! are validated here before any C++ call; depth is in metres with 0 meaning "no surface";
//! poses are [`Pose`] (row-major 4×4) named by frames (`world_from_cam` is ViSP's `wMc`,
//! `cam_from_world` its `cMw`); twists are camera body twists `[v; ω]`. Every C++ exception
//! becomes [`VisionError::Cpp`] carrying ViSP's (or OpenCV's) message.

// `!(x > 0.0)` is used on purpose throughout: unlike `x <= 0.0` it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bench;
mod ffi;
mod klt;
mod matcher;
mod scene;
mod servo;
mod sim_camera;
pub mod view;

use nalgebra::{Matrix3, Matrix4, Vector3};
use thiserror::Error;

use crate::camera::Intrinsics;
use crate::geometry::Rigid;

pub use ffi::bridge::{
    BackTrack, CameraTwist, InteractionMatrixKind, Keypoint, KltParams, Match, Pose, RenderedFrame,
};
pub use klt::KltTracker;
pub use matcher::{
    KeypointMatcher, MatcherConfig, DEFAULT_MAX_FEATURES, DEFAULT_RATIO, MAX_FEATURES_LIMIT,
};
pub use scene::{
    look_at, procedural_texture, visp_images_dir, SceneRenderer, Texture, TexturedQuad,
    VISP_IMAGES_DEFAULT, VISP_IMAGES_ENV,
};
pub use servo::{vp_exponential_map, vp_velocity_twist, ServoReference};
pub use sim_camera::{
    SimCamera, DEFAULT_MAX_ROTATION_VELOCITY, DEFAULT_MAX_TRANSLATION_VELOCITY,
    DEFAULT_SAMPLING_TIME,
};

/// Errors of the vision bridge.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum VisionError {
    /// An exception thrown by ViSP, OpenCV or the C++ wrappers (message kept verbatim).
    #[error("C++ vision error: {0}")]
    Cpp(String),
    #[error("invalid image: {0}")]
    InvalidImage(String),
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    #[error(
        "texture file not found: {0} (ViSP textures come with the Debian package visp-images-data)"
    )]
    MissingTexture(std::path::PathBuf),
    #[error("the C++ side returned a null {0}")]
    Null(&'static str),
}

impl From<cxx::Exception> for VisionError {
    fn from(e: cxx::Exception) -> Self {
        VisionError::Cpp(e.what().to_string())
    }
}

/// A borrowed 8-bit grey image: `height` rows of `width` pixels, row `r` starting at
/// `data[r * stride]`. Construction checks that the buffer is large enough.
#[derive(Debug, Clone, Copy)]
pub struct GreyImage<'a> {
    data: &'a [u8],
    width: u32,
    height: u32,
    stride: u32,
}

impl<'a> GreyImage<'a> {
    /// Checks `width, height > 0`, `stride ≥ width` and `data.len() ≥ stride·(height−1) + width`.
    pub fn new(data: &'a [u8], width: u32, height: u32, stride: u32) -> Result<Self, VisionError> {
        if width == 0 || height == 0 {
            return Err(VisionError::InvalidImage(format!(
                "empty image {width}x{height}"
            )));
        }
        if stride < width {
            return Err(VisionError::InvalidImage(format!(
                "stride {stride} < width {width}"
            )));
        }
        let need = (stride as usize)
            .checked_mul(height as usize - 1)
            .and_then(|x| x.checked_add(width as usize))
            .ok_or_else(|| {
                VisionError::InvalidImage(format!("{width}x{height} stride {stride} overflows"))
            })?;
        if data.len() < need {
            return Err(VisionError::InvalidImage(format!(
                "buffer holds {} bytes, {need} needed for {width}x{height} with stride {stride}",
                data.len()
            )));
        }
        Ok(GreyImage {
            data,
            width,
            height,
            stride,
        })
    }

    /// A tightly packed image (`stride = width`).
    pub fn packed(data: &'a [u8], width: u32, height: u32) -> Result<Self, VisionError> {
        Self::new(data, width, height, width)
    }

    pub fn data(&self) -> &'a [u8] {
        self.data
    }
    pub fn width(&self) -> u32 {
        self.width
    }
    pub fn height(&self) -> u32 {
        self.height
    }
    pub fn stride(&self) -> u32 {
        self.stride
    }
    /// Pixel `(u, v)` = (column, row), or `None` outside the image.
    pub fn get(&self, u: u32, v: u32) -> Option<u8> {
        (u < self.width && v < self.height)
            .then(|| self.data[v as usize * self.stride as usize + u as usize])
    }
}

impl Pose {
    pub fn identity() -> Self {
        Self::from_matrix4(&Matrix4::identity())
    }
    pub fn from_matrix4(m: &Matrix4<f64>) -> Self {
        let mut a = [0.0; 16];
        for r in 0..4 {
            for c in 0..4 {
                a[4 * r + c] = m[(r, c)];
            }
        }
        Pose { m: a }
    }
    pub fn to_matrix4(&self) -> Matrix4<f64> {
        Matrix4::from_row_slice(&self.m)
    }
    /// `x ↦ R x + t` as a homogeneous matrix.
    pub fn from_rigid(t: &Rigid) -> Self {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(t.rot());
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(t.trans());
        Self::from_matrix4(&m)
    }
    pub fn to_rigid(&self) -> Rigid {
        let m = self.to_matrix4();
        Rigid::new(
            Matrix3::from(m.fixed_view::<3, 3>(0, 0)),
            Vector3::from(m.fixed_view::<3, 1>(0, 3)),
        )
    }
    pub fn inverse(&self) -> Self {
        Self::from_rigid(&self.to_rigid().inverse())
    }
    /// `self · other`.
    pub fn compose(&self, other: &Pose) -> Self {
        Self::from_matrix4(&(self.to_matrix4() * other.to_matrix4()))
    }
    pub fn is_finite(&self) -> bool {
        self.m.iter().all(|x| x.is_finite())
    }
}

impl CameraTwist {
    pub fn new(v: [f64; 6]) -> Self {
        CameraTwist { v }
    }
}

impl RenderedFrame {
    /// The grey image as a [`GreyImage`] view (stride = width).
    pub fn grey_image(&self) -> Result<GreyImage<'_>, VisionError> {
        GreyImage::packed(&self.grey, self.width, self.height)
    }
    /// Depth in metres at pixel `(u, v)`; `None` outside the image or where no surface was hit.
    pub fn depth_at(&self, u: u32, v: u32) -> Option<f32> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let z = self.depth[v as usize * self.width as usize + u as usize];
        (z > 0.0).then_some(z)
    }
    /// Fraction of the pixels with a surface (depth > 0).
    pub fn valid_depth_fraction(&self) -> f64 {
        if self.depth.is_empty() {
            return 0.0;
        }
        self.depth.iter().filter(|z| **z > 0.0).count() as f64 / self.depth.len() as f64
    }
}

/// The intrinsics as the bridge carries them (validated first).
fn to_ffi_intrinsics(k: &Intrinsics) -> Result<ffi::bridge::CameraIntrinsics, VisionError> {
    k.validate()
        .map_err(|e| VisionError::InvalidArgument(e.to_string()))?;
    Ok(ffi::bridge::CameraIntrinsics {
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        width: k.width,
        height: k.height,
    })
}

fn check_pose(p: &Pose, what: &str) -> Result<(), VisionError> {
    if !p.is_finite() {
        return Err(VisionError::InvalidArgument(format!(
            "{what}: non-finite pose"
        )));
    }
    let m = p.to_matrix4();
    if m[(3, 0)] != 0.0 || m[(3, 1)] != 0.0 || m[(3, 2)] != 0.0 || m[(3, 3)] != 1.0 {
        return Err(VisionError::InvalidArgument(format!(
            "{what}: last row must be [0 0 0 1]"
        )));
    }
    crate::geometry::check_rotation(p.to_rigid().rot())
        .map_err(|e| VisionError::InvalidArgument(format!("{what}: rotation block: {e}")))
}

fn non_null<T: cxx::memory::UniquePtrTarget>(
    p: cxx::UniquePtr<T>,
    what: &'static str,
) -> Result<cxx::UniquePtr<T>, VisionError> {
    if p.is_null() {
        Err(VisionError::Null(what))
    } else {
        Ok(p)
    }
}
