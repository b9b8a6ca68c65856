//! The undesired equilibria under ViSP's other interaction-matrix choices (`desired`, `mean`,
//! see [`crate::control::variants`]) and the adaptive gain: derived here, checked numerically
//! by the tests below and reported by `vs3d diagnose --interaction`.
//!
//! # One equilibrium set for the three choices
//! On the rigid set `s_i = R s*_i + p` (eq. 11) the twist `−λ L̂⁺ e` is zero iff `L̂ᵀ e = 0` (for a
//! full-rank `L̂`). Its translation rows read `Σ e_i = 0`, i.e. `p = (I − R) s*_Σ` (13b), for every
//! choice. Then `e_i = (R − I) q*_i` (`q*_i = s*_i − s*_Σ`, `Σ q*_i = 0`), and the rotation rows
//! `Σ ŝ_i × e_i` over the points `ŝ_i` that build `L̂` are, once the centroid terms cancel:
//!
//! ```text
//!   current  ŝ_i = R q*_i + s*_Σ          Σ R q*_i × (R − I) q*_i = Σ q*_i × R q*_i
//!   desired  ŝ_i = q*_i + s*_Σ            Σ q*_i × (R − I) q*_i   = Σ q*_i × R q*_i
//!   mean     ŝ_i = ½(R + I) q*_i + s*_Σ   the average of the two  = Σ q*_i × R q*_i
//! ```
//!
//! The same condition `Σ q*_i × R q*_i = sin θ (tr M̂ − M̂) r + (1 − cos θ) (M̂ r) × r = 0` for all
//! three; its dot product with `r` gives `sin θ (tr M̂ − rᵀM̂r) = 0`, so `θ ∈ {0, π}`, and at π
//! `(M̂ r) × r = 0`: `r` is an eigenvector of `M̂` (13c). **The desired and mean laws have exactly
//! the paper's three undesired equilibria (13), and no others**; a gain `λ(x) > 0` (adaptive or
//! not) only rescales the twist, so it changes neither the set nor the kind of any equilibrium
//! (its linearisation is scaled by `λ(0)` there, since `L̂⁺e = 0`).
//!
//! # Where Section II does not carry over
//! * **mean** at the equilibria: `ŝ_i = r̂ r̂ᵀ q*_i + s*_Σ` lie on the rotation axis — the mean
//!   interaction matrix is rank 5 there. The twist at the equilibrium is still zero (ViSP's SVD
//!   pseudo-inverse gives `L̂⁺e = 0` since `L̂ᵀe = 0`), but the flow is not continuous there. On an
//!   eigen-axis `r` (any `p`): the centred midpoints are `½(R + I) q*_i`, whose components normal
//!   to `r` are those of `q*_i` turned by θ/2 and scaled by `cos(θ/2)`, and
//!   `(R − I) q*_i` is turned by `θ/2 + π/2` and scaled by `2 sin(θ/2)`, so the torque along `r` is
//!   `2 cos(θ/2) sin(θ/2) Σ‖q*⊥‖²` while `Ĝ r = cos²(θ/2) Σ‖q*⊥‖² r`:
//!
//!   ```text
//!     mean:  ω = 2λ tan(θ/2) r   ⇒  θ̇ = −2λ tan(θ/2),   sin(θ(t)/2) = sin(θ₀/2) e^{−λ t}
//!   ```
//!
//!   (against `ω = λ sin θ r`, `tan(θ/2) = tan(θ₀/2) e^{−λt}` for the current law). The speed
//!   grows without bound as θ → π instead of vanishing: the mean law has **no slow start**
//!   (saturation bounds it in practice), and the undesired equilibria are not linearisable.
//! * **desired**: on the axis, `ω = λ sin θ r` exactly as with the current matrix (the torque is
//!   the same `Σ q* × R q*` and `G* r = (tr M̂ − μ) r`), so the slow start of (33) is the same.
//!   But `v` differs: `L(s*)` is constant, so `e_I`, `e_N` of Section II-B (projections on
//!   `Im L(s)`) are no longer what the law zeroes; Lemma 1 and Propositions 1–2 are statements
//!   about `L(s)` and are not re-proved here. The kinds below come from the linearisation.

use super::{equilibria, AnalysisError, Equilibrium};
use crate::control::{Gain, Interaction, Law};
use nalgebra::{Matrix3, Matrix6, Rotation3, Vector3, Vector6};
use serde::Serialize;

