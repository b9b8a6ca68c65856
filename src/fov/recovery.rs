//! Two-phase FoV recovery (Section III-B).
//!
//! 1. Find γ' with `z` fixed at its initial value such that the sphere centred at
//!    `s'_Σ = [x_s(γ'), y_s(γ'), z_s(0)]` projects (42) inside `V`.
//! 2. Phase 1: `v = λ (s_Σ − s'_Σ)`, `ω = 0` — a pure translation, so every feature moves on a
//!    straight line towards its image at the waypoint and none can leave `V`.
//! 3. Phase 2: the law (9).
//!
//! **Switch rule** (the paper says "sufficiently close"): γ' is chosen so that the waypoint
//! ellipse is inside with `margin + slack` pixels; phase 2 starts at the first step at which the
//! *current* sphere's ellipse is inside with `margin` pixels, i.e. the sufficient condition of
//! Section III-A holds from here on. Since phase 1 converges exponentially to the waypoint where
//! the ellipse has `slack` pixels to spare, the switch happens in finite time (after roughly
//! `ln(d₀/d_slack)/λ` seconds).

use super::{ellipse_at, shared_radius, PixelEllipse};
use crate::camera::Intrinsics;
use crate::control::Twist;
use crate::geometry::centroid;
use crate::numfmt::{Num, Num3};
use nalgebra::Vector3;
use serde::Serialize;
use thiserror::Error;

/// Extra pixels of margin the waypoint gets beyond the requested margin, so that the switch to
/// phase 2 happens in finite time (see the module doc).
pub const RECOVERY_SLACK_PX: f64 = 5.0;

/// γ' is searched on a grid of this many steps over [0, 1] (resolution 10⁻³ of the segment).
const GAMMA_STEPS: usize = 1000;

#[derive(Debug, Error, PartialEq)]
pub enum FovError {
    #[error("the target features' FoV ellipse does not lie inside the image ({}): no FoV guarantee is possible; choose a target view with the object farther from the image border", margin_text(*.0))]
    TargetOutside(Option<f64>),
    #[error("no waypoint on the centroid segment at the initial depth brings the FoV ellipse inside the image (the object is too close to the camera at z = {z:.3} m for its radius {radius:.3} m); start farther away or run without --fov-guard")]
    NoWaypoint { z: f64, radius: f64 },
    #[error("the FoV recovery (phase 1) twist is not finite (feature centroid {} m, waypoint {} m, λ = {})", Num3(*centroid), Num3(*waypoint), Num(*lambda))]
    NonFiniteTwist {
        centroid: [f64; 3],
        waypoint: [f64; 3],
        lambda: f64,
    },
}

/// The margin of [`FovError::TargetOutside`] in words: how far (px) the ellipse comes to the
/// image border (negative: beyond it), or that there is no ellipse.
fn margin_text(min_margin: Option<f64>) -> String {
    match min_margin {
        Some(m) if m.is_finite() && m < 0.0 => {
            format!("it reaches {:.1} px beyond the image border", -m)
        }
        Some(m) if m.is_finite() => format!(
            "its closest point is only {m:.1} px inside the image border, less than the margin"
        ),
        Some(_) => "its margin to the image border is not finite".to_string(),
        None => "there is no ellipse: the features' bounding sphere is not in front of the camera"
            .to_string(),
    }
}

/// The phase-1 waypoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RecoveryPlan {
    pub gamma: f64,
    pub waypoint: [f64; 3],
    pub ellipse: PixelEllipse,
}

/// Find the smallest γ' ∈ [0, 1] whose waypoint `[x_s(γ'), y_s(γ'), z_s(0)]` gives an ellipse
/// inside V with `margin` pixels.
pub fn plan_recovery(
    k: &Intrinsics,
    start: &Vector3<f64>,
    target: &Vector3<f64>,
    radius: f64,
    margin: f64,
) -> Option<RecoveryPlan> {
    (0..=GAMMA_STEPS).find_map(|i| {
        let g = i as f64 / GAMMA_STEPS as f64;
        let c = target * g + start * (1.0 - g);
        let w = Vector3::new(c.x, c.y, start.z);
        ellipse_at(k, w, radius)
            .filter(|e| e.inside(k, margin))
            .map(|ellipse| RecoveryPlan {
                gamma: g,
                waypoint: [w.x, w.y, w.z],
                ellipse,
            })
    })
}

