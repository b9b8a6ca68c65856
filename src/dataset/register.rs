//! Registration of a separate depth sensor's image into the colour camera's frame (what
//! librealsense's `rs2::align` to colour does).
//!
//! Convention: `depth_from_colour = T` maps colour-frame points to depth-frame points,
//! `X_d = T X_c` (ViSP's `depth_M_color`), so a depth pixel goes to the colour image through
//! `T⁻¹`: for each depth pixel `(u_d, v_d)` with depth `z_d`,
//! `X_d = K_d⁻¹ [u_d z_d, v_d z_d, z_d]ᵀ` (eq. 2), `X_c = T⁻¹ X_d`, `(u_c, v_c) = π(K_c X_c)`,
//! and the colour pixel gets the depth `X_c.z` (the depth *in the colour frame*). As in
//! librealsense, the depth pixel is splatted over the colour pixels between the projections
//! of its two corners `(u_d ∓ ½, v_d ∓ ½)`, so a denser colour grid has no holes; where
//! several depth pixels land, the nearest wins (z-buffer). Lens distortion is not modelled.

use crate::camera::Intrinsics;
use crate::depth_image::DepthImage;
use crate::geometry::Rigid;
use nalgebra::Vector3;

/// The largest footprint, in colour pixels, that one depth pixel is splatted over (real
/// sensor pairs are at a few pixels: 640×480 depth into 1920×1080 colour is ~3).
pub const MAX_SPLAT_PX: f64 = 32.0;

/// Register `depth` (metres, depth sensor `k_depth`) into the colour camera `k_colour`.
pub fn register_depth(
    depth: &DepthImage,
    k_depth: &Intrinsics,
    k_colour: &Intrinsics,
    depth_from_colour: &Rigid,
) -> DepthImage {
    let colour_from_depth = depth_from_colour.inverse();
    let (wc, hc) = (k_colour.width as i64, k_colour.height as i64);
    let mut out = vec![f32::INFINITY; (wc * hc) as usize];
    let project = |u: f64, v: f64, z: f64| -> Option<(f64, f64, f64)> {
        let xd = Vector3::new(
            (u - k_depth.cx) * z / k_depth.fx,
            (v - k_depth.cy) * z / k_depth.fy,
            z,
        );
        let xc = colour_from_depth.apply(&xd);
        k_colour.project(&xc).map(|(uc, vc)| (uc, vc, xc.z))
    };
    for vd in 0..depth.height {
        for ud in 0..depth.width {
            let z = depth.data[(vd * depth.width + ud) as usize] as f64;
            if !(z.is_finite() && z > 0.0) {
                continue;
            }
            let (u, v) = (ud as f64, vd as f64);
            let (Some(a), Some(b)) = (project(u - 0.5, v - 0.5, z), project(u + 0.5, v + 0.5, z))
            else {
                continue;
            };
            // A footprint beyond MAX_SPLAT_PX (inconsistent intrinsics, e.g. a depth focal
            // length far below the colour one) or non-finite is no measurement: splatting it
            // would cost O(colour pixels) per depth pixel.
            let finite = [a.0, a.1, a.2, b.0, b.1, b.2].iter().all(|x| x.is_finite());
            if !finite || (a.0 - b.0).abs() > MAX_SPLAT_PX || (a.1 - b.1).abs() > MAX_SPLAT_PX {
                continue;
            }
            let zc = 0.5 * (a.2 + b.2);
            let (u0, u1) = (
                (a.0.min(b.0) + 0.5).floor() as i64,
                (a.0.max(b.0) - 0.5).ceil() as i64,
            );
            let (v0, v1) = (
                (a.1.min(b.1) + 0.5).floor() as i64,
                (a.1.max(b.1) - 0.5).ceil() as i64,
            );
            for y in v0.max(0)..=v1.min(hc - 1) {
                for x in u0.max(0)..=u1.min(wc - 1) {
                    let o = &mut out[(y * wc + x) as usize];
                    if (zc as f32) < *o {
                        *o = zc as f32;
                    }
                }
            }
        }
    }
    for z in &mut out {
        if !z.is_finite() {
            *z = 0.0;
        }
    }
    DepthImage {
        width: k_colour.width,
        height: k_colour.height,
        data: out,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fronto-parallel plane at 0.6 m seen by a depth sensor 5 cm along +x of the colour
    /// camera (`X_d = X_c + [-0.05, 0, 0]`), with different focal lengths: after registration
    /// every interior colour pixel reads 0.6 m (no holes despite the denser colour grid); with
    /// a small box in front, the box shows up where the *colour* camera sees it, and the plane
    /// around it where visible.
    #[test]
    fn plane_and_box_register_into_colour_frame() {
        let kd = Intrinsics::new(476.0, 476.0, 160.0, 120.0, 320, 240).unwrap();
        let kc = Intrinsics::new(615.0, 615.0, 160.0, 120.0, 320, 240).unwrap();
        let depth_from_colour =
            Rigid::new(nalgebra::Matrix3::identity(), Vector3::new(-0.05, 0.0, 0.0));
        let scene = |with_box: bool| {
            let mut data = vec![0f32; 320 * 240];
            for v in 0..240 {
                for u in 0..320 {
                    let ray =
                        Vector3::new((u as f64 - kd.cx) / kd.fx, (v as f64 - kd.cy) / kd.fy, 1.0);
                    // Box: colour-frame |x| < 0.02, |y| < 0.02 at z = 0.5 (x_c = x_d + 0.05).
                    let on_box =
                        with_box && (ray.x * 0.5 + 0.05).abs() < 0.02 && (ray.y * 0.5).abs() < 0.02;
                    data[v * 320 + u] = if on_box { 0.5 } else { 0.6 };
                }
            }
            register_depth(
                &DepthImage::new(320, 240, data).unwrap(),
                &kd,
                &kc,
                &depth_from_colour,
            )
        };
        let plane = scene(false);
        for v in 20..220 {
            for u in 20..300 {
                assert!(
                    (plane.data[v * 320 + u] - 0.6).abs() < 1e-6,
                    "({u}, {v}): {}",
                    plane.data[v * 320 + u]
                );
            }
        }
        let r = scene(true);
        // The colour centre sees the box (x_c = 0).
        assert!((r.data[120 * 320 + 160] - 0.5).abs() < 1e-6);
        // 50 px right of the centre: x_c = 50/615·0.6 ≈ 0.049 m, off the box: the plane.
        assert!((r.data[120 * 320 + 210] - 0.6).abs() < 1e-6);
        // Left of the box, the plane the depth sensor cannot see behind the box is a hole
        // (occlusion), not an invented depth.
        assert_eq!(r.data[120 * 320 + 130], 0.0);
    }
}
