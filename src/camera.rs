//! Pinhole camera model: the calibration matrix of eq. (1), back-projection eq. (2), projection,
//! and the Intel RealSense D435i preset of Table I.

use crate::numfmt::Num;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum CameraError {
    #[error("invalid camera intrinsics: {0}")]
    Invalid(String),
    #[error("depth must be positive and finite to back-project, got z = {}", crate::numfmt::Num(*.0))]
    BadDepth(f64),
    #[error("unknown camera preset '{0}' (known: d435i)")]
    UnknownPreset(String),
}

/// Camera intrinsics in pixel units: `K = [[F_x, 0, C_x], [0, F_y, C_y], [0, 0, 1]]` (eq. 1) and
/// the image size `u_max × v_max` that bounds the FoV rectangle `V` of eq. (35).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Intrinsics {
    /// From focal lengths in pixels `F_x, F_y`, principal point and image size.
    pub fn new(
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
    ) -> Result<Self, CameraError> {
        let k = Intrinsics {
            fx,
            fy,
            cx,
            cy,
            width,
            height,
        };
        k.validate()?;
        Ok(k)
    }

    /// From the physical parameters of Table I: focal distance `f` and pixel size `l_x, l_y`
    /// (same length unit), so that `F_x = f / l_x`, `F_y = f / l_y` (after eq. 1).
    pub fn from_physical(
        f: f64,
        lx: f64,
        ly: f64,
        cx: f64,
        cy: f64,
        u_max: u32,
        v_max: u32,
    ) -> Result<Self, CameraError> {
        if !(f > 0.0 && lx > 0.0 && ly > 0.0) {
            return Err(CameraError::Invalid(format!(
                "f, l_x, l_y must be positive (got {}, {}, {})",
                Num(f),
                Num(lx),
                Num(ly)
            )));
        }
        Self::new(f / lx, f / ly, cx, cy, u_max, v_max)
    }

    /// The D435i colour camera of Table I: f = 1.88 mm, l_x = 3.0732 µm, l_y = 3.0731 µm,
    /// c = (314.7, 246.49), 640 × 480, i.e. F_x ≈ 611.74 px, F_y ≈ 611.76 px.
    pub fn d435i() -> Self {
        Intrinsics {
            fx: 1.88e-3 / 3.0732e-6,
            fy: 1.88e-3 / 3.0731e-6,
            cx: 314.7,
            cy: 246.49,
            width: 640,
            height: 480,
        }
    }

    /// A named preset (`d435i`).
    pub fn preset(name: &str) -> Result<Self, CameraError> {
        match name.to_ascii_lowercase().as_str() {
            "d435i" | "d435" => Ok(Self::d435i()),
            other => Err(CameraError::UnknownPreset(other.to_string())),
        }
    }

    pub fn validate(&self) -> Result<(), CameraError> {
        let vals = [self.fx, self.fy, self.cx, self.cy];
        if !vals.iter().all(|v| v.is_finite()) {
            return Err(CameraError::Invalid("non-finite parameter".into()));
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(CameraError::Invalid(format!(
                "focal lengths must be positive (fx={}, fy={})",
                Num(self.fx),
                Num(self.fy)
            )));
        }
        if self.width == 0 || self.height == 0 {
            return Err(CameraError::Invalid("image size must be non-zero".into()));
        }
        Ok(())
    }

    /// The calibration matrix `K` of eq. (1).
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Eq. (2): `p = K⁻¹ [u z, v z, z]ᵀ`, in closed form `((u − C_x) z / F_x, (v − C_y) z / F_y, z)`.
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> Result<Vector3<f64>, CameraError> {
        if !(z.is_finite() && z > 0.0) {
            return Err(CameraError::BadDepth(z));
        }
        Ok(Vector3::new(
            (u - self.cx) * z / self.fx,
            (v - self.cy) * z / self.fy,
            z,
        ))
    }

    /// Perspective projection `(u, v) = (F_x x/z + C_x, F_y y/z + C_y)`; `None` for points on or
    /// behind the camera plane (z ≤ 0).
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        // Written so that NaN fails the test too.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(p.z > 0.0) || !p.iter().all(|x| x.is_finite()) {
            return None;
        }
        Some((self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// Is the pixel inside the FoV rectangle `V = [0, u_max) × [0, v_max)` of eq. (35), shrunk by
    /// `margin` pixels on every side?
    pub fn in_image(&self, u: f64, v: f64, margin: f64) -> bool {
        u >= margin
            && u < self.width as f64 - margin
            && v >= margin
            && v < self.height as f64 - margin
    }

    /// Does the 3D point project inside the image (with margin)?
    pub fn sees(&self, p: &Vector3<f64>, margin: f64) -> bool {
        self.project(p)
            .is_some_and(|(u, v)| self.in_image(u, v, margin))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn d435i_table_i() {
        let k = Intrinsics::d435i();
        assert!((k.fx - 611.7402).abs() < 1e-3, "{}", k.fx);
        assert!((k.fy - 611.7601).abs() < 1e-3, "{}", k.fy);
        let p =
            Intrinsics::from_physical(1.88, 3.0732e-3, 3.0731e-3, 314.7, 246.49, 640, 480).unwrap();
        assert!((p.fx - k.fx).abs() < 1e-9 && (p.fy - k.fy).abs() < 1e-9);
    }

    #[test]
    fn principal_point_back_projects_to_axis() {
        let k = Intrinsics::d435i();
        let p = k.back_project(k.cx, k.cy, 0.5).unwrap();
        assert_eq!(p, Vector3::new(0.0, 0.0, 0.5));
    }

    #[test]
    fn back_project_equals_k_inverse_form() {
        let k = Intrinsics::d435i();
        let (u, v, z) = (100.0, 400.0, 0.73);
        let kinv = k.k().try_inverse().unwrap();
        let p = kinv * Vector3::new(u * z, v * z, z);
        assert!((p - k.back_project(u, v, z).unwrap()).norm() < 1e-12);
    }

    #[test]
    fn bad_depth_is_an_error() {
        let k = Intrinsics::d435i();
        assert!(k.back_project(1.0, 1.0, 0.0).is_err());
        assert!(k.back_project(1.0, 1.0, f64::NAN).is_err());
        assert!(k.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }

    proptest! {
        #[test]
        fn project_inverts_back_project(u in 0.0..640.0f64, v in 0.0..480.0f64, z in 0.05..5.0f64) {
            let k = Intrinsics::d435i();
            let p = k.back_project(u, v, z).unwrap();
            let (u2, v2) = k.project(&p).unwrap();
            prop_assert!((u - u2).abs() < 1e-9 && (v - v2).abs() < 1e-9);
        }
    }
}
