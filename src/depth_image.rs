//! Depth images and sub-pixel depth lookup with a validity rule.

use crate::camera::Intrinsics;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use thiserror::Error;

/// A depth discontinuity between the four pixels around a sub-pixel position larger than
/// `DEPTH_EDGE_ABS + DEPTH_EDGE_REL · z` (metres) makes the lookup invalid: interpolating across
/// an occlusion edge would invent a point floating between two surfaces. 1 cm + 2 % of z is
/// about 10× the D435i's RMS depth noise at 0.5 m (≈ 0.7 mm) plus its 1 mm quantisation, so
/// slanted surfaces pass and occlusion edges do not.
pub const DEPTH_EDGE_ABS: f64 = 0.01;
pub const DEPTH_EDGE_REL: f64 = 0.02;

/// Largest residual from the window's plane, as a fraction of the edge rule (see
/// [`DepthImage::window_ok`]).
pub const PLANE_TOL_FRACTION: f64 = 0.5;

/// Largest angle (deg) between the window's plane normal and the viewing ray. A face seen at
/// incidence α changes depth by `tan α · z / f` per pixel, so a tracking error of δ px moves the
/// feature by `δ · z / (f cos α)` in 3D: 2× the frontal error at 60°, 2.9× at 70°, 5.8× at 80°.
/// 70° keeps faces at grazing views (the span rule stopped at ≈ 58° at 0.6 m) while refusing
/// the near-edge-on ones whose 3D points are dominated by tracking error.
pub const MAX_INCIDENCE_DEG: f64 = 70.0;

/// Depths outside this range (metres) are treated as missing. The D435i's minimum range is
/// ≈ 0.1 m at 640×480 and its useful range ≈ 10 m.
pub const MIN_DEPTH: f64 = 0.05;
pub const MAX_DEPTH: f64 = 20.0;

#[derive(Debug, Error, PartialEq)]
pub enum DepthError {
    #[error("depth image is {got} values, expected {width}×{height} = {}", width * height)]
    Size { width: u32, height: u32, got: usize },
    #[error("pixel ({u:.1}, {v:.1}) is outside the {width}×{height} depth image")]
    Outside {
        u: f64,
        v: f64,
        width: u32,
        height: u32,
    },
    #[error("no depth at pixel ({u:.1}, {v:.1}) (zero, missing or out of range)")]
    Missing { u: f64, v: f64 },
    #[error("depth edge at pixel ({u:.1}, {v:.1}): neighbours span {span:.4} m")]
    Edge { u: f64, v: f64, span: f64 },
}

/// A depth image in metres, row-major; 0 (or non-finite) means no measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

impl DepthImage {
    pub fn new(width: u32, height: u32, data: Vec<f32>) -> Result<Self, DepthError> {
        if data.len() != width as usize * height as usize {
            return Err(DepthError::Size {
                width,
                height,
                got: data.len(),
            });
        }
        Ok(DepthImage {
            width,
            height,
            data,
        })
    }

    /// From 16-bit depth with a scale (metres per unit), as stored in PNG files.
    pub fn from_u16(width: u32, height: u32, raw: &[u16], scale: f64) -> Result<Self, DepthError> {
        let data = raw.iter().map(|&d| (d as f64 * scale) as f32).collect();
        Self::new(width, height, data)
    }

    fn at(&self, u: u32, v: u32) -> Option<f64> {
        let z = *self
            .data
            .get(v as usize * self.width as usize + u as usize)? as f64;
        (z.is_finite() && (MIN_DEPTH..=MAX_DEPTH).contains(&z)).then_some(z)
    }

