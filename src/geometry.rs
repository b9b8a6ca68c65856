//! Rigid-body geometry: skew matrices, axis–angle rotations, the SE(3) exponential map of a
//! camera body twist, and the rigid fit `s ≈ R s* + p` of paper eq. (11).
//!
//! Conventions (see `DESIGN.md`): `cur_from_des = (R, p)` maps a target point to the current
//! camera frame, `s_i = R s*_i + p` (eq. 11). Twists are camera **body** twists `(v, ω)`, so a
//! static point expressed in the camera frame moves as `ṡ = -v - ω × s`.

use nalgebra::{
    DMatrix, IsometryMatrix3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use thiserror::Error;

/// Errors of the geometry module.
#[derive(Debug, Error, PartialEq)]
pub enum GeometryError {
    #[error("rotation axis has zero length; give a non-zero axis such as 0,0,1")]
    ZeroAxis,
    #[error("non-finite value in {0}")]
    NonFinite(&'static str),
    #[error("rigid fit needs at least 3 point pairs, got {0}")]
    TooFewPoints(usize),
    #[error("point sets differ in size: {current} current vs {target} target points")]
    SizeMismatch { current: usize, target: usize },
    #[error("not a rotation: ‖RᵀR − I‖∞ = {orthonormality:.2e}, det R = {det:.6} (tolerance {ROTATION_TOL:e}; write poses with at least 7 significant digits)")]
    NotARotation { orthonormality: f64, det: f64 },
}

/// A 3×3 block is accepted as a rotation when `‖RᵀR − I‖∞ ≤ ROTATION_TOL` and
/// `|det R − 1| ≤ ROTATION_TOL`. This is the one tolerance for "is this a rotation" in vs3d: the
/// value ViSP itself checks (`vpRotationMatrix::isARotationMatrix`, 1e-6), so every pose vs3d
/// accepts can be handed to ViSP. ViSP's recorded poses (`mbt-depth`, stored as f32) are within
/// 2.2e-7; a text file printed with fewer than 7 significant digits is refused.
pub const ROTATION_TOL: f64 = 1e-6;

/// Check that `rot` is a rotation within [`ROTATION_TOL`]; the error says how far it is.
pub fn check_rotation(rot: &Matrix3<f64>) -> Result<(), GeometryError> {
    if !rot.iter().all(|x| x.is_finite()) {
        return Err(GeometryError::NonFinite("rotation"));
    }
    let orthonormality = (rot.transpose() * rot - Matrix3::identity()).abs().max();
    let det = rot.determinant();
    if orthonormality > ROTATION_TOL || (det - 1.0).abs() > ROTATION_TOL {
        return Err(GeometryError::NotARotation {
            orthonormality,
            det,
        });
    }
    Ok(())
}

/// Rotation `R(r, θ) = I + sin θ S(r) + (1 − cos θ) S²(r)` (Euler–Rodrigues, paper ref. [17];
/// `S(a)` is the skew-symmetric matrix of `a × ·`, nalgebra's `cross_matrix`), computed by
/// nalgebra's `Rotation3::from_axis_angle`. The axis is normalised; a zero axis is an error.
pub fn rotation_from_axis_angle(
    axis: &Vector3<f64>,
    angle: f64,
) -> Result<Matrix3<f64>, GeometryError> {
    if !axis.iter().all(|x| x.is_finite()) || !angle.is_finite() {
        return Err(GeometryError::NonFinite("rotation axis/angle"));
    }
    let norm = axis.norm();
    if norm < 1e-12 {
        return Err(GeometryError::ZeroAxis);
    }
    let r = nalgebra::Unit::new_unchecked(axis / norm);
    Ok(*Rotation3::from_axis_angle(&r, angle).matrix())
}

/// Axis–angle of a rotation matrix, with `θ ∈ [0, π]` and a unit axis `r`.
///
/// Goes through the quaternion (Shepperd's method in nalgebra), which stays accurate near
/// θ = π where `acos((tr R − 1)/2)` loses all precision. At θ = 0 the axis is undefined and
/// `[0, 0, 1]` is returned; at exactly θ = π the sign of the axis is arbitrary (±r is the same
/// rotation).
pub fn axis_angle(rot: &Matrix3<f64>) -> (Vector3<f64>, f64) {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*rot));
    let w = q.w;
    let v = q.imag();
    let vn = v.norm();
    if vn < 1e-15 {
        return (Vector3::z(), 0.0);
    }
    // θ = 2 atan2(|v|, |w|) ∈ [0, π]; flip the axis with the sign of w so that the pair (r, θ)
    // describes the same rotation.
    let angle = 2.0 * vn.atan2(w.abs());
    let axis = if w < 0.0 { -v / vn } else { v / vn };
    (axis, angle)
}

