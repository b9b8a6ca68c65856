//! Section III checked by independent computations: the ellipse formulas (39)–(41) against a
//! conic fitted to the projected contour of the sphere, and (42) against the projected contour
//! in pixels; the containment of the projected features in the projected sphere (the
//! convex-hull argument) step by step; the γ′ search of Section III-B against a brute-force
//! scan; the straightness of the image paths of phase 1.

use crate::camera::Intrinsics;
use crate::fov::{ellipse_at, plan_recovery, project_sphere, FovGuard, Sphere};
use nalgebra::{DMatrix, Matrix2, Vector3};
use serde::Serialize;

/// An ellipse in the normalised image plane (f = 1, metric units over f): centre, semi-axes
/// `a ≥ b`, and the direction of the major axis (rad, in (−π/2, π/2]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ImageEllipse {
    pub x: f64,
    pub y: f64,
    pub a: f64,
    pub b: f64,
    pub angle: f64,
}

/// An axis direction folded into (−π/2, π/2] (an axis has no sign).
fn fold_axis(a: f64) -> f64 {
    let mut a = a.rem_euclid(std::f64::consts::PI);
    if a > std::f64::consts::FRAC_PI_2 {
        a -= std::f64::consts::PI;
    }
    a
}

/// Difference of two axis directions (rad, in [0, π/2]).
pub fn axis_difference(a: f64, b: f64) -> f64 {
    fold_axis(a - b).abs()
}

/// Eqs. (39)–(41) as printed, with f = 1: centre `z_s/(z_s² − ρ²) [x_s, y_s]`, `a_e`, `b_e`. The
/// paper gives no orientation; the major axis is taken along `[x_s, y_s]` (radial), which is
/// what the fit is compared with. `None` when `z_s ≤ ρ` (no bounded image).
pub fn ellipse_eq39_41(c: &Vector3<f64>, rho: f64) -> Option<ImageEllipse> {
    let d = c.z * c.z - rho * rho;
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(c.z > rho && d > 0.0 && rho > 0.0 && c.iter().all(|x| x.is_finite())) {
        return None;
    }
    let r2 = c.x * c.x + c.y * c.y;
    Some(ImageEllipse {
        x: c.z / d * c.x,
        y: c.z / d * c.y,
        a: rho * ((1.0 / d) * (1.0 + r2 / d)).sqrt(),
        b: rho * (1.0 / d).sqrt(),
        angle: fold_axis(c.y.atan2(c.x)),
    })
}

/// `n` points of the sphere's contour seen from the optical centre: the circle where the
/// tangent cone from the origin touches the sphere (distance `(L² − ρ²)/L` along the centre's
/// direction, radius `ρ √(L² − ρ²)/L`, `L = ‖c‖`). `None` if the origin is inside the sphere.
pub fn sphere_contour(c: &Vector3<f64>, rho: f64, n: usize) -> Option<Vec<Vector3<f64>>> {
    let l2 = c.norm_squared();
    let l = l2.sqrt();
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(l > rho && rho > 0.0 && l.is_finite()) {
        return None;
    }
    let u = c / l;
    let other = if u.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = u.cross(&other).normalize();
    let e2 = u.cross(&e1);
    let along = (l2 - rho * rho) / l;
    let rt = rho * (l2 - rho * rho).sqrt() / l;
    Some(
        (0..n)
            .map(|i| {
                let p = std::f64::consts::TAU * i as f64 / n as f64;
                u * along + (e1 * p.cos() + e2 * p.sin()) * rt
            })
            .collect(),
    )
}