    /// Bilinear depth at sub-pixel `(u, v)` (pixel centres at integer coordinates). Invalid when
    /// any of the four neighbours has no depth or they straddle a depth edge.
    pub fn lookup(&self, u: f64, v: f64) -> Result<f64, DepthError> {
        let (w, h) = (self.width, self.height);
        if !(u.is_finite()
            && v.is_finite()
            && u >= 0.0
            && v >= 0.0
            && u <= (w - 1) as f64
            && v <= (h - 1) as f64)
        {
            return Err(DepthError::Outside {
                u,
                v,
                width: w,
                height: h,
            });
        }
        let (u0, v0) = (u.floor() as u32, v.floor() as u32);
        let (u1, v1) = ((u0 + 1).min(w - 1), (v0 + 1).min(h - 1));
        let (a, b) = (u - u0 as f64, v - v0 as f64);
        let q = [
            self.at(u0, v0),
            self.at(u1, v0),
            self.at(u0, v1),
            self.at(u1, v1),
        ];
        let [Some(z00), Some(z10), Some(z01), Some(z11)] = q else {
            return Err(DepthError::Missing { u, v });
        };
        let lo = z00.min(z10).min(z01).min(z11);
        let hi = z00.max(z10).max(z01).max(z11);
        if hi - lo > DEPTH_EDGE_ABS + DEPTH_EDGE_REL * lo {
            return Err(DepthError::Edge {
                u,
                v,
                span: hi - lo,
            });
        }
        Ok(z00 * (1.0 - a) * (1.0 - b) + z10 * a * (1.0 - b) + z01 * (1.0 - a) * b + z11 * a * b)
    }

    /// Does the `(2r+1)²` window around `(u, v)` lie on one surface? A KLT window that
    /// straddles an occlusion edge sees two surfaces moving differently and slides along the
    /// edge (the paper's Fig. 3 drift), so features are only accepted where
    ///
    /// 1. *no hole*: every pixel of the window has depth,
    /// 2. *one surface*: a plane fitted to the window's depths leaves no residual larger than
    ///    half the edge rule, `(DEPTH_EDGE_ABS + DEPTH_EDGE_REL · z) / 2`, and
    /// 3. *not edge-on*: that plane is seen at most [`MAX_INCIDENCE_DEG`] from its normal
    ///    (`k`: the camera of the depth image, for the viewing ray).
    ///
    /// The plane is fitted in inverse depth, `1/z = a + b (x − u) + c (y − v)`, which is exact
    /// for any plane seen by a pinhole camera (`n·X = d` with `X = z K⁻¹ (x, y, 1)` gives
    /// `1/z = n·K⁻¹ (x, y, 1) / d`), so a face is accepted however slanted it is: a bound on
    /// the depth *span* (the previous rule) rejected a face at 70° incidence at 0.6 m, which
    /// spans 3.3 cm over 15 px. A depth step `s` through the window leaves residuals of about
    /// `s/2`, so steps beyond the edge rule (≈ 1.2 cm at 0.6 m) are still rejected, and a
    /// smooth crease (two faces meeting at an angle, castel's walls) passes when it is within
    /// the sensor's noise scale of one plane. On a symmetric window the normal equations are
    /// diagonal, so the fit is one pass over the window.
    pub fn window_ok(&self, u: f64, v: f64, r: u32, k: &Intrinsics) -> bool {
        if !(u.is_finite() && v.is_finite()) {
            return false;
        }
        let (uc, vc) = (u.round() as i64, v.round() as i64);
        let r = r as i64;
        if uc - r < 0 || vc - r < 0 || uc + r >= self.width as i64 || vc + r >= self.height as i64 {
            return false;
        }
        let (mut s0, mut sx, mut sy, mut sxx) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut lo = f64::INFINITY;
        for y in vc - r..=vc + r {
            for x in uc - r..=uc + r {
                let Some(z) = self.at(x as u32, y as u32) else {
                    return false;
                };
                let (dx, dy) = ((x - uc) as f64, (y - vc) as f64);
                s0 += 1.0 / z;
                sx += dx / z;
                sy += dy / z;
                sxx += dx * dx;
                lo = lo.min(z);
            }
        }
        let n = ((2 * r + 1) * (2 * r + 1)) as f64;
        let a = s0 / n;
        // Σx² = Σy² over the square window; no slope for a 1×1 window.
        let (b, c) = if sxx > 0.0 {
            (sx / sxx, sy / sxx)
        } else {
            (0.0, 0.0)
        };
        // Incidence: with dx, dy in pixels the plane is n/d = (b fx, c fy, a − b (u − cx) −
        // c (v − cy)) and n·ray/d = a for the ray (K⁻¹ (u, v, 1)) through the centre.
        let n = nalgebra::Vector3::new(
            b * k.fx,
            c * k.fy,
            a - b * (uc as f64 - k.cx) - c * (vc as f64 - k.cy),
        );
        let ray = nalgebra::Vector3::new((uc as f64 - k.cx) / k.fx, (vc as f64 - k.cy) / k.fy, 1.0);
        let cos = a.abs() / (n.norm() * ray.norm());
        // NaN (a degenerate plane) is refused too.
        if cos.is_nan() || cos < MAX_INCIDENCE_DEG.to_radians().cos() {
            return false;
        }
        let tol = PLANE_TOL_FRACTION * (DEPTH_EDGE_ABS + DEPTH_EDGE_REL * lo);
        for y in vc - r..=vc + r {
            for x in uc - r..=uc + r {
                let z = self.at(x as u32, y as u32).unwrap_or(0.0);
                let inv = a + b * (x - uc) as f64 + c * (y - vc) as f64;
                if inv.is_nan() || inv <= 0.0 || (z - 1.0 / inv).abs() > tol {
                    return false;
                }
            }
        }
        true
    }

