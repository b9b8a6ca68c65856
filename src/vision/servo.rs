//! [`ServoReference`]: ViSP's own eq. (9), `v = −λ L⁺ (s − s*)`, with one `vpFeaturePoint3D`
//! per point, `vpServo::EYEINHAND_CAMERA` and `vpServo::PSEUDO_INVERSE`; and
//! [`vp_exponential_map`].
//!
//! `vpFeaturePoint3D` uses the same interaction matrix as vs3d (row block `[−I₃, S(s_i)]`, i.e.
//! `ṡ = −v − ω × s`), so with [`InteractionMatrixKind::Current`] this is a reference for
//! [`crate::control::law`]. Note that ViSP's default is `DESIRED` (computed once and cached by
//! `vpServo`); the kind is explicit here, and the non-current kinds are recomputed at every call.
//! `vpFeaturePoint3D` refuses points with `Z ≤ 0`.

use nalgebra::{DMatrix, Vector3};

use super::ffi::bridge as ffi;
use super::{non_null, CameraTwist, InteractionMatrixKind, Pose, VisionError};

pub struct ServoReference {
    inner: cxx::UniquePtr<ffi::ServoReference>,
}

impl ServoReference {
    pub fn new(kind: InteractionMatrixKind) -> Result<Self, VisionError> {
        Ok(ServoReference {
            inner: non_null(ffi::new_servo_reference(kind)?, "ServoReference")?,
        })
    }

    /// The paper's choice: the current interaction matrix `L(s)`.
    pub fn current() -> Result<Self, VisionError> {
        Self::new(InteractionMatrixKind::Current)
    }

    /// `v = −λ L⁺ (s − s*)` for points given as `x, y, z` triples (camera frame, metres).
    pub fn compute_flat(
        &mut self,
        current: &[f64],
        target: &[f64],
        lambda: f64,
    ) -> Result<[f64; 6], VisionError> {
        if current.len() != target.len() {
            return Err(VisionError::InvalidArgument(format!(
                "current and target differ in length: {} vs {}",
                current.len(),
                target.len()
            )));
        }
        if current.is_empty() || !current.len().is_multiple_of(3) {
            return Err(VisionError::InvalidArgument(format!(
                "points must be x, y, z triples, got {} values",
                current.len()
            )));
        }
        if !(lambda > 0.0 && lambda.is_finite()) {
            return Err(VisionError::InvalidArgument(format!(
                "λ must be finite and > 0, got {lambda}"
            )));
        }
        if current.iter().chain(target).any(|x| !x.is_finite()) {
            return Err(VisionError::InvalidArgument("non-finite coordinate".into()));
        }
        Ok(self.inner.pin_mut().compute(current, target, lambda)?.v)
    }

    /// [`compute_flat`](Self::compute_flat) over 3-vectors; returns `[vx, vy, vz, ωx, ωy, ωz]`.
    pub fn compute(
        &mut self,
        current: &[Vector3<f64>],
        target: &[Vector3<f64>],
        lambda: f64,
    ) -> Result<[f64; 6], VisionError> {
        let flat =
            |p: &[Vector3<f64>]| p.iter().flat_map(|x| [x.x, x.y, x.z]).collect::<Vec<f64>>();
        self.compute_flat(&flat(current), &flat(target), lambda)
    }

    /// Use ViSP's `vpAdaptiveGain(λ₀, λ∞, λ'₀)` (`initStandard`) from now on; the `lambda`
    /// argument of [`compute`](Self::compute) is then ignored.
    pub fn set_adaptive_gain(
        &mut self,
        at_zero: f64,
        at_infinity: f64,
        slope_at_zero: f64,
    ) -> Result<(), VisionError> {
        Ok(self
            .inner
            .pin_mut()
            .set_adaptive_gain(at_zero, at_infinity, slope_at_zero)?)
    }

    /// The `3n × 6` interaction matrix used by the last [`compute`](Self::compute) (empty before).
    pub fn interaction_matrix(&self) -> Result<DMatrix<f64>, VisionError> {
        let l = self.inner.interaction_matrix()?;
        if l.len() % 6 != 0 {
            return Err(VisionError::Cpp(format!(
                "interaction matrix with {} entries is not 6 columns wide",
                l.len()
            )));
        }
        Ok(DMatrix::from_row_slice(l.len() / 6, 6, &l))
    }

    /// The error `s − s*` (length `3n`) of the last call.
    pub fn error(&self) -> Result<Vec<f64>, VisionError> {
        Ok(self.inner.error()?)
    }
}

/// `vpExponentialMap::direct(ξ, dt)`: the displacement `cam_old_from_cam_new` produced by the
/// body twist `ξ = [v; ω]` held for `dt` seconds.
pub fn vp_exponential_map(twist: &[f64; 6], dt: f64) -> Result<Pose, VisionError> {
    if twist.iter().any(|x| !x.is_finite()) || !dt.is_finite() {
        return Err(VisionError::InvalidArgument(
            "non-finite twist or dt".into(),
        ));
    }
    Ok(ffi::vp_exponential_map(&CameraTwist::new(*twist), dt)?)
}

/// `vpVelocityTwistMatrix(bMc) · ξ`: the camera-frame twist `ξ` expressed in frame `b`
/// (`b_from_cam`, e.g. the hand-eye `ee_from_camera`). The reference of
/// [`crate::control::twist_in_frame`].
pub fn vp_velocity_twist(b_from_cam: &Pose, twist: &[f64; 6]) -> Result<[f64; 6], VisionError> {
    if twist.iter().any(|x| !x.is_finite()) {
        return Err(VisionError::InvalidArgument("non-finite twist".into()));
    }
    Ok(ffi::vp_velocity_twist(b_from_cam, &CameraTwist::new(*twist))?.v)
}