/// Phase of the guarded controller: 1 = FoV recovery translation, 2 = the law (9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Phase {
    Recovery = 1,
    Servo = 2,
}

/// The two-phase guard as a small state machine.
#[derive(Debug, Clone)]
pub struct FovGuard {
    pub plan: Option<RecoveryPlan>,
    pub phase: Phase,
    pub margin: f64,
    pub radius: f64,
    /// Time constant (s) of the blend from phase 1 into the law; 0 = the paper's switch.
    pub blend_s: f64,
    /// Control period (s) the blend decays by.
    pub dt: f64,
    /// The last phase-1 twist (until the first phase-2 step uses it).
    last_recovery: Option<Twist>,
    /// The twist offset being blended out in phase 2.
    offset: Option<Twist>,
}

impl FovGuard {
    /// Decide at t = 0: if the sufficient condition holds, go straight to phase 2; otherwise plan
    /// the phase-1 waypoint.
    pub fn new(
        k: &Intrinsics,
        current: &[Vector3<f64>],
        target: &[Vector3<f64>],
        margin: f64,
    ) -> Result<FovGuard, FovError> {
        let (c0, ct) = (centroid(current), centroid(target));
        let radius = shared_radius(current, target);
        let et = ellipse_at(k, ct, radius);
        if !et.is_some_and(|e| e.inside(k, margin)) {
            return Err(FovError::TargetOutside(et.map(|e| e.min_margin(k))));
        }
        let e0 = ellipse_at(k, c0, radius);
        if e0.is_some_and(|e| e.inside(k, margin)) {
            return Ok(FovGuard {
                plan: None,
                phase: Phase::Servo,
                margin,
                radius,
                blend_s: 0.0,
                dt: 0.0,
                last_recovery: None,
                offset: None,
            });
        }
        let plan = plan_recovery(k, &c0, &ct, radius, margin + RECOVERY_SLACK_PX)
            .ok_or(FovError::NoWaypoint { z: c0.z, radius })?;
        Ok(FovGuard {
            plan: Some(plan),
            phase: Phase::Recovery,
            margin,
            radius,
            blend_s: 0.0,
            dt: 0.0,
            last_recovery: None,
            offset: None,
        })
    }

    /// Blend phase 1 into the law with time constant `blend_s` seconds instead of switching
    /// in one period (continuous sequencing, as ViSP's `computeControlLaw(t)`): at the first
    /// phase-2 step the twist repeats the last phase-1 twist, and the difference to the law
    /// decays as `e^(−t/blend_s)`, `t` counted in control periods of `dt` seconds. `0` (or a
    /// non-finite or non-positive `blend_s` or `dt`) keeps the paper's switch.
    pub fn with_blend(mut self, blend_s: f64, dt: f64) -> FovGuard {
        let ok = |x: f64| x.is_finite() && x > 0.0;
        if ok(blend_s) && ok(dt) {
            self.blend_s = blend_s;
            self.dt = dt;
        } else {
            self.blend_s = 0.0;
        }
        self
    }

    /// The phase-2 twist after the blend: `law` itself with the paper's switch (or once the
    /// offset has decayed below 10⁻¹² of the law), else `law + offset`, the offset starting at
    /// `last phase-1 twist − law` on the first phase-2 step and shrinking by `e^(−dt/blend_s)`
    /// per step.
    pub fn blend(&mut self, law: Twist) -> Twist {
        if self.blend_s <= 0.0 {
            return law;
        }
        if let Some(last) = self.last_recovery.take() {
            self.offset = Some(Twist {
                v: last.v - law.v,
                w: last.w - law.w,
            });
        } else if let Some(o) = self.offset.as_mut() {
            let k = (-self.dt / self.blend_s).exp();
            o.v *= k;
            o.w *= k;
        }
        match self.offset {
            Some(o) if o.v.norm() + o.w.norm() > 1e-12 * (law.v.norm() + law.w.norm()) => Twist {
                v: law.v + o.v,
                w: law.w + o.w,
            },
            _ => {
                self.offset = None;
                law
            }
        }
    }

