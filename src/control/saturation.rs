//! Velocity saturation that keeps the twist's direction.

use super::Twist;
use thiserror::Error;

#[derive(Debug, Error, PartialEq)]
pub enum SaturationError {
    #[error("velocity limits must be positive and finite (got linear {} m/s, angular {} rad/s)", crate::numfmt::Num(*linear), crate::numfmt::Num(*angular))]
    InvalidLimits { linear: f64, angular: f64 },
}

/// Limits on the norm of the linear (m/s) and angular (rad/s) parts of a twist.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Saturation {
    pub max_linear: f64,
    pub max_angular: f64,
}

impl Default for Saturation {
    /// 1 m/s and 90°/s: `vpSimulatorCamera`'s own defaults, far above the paper's 2 cm/s.
    fn default() -> Self {
        Saturation {
            max_linear: 1.0,
            max_angular: std::f64::consts::FRAC_PI_2,
        }
    }
}

/// What saturation did to a twist.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Saturated {
    pub twist: Twist,
    /// The uniform factor in (0, 1] applied to all six components (1: untouched).
    pub scale: f64,
    /// True if the input was not finite and a zero twist was returned instead.
    pub was_non_finite: bool,
}

impl Saturation {
    pub fn new(max_linear: f64, max_angular: f64) -> Result<Self, SaturationError> {
        let ok = |x: f64| x.is_finite() && x > 0.0;
        if !ok(max_linear) || !ok(max_angular) {
            return Err(SaturationError::InvalidLimits {
                linear: max_linear,
                angular: max_angular,
            });
        }
        Ok(Saturation {
            max_linear,
            max_angular,
        })
    }

    /// Uniform scaling `k = min(1, v_max/‖v‖, ω_max/‖ω‖)` applied to the whole twist, so the
    /// direction of the 6-vector (and the straight-line centroid motion of eq. 37) is preserved.
    /// A non-finite input becomes the zero twist: a command sent anywhere is always finite.
    pub fn apply(&self, t: &Twist) -> Saturated {
        if !t.is_finite() {
            return Saturated {
                twist: Twist::zero(),
                scale: 0.0,
                was_non_finite: true,
            };
        }
        let nv = t.v.norm();
        let nw = t.w.norm();
        let mut k = 1.0f64;
        if nv > self.max_linear {
            k = k.min(self.max_linear / nv);
        }
        if nw > self.max_angular {
            k = k.min(self.max_angular / nw);
        }
        Saturated {
            twist: Twist {
                v: t.v * k,
                w: t.w * k,
            },
            scale: k,
            was_non_finite: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use proptest::prelude::*;

    #[test]
    fn scales_uniformly() {
        let s = Saturation::new(0.1, 1.0).unwrap();
        let t = Twist {
            v: Vector3::new(0.3, 0.4, 0.0),
            w: Vector3::new(0.0, 0.0, 0.5),
        };
        let out = s.apply(&t);
        assert!((out.scale - 0.2).abs() < 1e-15);
        assert!((out.twist.v.norm() - 0.1).abs() < 1e-15);
        assert!((out.twist.w.z - 0.1).abs() < 1e-15);
    }

    #[test]
    fn nan_becomes_zero() {
        let s = Saturation::default();
        let t = Twist {
            v: Vector3::new(f64::NAN, 0.0, 0.0),
            w: Vector3::zeros(),
        };
        let out = s.apply(&t);
        assert!(out.was_non_finite);
        assert_eq!(out.twist, Twist::zero());
    }

    #[test]
    fn invalid_limits() {
        assert!(Saturation::new(0.0, 1.0).is_err());
        assert!(Saturation::new(1.0, f64::INFINITY).is_err());
    }

    proptest! {
        #[test]
        fn within_limits_and_parallel(v in proptest::array::uniform6(-10.0..10.0f64), lv in 0.01..2.0f64, lw in 0.01..2.0f64) {
            let s = Saturation::new(lv, lw).unwrap();
            let t = Twist::from_array(v);
            let out = s.apply(&t);
            prop_assert!(out.twist.v.norm() <= lv * (1.0 + 1e-12));
            prop_assert!(out.twist.w.norm() <= lw * (1.0 + 1e-12));
            let a = t.to_array();
            let b = out.twist.to_array();
            for i in 0..6 { prop_assert!((a[i] * out.scale - b[i]).abs() < 1e-12); }
        }
    }
}