/// Least-squares conic through image points (the right singular vector of the smallest
/// singular value of `[x², xy, y², x, y, 1]`, on centred and scaled points), read as an
/// ellipse. `None` for fewer than 6 points or a conic that is not a real ellipse.
pub fn fit_ellipse(pts: &[(f64, f64)]) -> Option<ImageEllipse> {
    let n = pts.len();
    if n < 6 {
        return None;
    }
    let (mx, my) = pts.iter().fold((0.0, 0.0), |a, p| {
        (a.0 + p.0 / n as f64, a.1 + p.1 / n as f64)
    });
    let s = (pts
        .iter()
        .map(|p| (p.0 - mx).powi(2) + (p.1 - my).powi(2))
        .sum::<f64>()
        / n as f64)
        .sqrt();
    if !(s.is_finite() && s > 0.0) {
        return None;
    }
    let mut d = DMatrix::<f64>::zeros(n, 6);
    for (i, p) in pts.iter().enumerate() {
        let (x, y) = ((p.0 - mx) / s, (p.1 - my) / s);
        for (j, v) in [x * x, x * y, y * y, x, y, 1.0].into_iter().enumerate() {
            d[(i, j)] = v;
        }
    }
    let svd = d.svd(false, true);
    let vt = svd.v_t?;
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let c = vt.row(imin);
    let (a, b, cc, dd, e, f) = (c[0], c[1], c[2], c[3], c[4], c[5]);
    let m = Matrix2::new(2.0 * a, b, b, 2.0 * cc);
    let centre = m.lu().solve(&nalgebra::Vector2::new(-dd, -e))?;
    let (x0, y0) = (centre.x, centre.y);
    let fc = a * x0 * x0 + b * x0 * y0 + cc * y0 * y0 + dd * x0 + e * y0 + f;
    let q = Matrix2::new(a, b / 2.0, b / 2.0, cc).symmetric_eigen();
    let axes: Vec<(f64, f64)> = (0..2)
        .map(|i| {
            let l = q.eigenvalues[i];
            let v = q.eigenvectors.column(i);
            ((-fc / l).sqrt(), v[1].atan2(v[0]))
        })
        .collect();
    if !axes.iter().all(|(r, _)| r.is_finite() && *r > 0.0) {
        return None;
    }
    let (major, minor) = if axes[0].0 >= axes[1].0 {
        (axes[0], axes[1])
    } else {
        (axes[1], axes[0])
    };
    Some(ImageEllipse {
        x: x0 * s + mx,
        y: y0 * s + my,
        a: major.0 * s,
        b: minor.0 * s,
        angle: fold_axis(major.1),
    })
}

/// The ellipse of the sphere's image found without (39)–(41): `n` contour points projected on
/// the normalised plane and fitted ([`sphere_contour`], [`fit_ellipse`]).
pub fn ellipse_from_contour(c: &Vector3<f64>, rho: f64, n: usize) -> Option<ImageEllipse> {
    let pts: Vec<(f64, f64)> = sphere_contour(c, rho, n)?
        .iter()
        .map(|p| (p.x / p.z, p.y / p.z))
        .collect();
    fit_ellipse(&pts)
}

/// The check of (39)–(42) over random spheres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EllipseFormulaCheck {
    pub spheres: usize,
    /// Largest ‖centre (39) − fitted centre‖ / fitted a.
    pub centre: f64,
    /// Largest |a (40) − fitted a| / fitted a and |b (41) − fitted b| / fitted b.
    pub major: f64,
    pub minor: f64,
    /// Largest difference (rad) between the fitted major axis and the radial direction, over the
    /// spheres whose fitted a/b ≥ 1.001 (`oriented` of them; a near-circle has no axis).
    pub angle: f64,
    pub oriented: usize,
    /// (42) in pixels (the camera's intrinsics): the largest `((u − u_e)/r_u)² + ((v − v_e)/r_v)²`
    /// over every projected contour point of every sphere (≤ 1: the ellipse wraps the image),
    /// and the smallest over the spheres of each sphere's largest one (near 1: it is tight).
    pub wrap_max: f64,
    pub wrap_tight_min: f64,
    /// Spheres where a fit or a formula gave no ellipse (should be 0).
    pub failed: usize,
}

/// Contour points per sphere.
pub const CONTOUR_POINTS: usize = 720;

