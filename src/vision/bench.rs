//! [`BenchReference`]: the per-frame work of the vision loop written as a plain ViSP program
//! (`cpp/src/bench_reference.cpp`), one C++ call per frame. It exists for `benches/vision.rs`,
//! which times it against the same work done by vs3d (KLT through [`super::KltTracker`], depth
//! through [`DepthImage::lookup`], [`crate::control::law`] and
//! [`crate::control::projection_norms`]).
//!
//! One [`step`](BenchReference::step): `vpKltOpencv::track`; for every surviving point with a
//! target, the bilinear depth of [`DepthImage::lookup`] with the same validity rule (the
//! constants [`MIN_DEPTH`], [`MAX_DEPTH`], [`DEPTH_EDGE_ABS`], [`DEPTH_EDGE_REL`] are handed to
//! C++) and the back-projection of eq. (2); one `vpFeaturePoint3D` per valid point and
//! `vpServo` (`EYEINHAND_CAMERA`, `CURRENT`, `PSEUDO_INVERSE`) `computeControlLaw`; then
//! `e_I = L L⁺ e` with `vpMatrix::pseudoInverse` and `e_N = e − e_I`.

use nalgebra::Vector3;

use super::ffi::bridge as ffi;
use super::{non_null, to_ffi_intrinsics, GreyImage, Keypoint, KltParams, VisionError};
use crate::camera::Intrinsics;
use crate::frontend::depth::{DepthImage, DEPTH_EDGE_ABS, DEPTH_EDGE_REL, MAX_DEPTH, MIN_DEPTH};

pub use ffi::BenchFrame;

/// A `vpKltOpencv` + `vpServo` loop owned by C++ (see the module doc).
pub struct BenchReference {
    inner: cxx::UniquePtr<ffi::BenchReference>,
    intrinsics: Intrinsics,
}

impl BenchReference {
    /// A loop for images of `intrinsics`' size, with these KLT parameters and gain `lambda`.
    pub fn new(klt: &KltParams, intrinsics: &Intrinsics, lambda: f64) -> Result<Self, VisionError> {
        klt.validate()?;
        if !(lambda > 0.0 && lambda.is_finite()) {
            return Err(VisionError::InvalidArgument(format!(
                "λ must be finite and > 0, got {lambda}"
            )));
        }
        let params = ffi::BenchParams {
            klt: *klt,
            intrinsics: to_ffi_intrinsics(intrinsics)?,
            min_depth: MIN_DEPTH,
            max_depth: MAX_DEPTH,
            edge_abs: DEPTH_EDGE_ABS,
            edge_rel: DEPTH_EDGE_REL,
            lambda,
        };
        Ok(BenchReference {
            inner: non_null(ffi::new_bench_reference(&params)?, "BenchReference")?,
            intrinsics: *intrinsics,
        })
    }

    fn check_image(&self, image: &GreyImage<'_>) -> Result<(), VisionError> {
        let (w, h) = (self.intrinsics.width, self.intrinsics.height);
        if (image.width(), image.height()) != (w, h) {
            return Err(VisionError::InvalidImage(format!(
                "image is {}x{}, the intrinsics say {w}x{h}",
                image.width(),
                image.height()
            )));
        }
        Ok(())
    }

    /// Start tracking `points` in `image`. Ids must be `0..n` (each once); `targets[id]` is the
    /// target feature `s*` of point `id`. Replaces any previous points.
    pub fn init(
        &mut self,
        image: &GreyImage<'_>,
        points: &[Keypoint],
        targets: &[Vector3<f64>],
    ) -> Result<(), VisionError> {
        self.check_image(image)?;
        if points.len() != targets.len() {
            return Err(VisionError::InvalidArgument(format!(
                "{} points but {} targets",
                points.len(),
                targets.len()
            )));
        }
        let flat: Vec<f64> = targets.iter().flat_map(|t| [t.x, t.y, t.z]).collect();
        Ok(self.inner.pin_mut().init(
            image.data(),
            image.width(),
            image.height(),
            image.stride(),
            points,
            &flat,
        )?)
    }

    /// Process one frame (grey image and its depth); see the module doc.
    pub fn step(
        &mut self,
        image: &GreyImage<'_>,
        depth: &DepthImage,
    ) -> Result<BenchFrame, VisionError> {
        self.check_image(image)?;
        if (depth.width, depth.height) != (image.width(), image.height())
            || depth.data.len() != depth.width as usize * depth.height as usize
        {
            return Err(VisionError::InvalidArgument(format!(
                "depth is {}x{} ({} values), image {}x{}",
                depth.width,
                depth.height,
                depth.data.len(),
                image.width(),
                image.height()
            )));
        }
        Ok(self.inner.pin_mut().step(
            image.data(),
            image.width(),
            image.height(),
            image.stride(),
            &depth.data,
        )?)
    }
}
