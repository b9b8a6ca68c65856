//! Interaction matrix (eq. 6) and the law `v = −λ L⁺ e` (eq. 9) with the **current**
//! interaction matrix `L = L(s)`.
//!
//! # The exact closed form
//! Row block `i` of `L(s)` is `[−I₃, S(s_i)]`, so `ṡ_i = −v + s_i × ω = −v − ω × s_i`.
//! Write `c = s_Σ` and `q_i = s_i − c` (so `Σ q_i = 0`). Then
//! `L(s) [v; ω] = L(q) [v − c × ω; ω]`: a change of variables `v' = v − c × ω` with an
//! invertible matrix, so both have the same range and `L⁺e` maps accordingly. With centred
//! points `L(q)ᵀ L(q) = diag(n I₃, G)` where `G = −Σ S²(q_i) = Σ (‖q_i‖² I − q_i q_iᵀ)` is
//! symmetric positive definite for non-collinear points. Hence, exactly and for **any** `s, s*`
//! (rigid or not):
//!
//! ```text
//!   ω = λ G⁻¹ Σ q_i × e_i,      v = λ ē + c × ω,      ē = (1/n) Σ e_i
//! ```
//!
//! O(n) work and one 3×3 solve.
//!
//! # On the printed forms (27)–(29)
//! Under the rigid model `s = R s* + p` the exact `ω` above equals (28) (with the paper's
//! `G = Σ S²(q*_i)`, i.e. `−G*`), but `v = λ(p + (R − I) s*_Σ) + s_Σ × ω`, which is **not** (29)
//! `v = λ p + S(p) ω` unless `s*_Σ = 0`; and (27)/(28) do not hold at all once the features break
//! the rigid constraint (matching/tracking errors, noise), which is exactly when the paper's
//! experiments stall. vs3d therefore implements the exact form above and tests it against the
//! SVD pseudo-inverse on random, noisy, non-rigid sets.

use super::twist::Twist;
use crate::features::{validate_points, FeatureError};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use thiserror::Error;

/// Relative singular-value cut-off for the SVD pseudo-inverse (`σ < RANK_TOL · σ_max` is
/// treated as zero). Only reached by sets that already failed the collinearity check.
pub const RANK_TOL: f64 = 1e-12;

