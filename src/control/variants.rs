//! The interaction-matrix choices of ViSP's `vpServo` and its adaptive gain, for the law of
//! eq. (9): `v = −λ(x) L̂⁺ e` with `x = ‖L̂⁺ e‖∞` and `L̂` one of
//!
//! - `current`: `L(s)`, the paper's law (eq. 9);
//! - `desired`: `L(s*)`, ViSP's default (`vpServo::DESIRED`), constant over the run;
//! - `mean`: `(L(s) + L(s*)) / 2` (`vpServo::MEAN`).
//!
//! `L` is affine in its points (row block `[−I₃, S(s_i)]`), so the mean matrix is `L(m)` with
//! the midpoints `m_i = (s_i + s*_i)/2`, and all three are the closed form of
//! [`super::law`] over another point set: `L̂⁺ e` costs O(n) whichever is chosen.
//!
//! The adaptive gain is ViSP's `vpAdaptiveGain`:
//! `λ(x) = (λ₀ − λ∞) exp(−λ'₀ x / (λ₀ − λ∞)) + λ∞`, high (`λ₀`) near convergence and low (`λ∞`)
//! far away, with slope `−λ'₀` at `x = 0`; `vpServo::computeControlLaw` evaluates it at
//! `x = ‖L̂⁺ e‖∞` (the largest component of the unscaled twist, m/s and rad/s mixed, as ViSP
//! does), so the twist is `−λ(‖L̂⁺e‖∞) L̂⁺ e`.

use super::law::{check_finite_sets, check_gain, check_moments_of, moments_of, pinv_from_moments};
use super::{LawError, Twist};
use nalgebra::Vector3;
use serde::Serialize;

/// Which interaction matrix the law inverts (`vpServo::vpServoIteractionMatrixType`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Interaction {
    /// `L(s)`: the paper's law.
    #[default]
    Current,
    /// `L(s*)`, constant.
    Desired,
    /// `(L(s) + L(s*)) / 2 = L((s + s*)/2)`.
    Mean,
}

impl Interaction {
    pub const ALL: [Interaction; 3] = [
        Interaction::Current,
        Interaction::Desired,
        Interaction::Mean,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Interaction::Current => "current",
            Interaction::Desired => "desired",
            Interaction::Mean => "mean",
        }
    }
}

/// ViSP's `vpAdaptiveGain(λ₀, λ∞, λ'₀)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AdaptiveGain {
    /// `λ₀`: the gain at `x = 0` (near convergence).
    pub at_zero: f64,
    /// `λ∞`: the gain as `x → ∞` (far away).
    pub at_infinity: f64,
    /// `λ'₀`: minus the slope at `x = 0`.
    pub slope_at_zero: f64,
}

impl AdaptiveGain {
    /// Checked as ViSP requires: `λ₀ ≥ λ∞ > 0`, `λ'₀ > 0`, all finite.
    pub fn new(at_zero: f64, at_infinity: f64, slope_at_zero: f64) -> Result<Self, LawError> {
        let finite = at_zero.is_finite() && at_infinity.is_finite() && slope_at_zero.is_finite();
        if !(finite && at_infinity > 0.0 && at_zero >= at_infinity && slope_at_zero > 0.0) {
            return Err(LawError::InvalidAdaptiveGain {
                at_zero,
                at_infinity,
                slope_at_zero,
            });
        }
        Ok(AdaptiveGain {
            at_zero,
            at_infinity,
            slope_at_zero,
        })
    }

    /// `λ(x) = (λ₀ − λ∞) exp(−λ'₀ x / (λ₀ − λ∞)) + λ∞`; `λ∞` when `λ₀ = λ∞` (a constant gain).
    pub fn at(&self, x: f64) -> f64 {
        let a = self.at_zero - self.at_infinity;
        if a <= 0.0 {
            return self.at_infinity;
        }
        a * (-self.slope_at_zero * x / a).exp() + self.at_infinity
    }
}

/// The gain of the law: constant (the paper's λ) or adaptive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Gain {
    Constant { lambda: f64 },
    Adaptive(AdaptiveGain),
}