/// (39)–(41) against [`ellipse_from_contour`] and (42) against the contour projected through
/// `k`, over `count` random spheres (seeded): centre depth `z ∈ [0.2, 3]` m, lateral
/// `|x|, |y| ≤ 0.8 z`, radius `ρ ∈ [0.005, 0.7 z]`.
pub fn ellipse_formula_check(k: &Intrinsics, count: usize, seed: u64) -> EllipseFormulaCheck {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut r = EllipseFormulaCheck {
        spheres: count,
        centre: 0.0,
        major: 0.0,
        minor: 0.0,
        angle: 0.0,
        oriented: 0,
        wrap_max: 0.0,
        wrap_tight_min: f64::INFINITY,
        failed: 0,
    };
    for _ in 0..count {
        let z = rng.gen_range(0.2..3.0);
        let c = Vector3::new(
            rng.gen_range(-0.8 * z..0.8 * z),
            rng.gen_range(-0.8 * z..0.8 * z),
            z,
        );
        let rho = rng.gen_range(0.005..0.7 * z);
        let (Some(p), Some(f), Some(px), Some(contour)) = (
            ellipse_eq39_41(&c, rho),
            ellipse_from_contour(&c, rho, CONTOUR_POINTS),
            project_sphere(
                k,
                &Sphere {
                    centre: c,
                    radius: rho,
                },
            ),
            sphere_contour(&c, rho, CONTOUR_POINTS),
        ) else {
            r.failed += 1;
            continue;
        };
        r.centre = r
            .centre
            .max(((p.x - f.x).powi(2) + (p.y - f.y).powi(2)).sqrt() / f.a);
        r.major = r.major.max((p.a - f.a).abs() / f.a);
        r.minor = r.minor.max((p.b - f.b).abs() / f.b);
        if f.a / f.b >= 1.001 {
            r.oriented += 1;
            r.angle = r.angle.max(axis_difference(p.angle, f.angle));
        }
        let mut most: f64 = 0.0;
        for q in &contour {
            let Some((u, v)) = k.project(q) else {
                r.failed += 1;
                break;
            };
            most = most.max(((u - px.u) / px.ru).powi(2) + ((v - px.v) / px.rv).powi(2));
        }
        r.wrap_max = r.wrap_max.max(most);
        r.wrap_tight_min = r.wrap_tight_min.min(most);
    }
    r
}

/// How far (rad) the ray through `q` lies inside the tangent cone from the optical centre to
/// the sphere `(c, ρ)`: the cone's half-angle `asin(ρ/‖c‖)` minus the angle between `q` and
/// `c`; ≥ 0 iff `q` projects inside the sphere's exact image.
pub fn cone_margin(q: &Vector3<f64>, c: &Vector3<f64>, rho: f64) -> f64 {
    let half = (rho / c.norm()).min(1.0).asin();
    let cos = q.normalize().dot(&c.normalize()).clamp(-1.0, 1.0);
    half - cos.acos()
}

/// The convex-hull argument of Section III-A counted on a run: at each step, the sphere
/// `B(s_Σ(t), ρ_s)` and every feature's pixel; a feature inside the sphere must project inside
/// its image (exactly: the tangent cone), hence inside (42).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Containment {
    pub steps: usize,
    /// Feature pixels checked.
    pub pixels: usize,
    /// 3D features outside the sphere (the premise fails there; relative tolerance 1e-9).
    pub outside_sphere: usize,
    /// Pixels outside the tangent cone (by more than the step's tolerance) and outside (42) (normalised
    /// radius above 1 + 1e-9).
    pub outside_cone: usize,
    pub outside_wrap: usize,
    /// Pixels outside the cone at a step where every 3D feature is inside the sphere: where the
    /// argument would fail.
    pub violations: usize,
    /// Smallest cone margin (rad; ≥ 0 inside) and largest normalised radius in (42) (≤ 1 inside).
    pub min_cone_margin: f64,
    pub max_wrap_radius: f64,
    /// Steps whose sphere has no image (`z_s ≤ ρ_s`).
    pub no_ellipse: usize,
}

impl Default for Containment {
    fn default() -> Self {
        Containment {
            steps: 0,
            pixels: 0,
            outside_sphere: 0,
            outside_cone: 0,
            outside_wrap: 0,
            violations: 0,
            min_cone_margin: f64::INFINITY,
            max_wrap_radius: 0.0,
            no_ellipse: 0,
        }
    }
}