/// A rigid transform `(R, p)` acting as `x ↦ R x + p`: the one rigid-transform type of vs3d
/// (geometry, the vision bridge's poses, dataset poses), a thin named wrapper over nalgebra's
/// [`IsometryMatrix3`]. The rotation is kept as a matrix, so applying, composing and inverting
/// are exactly the floating-point operations of `R x + p`, `(R₁R₂, R₁p₂ + p₁)` and
/// `(Rᵀ, −Rᵀp)`. Name values by their frames: `cur_from_des`, `world_from_cam` (DESIGN.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid(pub IsometryMatrix3<f64>);

impl Rigid {
    /// From a rotation matrix and a translation. `rot` is trusted to be a rotation: check input
    /// from outside with [`check_rotation`] first.
    pub fn new(rot: Matrix3<f64>, trans: Vector3<f64>) -> Self {
        Rigid(IsometryMatrix3::from_parts(
            Translation3::from(trans),
            Rotation3::from_matrix_unchecked(rot),
        ))
    }
    pub fn identity() -> Self {
        Rigid(IsometryMatrix3::identity())
    }
    /// `R`.
    pub fn rot(&self) -> &Matrix3<f64> {
        self.0.rotation.matrix()
    }
    /// `p`.
    pub fn trans(&self) -> &Vector3<f64> {
        &self.0.translation.vector
    }
    /// `R x + p`.
    pub fn apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.rot() * x + self.trans()
    }
    pub fn inverse(&self) -> Self {
        Rigid(self.0.inverse())
    }
    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Rigid) -> Self {
        Rigid(self.0 * other.0)
    }
}

/// SE(3) exponential of a body twist held for `dt`: returns `cam_old_from_cam_new`, the pose of
/// the camera after the motion expressed in the camera frame before it. This is what
/// `vpSimulatorCamera` does (`wMc ← wMc · vpExponentialMap::direct(v, dt)`).
///
/// With `φ = ω dt`, `θ = ‖φ‖`: `R = exp(S(φ))`,
/// `t = (I + (1 − cos θ)/θ² S(φ) + (θ − sin θ)/θ³ S²(φ)) v dt` (Lynch & Park, ref. [16], eq. 3.88).
/// Small angles use the Taylor series of the coefficients.
pub fn se3_exp(v: &Vector3<f64>, w: &Vector3<f64>, dt: f64) -> Rigid {
    let phi = w * dt;
    let rho = v * dt;
    let theta = phi.norm();
    let s = phi.cross_matrix();
    let s2 = s * s;
    // Below 1e-3 rad the series (to θ⁴, truncation < 1e-19) replaces the closed forms, whose
    // `θ − sin θ` loses digits; above it, `1 − cos θ = 2 sin²(θ/2)` avoids the cancellation.
    let (a, b, c) = if theta < 1e-3 {
        let t2 = theta * theta;
        let t4 = t2 * t2;
        (
            1.0 - t2 / 6.0 + t4 / 120.0,
            0.5 - t2 / 24.0 + t4 / 720.0,
            1.0 / 6.0 - t2 / 120.0 + t4 / 5040.0,
        )
    } else {
        let h = (theta / 2.0).sin();
        (
            theta.sin() / theta,
            2.0 * h * h / (theta * theta),
            (theta - theta.sin()) / (theta * theta * theta),
        )
    };
    let rot = Matrix3::identity() + s * a + s2 * b;
    let vmat = Matrix3::identity() + s * b + s2 * c;
    Rigid::new(rot, vmat * rho)
}

/// Result of the rigid fit of `s ≈ R s* + p` (eq. 11).
#[derive(Debug, Clone, Copy)]
pub struct RigidFit {
    pub cur_from_des: Rigid,
    /// Rotation angle θ ∈ [0, π] (radians).
    pub angle: f64,
    /// Unit rotation axis r.
    pub axis: Vector3<f64>,
    /// RMS of `‖s_i − (R s*_i + p)‖` over the points (metres): how far the feature set is from
    /// satisfying the rigid-motion constraint (11).
    pub rms_residual: f64,
}