/// The closed loop in SE(3): with `s_i = R s*_i + p` and the camera twist `(v, ω)` of `law`,
/// `Ṙ = −S(ω) R` and `ṗ = −v − ω × p` (a static point moves as `ṡ = −v − ω × s`). Returns
/// `(ȧ, ṗ)` for `R = exp(S(a)) R₀` at `a = 0`: `ȧ = −ω`.
fn flow(
    law: &Law,
    target: &[Vector3<f64>],
    r: &Matrix3<f64>,
    p: &Vector3<f64>,
) -> Result<Vector6<f64>, AnalysisError> {
    let cur: Vec<Vector3<f64>> = target.iter().map(|t| r * t + p).collect();
    let tw = law.twist_unchecked(&cur, target)?;
    let da = -tw.w;
    let dp = -tw.v - tw.w.cross(p);
    Ok(Vector6::new(da.x, da.y, da.z, dp.x, dp.y, dp.z))
}

/// The Jacobian of [`flow`] at `(R₀, p₀)` in the coordinates `(a, δp)`, `R = exp(S(a)) R₀`,
/// `p = p₀ + δp`, by central differences of step `h` (at an equilibrium the flow is zero, so this
/// is the linearisation of the closed loop).
pub fn closed_loop_jacobian(
    law: &Law,
    target: &[Vector3<f64>],
    r0: &Matrix3<f64>,
    p0: &Vector3<f64>,
    h: f64,
) -> Result<Matrix6<f64>, AnalysisError> {
    let mut j = Matrix6::zeros();
    for k in 0..6 {
        let at = |sign: f64| {
            let mut d = Vector6::zeros();
            d[k] = sign * h;
            let a = Vector3::new(d[0], d[1], d[2]);
            let r = Rotation3::new(a).matrix() * r0;
            let p = p0 + Vector3::new(d[3], d[4], d[5]);
            flow(law, target, &r, &p)
        };
        let col = (at(1.0)? - at(-1.0)?) / (2.0 * h);
        j.set_column(k, &col);
    }
    Ok(j)
}

/// One undesired equilibrium under one law.
#[derive(Debug, Clone, Serialize)]
pub struct ChoiceEquilibrium {
    /// `a`, `b`, `c` as in [`super::equilibria`].
    pub name: char,
    pub interaction: Interaction,
    /// `‖L̂⁺ ê‖`: zero (to round-off) at an equilibrium of this law.
    pub twist_at_equilibrium: f64,
    /// Whether `L̂` has full rank at `ê` (false for `mean`: its points are collinear there).
    pub full_rank: bool,
    /// Eigenvalues of the linearised closed loop (`[re, im]`, 1/s), when it is differentiable.
    pub eigenvalues: Option<Vec<[f64; 2]>>,
    /// Directions with a positive real part (unstable), when linearisable.
    pub unstable_directions: Option<usize>,
    /// `stable`, `saddle (k unstable)`, `unstable`, or for `mean` `singular: ‖ω‖ = 2λ tan(θ/2)
    /// grows without bound near it (L̂ rank 5)`.
    pub kind: String,
    /// ‖ω‖ / (λ(0) |δθ|) at `θ = π − δθ` (δθ = 1°) about the equilibrium's axis with `p = p̂`: 1
    /// for the slow start of (33); see [`start_speed`].
    pub start_speed_ratio: f64,
    /// Whether the slow-start warning of Section II-C applies (the start speed vanishes with δθ).
    pub slow_start: bool,
}

/// `‖ω‖ / (λ(0) δθ)` at `θ = π − δθ` about `eq`'s axis, with `p = p̂` (13b): the rotation speed
/// of a start `δθ` short of the equilibrium, relative to the paper's (33) `‖ω‖ = λ δθ`.
pub fn start_speed(
    law: &Law,
    target: &[Vector3<f64>],
    eq: &Equilibrium,
    dtheta: f64,
) -> Result<f64, AnalysisError> {
    let r = Vector3::from(eq.axis);
    let rot = *Rotation3::from_axis_angle(
        &nalgebra::Unit::new_normalize(r),
        std::f64::consts::PI - dtheta,
    )
    .matrix();
    let c = crate::geometry::centroid(target);
    let p = (Matrix3::identity() - rot) * c;
    let cur: Vec<Vector3<f64>> = target.iter().map(|t| rot * t + p).collect();
    let tw = law.twist_unchecked(&cur, target)?;
    Ok(tw.w.norm() / (law.gain.at(0.0) * dtheta))
}