impl Containment {
    /// One step: the sphere's centre and radius, the 3D features (the premise) and the pixels;
    /// a pixel counts as outside the cone when it is more than `tol_rad` outside it.
    pub fn add_step(
        &mut self,
        k: &Intrinsics,
        centre: &Vector3<f64>,
        radius: f64,
        features: &[Vector3<f64>],
        pixels: &[(f64, f64)],
        tol_rad: f64,
    ) {
        self.steps += 1;
        let out3 = features
            .iter()
            .filter(|p| (*p - centre).norm() > radius * (1.0 + 1e-9))
            .count();
        self.outside_sphere += out3;
        let Some(e) = ellipse_at(k, *centre, radius) else {
            self.no_ellipse += 1;
            return;
        };
        for &(u, v) in pixels {
            self.pixels += 1;
            let q = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
            let m = cone_margin(&q, centre, radius);
            let w = (((u - e.u) / e.ru).powi(2) + ((v - e.v) / e.rv).powi(2)).sqrt();
            self.min_cone_margin = self.min_cone_margin.min(m);
            self.max_wrap_radius = self.max_wrap_radius.max(w);
            if m < -tol_rad {
                self.outside_cone += 1;
                if out3 == 0 {
                    self.violations += 1;
                }
            }
            if w > 1.0 + 1e-9 {
                self.outside_wrap += 1;
            }
        }
    }

    /// Sum of two counts (two runs).
    pub fn merge(self, o: Containment) -> Containment {
        Containment {
            steps: self.steps + o.steps,
            pixels: self.pixels + o.pixels,
            outside_sphere: self.outside_sphere + o.outside_sphere,
            outside_cone: self.outside_cone + o.outside_cone,
            outside_wrap: self.outside_wrap + o.outside_wrap,
            violations: self.violations + o.violations,
            min_cone_margin: self.min_cone_margin.min(o.min_cone_margin),
            max_wrap_radius: self.max_wrap_radius.max(o.max_wrap_radius),
            no_ellipse: self.no_ellipse + o.no_ellipse,
        }
    }
}

/// The smallest γ on a grid of `steps` over [0, 1] whose waypoint `[x_s(γ), y_s(γ), z_s(0)]`
/// gives an ellipse (42) inside V with `margin` px, and the number of separate γ intervals
/// where it does (a brute-force scan of Section III-B's first step).
pub fn brute_gamma(
    k: &Intrinsics,
    start: &Vector3<f64>,
    target: &Vector3<f64>,
    radius: f64,
    margin: f64,
    steps: usize,
) -> (Option<f64>, usize) {
    let steps = steps.max(1);
    let (mut first, mut intervals, mut was) = (None, 0, false);
    for i in 0..=steps {
        let g = i as f64 / steps as f64;
        let c = target * g + start * (1.0 - g);
        let inside = ellipse_at(k, Vector3::new(c.x, c.y, start.z), radius)
            .is_some_and(|e| e.inside(k, margin));
        if inside && !was {
            intervals += 1;
            first.get_or_insert(g);
        }
        was = inside;
    }
    (first, intervals)
}

/// vs3d's γ′ search ([`plan_recovery`]) against [`brute_gamma`] (10⁵ steps) on a set of
/// `(start centroid, target centroid, radius)` cases.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GammaCheck {
    pub cases: usize,
    /// Cases where both found a γ′ / neither did / only one did.
    pub both: usize,
    pub neither: usize,
    pub one_only: usize,
    /// Largest `γ′_search − γ′_brute` (≥ 0; the search's grid step is 10⁻³) and the smallest
    /// (negative would mean the search's γ′ is below the brute-force infimum).
    pub max_excess: f64,
    pub min_excess: f64,
    /// Searched waypoints whose ellipse is not inside V with the margin.
    pub not_inside: usize,
    /// Cases whose inside set along γ is more than one interval.
    pub split: usize,
}

