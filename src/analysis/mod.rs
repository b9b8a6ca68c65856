//! Equilibrium analysis of Section II: the undesired equilibria (13)–(16) and the slow-start
//! diagnostics of Section II-C.
//!
//! # What the law does near θ = π (derived here, checked by tests and simulation)
//! With the exact law (see `control`) and a rigid displacement `s_i = R s*_i + p`,
//! `q_i = R q*_i` and
//! `Σ q*_i × Rᵀ q*_i = −sin θ G* r + (1 − cos θ) (M̂ r) × r`, `G* = Σ(‖q*‖² I − q* q*ᵀ)`,
//! so for an axis `r` that is an eigenvector of `M̂` (13c) the angular velocity is **exactly**
//!
//! ```text
//!   ω = λ sin θ r      ⇒  θ̇ = −λ sin θ,   tan(θ(t)/2) = tan(θ₀/2) e^{−λ t}
//! ```
//!
//! whatever `p`. Near θ = π, `θ = π + δθ`: `ω ≈ −λ δθ r̂` (= λ(π − θ) r̂, the first term of (31)).
//! The paper's (33) prints `+λ δθ r̂`: the sign is wrong (with δθ < 0 for θ₀ = 178°, the
//! rotation speed is `λ |δθ|` about `+r̂`, driving θ down to 0).
//!
//! # The three equilibria are not alike
//! On the set of rotations by π (about the target centroid, (13b)), `‖ê‖² = 4 (tr M̂ − μ)` for
//! axis eigenvalue μ, and `‖e‖` never increases along (10) (`d/dt ½‖e‖² = −λ ‖e_I‖²`). So:
//! * `a` (largest μ, smallest `‖ê‖`) minimises `‖e‖` among the θ = π configurations: axis
//!   errors shrink, the only way out is θ — a start near it stays slow (one unstable direction);
//! * `b` is a saddle (two unstable directions);
//! * `c` (smallest μ, largest `‖ê‖`) maximises it: axis errors grow too (three unstable
//!   directions), so an off-axis start drifts *towards* `a` while θ stays near π.
//!
//! The axis drift is slower than the θ escape for typical scenes, so the slow start is seen
//! from all three; the tests in `sim` check what is claimed here.

pub mod paper;
pub mod variants;

use crate::control::{law, LawError};
use crate::features::{validate_points, FeatureError};
use crate::geometry::{centroid, rigid_fit, RigidFit};
use nalgebra::{Matrix3, Vector3};
use serde::Serialize;
use thiserror::Error;

/// A start is flagged as "near" an undesired equilibrium when `π − θ` is below this (degrees) …
pub const NEAR_PI_DEG: f64 = 20.0;
/// … and the rotation axis is within this angle of the equilibrium's axis (degrees, up to sign).
pub const NEAR_AXIS_DEG: f64 = 15.0;

