//! The camera body twist `(v, ω)` and its expression in another frame rigidly attached to the
//! camera (the robot's end effector, through the hand-eye transform).

use crate::geometry::Rigid;
use nalgebra::{Vector3, Vector6};

/// A camera body twist `(v, ω)` in the camera frame (m/s, rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    pub v: Vector3<f64>,
    pub w: Vector3<f64>,
}

impl Twist {
    pub fn zero() -> Self {
        Twist {
            v: Vector3::zeros(),
            w: Vector3::zeros(),
        }
    }
    pub fn to_array(&self) -> [f64; 6] {
        [self.v.x, self.v.y, self.v.z, self.w.x, self.w.y, self.w.z]
    }
    pub fn from_array(a: [f64; 6]) -> Self {
        Twist {
            v: Vector3::new(a[0], a[1], a[2]),
            w: Vector3::new(a[3], a[4], a[5]),
        }
    }
    pub fn to_vector6(&self) -> Vector6<f64> {
        Vector6::from_row_slice(&self.to_array())
    }
    pub fn is_finite(&self) -> bool {
        self.v.iter().chain(self.w.iter()).all(|x| x.is_finite())
    }
    pub fn scale(&self, k: f64) -> Self {
        Twist {
            v: self.v * k,
            w: self.w * k,
        }
    }
}

/// A camera-frame velocity twist expressed in another frame rigidly attached to the camera, e.g.
/// the end effector with `b_from_cam = ee_from_camera` (hand-eye): `ω_b = R ω_c`,
/// `v_b = R v_c + p × (R ω_c)` — the velocity twist matrix `[R, [p]× R; 0, R]` of ViSP's
/// `vpVelocityTwistMatrix(bMc)`. (The velocity of the point of the body at the origin of `b`.)
pub fn twist_in_frame(b_from_cam: &Rigid, t: &Twist) -> Twist {
    let r = b_from_cam.rot();
    let w = r * t.w;
    Twist {
        v: r * t.v + b_from_cam.trans().cross(&w),
        w,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{axis_angle, rotation_from_axis_angle, se3_exp};
    use nalgebra::Matrix3;

    #[test]
    fn twist_in_frame_is_the_motion_of_the_other_frame() {
        // ee_from_cam: 30° about a tilted axis, 10 cm offset.
        let r = rotation_from_axis_angle(&Vector3::new(0.3, -0.5, 0.8), 0.52).unwrap();
        let ee_from_cam = Rigid::new(r, Vector3::new(0.02, -0.05, 0.1));
        let t = Twist {
            v: Vector3::new(0.03, -0.01, 0.02),
            w: Vector3::new(0.2, 0.1, -0.3),
        };
        let te = twist_in_frame(&ee_from_cam, &t);
        // The end effector's own motion over a short dt, from the camera's.
        let dt = 1e-6;
        let ee_old_from_ee_new = ee_from_cam
            .compose(&se3_exp(&t.v, &t.w, dt))
            .compose(&ee_from_cam.inverse());
        let v = ee_old_from_ee_new.trans() / dt;
        let (axis, angle) = axis_angle(ee_old_from_ee_new.rot());
        let w = axis * angle / dt;
        assert!((v - te.v).norm() < 1e-6, "{v} vs {}", te.v);
        assert!((w - te.w).norm() < 1e-6, "{w} vs {}", te.w);
        // Hand-derived: identity rotation, offset p: v_e = v_c + p × ω_c.
        let p = Vector3::new(0.0, 0.0, 0.1);
        let te = twist_in_frame(&Rigid::new(Matrix3::identity(), p), &t);
        assert!((te.v - (t.v + p.cross(&t.w))).norm() < 1e-15 && te.w == t.w);
    }
}
