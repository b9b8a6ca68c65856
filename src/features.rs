//! Matched 3D feature sets `(s_i, s*_i)` with stable ids (eqs. 3–4), the error (7), and the
//! check that a set can drive all 6 DoF.

use crate::geometry::centroid;
use nalgebra::{Matrix3, Vector3};
use thiserror::Error;

/// Fewest matched points that give `rank L(s) = 6` (paper, after eq. 6: "at least 3 distinct
/// non-aligned features").
pub const MIN_FEATURES: usize = 3;

/// Collinearity threshold on the *relative thickness* of a point set: the RMS distance of the
/// points from their best-fit line divided by their RMS distance from the centroid,
/// `sqrt((c₂ + c₃)/(c₁ + c₂ + c₃))` with `c₁ ≥ c₂ ≥ c₃` the eigenvalues of the scatter matrix
/// `Σ (s_i − s_Σ)(s_i − s_Σ)ᵀ`.
///
/// The rotational block of `LᵀL` (centred) is `G = Σ (‖q_i‖² I − q_i q_iᵀ)` whose smallest
/// eigenvalue is `c₂ + c₃`, so its condition number is at least `(c₁+c₂)/(c₂+c₃) ≥ 1/(2·t²)`
/// for thickness `t`. At `t = 10⁻³` that is ~5·10⁵: a 1 mm depth error on a 10 cm object is
/// amplified into rotations of the order of radians. Below this the set is rejected as
/// (near-)collinear.
pub const COLLINEAR_THICKNESS: f64 = 1e-3;

/// Smallest RMS spread (metres) of a feature set about its centroid: below 1 µm the points are
/// one point as far as any RGB-D camera can tell.
pub const MIN_SPREAD: f64 = 1e-6;

#[derive(Debug, Error, PartialEq)]
pub enum FeatureError {
    #[error("need at least {MIN_FEATURES} matched features to control 6 DoF, got {0}")]
    TooFew(usize),
    #[error("current and target sets differ in size: {current} vs {target} points (points are matched by order)")]
    SizeMismatch { current: usize, target: usize },
    #[error("{which} point {index} is not finite: {}", crate::numfmt::Num3(*value))]
    NonFinite {
        which: &'static str,
        index: usize,
        value: [f64; 3],
    },
    #[error(
        "{which} point {index} has depth z = {z} ≤ 0: features must lie in front of the camera"
    )]
    NonPositiveDepth {
        which: &'static str,
        index: usize,
        z: f64,
    },
    #[error("{which} points are (near-)collinear: relative thickness {thickness:.3e} < {COLLINEAR_THICKNESS:e}; the rotation about their line is unobservable — use features spread in 2D")]
    Collinear { which: &'static str, thickness: f64 },
    #[error(
        "{which} points all coincide (RMS spread {spread:.3e} m): the rotation is unobservable"
    )]
    Coincident { which: &'static str, spread: f64 },
    #[error("duplicate feature id {0}")]
    DuplicateId(u64),
}

/// Largest eigenvalue of a symmetric 3×3 matrix, in closed form (Smith, CACM 1961): no
/// iteration, so the per-frame validation stays in the tens of nanoseconds.
pub fn sym3_max_eigenvalue(m: &Matrix3<f64>) -> f64 {
    let p1 = m[(0, 1)].powi(2) + m[(0, 2)].powi(2) + m[(1, 2)].powi(2);
    let q = m.trace() / 3.0;
    let p2 = (m[(0, 0)] - q).powi(2) + (m[(1, 1)] - q).powi(2) + (m[(2, 2)] - q).powi(2) + 2.0 * p1;
    if p2 <= 0.0 {
        return q;
    }
    let p = (p2 / 6.0).sqrt();
    let b = (m - Matrix3::identity() * q) / p;
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    q + 2.0 * p * (r.acos() / 3.0).cos()
}

/// Relative thickness of a point set (see [`COLLINEAR_THICKNESS`]) and its RMS spread (m).
pub fn thickness(points: &[Vector3<f64>]) -> (f64, f64) {
    let c = centroid(points);
    let mut m = Matrix3::zeros();
    for p in points {
        let q = p - c;
        m += q * q.transpose();
    }
    let tr = m.trace();
    let spread = (tr / points.len().max(1) as f64).sqrt();
    // Written so that NaN fails the test too.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(tr > 0.0) {
        return (0.0, spread);
    }
    let c1 = sym3_max_eigenvalue(&m).min(tr);
    (((tr - c1).max(0.0) / tr).sqrt(), spread)
}

/// Check one point set: enough points, finite, optionally in front of the camera, not collinear.
pub fn validate_points(
    which: &'static str,
    points: &[Vector3<f64>],
    require_positive_depth: bool,
) -> Result<(), FeatureError> {
    if points.len() < MIN_FEATURES {
        return Err(FeatureError::TooFew(points.len()));
    }
    for (i, p) in points.iter().enumerate() {
        if !p.iter().all(|x| x.is_finite()) {
            return Err(FeatureError::NonFinite {
                which,
                index: i,
                value: [p.x, p.y, p.z],
            });
        }
        if require_positive_depth && p.z <= 0.0 {
            return Err(FeatureError::NonPositiveDepth {
                which,
                index: i,
                z: p.z,
            });
        }
    }
    let (t, spread) = thickness(points);
    if spread < MIN_SPREAD {
        return Err(FeatureError::Coincident { which, spread });
    }
    if t < COLLINEAR_THICKNESS {
        return Err(FeatureError::Collinear {
            which,
            thickness: t,
        });
    }
    Ok(())
}

