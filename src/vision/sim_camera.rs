//! [`SimCamera`]: `vpSimulatorCamera`, a free-flying camera integrated with the exponential map,
//! `world_from_cam ← world_from_cam · exp(ξ dt)` with the camera body twist `ξ = [v; ω]`.
//!
//! ViSP saturates every commanded twist (`vpRobot::saturateVelocities`): one common factor scales
//! all six components so that none exceeds its limit (direction preserved), and ViSP prints
//! "Excess velocity ..." on stdout when that happens. The limits default to
//! [`DEFAULT_MAX_TRANSLATION_VELOCITY`] and [`DEFAULT_MAX_ROTATION_VELOCITY`] per component;
//! set them to `f64::INFINITY` to integrate the twist as given.

use super::ffi::bridge as ffi;
use super::{check_pose, non_null, CameraTwist, Pose, VisionError};

/// ViSP's per-component limit on `|v_x|, |v_y|, |v_z|` (m/s).
pub const DEFAULT_MAX_TRANSLATION_VELOCITY: f64 = 1.0;
/// ViSP's per-component limit on `|ω_x|, |ω_y|, |ω_z|`: 90°/s in rad/s.
pub const DEFAULT_MAX_ROTATION_VELOCITY: f64 = std::f64::consts::FRAC_PI_2;
/// ViSP's default sampling time (s).
pub const DEFAULT_SAMPLING_TIME: f64 = 0.04;

pub struct SimCamera {
    inner: cxx::UniquePtr<ffi::SimCamera>,
}

impl SimCamera {
    /// At the world origin, `dt` = 0.04 s, limits 1 m/s and 90°/s.
    pub fn new() -> Result<Self, VisionError> {
        Ok(SimCamera {
            inner: non_null(ffi::new_sim_camera()?, "SimCamera")?,
        })
    }

    pub fn set_sampling_time(&mut self, dt: f64) -> Result<(), VisionError> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(VisionError::InvalidArgument(format!(
                "sampling time must be finite and > 0, got {dt}"
            )));
        }
        Ok(self.inner.pin_mut().set_sampling_time(dt)?)
    }

    pub fn sampling_time(&self) -> Result<f64, VisionError> {
        Ok(self.inner.sampling_time()?)
    }

    /// Per-component limit on the translational velocity (m/s), `> 0` (`INFINITY` = none).
    pub fn set_max_translation_velocity(&mut self, v_max: f64) -> Result<(), VisionError> {
        if !(v_max > 0.0) {
            return Err(VisionError::InvalidArgument(format!(
                "max translation velocity must be > 0, got {v_max}"
            )));
        }
        Ok(self.inner.pin_mut().set_max_translation_velocity(v_max)?)
    }

    /// Per-component limit on the angular velocity (rad/s), `> 0` (`INFINITY` = none).
    pub fn set_max_rotation_velocity(&mut self, w_max: f64) -> Result<(), VisionError> {
        if !(w_max > 0.0) {
            return Err(VisionError::InvalidArgument(format!(
                "max rotation velocity must be > 0, got {w_max}"
            )));
        }
        Ok(self.inner.pin_mut().set_max_rotation_velocity(w_max)?)
    }

    pub fn max_translation_velocity(&self) -> Result<f64, VisionError> {
        Ok(self.inner.max_translation_velocity()?)
    }

    pub fn max_rotation_velocity(&self) -> Result<f64, VisionError> {
        Ok(self.inner.max_rotation_velocity()?)
    }

    /// Set `world_from_cam` (ViSP's `wMc`).
    pub fn set_position(&mut self, world_from_cam: &Pose) -> Result<(), VisionError> {
        check_pose(world_from_cam, "world_from_cam")?;
        Ok(self.inner.pin_mut().set_position(world_from_cam)?)
    }

    /// `world_from_cam` (ViSP's `wMc`).
    pub fn position(&self) -> Result<Pose, VisionError> {
        Ok(self.inner.position()?)
    }

    /// Apply the camera-frame twist `[vx, vy, vz, ωx, ωy, ωz]` for one sampling time
    /// (`vpRobot::CAMERA_FRAME`), after ViSP's saturation.
    pub fn set_velocity(&mut self, twist: &[f64; 6]) -> Result<(), VisionError> {
        if twist.iter().any(|x| !x.is_finite()) {
            return Err(VisionError::InvalidArgument(format!(
                "non-finite twist {twist:?}"
            )));
        }
        Ok(self
            .inner
            .pin_mut()
            .set_velocity(&CameraTwist::new(*twist))?)
    }
}
