//! RANSAC over Kabsch fits: reject matched 3D pairs that break the rigid-motion constraint (11).
//!
//! The paper notes that matching errors give features that do not satisfy (11) and make the
//! loop converge to a point with `e ≠ 0` (the red area of Fig. 3). A wrong keypoint match is
//! typically centimetres off the rigid motion of the others; RGB-D noise is about a millimetre.

use crate::features::thickness;
use crate::geometry::{rigid_fit, RigidFit};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

/// Default inlier threshold (m) on `‖s_i − (R s*_i + p)‖`: 5 mm is ~5× the D435i's combined
/// depth (≈0.7 mm RMS at 0.5 m) and pixel (0.5 px ≈ 0.4 mm at 0.5 m) noise, and well under the
/// centimetre-level error of a wrong match.
pub const RIGID_INLIER_M: f64 = 0.005;

/// Default RANSAC iterations: with 50 % outliers, 3-point samples are all-inlier with
/// probability 1/8, so 200 draws miss one with probability (7/8)²⁰⁰ ≈ 3·10⁻¹².
pub const RANSAC_ITERATIONS: usize = 200;

#[derive(Debug, Error, PartialEq)]
pub enum RansacError {
    #[error("need at least 3 matched 3D pairs for a rigid fit, got {0}")]
    TooFew(usize),
    #[error("current and target sets differ in size: {0} vs {1}")]
    SizeMismatch(usize, usize),
    #[error("no rigid motion is supported by at least 3 well-spread pairs (best consensus {0})")]
    NoConsensus(usize),
    #[error("invalid RANSAC parameter: {0}")]
    Invalid(String),
}

/// A RANSAC result.
#[derive(Debug, Clone)]
pub struct Consensus {
    pub inliers: Vec<bool>,
    pub n_inliers: usize,
    /// The rigid fit refitted on the inliers; its `rms_residual` is over the inliers.
    pub fit: RigidFit,
}

/// Residuals `‖s_i − (R s*_i + p)‖`.
pub fn residuals(fit: &RigidFit, current: &[Vector3<f64>], target: &[Vector3<f64>]) -> Vec<f64> {
    current
        .iter()
        .zip(target)
        .map(|(s, t)| (s - fit.cur_from_des.apply(t)).norm())
        .collect()
}

fn subset(v: &[Vector3<f64>], mask: &[bool]) -> Vec<Vector3<f64>> {
    v.iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .map(|(p, _)| *p)
        .collect()
}