    /// In phase 1, the recovery twist `v = λ (s_Σ − s'_Σ)`, `ω = 0`; `None` once in phase 2
    /// (the caller then applies the law). Applies the switch rule first. A twist that is not
    /// finite (non-finite features, waypoint or gain) is [`FovError::NonFiniteTwist`]: the
    /// caller stops the camera rather than command it.
    pub fn step(
        &mut self,
        k: &Intrinsics,
        current: &[Vector3<f64>],
        lambda: f64,
    ) -> Result<Option<Twist>, FovError> {
        if self.phase == Phase::Servo {
            return Ok(None);
        }
        let Some(plan) = self.plan else {
            return Ok(None);
        };
        let c = centroid(current);
        let e = ellipse_at(k, c, self.radius);
        if e.is_some_and(|e| e.inside(k, self.margin)) {
            self.phase = Phase::Servo;
            return Ok(None);
        }
        let w = Vector3::from(plan.waypoint);
        let tw = Twist {
            v: (c - w) * lambda,
            w: Vector3::zeros(),
        };
        if !tw.is_finite() {
            return Err(FovError::NonFiniteTwist {
                centroid: [c.x, c.y, c.z],
                waypoint: plan.waypoint,
                lambda,
            });
        }
        self.last_recovery = Some(tw);
        Ok(Some(tw))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fov::{project_sphere, Sphere};

    fn grid(cx: f64, cy: f64, z: f64) -> Vec<Vector3<f64>> {
        let mut v = Vec::new();
        for i in -2..=2 {
            for j in -2..=2 {
                v.push(Vector3::new(
                    cx + 0.02 * i as f64,
                    cy + 0.02 * j as f64,
                    z + 0.005 * (i * j) as f64,
                ));
            }
        }
        v
    }

    #[test]
    fn no_recovery_when_condition_holds() {
        let k = Intrinsics::d435i();
        let t = grid(0.0, 0.0, 0.5);
        let g = FovGuard::new(&k, &t, &t, 0.0).unwrap();
        assert_eq!(g.phase, Phase::Servo);
    }

    #[test]
    fn recovery_translation_reaches_condition() {
        let k = Intrinsics::d435i();
        let t = grid(0.0, 0.0, 0.5);
        let c = grid(0.2, 0.1, 0.45); // near the image corner
        let mut g = FovGuard::new(&k, &c, &t, 0.0).unwrap();
        assert_eq!(g.phase, Phase::Recovery);
        let plan = g.plan.unwrap();
        assert!(plan.gamma > 0.0 && plan.gamma <= 1.0);
        assert!(
            (plan.waypoint[2] - crate::geometry::centroid(&c).z).abs() < 1e-12,
            "z stays at z_s(0)"
        );
        // Integrate phase 1 exactly (pure translation) and check the switch comes in finite time
        // with ω = 0 throughout.
        let mut cur = c.clone();
        let dt = 0.01;
        let mut steps = 0;
        while let Some(tw) = g.step(&k, &cur, 1.0).unwrap() {
            assert_eq!(tw.w, Vector3::zeros());
            for p in cur.iter_mut() {
                *p -= tw.v * dt;
            }
            steps += 1;
            assert!(steps < 5000, "phase 1 never ended");
        }
        assert_eq!(g.phase, Phase::Servo);
        let e = project_sphere(&k, &Sphere::wrapping(&cur)).unwrap();
        assert!(e.inside(&k, 0.0));
    }

    /// A waypoint that is not finite (a corrupted plan) gives no twist to command but an error.
    #[test]
    fn non_finite_recovery_twist_is_an_error() {
        let k = Intrinsics::d435i();
        let t = grid(0.0, 0.0, 0.5);
        let c = grid(0.2, 0.1, 0.45);
        let mut g = FovGuard::new(&k, &c, &t, 0.0).unwrap();
        assert!(g
            .step(&k, &c, 1.0)
            .unwrap()
            .is_some_and(|tw| tw.is_finite()));
        g.plan.as_mut().unwrap().waypoint[0] = f64::NAN;
        assert!(matches!(
            g.step(&k, &c, 1.0),
            Err(FovError::NonFiniteTwist { .. })
        ));
        let mut g = FovGuard::new(&k, &c, &t, 0.0).unwrap();
        assert!(matches!(
            g.step(&k, &c, f64::INFINITY),
            Err(FovError::NonFiniteTwist { .. })
        ));
    }

    #[test]
    fn target_outside_is_an_error() {
        let k = Intrinsics::d435i();
        let t = grid(0.3, 0.0, 0.4);
        assert!(matches!(
            FovGuard::new(&k, &t, &t, 0.0),
            Err(FovError::TargetOutside(_))
        ));
    }
}
