//! Field of view (Section III): the wrapping sphere (36), its projected ellipse (39)–(41), the
//! wrapping circle in pixel units (42), the sufficient condition of Section III-A, the region
//! swept along the centroid segment (38), and the two-phase recovery of Section III-B.

mod recovery;
pub use recovery::*;

use crate::camera::Intrinsics;
use crate::geometry::centroid;
use nalgebra::Vector3;
use serde::Serialize;

/// The sphere `B(s_Σ, ρ_s)` of eq. (36): centred on the feature centroid, radius
/// `ρ_s = max_i ‖s_i − s_Σ‖`. Under the rigid constraint (11) `ρ_s` is the same for `s` and `s*`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    pub centre: Vector3<f64>,
    pub radius: f64,
}

impl Sphere {
    /// Eq. (36).
    pub fn wrapping(points: &[Vector3<f64>]) -> Sphere {
        let c = centroid(points);
        let radius = points.iter().map(|p| (p - c).norm()).fold(0.0, f64::max);
        Sphere { centre: c, radius }
    }
}

/// The image of the wrapping circle (42) in pixels: the axis-aligned ellipse
/// `(u − u_e)²/r_u² + (v − v_e)²/r_v² = 1`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PixelEllipse {
    pub u: f64,
    pub v: f64,
    pub ru: f64,
    pub rv: f64,
}

impl PixelEllipse {
    /// Signed margins in pixels to the four sides of `V = [0, u_max) × [0, v_max)`:
    /// `[left, right, top, bottom]`; all ≥ 0 means inside.
    pub fn margins(&self, k: &Intrinsics) -> [f64; 4] {
        [
            self.u - self.ru,
            k.width as f64 - (self.u + self.ru),
            self.v - self.rv,
            k.height as f64 - (self.v + self.rv),
        ]
    }
    /// Smallest of the four margins (pixels).
    pub fn min_margin(&self, k: &Intrinsics) -> f64 {
        self.margins(k)
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
    }
    /// Inside `V` with at least `margin` pixels on every side.
    pub fn inside(&self, k: &Intrinsics, margin: f64) -> bool {
        self.min_margin(k) >= margin
    }
}

/// Projection of a sphere, eqs. (39)–(42).
///
/// In metric image units with focal distance `f` (eqs. 39–41):
/// `[x_e, y_e] = f z_s/(z_s² − ρ²) [x_s, y_s]`,
/// `a_e = f ρ sqrt((1/(z_s² − ρ²))(1 + (x_s² + y_s²)/(z_s² − ρ²)))`; eq. (42) divides by the
/// pixel size, which with `F = f/l` is the same as using `F_x`, `F_y` in place of `f`:
/// `u_e = F_x x_e/f + C_x`, `r_u = F_x a_e/f`, and likewise for v.
///
/// `None` when `z_s ≤ ρ`: the sphere reaches the camera plane, its image is unbounded, and no
/// ellipse can lie in the image.
pub fn project_sphere(k: &Intrinsics, sphere: &Sphere) -> Option<PixelEllipse> {
    let Sphere {
        centre: c,
        radius: rho,
    } = *sphere;
    let d = c.z * c.z - rho * rho;
    // Written so that NaN fails the test too.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(c.z > rho && d > 0.0 && c.iter().all(|x| x.is_finite())) {
        return None;
    }
    // With f = 1 (normalised image plane), then scaled by F_x, F_y.
    let xe = c.z / d * c.x;
    let ye = c.z / d * c.y;
    let ae = rho * ((1.0 / d) * (1.0 + (c.x * c.x + c.y * c.y) / d)).sqrt();
    Some(PixelEllipse {
        u: k.fx * xe + k.cx,
        v: k.fy * ye + k.cy,
        ru: k.fx * ae,
        rv: k.fy * ae,
    })
}

/// The one radius the FoV condition gives two feature sets (the current and the target): the
/// larger of their wrapping spheres' radii (36), so that one sphere wraps either set.
pub fn shared_radius(current: &[Vector3<f64>], target: &[Vector3<f64>]) -> f64 {
    Sphere::wrapping(current)
        .radius
        .max(Sphere::wrapping(target).radius)
}

/// The ellipse (42) of the sphere of `radius` centred at `centre` ([`project_sphere`]): the one
/// projection every loop, overlay and the recovery use.
pub fn ellipse_at(k: &Intrinsics, centre: Vector3<f64>, radius: f64) -> Option<PixelEllipse> {
    project_sphere(k, &Sphere { centre, radius })
}

/// Sphere centred at `s_Σ(γ) = γ s*_Σ + (1 − γ) s_Σ0` (eq. 38) with the given radius.
pub fn sphere_on_segment(
    start: &Vector3<f64>,
    target: &Vector3<f64>,
    radius: f64,
    gamma: f64,
) -> Sphere {
    Sphere {
        centre: target * gamma + start * (1.0 - gamma),
        radius,
    }
}

/// Samples of the swept FoV region: the ellipse (42) at `samples` values of γ ∈ [0, 1] along
/// the centroid segment (38), for plots (Fig. 6's orange area). Entries with no finite
/// projection are `None`.
pub fn swept_region(
    k: &Intrinsics,
    start: &Vector3<f64>,
    target: &Vector3<f64>,
    radius: f64,
    samples: usize,
) -> Vec<Option<PixelEllipse>> {
    let m = samples.max(2);
    (0..m)
        .map(|i| {
            project_sphere(
                k,
                &sphere_on_segment(start, target, radius, i as f64 / (m - 1) as f64),
            )
        })
        .collect()
}