    /// A keypoint-detection mask (row-major bytes, 255 = usable): pixels whose whole
    /// `(2r+1)²` window lies inside the image and has depth everywhere, the first part of
    /// [`window_ok`](Self::window_ok), in O(pixels) through an integral image. Detecting only
    /// there spends the detector's keypoint budget on pixels that can become 3D features
    /// (on ViSP's castel frames about half the image has no depth, and most keypoints of an
    /// unmasked detector land there).
    pub fn detection_mask(&self, r: u32) -> Vec<u8> {
        let (w, h) = (self.width as usize, self.height as usize);
        let r = r as usize;
        // integral[y][x] = number of invalid pixels in [0, x) × [0, y).
        let mut integral = vec![0u32; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut row = 0u32;
            for x in 0..w {
                row += u32::from(self.at(x as u32, y as u32).is_none());
                integral[(y + 1) * (w + 1) + x + 1] = integral[y * (w + 1) + x + 1] + row;
            }
        }
        let mut mask = vec![0u8; w * h];
        if w <= 2 * r || h <= 2 * r {
            return mask;
        }
        for y in r..h - r {
            for x in r..w - r {
                let (x0, y0, x1, y1) = (x - r, y - r, x + r + 1, y + r + 1);
                let bad = integral[y1 * (w + 1) + x1] + integral[y0 * (w + 1) + x0]
                    - integral[y0 * (w + 1) + x1]
                    - integral[y1 * (w + 1) + x0];
                if bad == 0 {
                    mask[y * w + x] = 255;
                }
            }
        }
        mask
    }

    /// Fraction of pixels with a valid depth.
    pub fn valid_fraction(&self) -> f64 {
        let n = self
            .data
            .iter()
            .filter(|z| z.is_finite() && (MIN_DEPTH..=MAX_DEPTH).contains(&(**z as f64)))
            .count();
        n as f64 / self.data.len().max(1) as f64
    }
}