/// Steps of the brute-force scan.
pub const BRUTE_STEPS: usize = 100_000;

pub fn gamma_search_check(
    k: &Intrinsics,
    cases: &[(Vector3<f64>, Vector3<f64>, f64)],
    margin: f64,
) -> GammaCheck {
    let mut r = GammaCheck {
        cases: cases.len(),
        both: 0,
        neither: 0,
        one_only: 0,
        max_excess: 0.0,
        min_excess: f64::INFINITY,
        not_inside: 0,
        split: 0,
    };
    for (s, t, rho) in cases {
        let plan = plan_recovery(k, s, t, *rho, margin);
        let (brute, intervals) = brute_gamma(k, s, t, *rho, margin, BRUTE_STEPS);
        if intervals > 1 {
            r.split += 1;
        }
        match (plan, brute) {
            (Some(p), Some(b)) => {
                r.both += 1;
                r.max_excess = r.max_excess.max(p.gamma - b);
                r.min_excess = r.min_excess.min(p.gamma - b);
                if !ellipse_at(k, Vector3::from(p.waypoint), *rho)
                    .is_some_and(|e| e.inside(k, margin))
                    || (p.waypoint[2] - s.z).abs() > 1e-12
                {
                    r.not_inside += 1;
                }
            }
            (None, None) => r.neither += 1,
            _ => r.one_only += 1,
        }
    }
    if r.both == 0 {
        r.min_excess = 0.0;
    }
    r
}

/// `count` random recovery cases (seeded) for `k`: a target sphere whose ellipse (42) lies
/// inside V with `margin` px (centroid depth 0.4–1.2 m, radius 0.02–0.12 m) and a start whose
/// ellipse does not (the target centroid moved by up to ±0.4 m across and ±0.2 m in depth).
pub fn random_recovery_cases(
    k: &Intrinsics,
    count: usize,
    seed: u64,
    margin: f64,
) -> Vec<(Vector3<f64>, Vector3<f64>, f64)> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(count);
    let mut tries = 0;
    while out.len() < count && tries < 200 * count {
        tries += 1;
        let z = rng.gen_range(0.4..1.2);
        let t = Vector3::new(
            rng.gen_range(-0.15..0.15) * z,
            rng.gen_range(-0.1..0.1) * z,
            z,
        );
        let rho = rng.gen_range(0.02..0.12);
        let s = t + Vector3::new(
            rng.gen_range(-0.4..0.4),
            rng.gen_range(-0.4..0.4),
            rng.gen_range(-0.2..0.2),
        );
        let inside = |c: &Vector3<f64>| ellipse_at(k, *c, rho).is_some_and(|e| e.inside(k, margin));
        if inside(&t) && !inside(&s) && s.z > rho {
            out.push((s, t, rho));
        }
    }
    out
}

/// How far a sampled image path bends: the largest distance of its points from the chord
/// joining its ends, and the chord's length (px). `None` for fewer than 3 points or a chord
/// shorter than 1e-9.
pub fn chord_deviation(pts: &[(f64, f64)]) -> Option<(f64, f64)> {
    let (a, b) = (*pts.first()?, *pts.last()?);
    if pts.len() < 3 {
        return None;
    }
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len = (dx * dx + dy * dy).sqrt();
    if !(len.is_finite() && len > 1e-9) {
        return None;
    }
    let dist = pts
        .iter()
        .map(|p| ((p.0 - a.0) * dy - (p.1 - a.1) * dx).abs() / len)
        .fold(0.0, f64::max);
    Some((dist, len))
}