/// Result of the FoV analysis of Section III-A for a current/target pair.
#[derive(Debug, Clone, Serialize)]
pub struct FovReport {
    /// Every current feature projects inside the image (with the margin).
    pub features_in_image: bool,
    /// The wrapping ellipse (42) of the current features' sphere (36) lies inside the image.
    pub initial_inside: bool,
    /// The same for the target features.
    pub target_inside: bool,
    /// The paper's sufficient condition: both ellipses inside ⇒ the features stay in the FoV.
    pub guaranteed: bool,
    /// Every sampled ellipse along the segment (38) lies inside (a direct check of the swept
    /// region, reported next to the paper's two-end condition).
    pub swept_inside: bool,
    /// Margin requested (pixels).
    pub margin_px: f64,
    /// Smallest signed margin of the current / target ellipse (pixels; negative = outside;
    /// null when the sphere reaches the camera plane).
    pub initial_margin_px: Option<f64>,
    pub target_margin_px: Option<f64>,
    /// Smallest signed margin of a current feature's pixel to the image border.
    pub features_margin_px: Option<f64>,
    pub initial_ellipse: Option<PixelEllipse>,
    pub target_ellipse: Option<PixelEllipse>,
    pub radius: f64,
}

/// Signed margin of a pixel to the border of V (≥ 0 inside).
fn pixel_margin(k: &Intrinsics, u: f64, v: f64) -> f64 {
    [u, k.width as f64 - u, v, k.height as f64 - v]
        .into_iter()
        .fold(f64::INFINITY, f64::min)
}

/// Section III-A for the current features `s` and the target `s*`, with `margin` pixels.
pub fn analyse(
    k: &Intrinsics,
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
    margin: f64,
) -> FovReport {
    let mut feat_margin: Option<f64> = Some(f64::INFINITY);
    for p in current {
        feat_margin = match (feat_margin, k.project(p)) {
            (Some(m), Some((u, v))) => Some(m.min(pixel_margin(k, u, v))),
            _ => None,
        };
    }
    let features_in_image = feat_margin.is_some_and(|m| m >= margin);
    let s0 = Sphere::wrapping(current);
    let st = Sphere::wrapping(target);
    // ρ_s is the same for both under the rigid constraint; with noisy/non-rigid features use
    // the larger so the wrapping property holds for both ends.
    let radius = s0.radius.max(st.radius);
    let e0 = project_sphere(
        k,
        &Sphere {
            centre: s0.centre,
            radius,
        },
    );
    let et = project_sphere(
        k,
        &Sphere {
            centre: st.centre,
            radius,
        },
    );
    let initial_inside = e0.is_some_and(|e| e.inside(k, margin));
    let target_inside = et.is_some_and(|e| e.inside(k, margin));
    let swept_inside = swept_region(k, &s0.centre, &st.centre, radius, 101)
        .iter()
        .all(|e| e.is_some_and(|e| e.inside(k, margin)));
    FovReport {
        features_in_image,
        initial_inside,
        target_inside,
        guaranteed: initial_inside && target_inside,
        swept_inside,
        margin_px: margin,
        initial_margin_px: e0.map(|e| e.min_margin(k)),
        target_margin_px: et.map(|e| e.min_margin(k)),
        features_margin_px: feat_margin,
        initial_ellipse: e0,
        target_ellipse: et,
        radius,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn centred_sphere_by_hand() {
        // Sphere on the optical axis: centre projects to the principal point and the image is a
        // circle of radius F ρ / sqrt(z² − ρ²) (tangent cone half-angle asin(ρ/z)).
        let k = Intrinsics::new(600.0, 600.0, 320.0, 240.0, 640, 480).unwrap();
        let e = project_sphere(
            &k,
            &Sphere {
                centre: Vector3::new(0.0, 0.0, 1.0),
                radius: 0.6,
            },
        )
        .unwrap();
        assert!((e.u - 320.0).abs() < 1e-12 && (e.v - 240.0).abs() < 1e-12);
        assert!((e.ru - 600.0 * 0.6 / 0.8).abs() < 1e-9);
        assert!(project_sphere(
            &k,
            &Sphere {
                centre: Vector3::new(0.0, 0.0, 0.5),
                radius: 0.6
            }
        )
        .is_none());
    }

    proptest! {
        /// The wrapping ellipse contains the projection of every point of the sphere, and is
        /// tight along its major axis (some silhouette point reaches it).
        #[test]
        fn ellipse_wraps_sphere(x in -0.5..0.5f64, y in -0.5..0.5f64, z in 0.5..2.0f64, rho in 0.01..0.4f64) {
            let k = Intrinsics::d435i();
            let sph = Sphere { centre: Vector3::new(x, y, z), radius: rho };
            let e = project_sphere(&k, &sph).unwrap();
            let mut worst: f64 = 0.0;
            for i in 0..40 {
                for j in 0..80 {
                    let th = std::f64::consts::PI * (i as f64 + 0.5) / 40.0;
                    let ph = 2.0 * std::f64::consts::PI * j as f64 / 80.0;
                    let p = sph.centre + Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos()) * rho;
                    let (u, v) = k.project(&p).unwrap();
                    let r = ((u - e.u) / e.ru).powi(2) + ((v - e.v) / e.rv).powi(2);
                    worst = worst.max(r);
                }
            }
            prop_assert!(worst <= 1.0 + 1e-9, "point outside wrapping circle: {worst}");
            prop_assert!(worst > 0.9, "circle not tight: {worst}");
        }
    }
}