/// Least-squares rigid fit of `current ≈ R target + p` (Kabsch/Umeyama without scale).
///
/// Centres both sets on their centroids, takes the SVD of the 3×3 cross-covariance
/// `H = Σ (s*_i − s*_Σ)(s_i − s_Σ)ᵀ = U Σ Vᵀ` and returns `R = V diag(1, 1, det(V Uᵀ)) Uᵀ`,
/// `p = s_Σ − R s*_Σ`. The determinant correction keeps `R` a proper rotation.
pub fn rigid_fit(
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
) -> Result<RigidFit, GeometryError> {
    if current.len() != target.len() {
        return Err(GeometryError::SizeMismatch {
            current: current.len(),
            target: target.len(),
        });
    }
    let n = current.len();
    if n < 3 {
        return Err(GeometryError::TooFewPoints(n));
    }
    let cc = centroid(current);
    let ct = centroid(target);
    let mut h = Matrix3::zeros();
    for (s, st) in current.iter().zip(target) {
        h += (st - ct) * (s - cc).transpose();
    }
    if !h.iter().all(|x| x.is_finite()) {
        return Err(GeometryError::NonFinite("rigid-fit cross-covariance"));
    }
    // nalgebra's SVD can fail to reconstruct a 3×3 cross-covariance (nalgebra #1172); the
    // Jacobi SVD is exact to round-off.
    let hd = DMatrix::from_column_slice(3, 3, h.as_slice());
    let svd = crate::linalg::svd(&hd).map_err(|_| GeometryError::NonFinite("rigid-fit SVD"))?;
    let u = Matrix3::from_column_slice(svd.u.as_slice());
    let v = Matrix3::from_column_slice(svd.v.as_slice());
    let d = (v * u.transpose()).determinant().signum();
    let d = if d == 0.0 { 1.0 } else { d };
    let rot = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    let trans = cc - rot * ct;
    let xf = Rigid::new(rot, trans);
    let ss: f64 = current
        .iter()
        .zip(target)
        .map(|(s, st)| (s - xf.apply(st)).norm_squared())
        .sum();
    let (axis, angle) = axis_angle(&rot);
    Ok(RigidFit {
        cur_from_des: xf,
        angle,
        axis,
        rms_residual: (ss / n as f64).sqrt(),
    })
}