impl Gain {
    /// The gain at `x = ‖L̂⁺e‖∞`.
    pub fn at(&self, x: f64) -> f64 {
        match self {
            Gain::Constant { lambda } => *lambda,
            Gain::Adaptive(g) => g.at(x),
        }
    }

    /// The largest gain the law can apply (`λ`, or `λ₀`): what sampled-data stability
    /// (`λ·dt < 2`) depends on.
    pub fn max(&self) -> f64 {
        match self {
            Gain::Constant { lambda } => *lambda,
            Gain::Adaptive(g) => g.at_zero,
        }
    }

    pub fn check(&self) -> Result<(), LawError> {
        match self {
            Gain::Constant { lambda } => check_gain(*lambda),
            Gain::Adaptive(g) => {
                AdaptiveGain::new(g.at_zero, g.at_infinity, g.slope_at_zero).map(|_| ())
            }
        }
    }
}

/// One choice of law: the interaction matrix and the gain.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Law {
    pub interaction: Interaction,
    pub gain: Gain,
}

impl Law {
    /// The paper's law (9): current interaction matrix, constant gain `λ`.
    pub fn paper(lambda: f64) -> Law {
        Law {
            interaction: Interaction::Current,
            gain: Gain::Constant { lambda },
        }
    }

    /// Whether this is the paper's law (Section II's analysis applies as printed).
    pub fn is_paper(&self) -> bool {
        self.interaction == Interaction::Current && matches!(self.gain, Gain::Constant { .. })
    }

    /// `L̂⁺ e` (unscaled: the twist is `−λ(‖x‖∞) x`), without input validation.
    pub fn pinv_times_error(
        &self,
        current: &[Vector3<f64>],
        target: &[Vector3<f64>],
    ) -> Result<Twist, LawError> {
        let n = current.len().min(target.len());
        let err = |i: usize| current[i] - target[i];
        let m = match self.interaction {
            Interaction::Current => moments_of(n, |i| current[i], err),
            Interaction::Desired => moments_of(n, |i| target[i], err),
            Interaction::Mean => moments_of(n, |i| (current[i] + target[i]) * 0.5, err),
        };
        pinv_from_moments(&m)
    }

    /// The twist `−λ(‖L̂⁺e‖∞) L̂⁺ e`, with every input checked: the gain, sizes, finite values,
    /// and the rank of `L̂` (the points it is built from: at least 3, spread, not collinear).
    pub fn twist(
        &self,
        current: &[Vector3<f64>],
        target: &[Vector3<f64>],
    ) -> Result<Twist, LawError> {
        self.gain.check()?;
        check_finite_sets(current, target)?;
        let n = current.len();
        let err = |i: usize| current[i] - target[i];
        let (m, which) = match self.interaction {
            Interaction::Current => (moments_of(n, |i| current[i], err), "current"),
            Interaction::Desired => (moments_of(n, |i| target[i], err), "target"),
            Interaction::Mean => (
                moments_of(n, |i| (current[i] + target[i]) * 0.5, err),
                "midpoint",
            ),
        };
        check_moments_of(&m, n, which)?;
        self.scaled(pinv_from_moments(&m)?)
    }

    /// [`Law::twist`] without the input validation (inner loops over checked sets); still an
    /// error rather than a non-finite twist.
    pub fn twist_unchecked(
        &self,
        current: &[Vector3<f64>],
        target: &[Vector3<f64>],
    ) -> Result<Twist, LawError> {
        self.scaled(self.pinv_times_error(current, target)?)
    }

    fn scaled(&self, x: Twist) -> Result<Twist, LawError> {
        let inf = x.to_array().iter().fold(0.0f64, |a, c| a.max(c.abs()));
        let t = x.scale(-self.gain.at(inf));
        if t.is_finite() {
            Ok(t)
        } else {
            Err(LawError::NonFinite)
        }
    }