/// The three undesired equilibria (13) under `law`, each checked to be an equilibrium of it and
/// classified from the linearised closed loop.
pub fn equilibria_for(
    law: &Law,
    target: &[Vector3<f64>],
) -> Result<Vec<ChoiceEquilibrium>, AnalysisError> {
    let eqs = equilibria(target)?;
    let mut out = Vec::with_capacity(3);
    for eq in &eqs {
        let unit = Law {
            interaction: law.interaction,
            gain: Gain::Constant { lambda: 1.0 },
        };
        let x = unit.pinv_times_error(&eq.features, target);
        let full_rank = law_points_rank_ok(law.interaction, &eq.features, target);
        let twist_at_equilibrium = match x {
            Ok(t) if full_rank => t.to_vector6().norm(),
            // Rank 5: ViSP's pseudo-inverse gives L̂⁺ê = 0 because L̂ᵀê = 0 (checked here).
            _ if !full_rank => kernel_residual(law.interaction, &eq.features, target),
            Ok(t) => t.to_vector6().norm(),
            Err(e) => return Err(e.into()),
        };
        let (eigenvalues, unstable_directions, kind) = if full_rank {
            let r0 = Rotation3::from_axis_angle(
                &nalgebra::Unit::new_normalize(Vector3::from(eq.axis)),
                std::f64::consts::PI,
            );
            let j = closed_loop_jacobian(
                law,
                target,
                r0.matrix(),
                &Vector3::from(eq.translation),
                1e-6,
            )?;
            // nalgebra's plain `complex_eigenvalues` iterates without a bound; this one stops.
            match nalgebra::linalg::Schur::try_new(j, 1e-14, 100_000) {
                Some(schur) => {
                    let ev = schur.complex_eigenvalues();
                    let scale = ev
                        .iter()
                        .map(|z| z.norm())
                        .fold(0.0f64, f64::max)
                        .max(1e-12);
                    let k = ev.iter().filter(|z| z.re > 1e-6 * scale).count();
                    let kind = match k {
                        0 => "stable".to_string(),
                        6 => "unstable".to_string(),
                        k => format!("saddle ({k} unstable)"),
                    };
                    (
                        Some(ev.iter().map(|z| [z.re, z.im]).collect()),
                        Some(k),
                        kind,
                    )
                }
                None => (None, None, "eigenvalues did not converge".to_string()),
            }
        } else {
            (
                None,
                None,
                "singular: ‖ω‖ = 2λ tan(θ/2) grows without bound near it (L̂ rank 5)".to_string(),
            )
        };
        let ratio = start_speed(law, target, eq, 1f64.to_radians())?;
        out.push(ChoiceEquilibrium {
            name: eq.name,
            interaction: law.interaction,
            twist_at_equilibrium,
            full_rank,
            eigenvalues,
            unstable_directions,
            kind,
            start_speed_ratio: ratio,
            // (33): ω → 0 with δθ; a ratio of order one means it does.
            slow_start: ratio < SLOW_START_RATIO,
        });
    }
    Ok(out)
}

/// A start speed within this factor of (33)'s `λ δθ` counts as a slow start.
pub const SLOW_START_RATIO: f64 = 3.0;

/// Whether the points that build `L̂` are spread in 2D (full rank).
fn law_points_rank_ok(k: Interaction, cur: &[Vector3<f64>], target: &[Vector3<f64>]) -> bool {
    let pts: Vec<Vector3<f64>> = match k {
        Interaction::Current => cur.to_vec(),
        Interaction::Desired => target.to_vec(),
        Interaction::Mean => cur.iter().zip(target).map(|(a, b)| (a + b) * 0.5).collect(),
    };
    crate::features::validate_points("law", &pts, false).is_ok()
}