#[derive(Debug, Error)]
pub enum AnalysisError {
    #[error(transparent)]
    Features(#[from] FeatureError),
    #[error(transparent)]
    Law(#[from] LawError),
    #[error(transparent)]
    Geometry(#[from] crate::geometry::GeometryError),
}

/// How trajectories behave around an undesired equilibrium (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EquilibriumKind {
    /// Largest eigenvalue: axis errors decay; one unstable direction (θ).
    AxisStable,
    /// Middle eigenvalue: saddle in the axis; two unstable directions.
    Saddle,
    /// Smallest eigenvalue: axis errors grow; three unstable directions.
    AxisUnstable,
}

impl EquilibriumKind {
    /// In words, for messages (the JSON uses the snake_case names).
    pub fn describe(self) -> &'static str {
        match self {
            EquilibriumKind::AxisStable => "axis-stable: axis errors decay",
            EquilibriumKind::Saddle => "saddle in the axis",
            EquilibriumKind::AxisUnstable => "axis-unstable: axis errors grow",
        }
    }
}

/// One undesired equilibrium (13): θ̂ = π, r̂ an eigenvector of M̂, p̂ = (I − R̂) s*_Σ.
#[derive(Debug, Clone, Serialize)]
pub struct Equilibrium {
    /// `a`, `b`, `c` by descending eigenvalue (the paper's ρ_a, ρ_b, ρ_c lines).
    pub name: char,
    pub axis: [f64; 3],
    pub eigenvalue: f64,
    /// `‖ê‖ = ‖ŝ − s*‖ = 2 sqrt(tr M̂ − μ)`.
    pub error_norm: f64,
    /// `p̂` of (13b).
    pub translation: [f64; 3],
    pub kind: EquilibriumKind,
    #[serde(skip)]
    pub features: Vec<Vector3<f64>>,
}

/// Eq. (15): `M̂ = Σ s*_i s*_iᵀ − n s*_Σ s*_Σᵀ` (the scatter matrix of the target about its
/// centroid).
pub fn m_hat(target: &[Vector3<f64>]) -> Matrix3<f64> {
    let c = centroid(target);
    let n = target.len() as f64;
    let sum: Matrix3<f64> = target.iter().map(|s| s * s.transpose()).sum();
    sum - c * c.transpose() * n
}

/// The three undesired equilibria (13)–(16), sorted by descending eigenvalue of M̂.
pub fn equilibria(target: &[Vector3<f64>]) -> Result<[Equilibrium; 3], AnalysisError> {
    validate_points("target", target, false)?;
    let m = m_hat(target);
    let eig = m.symmetric_eigen();
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let c = centroid(target);
    let kinds = [
        EquilibriumKind::AxisStable,
        EquilibriumKind::Saddle,
        EquilibriumKind::AxisUnstable,
    ];
    let mk = |k: usize| {
        let i = idx[k];
        let mut r: Vector3<f64> = eig.eigenvectors.column(i).into_owned();
        // Deterministic sign: largest-magnitude component positive.
        let imax = r.iamax();
        if r[imax] < 0.0 {
            r = -r;
        }
        let r_hat = r * r.transpose() * 2.0 - Matrix3::identity(); // R(r, π)
        let p_hat = (Matrix3::identity() - r_hat) * c; // (13b)
        let feats: Vec<Vector3<f64>> = target.iter().map(|s| r_hat * s + p_hat).collect();
        let err = crate::features::error_norm(&feats, target);
        Equilibrium {
            name: ['a', 'b', 'c'][k],
            axis: [r.x, r.y, r.z],
            eigenvalue: eig.eigenvalues[i],
            error_norm: err,
            translation: [p_hat.x, p_hat.y, p_hat.z],
            kind: kinds[k],
            features: feats,
        }
    };
    Ok([mk(0), mk(1), mk(2)])
}

/// Slow-start diagnosis of Section II-C for a current/target pair.
#[derive(Debug, Clone, Serialize)]
pub struct SlowStart {
    /// Name of the nearest undesired equilibrium (`a`, `b`, `c`).
    pub nearest: char,
    /// `π − θ` of the rigid fit (degrees).
    pub pi_minus_theta_deg: f64,
    /// Angle between the fitted axis and the equilibrium axis, up to sign (degrees).
    pub axis_angle_deg: f64,
    /// Within [`NEAR_PI_DEG`] and [`NEAR_AXIS_DEG`]: the start is slow.
    pub warning: bool,
    /// `λ |sin θ|` (rad/s): the initial rotation speed about an eigen-axis (exact; ≈ λ|δθ|,
    /// eq. 33 with the sign corrected).
    pub predicted_angular_speed: f64,
    /// `‖ω‖` the law actually commands at this start (rad/s).
    pub actual_angular_speed: f64,
    /// Time for θ to fall to 90° if the axis were exactly the eigen-axis:
    /// `ln(tan(θ₀/2))/λ` (s); null if θ₀ ≤ 90°.
    pub predicted_time_to_90deg: Option<f64>,
    pub kind: EquilibriumKind,
    /// A sentence for people.
    pub message: String,
}

/// Diagnose a start: rigid fit, nearest equilibrium, predicted slow rotation.
pub fn slow_start(
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
    lambda: f64,
    eqs: &[Equilibrium; 3],
) -> Result<(RigidFit, SlowStart), AnalysisError> {
    let fit = rigid_fit(current, target)?;
    let tw = law(current, target, lambda)?;
    let r = fit.axis;
    let angle_to = |e: &Equilibrium| {
        let a = Vector3::from(e.axis);
        r.dot(&a).abs().clamp(0.0, 1.0).acos().to_degrees()
    };
    let (best, ang) = eqs
        .iter()
        .map(|e| (e, angle_to(e)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(e, a)| (e.clone(), a))
        .ok_or(AnalysisError::Features(FeatureError::TooFew(0)))?;
    let pi_minus = (std::f64::consts::PI - fit.angle).to_degrees();
    let warning = pi_minus < NEAR_PI_DEG && ang < NEAR_AXIS_DEG;
    let th = fit.angle;
    // At θ = π exactly the eigen-axis law never starts rotating: no finite time.
    let t90 = (th > std::f64::consts::FRAC_PI_2 && th < std::f64::consts::PI)
        .then(|| (th / 2.0).tan().ln() / lambda);
    let kind_txt = match best.kind {
        EquilibriumKind::AxisStable => "axis errors decay near it, so the slow phase persists",
        EquilibriumKind::Saddle => "it is a saddle in the axis",
        EquilibriumKind::AxisUnstable => "axis errors grow near it, so the axis drifts towards equilibrium a while θ stays near 180°",
    };
    let message = if warning {
        format!(
            "slow start: θ = {:.1}° is {:.1}° from 180° and the axis is {:.1}° from the axis of undesired equilibrium {} (‖ê‖ = {:.4} m); the camera will first mostly translate, rotating at only λ|sin θ| = {:.3}°/s about an exact eigen-axis (the law commands {:.3}°/s here){}; {}",
            th.to_degrees(), pi_minus, ang, best.name, best.error_norm,
            (lambda * th.sin().abs()).to_degrees(), tw.w.norm().to_degrees(),
            t90.map(|t| format!(", and needs ≈{t:.1} s to rotate down to 90°")).unwrap_or_default(),
            kind_txt
        )
    } else {
        format!("no slow start expected: θ = {:.1}°, nearest undesired equilibrium {} at {:.1}° axis distance", th.to_degrees(), best.name, ang)
    };
    Ok((
        fit,
        SlowStart {
            nearest: best.name,
            pi_minus_theta_deg: pi_minus,
            axis_angle_deg: ang,
            warning,
            predicted_angular_speed: lambda * th.sin().abs(),
            actual_angular_speed: tw.w.norm(),
            predicted_time_to_90deg: t90,
            kind: best.kind,
            message,
        },
    ))
}

/// The random-sample cloud of Fig. 1: `(‖e_N‖, ‖e_I‖)` for `count` rigid displacements of the
/// target (eq. 11 literally) with `r` uniform on the sphere, `θ` uniform in [−π, π] and `p`
/// uniform in the box `[−h, h]³`. Points outside the cloud violate the rigid constraint.
pub fn rigid_cloud(target: &[Vector3<f64>], count: usize, h: f64, seed: u64) -> Vec<(f64, f64)> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(count);
    while out.len() < count {
        let v = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let nv: f64 = v.norm();
        if !(1e-3..=1.0).contains(&nv) {
            continue;
        }
        let th = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
        let p = Vector3::new(
            rng.gen_range(-h..h),
            rng.gen_range(-h..h),
            rng.gen_range(-h..h),
        );
        let Ok(rot) = crate::geometry::rotation_from_axis_angle(&v, th) else {
            continue;
        };
        let cur: Vec<_> = target.iter().map(|s| rot * s + p).collect();
        if let Ok((_, ei, en)) = crate::control::projection_norms(&cur, target) {
            out.push((en, ei));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{interaction_matrix, stack};
    use crate::geometry::rotation_from_axis_angle;

    fn scene() -> Vec<Vector3<f64>> {
        // Anisotropic, non-planar: distinct eigenvalues.
        let mut v = Vec::new();
        for i in -3..=3 {
            for j in -2..=2 {
                v.push(Vector3::new(
                    0.03 * i as f64 + 0.01,
                    0.02 * j as f64,
                    0.5 + 0.004 * (i * i) as f64 - 0.003 * j as f64,
                ));
            }
        }
        v
    }

    #[test]
    fn equilibria_are_in_kernel_and_sorted() {
        let t = scene();
        let eqs = equilibria(&t).unwrap();
        assert!(eqs[0].eigenvalue >= eqs[1].eigenvalue && eqs[1].eigenvalue >= eqs[2].eigenvalue);
        assert!(eqs[0].error_norm <= eqs[1].error_norm && eqs[1].error_norm <= eqs[2].error_norm);
        let tr = m_hat(&t).trace();
        for e in &eqs {
            // ‖ê‖ = 2 sqrt(tr M̂ − μ)
            assert!((e.error_norm - 2.0 * (tr - e.eigenvalue).sqrt()).abs() < 1e-12);
            // ê ∈ ker(L(ŝ)ᵀ): the law outputs zero there.
            let err: Vec<_> = e.features.iter().zip(&t).map(|(s, t)| s - t).collect();
            let lt = interaction_matrix(&e.features).transpose() * stack(&err);
            assert!(lt.norm() < 1e-12, "{}", lt.norm());
            let tw = law(&e.features, &t, 1.0).unwrap();
            assert!(tw.to_vector6().norm() < 1e-12);
        }
    }

    #[test]
    fn exact_rotation_speed_about_eigen_axis() {
        // ω = λ sin θ r for r an eigenvector, any p (module doc).
        let t = scene();
        let eqs = equilibria(&t).unwrap();
        for e in &eqs {
            let r = Vector3::from(e.axis);
            for th_deg in [178.0f64, 170.0, 122.0, 30.0] {
                let th = th_deg.to_radians();
                let rot = rotation_from_axis_angle(&r, th).unwrap();
                let p = Vector3::new(0.01, -0.02, -0.12);
                let cur: Vec<_> = t.iter().map(|s| rot * s + p).collect();
                let tw = law(&cur, &t, 0.3).unwrap();
                assert!(
                    (tw.w - r * (0.3 * th.sin())).norm() < 1e-10,
                    "{} {th_deg}: {:?}",
                    e.name,
                    tw.w
                );
            }
        }
    }

    #[test]
    fn slow_start_flags_178_and_not_122() {
        let t = scene();
        let eqs = equilibria(&t).unwrap();
        let r = Vector3::from(eqs[2].axis);
        let rot = rotation_from_axis_angle(&r, 178f64.to_radians()).unwrap();
        let cur: Vec<_> = t
            .iter()
            .map(|s| rot * s + Vector3::new(0.0, 0.0, -0.12))
            .collect();
        let (_, d) = slow_start(&cur, &t, 0.5, &eqs).unwrap();
        assert!(d.warning);
        assert_eq!(d.nearest, 'c');
        assert!((d.predicted_angular_speed - d.actual_angular_speed).abs() < 1e-9);
        let rot = rotation_from_axis_angle(&r, 122f64.to_radians()).unwrap();
        let cur: Vec<_> = t.iter().map(|s| rot * s).collect();
        let (_, d) = slow_start(&cur, &t, 0.5, &eqs).unwrap();
        assert!(!d.warning);
    }
}