    /// E.g. `current, λ = 0.2` or `mean, adaptive λ(0) = 4, λ(∞) = 0.4, λ'(0) = 30`.
    pub fn describe(&self) -> String {
        let g = match self.gain {
            Gain::Constant { lambda } => format!("λ = {lambda}"),
            Gain::Adaptive(a) => format!(
                "adaptive λ(0) = {}, λ(∞) = {}, λ'(0) = {}",
                a.at_zero, a.at_infinity, a.slope_at_zero
            ),
        };
        format!("{}, {g}", self.interaction.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{interaction_matrix, law, stack};
    use nalgebra::{DMatrix, Rotation3, Unit};
    use proptest::prelude::*;

    /// `L⁺ e` through the one-sided Jacobi SVD of `crate::linalg` (nalgebra's pseudo-inverse
    /// is off by ~1e-10 here).
    fn pinv_e(l: &DMatrix<f64>, e: &nalgebra::DVector<f64>) -> nalgebra::DVector<f64> {
        crate::linalg::svd(l)
            .unwrap()
            .solve_pinv(e, crate::control::RANK_TOL)
    }

    fn rigid(
        target: &[Vector3<f64>],
        axis: Vector3<f64>,
        angle: f64,
        p: Vector3<f64>,
    ) -> Vec<Vector3<f64>> {
        let r = Rotation3::from_axis_angle(&Unit::new_normalize(axis), angle);
        target.iter().map(|t| r * t + p).collect()
    }

    fn cloud() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(0.1, 0.05, 0.6),
            Vector3::new(-0.12, 0.03, 0.7),
            Vector3::new(0.02, -0.1, 0.65),
            Vector3::new(0.08, 0.11, 0.8),
            Vector3::new(-0.05, -0.07, 0.55),
        ]
    }

    /// Each choice against the SVD pseudo-inverse of its own matrix, built as ViSP builds it
    /// (`L(s*)`, and `(L(s) + L(s*))/2` summed, not through the midpoints).
    #[test]
    fn each_choice_is_the_pseudo_inverse_of_its_matrix() {
        let t = cloud();
        let c = rigid(
            &t,
            Vector3::new(0.3, -0.2, 1.0),
            2.0,
            Vector3::new(0.02, -0.01, -0.1),
        );
        let e = stack(&c.iter().zip(&t).map(|(a, b)| a - b).collect::<Vec<_>>());
        for (k, l) in [
            (Interaction::Current, interaction_matrix(&c)),
            (Interaction::Desired, interaction_matrix(&t)),
            (
                Interaction::Mean,
                (interaction_matrix(&c) + interaction_matrix(&t)) * 0.5,
            ),
        ] {
            let x = pinv_e(&l, &e);
            let law = Law {
                interaction: k,
                gain: Gain::Constant { lambda: 0.7 },
            };
            let tw = law.twist(&c, &t).unwrap().to_array();
            for i in 0..6 {
                assert!(
                    (tw[i] + 0.7 * x[i]).abs() < 1e-12,
                    "{k:?} {i}: {} vs {}",
                    tw[i],
                    -0.7 * x[i]
                );
            }
        }
    }

    #[test]
    fn the_paper_law_is_unchanged() {
        let t = cloud();
        let c = rigid(
            &t,
            Vector3::new(0.0, 0.0, 1.0),
            3.0,
            Vector3::new(0.0, 0.0, -0.12),
        );
        let a = Law::paper(0.2).twist(&c, &t).unwrap();
        let b = law(&c, &t, 0.2).unwrap();
        assert_eq!(a, b);
    }

    /// ViSP's formula, by hand: vpAdaptiveGain(4, 0.4, 30) at 0, at 0.12 (a = 3.6,
    /// exp(−30·0.12/3.6) = e⁻¹) and far away.
    #[test]
    fn adaptive_gain_is_vispss_formula() {
        let g = AdaptiveGain::new(4.0, 0.4, 30.0).unwrap();
        assert!((g.at(0.0) - 4.0).abs() < 1e-15);
        assert!((g.at(0.12) - (3.6 * (-1.0f64).exp() + 0.4)).abs() < 1e-15);
        assert!((g.at(1e3) - 0.4).abs() < 1e-15);
        // λ₀ = λ∞: a constant gain.
        assert_eq!(AdaptiveGain::new(0.5, 0.5, 1.0).unwrap().at(3.0), 0.5);
        for bad in [
            (0.4, 4.0, 30.0),
            (4.0, 0.0, 30.0),
            (4.0, 0.4, 0.0),
            (f64::NAN, 0.4, 30.0),
            (f64::INFINITY, 0.4, 30.0),
        ] {
            assert!(AdaptiveGain::new(bad.0, bad.1, bad.2).is_err(), "{bad:?}");
        }
    }