/// Phase 1 on random starts: for each `(start, target, radius)` case a rigid cloud of `points`
/// features inside the sphere around the start (and the same cloud at the target), the guard's
/// own phase-1 twist ([`FovGuard::step`], λ, held for `dt`: a pure translation) applied until it
/// hands over; returns the largest chord deviation of a projected path over its chord's length
/// and the number of paths measured. Cases the guard refuses are skipped.
pub fn phase1_paths(
    k: &Intrinsics,
    cases: &[(Vector3<f64>, Vector3<f64>, f64)],
    points: usize,
    seed: u64,
    lambda: f64,
    dt: f64,
) -> (f64, usize) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (mut worst, mut paths) = (0.0f64, 0usize);
    for (s, t, rho) in cases {
        let offsets: Vec<Vector3<f64>> = (0..points)
            .map(|_| {
                let d: Vector3<f64> = Vector3::new(
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                );
                d * (0.99 * rho / d.norm().max(1.0))
            })
            .collect();
        let mean = offsets.iter().sum::<Vector3<f64>>() / points as f64;
        let mut cur: Vec<Vector3<f64>> = offsets.iter().map(|o| s + o - mean).collect();
        let target: Vec<Vector3<f64>> = offsets.iter().map(|o| t + o - mean).collect();
        let Ok(mut guard) = FovGuard::new(k, &cur, &target, 0.0) else {
            continue;
        };
        let mut tracks: Vec<Vec<(f64, f64)>> = vec![Vec::new(); points];
        for _ in 0..10_000 {
            for (tr, p) in tracks.iter_mut().zip(&cur) {
                if let Some(px) = k.project(p) {
                    tr.push(px);
                }
            }
            match guard.step(k, &cur, lambda) {
                Ok(Some(tw)) => {
                    for p in cur.iter_mut() {
                        *p -= tw.v * dt;
                    }
                }
                _ => break,
            }
        }
        for tr in &tracks {
            if let Some((d, len)) = chord_deviation(tr) {
                worst = worst.max(d / len);
                paths += 1;
            }
        }
    }
    (worst, paths)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fit recovers an ellipse drawn by hand, whatever its orientation.
    #[test]
    fn the_fit_recovers_a_known_ellipse() {
        for ang in [0.0f64, 0.4, -1.2, 1.5] {
            let pts: Vec<(f64, f64)> = (0..50)
                .map(|i| {
                    let t = i as f64 * 0.3;
                    let (x, y) = (3.0 * t.cos(), 1.0 * t.sin());
                    (
                        2.0 + x * ang.cos() - y * ang.sin(),
                        -1.0 + x * ang.sin() + y * ang.cos(),
                    )
                })
                .collect();
            let e = fit_ellipse(&pts).unwrap();
            assert!(
                (e.x - 2.0).abs() < 1e-9 && (e.y + 1.0).abs() < 1e-9,
                "{e:?}"
            );
            assert!(
                (e.a - 3.0).abs() < 1e-9 && (e.b - 1.0).abs() < 1e-9,
                "{e:?}"
            );
            assert!(axis_difference(e.angle, ang) < 1e-9, "{e:?} vs {ang}");
        }
        // Collinear points are no ellipse.
        let line: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, 2.0 * i as f64)).collect();
        assert!(fit_ellipse(&line).is_none());
    }

    /// (39)–(41) agree with the fitted image of the contour; a wrong formula would not: with
    /// `b_e` taken for `a_e` (the circle of (41)) the check fails.
    #[test]
    fn eq39_41_agree_with_the_contour_and_a_wrong_formula_does_not() {
        let k = Intrinsics::d435i();
        let r = ellipse_formula_check(&k, 300, 7);
        assert_eq!(r.failed, 0);
        assert!(r.centre < 1e-8 && r.major < 1e-8 && r.minor < 1e-8, "{r:?}");
        assert!(r.oriented > 250 && r.angle < 1e-6, "{r:?}");
        assert!(
            r.wrap_max <= 1.0 + 1e-9 && r.wrap_tight_min > 1.0 - 1e-4,
            "{r:?}"
        );
        // An off-axis sphere: its image is elongated radially, a ≠ b.
        let c = Vector3::new(0.4, -0.3, 0.8);
        let p = ellipse_eq39_41(&c, 0.2).unwrap();
        let f = ellipse_from_contour(&c, 0.2, CONTOUR_POINTS).unwrap();
        assert!(f.a / f.b > 1.1);
        assert!(
            (p.b - f.a).abs() / f.a > 0.05,
            "a circle of radius b_e would be wrong"
        );
        // The centre of the image is not the image of the centre.
        assert!((c.x / c.z - f.x).abs() > 1e-3);
        assert!(ellipse_eq39_41(&Vector3::new(0.0, 0.0, 0.1), 0.2).is_none());
    }

    /// Points inside a sphere project inside its cone; a point outside it can project outside.
    #[test]
    fn containment_counts_pixels_outside_the_sphere_image() {
        let k = Intrinsics::d435i();
        let c = Vector3::new(0.05, -0.02, 0.8);
        let inside: Vec<Vector3<f64>> = (0..40)
            .map(|i| {
                let a = i as f64 * 0.77;
                c + Vector3::new(a.cos() * 0.07, a.sin() * 0.05, (1.3 * a).sin() * 0.04)
            })
            .collect();
        let px: Vec<(f64, f64)> = inside.iter().map(|p| k.project(p).unwrap()).collect();
        let mut m = Containment::default();
        m.add_step(&k, &c, 0.1, &inside, &px, 1e-9);
        assert_eq!(
            (m.pixels, m.outside_cone, m.outside_wrap, m.violations),
            (40, 0, 0, 0)
        );
        assert!(m.min_cone_margin > 0.0 && m.max_wrap_radius < 1.0, "{m:?}");
        // A pixel outside (a tracker that drifted): counted, and a violation since every 3D
        // feature is inside the sphere.
        let far = k.project(&(c + Vector3::new(0.2, 0.0, 0.0))).unwrap();
        m.add_step(&k, &c, 0.1, &inside, &[far], 1e-9);
        assert_eq!((m.outside_cone, m.outside_wrap, m.violations), (1, 1, 1));
        // A 3D feature outside the sphere: the premise fails, no violation is counted.
        let mut out = inside.clone();
        out.push(c + Vector3::new(0.2, 0.0, 0.0));
        m.add_step(&k, &c, 0.1, &out, &[far], 1e-9);
        assert_eq!((m.outside_sphere, m.outside_cone, m.violations), (1, 2, 1));
    }

    /// The grid search returns the brute-force smallest γ′ to its resolution, on random cases.
    #[test]
    fn the_gamma_search_is_the_brute_force_infimum() {
        let k = Intrinsics::d435i();
        let cases = random_recovery_cases(&k, 60, 3, 5.0);
        assert_eq!(cases.len(), 60);
        let r = gamma_search_check(&k, &cases, 5.0);
        assert!(r.both > 30, "{r:?}");
        assert_eq!((r.one_only, r.not_inside), (0, 0), "{r:?}");
        assert!(r.min_excess >= 0.0 && r.max_excess <= 1e-3 + 1e-12, "{r:?}");
        // The scan itself: a start whose ellipse is inside gives γ′ = 0.
        let t = cases[0].1;
        assert_eq!(
            brute_gamma(&k, &t, &t, cases[0].2, 5.0, 100),
            (Some(0.0), 1)
        );
    }

    /// The guard's phase 1 moves every feature on a straight image path, on random starts.
    #[test]
    fn phase1_paths_are_straight_on_random_starts() {
        let k = Intrinsics::d435i();
        let cases = random_recovery_cases(&k, 20, 5, 5.0);
        let (worst, paths) = phase1_paths(&k, &cases, 8, 5, 0.5, 1.0 / 30.0);
        assert!(paths >= 80, "{paths}");
        assert!(worst < 1e-9, "{worst}");
    }

    #[test]
    fn chord_deviation_of_straight_and_bent_paths() {
        let line: Vec<(f64, f64)> = (0..20).map(|i| (i as f64, 0.5 * i as f64)).collect();
        let (d, len) = chord_deviation(&line).unwrap();
        assert!(d < 1e-12 && (len - (19.0f64.powi(2) * 1.25).sqrt()).abs() < 1e-9);
        let bent = [(0.0, 0.0), (5.0, 1.0), (10.0, 0.0)];
        assert_eq!(chord_deviation(&bent), Some((1.0, 10.0)));
        assert!(chord_deviation(&bent[..2]).is_none());
    }
}