/// RANSAC over 3-point Kabsch fits, then refit on the consensus (twice, so the final inlier set
/// is the one of the refined motion). Deterministic for a given `seed`.
pub fn ransac_rigid(
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
    threshold: f64,
    iterations: usize,
    seed: u64,
) -> Result<Consensus, RansacError> {
    let n = current.len();
    if n != target.len() {
        return Err(RansacError::SizeMismatch(n, target.len()));
    }
    if n < 3 {
        return Err(RansacError::TooFew(n));
    }
    if !(threshold.is_finite() && threshold > 0.0) || iterations == 0 {
        return Err(RansacError::Invalid(format!(
            "threshold {threshold} m, iterations {iterations}"
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut best: Option<(usize, Vec<bool>)> = None;
    for _ in 0..iterations {
        let i = rng.gen_range(0..n);
        let j = rng.gen_range(0..n);
        let k = rng.gen_range(0..n);
        if i == j || j == k || i == k {
            continue;
        }
        let tg = [target[i], target[j], target[k]];
        if thickness(&tg).0 < 0.05 {
            continue; // near-collinear sample: the fit is ill-posed
        }
        let Ok(fit) = rigid_fit(&[current[i], current[j], current[k]], &tg) else {
            continue;
        };
        let mask: Vec<bool> = residuals(&fit, current, target)
            .iter()
            .map(|r| *r <= threshold)
            .collect();
        let c = mask.iter().filter(|m| **m).count();
        if best.as_ref().is_none_or(|(b, _)| c > *b) {
            best = Some((c, mask));
            if c == n {
                break;
            }
        }
    }
    let (mut count, mut mask) = best.ok_or(RansacError::NoConsensus(0))?;
    if count < 3 {
        return Err(RansacError::NoConsensus(count));
    }
    let mut fit = rigid_fit(&subset(current, &mask), &subset(target, &mask))
        .map_err(|_| RansacError::NoConsensus(count))?;
    for _ in 0..2 {
        let m: Vec<bool> = residuals(&fit, current, target)
            .iter()
            .map(|r| *r <= threshold)
            .collect();
        let c = m.iter().filter(|x| **x).count();
        if c < 3 {
            break;
        }
        let Ok(f) = rigid_fit(&subset(current, &m), &subset(target, &m)) else {
            break;
        };
        mask = m;
        count = c;
        fit = f;
    }
    Ok(Consensus {
        inliers: mask,
        n_inliers: count,
        fit,
    })
}

/// Per-frame consistency for tracked features: fit all, drop the worst pair while its residual
/// exceeds `threshold`, refit. Removing one at a time keeps a single bad track from dragging
/// the fit and getting good tracks dropped with it. Returns the keep-mask and the final fit.
pub fn prune_inconsistent(
    current: &[Vector3<f64>],
    target: &[Vector3<f64>],
    threshold: f64,
    min_keep: usize,
) -> Result<(Vec<bool>, RigidFit), RansacError> {
    let n = current.len();
    if n != target.len() {
        return Err(RansacError::SizeMismatch(n, target.len()));
    }
    if n < 3 {
        return Err(RansacError::TooFew(n));
    }
    let mut keep = vec![true; n];
    loop {
        let fit = rigid_fit(&subset(current, &keep), &subset(target, &keep))
            .map_err(|_| RansacError::TooFew(keep.iter().filter(|k| **k).count()))?;
        let res = residuals(&fit, current, target);
        let worst = (0..n)
            .filter(|&i| keep[i])
            .max_by(|&a, &b| res[a].total_cmp(&res[b]));
        let kept = keep.iter().filter(|k| **k).count();
        match worst {
            Some(w) if res[w] > threshold && kept > min_keep.max(3) => keep[w] = false,
            _ => return Ok((keep, fit)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rotation_from_axis_angle;

    fn scene(n: usize) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|i| {
                let a = i as f64 * 2.399; // golden angle spiral
                let r = 0.02 + 0.1 * (i as f64 / n as f64).sqrt();
                Vector3::new(r * a.cos(), r * a.sin(), 0.5 + 0.03 * (3.0 * a).sin())
            })
            .collect()
    }

    #[test]
    fn rejects_wrong_matches() {
        let t = scene(40);
        let rot = rotation_from_axis_angle(&Vector3::new(0.1, 0.3, 1.0), 1.2).unwrap();
        let mut c: Vec<_> = t
            .iter()
            .map(|p| rot * p + Vector3::new(0.02, -0.01, -0.1))
            .collect();
        let bad = [3usize, 7, 11, 19, 23, 31, 36];
        for &b in &bad {
            c[b] += Vector3::new(0.03, -0.02, 0.05); // a wrong match: centimetres off
        }
        let cons = ransac_rigid(&c, &t, RIGID_INLIER_M, RANSAC_ITERATIONS, 1).unwrap();
        for i in 0..40 {
            assert_eq!(cons.inliers[i], !bad.contains(&i), "pair {i}");
        }
        assert!(cons.fit.rms_residual < 1e-9);
        assert!((cons.fit.angle - 1.2).abs() < 1e-9);
    }

    #[test]
    fn prune_drops_one_drifting_track() {
        let t = scene(30);
        let mut c = t.clone();
        c[5] += Vector3::new(0.0, 0.0, 0.02);
        let (keep, fit) = prune_inconsistent(&c, &t, RIGID_INLIER_M, 3).unwrap();
        assert!(!keep[5]);
        assert_eq!(keep.iter().filter(|k| **k).count(), 29);
        assert!(fit.rms_residual < 1e-9);
    }

    #[test]
    fn errors() {
        let t = scene(2);
        assert_eq!(
            ransac_rigid(&t, &t, 0.005, 10, 0).unwrap_err(),
            RansacError::TooFew(2)
        );
        let t = scene(10);
        assert!(ransac_rigid(&t, &t[..9], 0.005, 10, 0).is_err());
        assert!(ransac_rigid(&t, &t, -1.0, 10, 0).is_err());
    }
}