    /// The twist is −λ(‖L̂⁺e‖∞) L̂⁺e.
    #[test]
    fn the_adaptive_gain_is_evaluated_at_the_inf_norm_of_the_unscaled_twist() {
        let t = cloud();
        let c = rigid(
            &t,
            Vector3::new(1.0, 0.5, 0.2),
            0.4,
            Vector3::new(0.05, 0.0, 0.02),
        );
        let g = AdaptiveGain::new(4.0, 0.4, 30.0).unwrap();
        for k in Interaction::ALL {
            let unit = Law {
                interaction: k,
                gain: Gain::Constant { lambda: 1.0 },
            }
            .twist(&c, &t)
            .unwrap();
            let x = unit.to_array().iter().fold(0.0f64, |a, v| a.max(v.abs()));
            let tw = Law {
                interaction: k,
                gain: Gain::Adaptive(g),
            }
            .twist(&c, &t)
            .unwrap();
            let want = unit.scale(g.at(x));
            assert!(
                (tw.to_vector6() - want.to_vector6()).norm() < 1e-15,
                "{k:?}"
            );
        }
    }

    /// At θ = π about an eigen-axis with p = p̂ (eq. 13) the midpoints (s + s*)/2 lie on the
    /// rotation axis: the mean interaction matrix is rank deficient there, and the checked law
    /// says so instead of dividing by zero.
    #[test]
    fn the_mean_matrix_is_singular_at_the_undesired_equilibria() {
        let t = cloud();
        let eq = crate::analysis::equilibria(&t).unwrap();
        let c = &eq[0].features;
        let law = Law {
            interaction: Interaction::Mean,
            gain: Gain::Constant { lambda: 1.0 },
        };
        let e = law.twist(c, &t).unwrap_err();
        assert!(matches!(e, LawError::Features(_)), "{e}");
        assert!(e.to_string().contains("midpoint"), "{e}");
    }

    proptest! {
        /// Closed form == SVD pseudo-inverse of each matrix, on arbitrary (non-rigid) pairs.
        #[test]
        fn closed_forms_equal_the_svd(
            pts in proptest::collection::vec(
                (-0.4f64..0.4, -0.3f64..0.3, 0.3f64..1.5, -0.05f64..0.05, -0.05f64..0.05, -0.05f64..0.05),
                4..30,
            ),
        ) {
            let t: Vec<Vector3<f64>> = pts.iter().map(|p| Vector3::new(p.0, p.1, p.2)).collect();
            let c: Vec<Vector3<f64>> = pts.iter().map(|p| Vector3::new(p.0 + p.3, p.1 + p.4, p.2 + p.5)).collect();
            let e = stack(&c.iter().zip(&t).map(|(a, b)| a - b).collect::<Vec<_>>());
            for (k, l) in [
                (Interaction::Current, interaction_matrix(&c)),
                (Interaction::Desired, interaction_matrix(&t)),
                (Interaction::Mean, (interaction_matrix(&c) + interaction_matrix(&t)) * 0.5),
            ] {
                let law = Law { interaction: k, gain: Gain::Constant { lambda: 1.0 } };
                let Ok(tw) = law.twist(&c, &t) else { continue };
                let x = pinv_e(&l, &e);
                let scale = x.amax().max(1e-9);
                for i in 0..6 {
                    prop_assert!((tw.to_array()[i] + x[i]).abs() < 1e-7 * scale, "{:?} {}", k, i);
                }
            }
        }
    }
}