/// Centroid `s_Σ = (1/n) Σ s_i` (eq. 16). Zero for an empty slice.
pub fn centroid(points: &[Vector3<f64>]) -> Vector3<f64> {
    if points.is_empty() {
        return Vector3::zeros();
    }
    points.iter().fold(Vector3::zeros(), |a, p| a + p) / points.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn v3() -> impl Strategy<Value = Vector3<f64>> {
        (-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64).prop_map(|(x, y, z)| Vector3::new(x, y, z))
    }

    #[test]
    fn rodrigues_by_hand_matches_nalgebra() {
        // R = I + sin θ S(r) + (1 − cos θ) S²(r), written out for r = (1, 2, 2)/3, θ = 0.7.
        let r = Vector3::new(1.0, 2.0, 2.0) / 3.0;
        let th = 0.7f64;
        let s = Matrix3::new(0.0, -r.z, r.y, r.z, 0.0, -r.x, -r.y, r.x, 0.0);
        let by_hand = Matrix3::identity() + s * th.sin() + s * s * (1.0 - th.cos());
        let ours = rotation_from_axis_angle(&(r * 5.0), th).unwrap();
        assert!((ours - by_hand).abs().max() < 1e-15);
    }

    #[test]
    fn rotation_check_uses_one_tolerance() {
        let r = rotation_from_axis_angle(&Vector3::new(0.3, -1.0, 0.2), 1.1).unwrap();
        assert!(check_rotation(&r).is_ok());
        let mut near = r;
        near[(0, 0)] += 0.5 * ROTATION_TOL;
        assert!(check_rotation(&near).is_ok());
        let mut off = r;
        off[(0, 0)] += 5.0 * ROTATION_TOL;
        assert!(matches!(
            check_rotation(&off),
            Err(GeometryError::NotARotation { .. })
        ));
        assert!(
            check_rotation(&-r).is_err(),
            "a reflection is not a rotation"
        );
        let mut nan = r;
        nan[(1, 2)] = f64::NAN;
        assert!(check_rotation(&nan).is_err());
    }

    #[test]
    fn rotation_90_about_z_by_hand() {
        let r = rotation_from_axis_angle(&Vector3::z(), std::f64::consts::FRAC_PI_2).unwrap();
        let x = r * Vector3::x();
        assert!((x - Vector3::y()).norm() < 1e-15);
    }

    #[test]
    fn zero_axis_is_an_error() {
        assert_eq!(
            rotation_from_axis_angle(&Vector3::zeros(), 1.0),
            Err(GeometryError::ZeroAxis)
        );
    }

    #[test]
    fn axis_angle_near_pi_is_accurate() {
        let axis = Vector3::new(0.2, -0.05, -0.98).normalize();
        for deg in [170.0f64, 178.0, 179.9, 179.9999] {
            let r = rotation_from_axis_angle(&axis, deg.to_radians()).unwrap();
            let (a, th) = axis_angle(&r);
            assert!((th - deg.to_radians()).abs() < 1e-9, "{deg}: {th}");
            assert!((a - axis).norm() < 1e-6, "{deg}: {a:?}");
        }
    }

    #[test]
    fn se3_exp_pure_translation_and_small_motion() {
        let x = se3_exp(&Vector3::new(0.1, 0.0, 0.0), &Vector3::zeros(), 2.0);
        assert!((x.trans() - Vector3::new(0.2, 0.0, 0.0)).norm() < 1e-15);
        // A quarter turn about z while moving along x traces a quarter circle of radius 2/π·…:
        // exp of (v=[1,0,0], ω=[0,0,π/2]) for dt=1 ends at (2/π, 2/π, 0).
        let x = se3_exp(
            &Vector3::x(),
            &Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2),
            1.0,
        );
        let k = 2.0 / std::f64::consts::PI;
        assert!(
            (x.trans() - Vector3::new(k, k, 0.0)).norm() < 1e-12,
            "{:?}",
            x.trans()
        );
    }

    proptest! {
        #[test]
        fn axis_angle_roundtrip(axis in v3(), angle in 0.0..std::f64::consts::PI) {
            prop_assume!(axis.norm() > 0.1);
            let r = rotation_from_axis_angle(&axis, angle).unwrap();
            let (a, th) = axis_angle(&r);
            let r2 = rotation_from_axis_angle(&a, th).unwrap();
            prop_assert!((r - r2).norm() < 1e-9);
            prop_assert!((0.0..=std::f64::consts::PI).contains(&th));
        }

        /// The exp map integrates the constant twist: splitting dt in two halves composes.
        #[test]
        fn se3_exp_is_a_one_parameter_group(v in v3(), w in v3(), dt in 0.001..2.0f64) {
            let full = se3_exp(&v, &w, dt);
            let half = se3_exp(&v, &w, dt / 2.0);
            let two = half.compose(&half);
            prop_assert!((full.rot() - two.rot()).norm() < 1e-9);
            prop_assert!((full.trans() - two.trans()).norm() < 1e-9);
            prop_assert!((full.rot().determinant() - 1.0).abs() < 1e-9);
        }

        /// For small dt a static point moves as ṡ = -v - ω × s (body twist convention).
        #[test]
        fn se3_exp_matches_point_kinematics(v in v3(), w in v3(), s in v3()) {
            let dt = 1e-6;
            let new_from_old = se3_exp(&v, &w, dt).inverse();
            let s_new = new_from_old.apply(&s);
            let rate = (s_new - s) / dt;
            let expect = -v - w.cross(&s);
            prop_assert!((rate - expect).norm() < 1e-4);
        }

        #[test]
        fn rigid_fit_recovers_exact_motion(axis in v3(), angle in 0.0..3.1f64, p in v3(),
                                           pts in proptest::collection::vec(v3(), 4..30)) {
            prop_assume!(axis.norm() > 0.1);
            let c = centroid(&pts);
            let spread: f64 = pts.iter().map(|q| (q - c).norm()).fold(0.0, f64::max);
            prop_assume!(spread > 0.1);
            let rot = rotation_from_axis_angle(&axis, angle).unwrap();
            // Keep the set well conditioned: needs three non-collinear points.
            let m: Matrix3<f64> = pts.iter().map(|q| (q - c) * (q - c).transpose()).sum();
            let ev = m.symmetric_eigenvalues();
            let mut e: Vec<f64> = ev.iter().copied().collect();
            e.sort_by(|a, b| a.partial_cmp(b).unwrap());
            prop_assume!(e[1] > 1e-3);
            let cur: Vec<_> = pts.iter().map(|q| rot * q + p).collect();
            let fit = rigid_fit(&cur, &pts).unwrap();
            prop_assert!((fit.cur_from_des.rot() - rot).norm() < 1e-7);
            prop_assert!((fit.cur_from_des.trans() - p).norm() < 1e-7);
            prop_assert!(fit.rms_residual < 1e-9);
            prop_assert!((fit.angle - angle).abs() < 1e-6);
        }
    }
}