/// `‖L̂ᵀ e‖` for the matrix of choice `k` (zero iff `e ∈ ker L̂ᵀ`).
fn kernel_residual(k: Interaction, cur: &[Vector3<f64>], target: &[Vector3<f64>]) -> f64 {
    let mut t = Vector3::zeros();
    let mut r = Vector3::zeros();
    for (s, st) in cur.iter().zip(target) {
        let e = s - st;
        let pt = match k {
            Interaction::Current => *s,
            Interaction::Desired => *st,
            Interaction::Mean => (s + st) * 0.5,
        };
        t -= e;
        r += pt.cross(&e);
    }
    (t.norm_squared() + r.norm_squared()).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::AdaptiveGain;

    fn target() -> Vec<Vector3<f64>> {
        crate::sim::tests::paper_target()
    }

    fn law(k: Interaction) -> Law {
        Law {
            interaction: k,
            gain: Gain::Constant { lambda: 0.5 },
        }
    }

    /// The common condition of the module doc, by brute force: on a grid of rotations (and the
    /// translation (13b)), the law's twist vanishes only at θ = 0 and at the three θ = π
    /// eigen-axes, for each choice.
    #[test]
    fn the_three_choices_share_the_papers_equilibria() {
        let t = target();
        for k in Interaction::ALL {
            let eqs = equilibria_for(&law(k), &t).unwrap();
            for e in &eqs {
                assert!(
                    e.twist_at_equilibrium < 1e-10,
                    "{k:?} {}: {}",
                    e.name,
                    e.twist_at_equilibrium
                );
            }
        }
        // Away from them the twist is never zero: random axes and angles in ]0, π[.
        let c = crate::geometry::centroid(&t);
        let mut seed = 7u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..300 {
            let axis = Vector3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5).normalize();
            let th = 0.05 + rnd() * (std::f64::consts::PI - 0.1);
            let r = *Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), th).matrix();
            let p = (Matrix3::identity() - r) * c;
            let cur: Vec<Vector3<f64>> = t.iter().map(|x| r * x + p).collect();
            for k in Interaction::ALL {
                let tw = law(k).twist(&cur, &t).unwrap();
                assert!(
                    tw.w.norm() > 1e-6,
                    "{k:?}: zero twist at θ = {th}, r = {axis:?}"
                );
            }
        }
    }

    /// The kinds: the current law's are the ones of `analysis` (a: 1 unstable direction, b: 2,
    /// c: 3); the desired law's are measured; the mean law is not linearisable there.
    #[test]
    fn kinds_of_the_equilibria_per_choice() {
        let t = target();
        let cur = equilibria_for(&law(Interaction::Current), &t).unwrap();
        let got: Vec<Option<usize>> = cur.iter().map(|e| e.unstable_directions).collect();
        assert_eq!(got, vec![Some(1), Some(2), Some(3)], "{cur:#?}");
        // The desired law's linearisation has the same kinds (derived: the same torque, and a
        // constant L(s*) changes the coupling, not the count of unstable directions).
        let des = equilibria_for(&law(Interaction::Desired), &t).unwrap();
        let got: Vec<Option<usize>> = des.iter().map(|e| e.unstable_directions).collect();
        assert_eq!(got, vec![Some(1), Some(2), Some(3)], "{des:#?}");
        let mean = equilibria_for(&law(Interaction::Mean), &t).unwrap();
        for e in &mean {
            assert!(!e.full_rank && e.eigenvalues.is_none(), "{e:?}");
            assert!(e.kind.starts_with("singular"), "{e:?}");
            assert!(e.twist_at_equilibrium < 1e-12, "{e:?}");
        }
    }

    /// The slow start: ‖ω‖ = λ δθ (ratio 1) for current and desired, not for mean.
    #[test]
    fn slow_start_per_choice() {
        let t = target();
        for k in [Interaction::Current, Interaction::Desired] {
            for e in equilibria_for(&law(k), &t).unwrap() {
                assert!(
                    (e.start_speed_ratio - 1.0).abs() < 1e-3,
                    "{k:?} {}: {}",
                    e.name,
                    e.start_speed_ratio
                );
                assert!(e.slow_start);
            }
        }
        // Mean, by hand (module doc): ‖ω‖ = 2λ tan(θ/2) at θ = π − δθ on every eigen-axis.
        let eqs = crate::analysis::equilibria(&t).unwrap();
        for e in &eqs {
            for d in [0.5f64, 1.0, 5.0, 20.0, 60.0] {
                let dt = d.to_radians();
                let th = std::f64::consts::PI - dt;
                let r = start_speed(&law(Interaction::Mean), &t, e, dt).unwrap();
                let want = 2.0 * (th / 2.0).tan() / dt;
                assert!(
                    (r - want).abs() < 1e-6 * want,
                    "{} at {d}°: {r} vs {want}",
                    e.name
                );
            }
        }
        for e in equilibria_for(&law(Interaction::Mean), &t).unwrap() {
            assert!(!e.slow_start && e.start_speed_ratio > 1e4, "{e:?}");
        }
    }

    /// An adaptive gain scales the linearisation by λ(0) and changes no kind.
    #[test]
    fn the_adaptive_gain_changes_no_kind() {
        let t = target();
        let g = Law {
            interaction: Interaction::Current,
            gain: Gain::Adaptive(AdaptiveGain::new(4.0, 0.4, 30.0).unwrap()),
        };
        let a = equilibria_for(&g, &t).unwrap();
        let b = equilibria_for(&law(Interaction::Current), &t).unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.unstable_directions, y.unstable_directions);
            let (ex, ey) = (
                x.eigenvalues.as_ref().unwrap(),
                y.eigenvalues.as_ref().unwrap(),
            );
            let mut rx: Vec<f64> = ex.iter().map(|z| z[0]).collect();
            let mut ry: Vec<f64> = ey.iter().map(|z| z[0] * 4.0 / 0.5).collect();
            rx.sort_by(f64::total_cmp);
            ry.sort_by(f64::total_cmp);
            for (u, v) in rx.iter().zip(&ry) {
                assert!((u - v).abs() < 1e-4 * v.abs().max(1.0), "{rx:?} vs {ry:?}");
            }
        }
    }
}