#[derive(Debug, Error, PartialEq)]
pub enum LawError {
    #[error("invalid gain λ = {}: the law (9) needs a finite λ > 0", crate::numfmt::Num(*.0))]
    InvalidGain(f64),
    #[error("invalid adaptive gain λ(0) = {at_zero}, λ(∞) = {at_infinity}, λ'(0) = {slope_at_zero}: ViSP's vpAdaptiveGain needs finite λ(0) ≥ λ(∞) > 0 and λ'(0) > 0")]
    InvalidAdaptiveGain {
        at_zero: f64,
        at_infinity: f64,
        slope_at_zero: f64,
    },
    #[error(transparent)]
    Features(#[from] FeatureError),
    #[error("current and target sets differ in size: {0} vs {1}")]
    SizeMismatch(usize, usize),
    #[error("interaction matrix is rank deficient (rank {0} < 6)")]
    RankDeficient(usize),
    #[error("the control law produced a non-finite twist")]
    NonFinite,
}

/// Check the gain of eq. (9).
pub fn check_gain(lambda: f64) -> Result<(), LawError> {
    if lambda.is_finite() && lambda > 0.0 {
        Ok(())
    } else {
        Err(LawError::InvalidGain(lambda))
    }
}

/// Eq. (6): `L(s) ∈ ℝ^{3n×6}` with row block `i` equal to `[−I₃, S(s_i)]`.
pub fn interaction_matrix(current: &[Vector3<f64>]) -> DMatrix<f64> {
    let n = current.len();
    let mut l = DMatrix::zeros(3 * n, 6);
    for (i, s) in current.iter().enumerate() {
        let r = 3 * i;
        for k in 0..3 {
            l[(r + k, k)] = -1.0;
        }
        l.view_mut((r, 3), (3, 3)).copy_from(&s.cross_matrix());
    }
    l
}

/// Stack per-feature 3-vectors into one `3n` vector.
pub fn stack(e: &[Vector3<f64>]) -> DVector<f64> {
    DVector::from_iterator(3 * e.len(), e.iter().flat_map(|x| [x.x, x.y, x.z]))
}

fn check_sets(
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
    lambda: f64,
) -> Result<(), LawError> {
    check_gain(lambda)?;
    if current.len() != target.len() {
        return Err(LawError::SizeMismatch(current.len(), target.len()));
    }
    // Depth sign is not the law's business (eq. 9 is defined for any 3D points); the rank is.
    validate_points("current", current, false)?;
    Ok(())
}

/// Reference implementation of eq. (9): `v = −λ L⁺ e` through an SVD pseudo-inverse of the
/// current interaction matrix (the one-sided Jacobi SVD of [`crate::linalg`], accurate to
/// round-off where nalgebra's is not). O(n) memory for `L`, used by tests and benchmarks.
pub fn law_svd(
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
    lambda: f64,
) -> Result<Twist, LawError> {
    check_sets(current, target, lambda)?;
    let l = interaction_matrix(current);
    let e: Vec<Vector3<f64>> = current.iter().zip(target).map(|(s, t)| s - t).collect();
    let e = stack(&e);
    let svd = crate::linalg::svd(&l).map_err(|_| LawError::NonFinite)?;
    let rank = svd.rank(RANK_TOL);
    if rank < 6 {
        return Err(LawError::RankDeficient(rank));
    }
    let x = svd.solve_pinv(&e, RANK_TOL) * (-lambda);
    let t = Twist {
        v: Vector3::new(x[0], x[1], x[2]),
        w: Vector3::new(x[3], x[4], x[5]),
    };
    if !t.is_finite() {
        return Err(LawError::NonFinite);
    }
    Ok(t)
}

/// First and second moments of the points and the error, accumulated in one pass about the
/// first point `o` (shifting keeps the raw-moment formulas free of cancellation when the points
/// are far from the camera relative to their spread).
pub(super) struct Moments {
    n: f64,
    /// Centroid `c`.
    c: Vector3<f64>,
    /// `ē = (1/n) Σ e_i`.
    mean_e: Vector3<f64>,
    /// Scatter `C = Σ q_i q_iᵀ`, `q_i = s_i − c`.
    scatter: Matrix3<f64>,
    /// `Σ q_i × e_i`.
    torque: Vector3<f64>,
    finite: bool,
}

fn moments(current: &[Vector3<f64>], target: &[Vector3<f64>]) -> Moments {
    moments_of(current.len(), |i| current[i], |i| current[i] - target[i])
}

/// The moments of the points `point(i)` that build the interaction matrix, with the error
/// `err(i)`, `i < n` (the current points for eq. (9); the target's or the midpoints for ViSP's
/// other choices, see [`super::variants`]).
pub(super) fn moments_of(
    n: usize,
    point: impl Fn(usize) -> Vector3<f64>,
    err: impl Fn(usize) -> Vector3<f64>,
) -> Moments {
    let o = if n > 0 { point(0) } else { Vector3::zeros() };
    let mut sd = Vector3::zeros(); // Σ d_i, d_i = s_i − o
    let mut se = Vector3::zeros(); // Σ e_i
    let mut sdd = [0.0f64; 6]; // Σ d dᵀ (xx, yy, zz, xy, xz, yz)
    let mut sde = Vector3::zeros(); // Σ d_i × e_i
    for i in 0..n {
        let d = point(i) - o;
        let e = err(i);
        sd += d;
        se += e;
        sdd[0] += d.x * d.x;
        sdd[1] += d.y * d.y;
        sdd[2] += d.z * d.z;
        sdd[3] += d.x * d.y;
        sdd[4] += d.x * d.z;
        sdd[5] += d.y * d.z;
        sde += d.cross(&e);
    }
    let n = n as f64;
    let md = sd / n;
    let raw = Matrix3::new(
        sdd[0], sdd[3], sdd[4], sdd[3], sdd[1], sdd[5], sdd[4], sdd[5], sdd[2],
    );
    let scatter = raw - md * sd.transpose();
    // Σ q × e = Σ (d − d̄) × e = Σ d × e − d̄ × Σ e
    let torque = sde - md.cross(&se);
    let finite = scatter
        .iter()
        .chain(se.iter())
        .chain(torque.iter())
        .all(|x| x.is_finite());
    Moments {
        n,
        c: o + md,
        mean_e: se / n,
        scatter,
        torque,
        finite,
    }
}

/// `x = L⁺ e` in closed form (see the module doc). The law is `−λ x`.
/// With `G = tr(C) I − C = Σ(‖q‖² I − q qᵀ)`: `ω_x = −G⁻¹ Σ q_i × e_i`, `v_x = −ē + c × ω_x`.
pub(super) fn pinv_from_moments(m: &Moments) -> Result<Twist, LawError> {
    if !m.finite {
        return Err(LawError::NonFinite);
    }
    let g = Matrix3::identity() * m.scatter.trace() - m.scatter;
    let chol = g.cholesky().ok_or(LawError::RankDeficient(5))?;
    let w = -chol.solve(&m.torque);
    let v = -m.mean_e + m.c.cross(&w);
    let t = Twist { v, w };
    if !t.is_finite() {
        return Err(LawError::NonFinite);
    }
    Ok(t)
}

/// Rank check from the moments: the same rule as [`validate_points`] (count, spread,
/// collinearity), without another pass over the points.
fn check_moments(m: &Moments, len: usize) -> Result<(), LawError> {
    check_moments_of(m, len, "current")
}

/// [`check_moments`] for the points named `which` (`current`, `target`, `midpoint`).
pub(super) fn check_moments_of(
    m: &Moments,
    len: usize,
    which: &'static str,
) -> Result<(), LawError> {
    use crate::features::{sym3_max_eigenvalue, COLLINEAR_THICKNESS, MIN_FEATURES, MIN_SPREAD};
    if len < MIN_FEATURES {
        return Err(FeatureError::TooFew(len).into());
    }
    if !m.finite {
        return Err(LawError::NonFinite);
    }
    let tr = m.scatter.trace();
    let spread = (tr.max(0.0) / m.n).sqrt();
    if spread < MIN_SPREAD {
        return Err(FeatureError::Coincident { which, spread }.into());
    }
    let thick = ((tr - sym3_max_eigenvalue(&m.scatter).min(tr)).max(0.0) / tr).sqrt();
    if thick < COLLINEAR_THICKNESS {
        return Err(FeatureError::Collinear {
            which,
            thickness: thick,
        }
        .into());
    }
    Ok(())
}

fn pinv_times_error(current: &[Vector3<f64>], target: &[Vector3<f64>]) -> Result<Twist, LawError> {
    pinv_from_moments(&moments(current, target))
}

/// Same sizes, and every coordinate finite.
pub(super) fn check_finite_sets(
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
) -> Result<(), LawError> {
    if current.len() != target.len() {
        return Err(LawError::SizeMismatch(current.len(), target.len()));
    }
    if let Some((i, p)) = current
        .iter()
        .enumerate()
        .find(|(_, p)| !p.iter().all(|x| x.is_finite()))
    {
        return Err(FeatureError::NonFinite {
            which: "current",
            index: i,
            value: [p.x, p.y, p.z],
        }
        .into());
    }
    if let Some((i, p)) = target
        .iter()
        .enumerate()
        .find(|(_, p)| !p.iter().all(|x| x.is_finite()))
    {
        return Err(FeatureError::NonFinite {
            which: "target",
            index: i,
            value: [p.x, p.y, p.z],
        }
        .into());
    }
    Ok(())
}

/// Eq. (9) in the exact O(n) closed form: `ω = λ G⁻¹ Σ q_i × e_i`, `v = λ ē + s_Σ × ω`.
/// One pass over the points; rejects invalid gains, mismatched sizes, non-finite values and
/// sets that cannot drive 6 DoF (see `features`).
pub fn law(
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
    lambda: f64,
) -> Result<Twist, LawError> {
    check_gain(lambda)?;
    check_finite_sets(current, target)?;
    let m = moments(current, target);
    check_moments(&m, current.len())?;
    Ok(pinv_from_moments(&m)?.scale(-lambda))
}

/// Same as [`law`] without the input validation, for inner loops whose sets are already known
/// to be well formed (the simulator validates whenever the set changes). Still returns an error
/// rather than a non-finite twist.
pub fn law_unchecked(
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
    lambda: f64,
) -> Result<Twist, LawError> {
    Ok(pinv_times_error(current, target)?.scale(-lambda))
}

/// The projections of Section II-B at the current `s`: `e_I = L L⁺ e` on `Im(L)` and
/// Per-feature `(e_I, e_N)`.
pub type Projections = (Vec<Vector3<f64>>, Vec<Vector3<f64>>);

/// `e_N = e − e_I` on `ker(Lᵀ)`. Returned per feature, O(n).
pub fn projections(
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
) -> Result<Projections, LawError> {
    if current.len() != target.len() {
        return Err(LawError::SizeMismatch(current.len(), target.len()));
    }
    validate_points("current", current, false)?;
    projections_unchecked(current, target)
}

/// [`projections`] without input validation (see [`law_unchecked`]).
pub fn projections_unchecked(
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
) -> Result<Projections, LawError> {
    let x = pinv_times_error(current, target)?;
    let mut ei = Vec::with_capacity(current.len());
    let mut en = Vec::with_capacity(current.len());
    for (s, t) in current.iter().zip(target) {
        // (L x)_i = −v + s_i × ω
        let li = -x.v + s.cross(&x.w);
        ei.push(li);
        en.push((s - t) - li);
    }
    Ok((ei, en))
}

/// Norms `(‖e‖, ‖e_I‖, ‖e_N‖)`.
pub fn projection_norms(
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
) -> Result<(f64, f64, f64), LawError> {
    let (ei, en) = projections_unchecked(current, target)?;
    let n2 = |v: &[Vector3<f64>]| v.iter().map(|x| x.norm_squared()).sum::<f64>().sqrt();
    Ok((
        crate::features::error_norm(current, target),
        n2(&ei),
        n2(&en),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rotation_from_axis_angle;
    use proptest::prelude::*;

    fn square() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(-0.1, -0.1, 0.5),
            Vector3::new(0.1, -0.1, 0.5),
            Vector3::new(0.1, 0.1, 0.6),
            Vector3::new(-0.1, 0.1, 0.55),
        ]
    }

    #[test]
    fn pure_translation_by_hand() {
        // s = s* + d for every point: e_i = d, Σ q_i × d = 0 ⇒ ω = 0, v = λ d.
        let t = square();
        let d = Vector3::new(0.01, -0.02, 0.03);
        let c: Vec<_> = t.iter().map(|p| p + d).collect();
        let tw = law(&c, &t, 0.5).unwrap();
        assert!((tw.v - d * 0.5).norm() < 1e-15);
        assert!(tw.w.norm() < 1e-15);
        let tw2 = law_svd(&c, &t, 0.5).unwrap();
        assert!((tw2.to_vector6() - tw.to_vector6()).norm() < 1e-12);
    }

    #[test]
    fn rotation_about_eigen_axis_by_hand() {
        // Target symmetric square centred on the optical axis at z = 0.5: r = z is an eigenvector
        // of M̂ and the exact law gives ω = λ sin θ r (see analysis::equilibria).
        let t: Vec<_> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|(x, y)| Vector3::new(0.1 * x, 0.1 * y, 0.5))
            .collect();
        let th = 0.7f64;
        let r = rotation_from_axis_angle(&Vector3::z(), th).unwrap();
        let c: Vec<_> = t.iter().map(|p| r * p).collect();
        let tw = law(&c, &t, 1.0).unwrap();
        assert!(
            (tw.w - Vector3::new(0.0, 0.0, th.sin())).norm() < 1e-12,
            "{:?}",
            tw.w
        );
    }