/// A matched feature set: `current[k]` is matched to `target[k]`, both carry `ids[k]`.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureSet {
    pub ids: Vec<u64>,
    pub current: Vec<Vector3<f64>>,
    pub target: Vec<Vector3<f64>>,
}

impl FeatureSet {
    /// Pairs matched by order, ids `0..n`.
    pub fn from_matched(
        current: Vec<Vector3<f64>>,
        target: Vec<Vector3<f64>>,
    ) -> Result<Self, FeatureError> {
        let ids = (0..current.len() as u64).collect();
        Self::with_ids(ids, current, target)
    }

    /// Pairs with explicit stable ids; validates both sets (positive depth required).
    pub fn with_ids(
        ids: Vec<u64>,
        current: Vec<Vector3<f64>>,
        target: Vec<Vector3<f64>>,
    ) -> Result<Self, FeatureError> {
        if current.len() != target.len() || ids.len() != current.len() {
            return Err(FeatureError::SizeMismatch {
                current: current.len(),
                target: target.len(),
            });
        }
        let mut sorted = ids.clone();
        sorted.sort_unstable();
        if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
            return Err(FeatureError::DuplicateId(w[0]));
        }
        validate_points("target", &target, true)?;
        validate_points("current", &current, true)?;
        Ok(FeatureSet {
            ids,
            current,
            target,
        })
    }

    pub fn len(&self) -> usize {
        self.current.len()
    }
    pub fn is_empty(&self) -> bool {
        self.current.is_empty()
    }

    /// Eq. (7): `e = s − s*`, one 3-vector per feature.
    pub fn error(&self) -> Vec<Vector3<f64>> {
        self.current
            .iter()
            .zip(&self.target)
            .map(|(s, t)| s - t)
            .collect()
    }

    /// `‖e‖`, the Euclidean norm of the stacked error.
    pub fn error_norm(&self) -> f64 {
        error_norm(&self.current, &self.target)
    }

    /// Keep only the pairs whose id satisfies `keep` (feature loss removes a pair from both
    /// `s` and `s*`).
    pub fn retain_ids(&mut self, keep: impl Fn(u64) -> bool) {
        let mut k = 0;
        for i in 0..self.ids.len() {
            if keep(self.ids[i]) {
                self.ids.swap(k, i);
                self.current.swap(k, i);
                self.target.swap(k, i);
                k += 1;
            }
        }
        self.ids.truncate(k);
        self.current.truncate(k);
        self.target.truncate(k);
    }
}

/// `‖s − s*‖` over stacked vectors.
pub fn error_norm(current: &[Vector3<f64>], target: &[Vector3<f64>]) -> f64 {
    current
        .iter()
        .zip(target)
        .map(|(s, t)| (s - t).norm_squared())
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(-0.1, -0.1, 0.5),
            Vector3::new(0.1, -0.1, 0.5),
            Vector3::new(0.1, 0.1, 0.5),
            Vector3::new(-0.1, 0.1, 0.5),
        ]
    }

    #[test]
    fn closed_form_eigenvalue_matches_nalgebra() {
        let m = Matrix3::new(2.0, 0.3, -0.1, 0.3, 1.0, 0.2, -0.1, 0.2, 0.5);
        let ev = m.symmetric_eigenvalues();
        assert!((sym3_max_eigenvalue(&m) - ev.max()).abs() < 1e-12);
        assert_eq!(sym3_max_eigenvalue(&Matrix3::identity()), 1.0);
    }

    #[test]
    fn rejects_too_few() {
        let t = square()[..2].to_vec();
        assert_eq!(
            FeatureSet::from_matched(t.clone(), t),
            Err(FeatureError::TooFew(2))
        );
    }

    #[test]
    fn rejects_collinear_and_accepts_thin_but_planar() {
        let line: Vec<_> = (0..5)
            .map(|i| Vector3::new(0.05 * i as f64, 0.0, 0.5))
            .collect();
        assert!(matches!(
            FeatureSet::from_matched(line.clone(), line),
            Err(FeatureError::Collinear { .. })
        ));
        // 1 mm off a 20 cm line: thickness ~ 5e-3 > 1e-3, accepted.
        let mut thin: Vec<_> = (0..5)
            .map(|i| Vector3::new(0.05 * i as f64, 0.0, 0.5))
            .collect();
        thin[2].y = 0.002;
        assert!(FeatureSet::from_matched(thin.clone(), thin).is_ok());
    }

    #[test]
    fn rejects_bad_depth_and_nan() {
        let mut c = square();
        c[1].z = 0.0;
        assert!(matches!(
            FeatureSet::from_matched(c, square()),
            Err(FeatureError::NonPositiveDepth { index: 1, .. })
        ));
        let mut c = square();
        c[3].x = f64::NAN;
        assert!(matches!(
            FeatureSet::from_matched(c, square()),
            Err(FeatureError::NonFinite { index: 3, .. })
        ));
    }

    #[test]
    fn retain_keeps_pairs_together() {
        let t = square();
        let c: Vec<_> = t.iter().map(|p| p + Vector3::new(0.0, 0.0, 0.1)).collect();
        let mut fs = FeatureSet::from_matched(c, t).unwrap();
        fs.retain_ids(|id| id != 1);
        assert_eq!(fs.ids, vec![0, 2, 3]);
        for (s, t) in fs.current.iter().zip(&fs.target) {
            assert!((s - t - Vector3::new(0.0, 0.0, 0.1)).norm() < 1e-15);
        }
    }
}