/// D435i-like depth noise: RMS error `σ(z) = z² · subpixel / (F · baseline)` with subpixel
/// 0.08, baseline 50 mm and F the focal length in pixels (Intel's depth RMS-error formula),
/// then quantisation to `quantum` metres (1 mm, the D435i's default depth unit).
/// Pixels without depth stay without depth.
pub fn add_stereo_noise(depth: &mut DepthImage, focal_px: f64, quantum: f64, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let unit = Normal::new(0.0, 1.0).expect("unit normal");
    for z in depth.data.iter_mut() {
        let zf = *z as f64;
        if !(zf.is_finite() && zf > 0.0) {
            continue;
        }
        let sigma = zf * zf * 0.08 / (focal_px * 0.05);
        let mut n = zf + sigma * unit.sample(&mut rng);
        if quantum > 0.0 {
            n = (n / quantum).round() * quantum;
        }
        *z = n.max(0.0) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp() -> DepthImage {
        // A slanted plane z = 0.5 + 0.001 u.
        let (w, h) = (20u32, 10u32);
        let data = (0..h)
            .flat_map(|_| (0..w).map(|u| 0.5 + 0.001 * u as f32))
            .collect();
        DepthImage::new(w, h, data).unwrap()
    }

    #[test]
    fn bilinear_on_a_plane_is_exact() {
        let d = ramp();
        let z = d.lookup(3.25, 4.5).unwrap();
        assert!((z - (0.5 + 0.001 * 3.25)).abs() < 1e-6);
    }

    #[test]
    fn holes_edges_and_bounds_are_invalid() {
        let mut d = ramp();
        d.data[5 * 20 + 5] = 0.0;
        assert!(matches!(
            d.lookup(4.5, 4.5),
            Err(DepthError::Missing { .. })
        ));
        d.data[2 * 20 + 10] = 1.5;
        assert!(matches!(d.lookup(9.5, 1.5), Err(DepthError::Edge { .. })));
        assert!(matches!(
            d.lookup(-0.1, 1.0),
            Err(DepthError::Outside { .. })
        ));
        assert!(matches!(
            d.lookup(19.5, 1.0),
            Err(DepthError::Outside { .. })
        ));
        assert!(matches!(
            d.lookup(f64::NAN, 1.0),
            Err(DepthError::Outside { .. })
        ));
        assert!(DepthImage::new(3, 3, vec![0.0; 8]).is_err());
    }

    /// A 640×480 depth image (f = 611.7 px, centre (320, 240)) of the plane through (0, 0, z0)
    /// whose normal makes `incidence` with the optical axis (tilted about the image's y axis).
    fn slanted_plane(z0: f64, incidence: f64) -> DepthImage {
        let f = 611.7;
        let n = (incidence.sin(), -incidence.cos());
        let data = (0..480)
            .flat_map(|_v| {
                (0..640).map(move |u| {
                    let rx = (u as f64 - 320.0) / f;
                    let z = n.1 * z0 / (n.0 * rx + n.1);
                    if z > 0.0 {
                        z as f32
                    } else {
                        0.0
                    }
                })
            })
            .collect();
        DepthImage::new(640, 480, data).unwrap()
    }

    fn cam640() -> Intrinsics {
        Intrinsics::new(611.7, 611.7, 320.0, 240.0, 640, 480).unwrap()
    }

    #[test]
    fn window_rule_accepts_a_face_at_grazing_incidence() {
        let k = cam640();
        let d = slanted_plane(0.6, 65f64.to_radians());
        assert!(d.window_ok(320.0, 240.0, 7, &k));
        assert!(d.window_ok(250.3, 100.6, 7, &k));
        // Edge-on beyond MAX_INCIDENCE_DEG: refused (at the centre the ray is the optical axis).
        assert!(!slanted_plane(0.6, 75f64.to_radians()).window_ok(320.0, 240.0, 7, &k));
        // It spans more than the edge rule over the window: a span bound would reject it.
        let (a, b) = (
            d.data[240 * 640 + 313] as f64,
            d.data[240 * 640 + 327] as f64,
        );
        assert!((a - b).abs() > DEPTH_EDGE_ABS + DEPTH_EDGE_REL * a.min(b));
        // With D435i-like noise (σ ∝ z², ≈ 0.5–1.5 mm where this face is, 1 mm steps) the
        // windows still pass.
        let mut noisy = d.clone();
        add_stereo_noise(&mut noisy, 611.7, 0.001, 3);
        let pass = (0..200)
            .filter(|i| {
                noisy.window_ok(
                    140.0 + 1.2 * *i as f64,
                    120.0 + (*i % 7) as f64 * 30.0,
                    7,
                    &k,
                )
            })
            .count();
        assert!(pass > 190, "{pass}/200 noisy windows accepted");
    }

    #[test]
    fn window_rule_rejects_steps_and_holes() {
        let k = cam640();
        // A 3 cm step (an object's edge in front of a slanted face) through the window, in its
        // middle or near its side.
        let mut d = slanted_plane(0.6, 45f64.to_radians());
        for v in 0..480 {
            for u in 320..640 {
                d.data[v * 640 + u] -= 0.03;
            }
        }
        assert!(!d.window_ok(320.0, 240.0, 7, &k));
        assert!(!d.window_ok(316.0, 240.0, 7, &k));
        assert!(d.window_ok(300.0, 240.0, 7, &k), "away from the step");
        assert!(d.window_ok(340.0, 240.0, 7, &k), "on the near surface");
        // One missing pixel in the window is a hole.
        let mut d = slanted_plane(0.6, 30f64.to_radians());
        d.data[243 * 640 + 318] = 0.0;
        assert!(!d.window_ok(320.0, 240.0, 7, &k));
        assert!(d.window_ok(300.0, 240.0, 7, &k));
    }

    #[test]
    fn window_rule_rejects_edges_accepts_slopes() {
        let k = Intrinsics::new(500.0, 500.0, 10.0, 5.0, 20, 10).unwrap();
        let d = ramp();
        assert!(d.window_ok(8.0, 5.0, 3, &k));
        let mut e = ramp();
        e.data[5 * 20 + 10] = 0.9;
        assert!(!e.window_ok(8.0, 5.0, 3, &k));
        assert!(
            !d.window_ok(1.0, 5.0, 3, &k),
            "window must fit in the image"
        );
    }

    #[test]
    fn detection_mask_is_the_hole_part_of_the_window_rule() {
        let k = Intrinsics::new(500.0, 500.0, 10.0, 5.0, 20, 10).unwrap();
        let mut d = ramp();
        d.data[5 * 20 + 12] = 0.0;
        let m = d.detection_mask(2);
        for v in 0..10u32 {
            for u in 0..20u32 {
                let near_hole = (u as i64 - 12).abs() <= 2 && (v as i64 - 5).abs() <= 2;
                let inside = (2..18).contains(&u) && (2..8).contains(&v);
                assert_eq!(
                    m[(v * 20 + u) as usize] == 255,
                    inside && !near_hole,
                    "({u}, {v})"
                );
                if m[(v * 20 + u) as usize] == 255 {
                    assert!(d.window_ok(u as f64, v as f64, 2, &k));
                }
            }
        }
        assert!(DepthImage::new(3, 3, vec![0.5; 9])
            .unwrap()
            .detection_mask(2)
            .iter()
            .all(|&b| b == 0));
    }

    #[test]
    fn stereo_noise_is_small_and_quantised() {
        let mut d = DepthImage::new(100, 100, vec![0.5; 10000]).unwrap();
        add_stereo_noise(&mut d, 611.7, 0.001, 1);
        let mean: f64 = d.data.iter().map(|z| *z as f64).sum::<f64>() / 1e4;
        let var: f64 = d
            .data
            .iter()
            .map(|z| (*z as f64 - mean).powi(2))
            .sum::<f64>()
            / 1e4;
        assert!((mean - 0.5).abs() < 1e-4);
        assert!(var.sqrt() > 0.0003 && var.sqrt() < 0.0015, "{}", var.sqrt());
        assert!(d
            .data
            .iter()
            .all(|z| ((*z as f64) * 1000.0 - ((*z as f64) * 1000.0).round()).abs() < 1e-3));
    }
}