    #[test]
    fn zero_error_gives_zero_twist() {
        let t = square();
        let tw = law(&t, &t, 1.0).unwrap();
        assert!(tw.to_vector6().norm() < 1e-15);
    }

    #[test]
    fn invalid_gain_and_degenerate_sets() {
        let t = square();
        assert_eq!(law(&t, &t, 0.0), Err(LawError::InvalidGain(0.0)));
        assert_eq!(law(&t, &t, -1.0), Err(LawError::InvalidGain(-1.0)));
        assert!(matches!(
            law(&t, &t, f64::NAN),
            Err(LawError::InvalidGain(_))
        ));
        let line: Vec<_> = (0..4)
            .map(|i| Vector3::new(0.1 * i as f64, 0.0, 0.5))
            .collect();
        assert!(matches!(
            law(&line, &line, 1.0),
            Err(LawError::Features(FeatureError::Collinear { .. }))
        ));
        assert!(matches!(
            law_svd(&line, &line, 1.0),
            Err(LawError::Features(FeatureError::Collinear { .. }))
        ));
        assert!(matches!(
            law(&t[..2], &t[..2], 1.0),
            Err(LawError::Features(FeatureError::TooFew(2)))
        ));
    }

    #[test]
    fn interaction_matrix_predicts_feature_motion() {
        let s = square();
        let l = interaction_matrix(&s);
        let tw = Twist::from_array([0.1, -0.2, 0.3, 0.5, -0.4, 0.2]);
        let sdot = &l * tw.to_vector6();
        for (i, p) in s.iter().enumerate() {
            let expect = -tw.v - tw.w.cross(p);
            let got = Vector3::new(sdot[3 * i], sdot[3 * i + 1], sdot[3 * i + 2]);
            assert!((got - expect).norm() < 1e-15);
        }
    }

