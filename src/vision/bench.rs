//! [`BenchReference`]: the per-frame work of the vision loop written as a plain ViSP program
//! (`cpp/src/bench_reference.cpp`), one C++ call per frame. It exists for `benches/vision.rs`,
//! which times it against the same work done by vs3d (KLT through [`super::KltTracker`], depth
//! through `depth_image::DepthImage::lookup`, [`crate::control::law`] and
//! [`crate::control::projection_norms`]).
//!
//! One [`step`](BenchReference::step): `vpKltOpencv::track`; for every surviving point with a
//! target, the bilinear depth of `DepthImage::lookup` with the same validity rule (its
//! constants are handed to C++ as a [`BenchDepthRule`] by the caller, so the bridge does not
//! depend on the front end) and the back-projection of eq. (2); one `vpFeaturePoint3D` per valid point and
//! `vpServo` (`EYEINHAND_CAMERA`, `CURRENT`, `PSEUDO_INVERSE`) `computeControlLaw`; then
//! `e_I = L L⁺ e` with `vpMatrix::pseudoInverse` and `e_N = e − e_I`.

use nalgebra::Vector3;

use super::ffi::bridge as ffi;
use super::{non_null, to_ffi_intrinsics, GreyImage, Keypoint, KltParams, VisionError};
use crate::camera::Intrinsics;

pub use ffi::BenchFrame;

/// The depth validity rule the C++ loop applies (the front end's constants, see
/// `depth_image`): depth in `[min_depth, max_depth]` m, and a depth edge where neighbouring
/// samples differ by more than `edge_abs + edge_rel · z`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BenchDepthRule {
    pub min_depth: f64,
    pub max_depth: f64,
    pub edge_abs: f64,
    pub edge_rel: f64,
}

/// A `vpKltOpencv` + `vpServo` loop owned by C++ (see the module doc).
pub struct BenchReference {
    inner: cxx::UniquePtr<ffi::BenchReference>,
    intrinsics: Intrinsics,
}

impl BenchReference {
    /// A loop for images of `intrinsics`' size, with these KLT parameters, depth rule and gain
    /// `lambda`.
    pub fn new(
        klt: &KltParams,
        intrinsics: &Intrinsics,
        depth_rule: BenchDepthRule,
        lambda: f64,
    ) -> Result<Self, VisionError> {
        klt.validate()?;
        if !(lambda > 0.0 && lambda.is_finite()) {
            return Err(VisionError::InvalidArgument(format!(
                "λ must be finite and > 0, got {lambda}"
            )));
        }
        let params = ffi::BenchParams {
            klt: *klt,
            intrinsics: to_ffi_intrinsics(intrinsics)?,
            min_depth: depth_rule.min_depth,
            max_depth: depth_rule.max_depth,
            edge_abs: depth_rule.edge_abs,
            edge_rel: depth_rule.edge_rel,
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

    /// Process one frame: the grey image and its depth (m, row-major, packed, the image's
    /// size); see the module doc.
    pub fn step(
        &mut self,
        image: &GreyImage<'_>,
        depth: &[f32],
    ) -> Result<BenchFrame, VisionError> {
        self.check_image(image)?;
        let n = image.width() as usize * image.height() as usize;
        if depth.len() != n {
            return Err(VisionError::InvalidArgument(format!(
                "depth has {} values, the {}x{} image needs {n}",
                depth.len(),
                image.width(),
                image.height()
            )));
        }
        Ok(self.inner.pin_mut().step(
            image.data(),
            image.width(),
            image.height(),
            image.stride(),
            depth,
        )?)
    }

    /// The points `vpKltOpencv` tracks after the last step, `(id, u, v)` in its order.
    pub fn features(&self) -> Result<Vec<Keypoint>, VisionError> {
        Ok(self.inner.features()?)
    }
}
