//! Inputs shared by the benchmark files.

use nalgebra::Vector3;
use vs3d::geometry::rotation_from_axis_angle;

/// Deterministic pseudo-random table-top points
/// (LCG), rigidly displaced (2 rad about ≈ −z) plus 2 mm of noise.
pub fn points(n: usize) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let mut s = 12345u64;
    let mut r = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let tgt: Vec<_> = (0..n)
        .map(|_| Vector3::new(0.25 * r(), 0.2 * r(), 0.55 + 0.1 * r()))
        .collect();
    let rot = rotation_from_axis_angle(&Vector3::new(0.2, -0.05, -0.98), 2.0).expect("valid axis");
    let cur: Vec<_> = tgt
        .iter()
        .map(|p| rot * p + Vector3::new(0.01, 0.0, -0.12) + Vector3::new(r(), r(), r()) * 0.002)
        .collect();
    (cur, tgt)
}