    fn pt() -> impl Strategy<Value = Vector3<f64>> {
        (-0.5..0.5f64, -0.5..0.5f64, 0.2..2.0f64).prop_map(|(x, y, z)| Vector3::new(x, y, z))
    }

    proptest! {
        /// Closed form == SVD pseudo-inverse on arbitrary (non-rigid) pairs.
        #[test]
        fn closed_form_equals_svd(cur in proptest::collection::vec(pt(), 3..60),
                                  noise in proptest::collection::vec(pt(), 60),
                                  lambda in 0.01..5.0f64) {
            prop_assume!(crate::features::thickness(&cur).0 > 1e-2);
            let tgt: Vec<_> = cur.iter().zip(&noise).map(|(c, n)| c * 0.7 + n * 0.3).collect();
            let a = law(&cur, &tgt, lambda).unwrap();
            let b = law_svd(&cur, &tgt, lambda).unwrap();
            let scale = b.to_vector6().norm().max(1e-12);
            // Exact: the closed form satisfies the normal equations LᵀL x = −λ Lᵀe to round-off.
            let l = interaction_matrix(&cur);
            let e: Vec<_> = cur.iter().zip(&tgt).map(|(s, t)| s - t).collect();
            let rhs = l.transpose() * stack(&e) * (-lambda);
            let res = (l.transpose() * &l * a.to_vector6() - &rhs).norm();
            prop_assert!(res <= 1e-10 * rhs.norm().max(1e-12) + 1e-15, "normal-equation residual {res:e}");
            // Equal to the Jacobi-SVD reference to round-off times cond(L).
            prop_assert!((a.to_vector6() - b.to_vector6()).norm() / scale < 1e-9,
                "closed {:?} svd {:?}", a, b);
        }

        /// Closed form == SVD on rigid displacements plus depth noise.
        #[test]
        fn closed_form_equals_svd_rigid_noisy(tgt in proptest::collection::vec(pt(), 4..40),
                                               ax in pt(), th in 0.0..std::f64::consts::PI, p in pt(),
                                               noise in proptest::collection::vec(-0.005..0.005f64, 40)) {
            prop_assume!(crate::features::thickness(&tgt).0 > 1e-2);
            let r = rotation_from_axis_angle(&ax, th).unwrap();
            let cur: Vec<_> = tgt.iter().zip(&noise).map(|(t, n)| r * t + p * 0.2 + Vector3::new(0.0, 0.0, *n)).collect();
            prop_assume!(crate::features::thickness(&cur).0 > 1e-2);
            let a = law(&cur, &tgt, 1.0).unwrap();
            let b = law_svd(&cur, &tgt, 1.0).unwrap();
            let scale = b.to_vector6().norm().max(1e-12);
            // The closed form solves the normal equations LᵀL x = −Lᵀe to round-off …
            let l = interaction_matrix(&cur);
            let e: Vec<_> = cur.iter().zip(&tgt).map(|(s, t)| s - t).collect();
            let rhs = l.transpose() * stack(&e) * (-1.0);
            let lhs = l.transpose() * &l;
            let res_a = (&lhs * a.to_vector6() - &rhs).norm();
            let res_b = (&lhs * b.to_vector6() - &rhs).norm();
            prop_assert!(res_a <= 1e-10 * rhs.norm().max(1e-12) + 1e-14, "closed-form normal residual {res_a} (svd {res_b})");
            // … and equals the Jacobi-SVD reference to round-off times cond(L) (p up to 1 m
            // here, cond(L) ~ 10³). nalgebra's own SVD failed this at 3·10⁻⁵ (see crate::linalg).
            prop_assert!((a.to_vector6() - b.to_vector6()).norm() / scale < 1e-9, "closed {:?} svd {:?} (normal residuals {res_a:e} vs {res_b:e})", a, b);
        }

        /// e = e_I + e_N, e_I ∈ Im(L) (Lᵀ e_N = 0), and e_I equals L L⁺ e from the SVD.
        #[test]
        fn projections_decompose_error(cur in proptest::collection::vec(pt(), 3..30),
                                       tgt in proptest::collection::vec(pt(), 30)) {
            prop_assume!(crate::features::thickness(&cur).0 > 1e-2);
            let tgt = &tgt[..cur.len()];
            let (ei, en) = projections(&cur, tgt).unwrap();
            let l = interaction_matrix(&cur);
            let e: Vec<_> = cur.iter().zip(tgt).map(|(s, t)| s - t).collect();
            let ltn = l.transpose() * stack(&en);
            prop_assert!(ltn.norm() < 1e-9 * (1.0 + stack(&e).norm()));
            let sum: Vec<_> = ei.iter().zip(&en).map(|(a, b)| a + b).collect();
            prop_assert!((stack(&sum) - stack(&e)).norm() < 1e-12);
            let svd = crate::linalg::svd(&l).unwrap();
            let ei_ref = &l * svd.solve_pinv(&stack(&e), 1e-12);
            prop_assert!((ei_ref - stack(&ei)).norm() < 1e-9 * (1.0 + stack(&e).norm()));
        }
    }
}
