//! The paper's printed equations of Section II-C, evaluated literally, and the measures the
//! `vs3d paper` report reads off a run (slow-motion interval, velocity spikes, verdicts).
//! Pure nalgebra: every number the report puts next to the paper's comes from here or from a
//! simulation.
//!
//! Notation as in the paper: `q*_i = s*_i − s*_Σ`, `S(a) b = a × b`, `G = Σ S²(q*_i)` (negative
//! definite, as printed under (27)), the rigid start `s_i = R s*_i + p` (eq. 11 literally).

use crate::control::{interaction_matrix, law, LawError};
use crate::geometry::centroid;
use crate::trace::Sample;
use nalgebra::{DMatrix, Matrix3, Vector3};
use serde::Serialize;

mod section3;
pub use section3::*;

/// `G = Σ S²(q*_i)` of (27).
fn g_matrix(target: &[Vector3<f64>]) -> Matrix3<f64> {
    let c = centroid(target);
    target
        .iter()
        .map(|s| {
            let k = (s - c).cross_matrix();
            k * k
        })
        .sum()
}

/// Eq. (28) as printed: `ω = −λ R G⁻¹ Σ S(q*_i)(I₃ − Rᵀ) q*_i`. `None` if `G` is singular.
pub fn omega_eq28(
    target: &[Vector3<f64>],
    rot: &Matrix3<f64>,
    lambda: f64,
) -> Option<Vector3<f64>> {
    let c = centroid(target);
    let sum: Vector3<f64> = target
        .iter()
        .map(|s| {
            let q = s - c;
            q.cross_matrix() * (Matrix3::identity() - rot.transpose()) * q
        })
        .sum();
    let g_inv = g_matrix(target).try_inverse()?;
    Some(-lambda * rot * g_inv * sum)
}

/// Eq. (32) as printed: `ω = λ (π − θ) r̂ + 2λ R̃ G⁻¹ Sᵀ(r̂) M̂ r̂`, with `R̃` of (30) when
/// `corrected` is false, or the first-order form [`r_first_order_at_pi`] when true. Its second
/// term vanishes on an eigen-axis of `M̂` (giving (33)) but not off one, where it does not
/// shrink with `π − θ`. `None` if `G` is singular.
pub fn omega_eq32(
    target: &[Vector3<f64>],
    axis: &Vector3<f64>,
    angle: f64,
    lambda: f64,
    corrected: bool,
) -> Option<Vector3<f64>> {
    let r = axis.normalize();
    let rt = if corrected {
        r_first_order_at_pi(&r, angle)
    } else {
        r_tilde_eq30(&r, angle)
    };
    let g_inv = g_matrix(target).try_inverse()?;
    let m = super::m_hat(target);
    Some(
        lambda * (std::f64::consts::PI - angle) * r
            + 2.0 * lambda * rt * g_inv * r.cross_matrix().transpose() * m * r,
    )
}

/// Eq. (29) as printed: `v = λ p + S(p) ω`.
pub fn v_eq29(p: &Vector3<f64>, omega: &Vector3<f64>, lambda: f64) -> Vector3<f64> {
    lambda * p + p.cross(omega)
}

/// Eq. (27) as printed: the `3n`-column pseudo-inverse, blocks
/// `[−I/n + S(p) R G⁻¹ S(q*_i) Rᵀ ; R G⁻¹ S(q*_i) Rᵀ]`. `None` if `G` is singular.
pub fn pinv_eq27(
    target: &[Vector3<f64>],
    rot: &Matrix3<f64>,
    p: &Vector3<f64>,
) -> Option<DMatrix<f64>> {
    let n = target.len();
    let c = centroid(target);
    let g_inv = g_matrix(target).try_inverse()?;
    let mut m = DMatrix::zeros(6, 3 * n);
    for (i, s) in target.iter().enumerate() {
        let low = rot * g_inv * (s - c).cross_matrix() * rot.transpose();
        let top = -Matrix3::identity() / n as f64 + p.cross_matrix() * low;
        m.view_mut((0, 3 * i), (3, 3)).copy_from(&top);
        m.view_mut((3, 3 * i), (3, 3)).copy_from(&low);
    }
    Some(m)
}

/// Eq. (30) as printed: `R̃ = (π − θ) S(r̂) + r̂ r̂ᵀ`.
pub fn r_tilde_eq30(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let r = axis.normalize();
    (std::f64::consts::PI - angle) * r.cross_matrix() + r * r.transpose()
}

/// The first-order expansion of Euler–Rodrigues at θ = π that (30) should be:
/// `R ≈ 2 r̂ r̂ᵀ − I₃ + (π − θ) S(r̂)`.
pub fn r_first_order_at_pi(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    let r = axis.normalize();
    2.0 * r * r.transpose() - Matrix3::identity()
        + (std::f64::consts::PI - angle) * r.cross_matrix()
}

/// One printed equation against vs3d's exact law at one rigid configuration.
#[derive(Debug, Clone, Serialize)]
pub struct EquationCheck {
    /// `‖printed − exact‖ / ‖exact‖`.
    pub rel_error: f64,
    pub printed: Vec<f64>,
    pub exact: Vec<f64>,
}

fn check(printed: &[f64], exact: &[f64]) -> EquationCheck {
    let d: f64 = printed
        .iter()
        .zip(exact)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let n: f64 = exact
        .iter()
        .map(|b| b * b)
        .sum::<f64>()
        .sqrt()
        .max(f64::MIN_POSITIVE);
    EquationCheck {
        rel_error: d / n,
        printed: printed.to_vec(),
        exact: exact.to_vec(),
    }
}

/// Eqs. (27)–(29) and (33) at the rigid start `s = R(r, θ) s* + p`.
#[derive(Debug, Clone, Serialize)]
pub struct SectionIIC {
    /// (27): the printed pseudo-inverse against `(LᵀL)⁻¹Lᵀ` (Frobenius, relative).
    pub eq27: EquationCheck,
    /// (28): ω of the printed closed form against the law.
    pub eq28: EquationCheck,
    /// (29): `v = λp + S(p)ω` (with the law's ω) against the law's v.
    pub eq29: EquationCheck,
    /// (33): `λ δθ r̂` with `δθ = θ − π` against the law's ω (meaningful for an eigen-axis r).
    pub eq33: EquationCheck,
    /// (33) with the sign of (32), `λ (π − θ) r̂`, against the law's ω.
    pub eq33_sign_of_32: EquationCheck,
    /// `‖R(r, θ) − R̃‖_F` with R̃ of (30), and with the first-order form
    /// [`r_first_order_at_pi`].
    pub eq30_abs_error: f64,
    pub first_order_abs_error: f64,
}

/// Evaluate (27)–(30), (33) at `s = R(axis, angle) s* + p` against the exact law.
pub fn section_ii_c(
    target: &[Vector3<f64>],
    axis: &Vector3<f64>,
    angle: f64,
    p: &Vector3<f64>,
    lambda: f64,
) -> Result<SectionIIC, LawError> {
    let r = axis.normalize();
    let rot =
        *nalgebra::Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(r), angle).matrix();
    let cur: Vec<Vector3<f64>> = target.iter().map(|s| rot * s + p).collect();
    let tw = law(&cur, target, lambda)?;
    let singular = || LawError::RankDeficient(5);
    let w28 = omega_eq28(target, &rot, lambda).ok_or_else(singular)?;
    let v29 = v_eq29(p, &tw.w, lambda);
    let l = interaction_matrix(&cur);
    let ltl = (l.transpose() * &l).try_inverse().ok_or_else(singular)?;
    let pinv = ltl * l.transpose();
    let p27 = pinv_eq27(target, &rot, p).ok_or_else(singular)?;
    let w33 = lambda * (angle - std::f64::consts::PI) * r;
    let w32 = -w33;
    let full = rotation_error(&rot, &r_tilde_eq30(&r, angle));
    let first = rotation_error(&rot, &r_first_order_at_pi(&r, angle));
    Ok(SectionIIC {
        eq27: check(p27.as_slice(), pinv.as_slice()),
        eq28: check(w28.as_slice(), tw.w.as_slice()),
        eq29: check(v29.as_slice(), tw.v.as_slice()),
        eq33: check(w33.as_slice(), tw.w.as_slice()),
        eq33_sign_of_32: check(w32.as_slice(), tw.w.as_slice()),
        eq30_abs_error: full,
        first_order_abs_error: first,
    })
}

fn rotation_error(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (a - b).norm()
}

/// `‖v‖` (m/s) and `‖ω‖` (rad/s) of a sample's twist.
pub fn speeds(s: &Sample) -> (f64, f64) {
    let t = s.twist;
    (
        (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt(),
        (t[3] * t[3] + t[4] * t[4] + t[5] * t[5]).sqrt(),
    )
}

/// The slow-motion interval of a start near θ = π (the paper's "very small camera velocity in
/// the time interval [8.8, 20] s followed by an increase in the angular velocity", where ‖e‖
/// has its plateau), made precise on the error norm: with `r(t) = |d‖e‖/dt|` (centred
/// differences), it starts at the first sample where `r < frac · max r` and ends at the first
/// later sample where `r ≥ frac · max r` again. `None` when the rate never drops or never picks
/// up again (a plain exponential decay has no such interval).
pub fn slow_interval(samples: &[Sample], frac: f64) -> Option<(f64, f64)> {
    if samples.len() < 3 {
        return None;
    }
    let rate: Vec<(f64, f64)> = samples
        .windows(3)
        .map(|w| {
            (
                w[1].t,
                ((w[2].error_norm - w[0].error_norm) / (w[2].t - w[0].t)).abs(),
            )
        })
        .filter(|r| r.1.is_finite())
        .collect();
    let max = rate.iter().map(|r| r.1).fold(0.0, f64::max);
    if max.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return None;
    }
    let start = rate.iter().position(|r| r.1 < frac * max)?;
    let end = rate[start..].iter().position(|r| r.1 >= frac * max)?;
    Some((rate[start].0, rate[start + end].0))
}

/// Intersection over union of two intervals (0 when disjoint).
pub fn interval_iou(a: (f64, f64), b: (f64, f64)) -> f64 {
    let inter = (a.1.min(b.1) - a.0.max(b.0)).max(0.0);
    let union = a.1.max(b.1) - a.0.min(b.0);
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// The largest step-to-step jump of the commanded linear velocity, `(t, ‖Δv‖ m/s)`, and the
/// median jump: a feature loss makes `e` jump, so the twist spikes (Fig. 9).
pub fn largest_velocity_jump(samples: &[Sample]) -> Option<((f64, f64), f64)> {
    largest_twist_jump(samples, false)
}

/// [`largest_velocity_jump`] of the linear (`angular = false`, m/s) or the angular
/// (`angular = true`, rad/s) part of the twist.
pub fn largest_twist_jump(samples: &[Sample], angular: bool) -> Option<((f64, f64), f64)> {
    let k0 = if angular { 3 } else { 0 };
    let mut jumps: Vec<(f64, f64)> = samples
        .windows(2)
        .map(|w| {
            let d: f64 = (k0..k0 + 3)
                .map(|k| (w[1].twist[k] - w[0].twist[k]).powi(2))
                .sum::<f64>()
                .sqrt();
            (w[1].t, d)
        })
        .filter(|j| j.1.is_finite())
        .collect();
    let best = *jumps.iter().max_by(|a, b| a.1.total_cmp(&b.1))?;
    jumps.sort_by(|a, b| a.1.total_cmp(&b.1));
    Some((best, jumps[jumps.len() / 2].1))
}

/// The jerk of the commanded twist: the largest `‖Δ²x‖ / Δt²` of the linear (`angular = false`,
/// m/s³) or angular (`angular = true`, rad/s³) part over consecutive sample triples, with its
/// time `(t, jerk)`, and the RMS jerk over the run. A twist held for `dt` and changed in one
/// step by `Δ` gives a jerk of `Δ/dt²` twice (up, then down): the step a robot feels, in the
/// units of a jerk limit. `None` for fewer than three samples.
pub fn twist_jerk(samples: &[Sample], angular: bool) -> Option<((f64, f64), f64)> {
    let k0 = if angular { 3 } else { 0 };
    let j: Vec<(f64, f64)> = samples
        .windows(3)
        .filter_map(|w| {
            let h0 = w[1].t - w[0].t;
            let h1 = w[2].t - w[1].t;
            if !(h0 > 0.0 && h1 > 0.0) {
                return None;
            }
            let h = 0.5 * (h0 + h1);
            let d: f64 = (k0..k0 + 3)
                .map(|k| {
                    let a =
                        (w[2].twist[k] - w[1].twist[k]) / h1 - (w[1].twist[k] - w[0].twist[k]) / h0;
                    (a / h).powi(2)
                })
                .sum::<f64>()
                .sqrt();
            d.is_finite().then_some((w[1].t, d))
        })
        .collect();
    let best = *j.iter().max_by(|a, b| a.1.total_cmp(&b.1))?;
    let rms = (j.iter().map(|x| x.1 * x.1).sum::<f64>() / j.len() as f64).sqrt();
    Some((best, rms))
}

/// The paper's "very small camera velocity [...] followed by an increase in the angular
/// velocity", measured on the twist itself: the first stretch, before ‖ω‖ reaches its peak,
/// where ‖v‖ < `frac`·max‖v‖ and ‖ω‖ < `frac`·max‖ω‖ (both speeds small). It ends at the first
/// later sample where either is back above its threshold, or at the ‖ω‖ peak. `None` if there
/// is no such stretch (e.g. ‖v‖ stays near its peak while ‖e‖ plateaus).
pub fn slow_twist_interval(samples: &[Sample], frac: f64) -> Option<(f64, f64)> {
    let sp: Vec<(f64, f64, f64)> = samples
        .iter()
        .map(|s| {
            let (v, w) = speeds(s);
            (s.t, v, w)
        })
        .filter(|x| x.1.is_finite() && x.2.is_finite())
        .collect();
    let vmax = sp.iter().map(|x| x.1).fold(0.0, f64::max);
    let (t_wpk, wmax) =
        sp.iter()
            .map(|x| (x.0, x.2))
            .fold((f64::NAN, 0.0), |a, b| if b.1 > a.1 { b } else { a });
    if !(vmax > 0.0 && wmax > 0.0) {
        return None;
    }
    let slow = |x: &(f64, f64, f64)| x.1 < frac * vmax && x.2 < frac * wmax;
    let start = sp.iter().position(|x| x.0 < t_wpk && slow(x))?;
    let end = sp[start..]
        .iter()
        .position(|x| x.0 >= t_wpk || !slow(x))
        .map(|k| sp[start + k].0)
        .unwrap_or(t_wpk);
    Some((sp[start].0, end))
}

/// `(min‖v‖, max‖v‖, ‖ω‖ at the start, ‖ω‖ at the end)` over the samples with `a ≤ t ≤ b`
/// (m/s, rad/s); `None` if there are none.
pub fn speeds_over(samples: &[Sample], a: f64, b: f64) -> Option<(f64, f64, f64, f64)> {
    let sel: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.t >= a - 1e-9 && s.t <= b + 1e-9)
        .map(speeds)
        .collect();
    let first = sel.first()?;
    let last = sel.last()?;
    let vmin = sel.iter().map(|x| x.0).fold(f64::INFINITY, f64::min);
    let vmax = sel.iter().map(|x| x.0).fold(0.0, f64::max);
    Some((vmin, vmax, first.1, last.1))
}

/// The largest ‖v‖ and ‖ω‖ of a run with their times: `((t, ‖v‖), (t, ‖ω‖))`.
pub fn peak_speeds(samples: &[Sample]) -> Option<((f64, f64), (f64, f64))> {
    let mut best: Option<((f64, f64), (f64, f64))> = None;
    for s in samples {
        let (v, w) = speeds(s);
        if !(v.is_finite() && w.is_finite()) {
            continue;
        }
        let b = best.get_or_insert(((s.t, v), (s.t, w)));
        if v > b.0 .1 {
            b.0 = (s.t, v);
        }
        if w > b.1 .1 {
            b.1 = (s.t, w);
        }
    }
    best
}

/// The true feature positions of a geometric run at every sample, replayed from its initial
/// points and its recorded (saturated) twists exactly as the loop applies them (each twist
/// held for `dt`, the SE(3) exponential). With measurement noise the twists came from noisy
/// features; the replayed points are the true ones.
pub fn replay_points(
    initial: &[Vector3<f64>],
    samples: &[Sample],
    dt: f64,
) -> Vec<Vec<Vector3<f64>>> {
    let mut pts = initial.to_vec();
    let mut out = Vec::with_capacity(samples.len());
    for s in samples {
        out.push(pts.clone());
        let t = s.twist;
        let m = crate::geometry::se3_exp(
            &Vector3::new(t[0], t[1], t[2]),
            &Vector3::new(t[3], t[4], t[5]),
            dt,
        )
        .inverse();
        for p in pts.iter_mut() {
            *p = m.apply(p);
        }
    }
    out
}

/// ρ_s of (36): `max_i ‖s_i − s_Σ‖`.
pub fn sphere_radius(points: &[Vector3<f64>]) -> f64 {
    let c = centroid(points);
    points.iter().map(|p| (p - c).norm()).fold(0.0, f64::max)
}

/// `‖a − b‖` over stacked feature vectors.
pub fn stacked_distance(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).norm_squared())
        .sum::<f64>()
        .sqrt()
}

/// Proposition 1 beyond one run: `count` random translations `Δp` uniform in `[−h, h]³` of
/// each undesired equilibrium `ŝ_x`; returns the largest `‖ẽ_N − ê_x‖ / ‖ê_x‖` over all of them.
pub fn proposition1_deviation(
    target: &[Vector3<f64>],
    eqs: &[crate::analysis::Equilibrium],
    count: usize,
    h: f64,
    seed: u64,
) -> Result<f64, LawError> {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut worst: f64 = 0.0;
    for q in eqs {
        let ehat: Vec<Vector3<f64>> = q.features.iter().zip(target).map(|(s, t)| s - t).collect();
        let nhat = ehat.iter().map(|x| x.norm_squared()).sum::<f64>().sqrt();
        for _ in 0..count {
            let dp = Vector3::new(
                rng.gen_range(-h..h),
                rng.gen_range(-h..h),
                rng.gen_range(-h..h),
            );
            let cur: Vec<Vector3<f64>> = q.features.iter().map(|s| s + dp).collect();
            let (_, en) = crate::control::projections(&cur, target)?;
            let d = stacked_distance(&en, &ehat) / nhat.max(f64::MIN_POSITIVE);
            worst = worst.max(d);
        }
    }
    Ok(worst)
}

/// `(dim ker L, dim ker Lᵀ)` of the interaction matrix (6) at `points` (3n×6), from its
/// singular values (a singular value below `1e-9 σ_max` counts as zero).
pub fn kernel_dims(points: &[Vector3<f64>]) -> (usize, usize) {
    let l = interaction_matrix(points);
    let sv = l.clone().svd(false, false).singular_values;
    let smax = sv.iter().copied().fold(0.0, f64::max);
    let rank = sv.iter().filter(|&&x| x > 1e-9 * smax).count();
    (l.ncols() - rank, l.nrows() - rank)
}

/// Whether ‖e‖ has settled: over the last `window` s of the run it changed by less than `tol`
/// (relative to its final value). `None` if the run is shorter than the window.
pub fn settled(samples: &[Sample], window: f64, tol: f64) -> Option<bool> {
    let last = samples.last()?;
    if last.t < window {
        return None;
    }
    let sel: Vec<f64> = samples
        .iter()
        .filter(|s| s.t >= last.t - window)
        .map(|s| s.error_norm)
        .collect();
    let hi = sel.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let lo = sel.iter().copied().fold(f64::INFINITY, f64::min);
    Some((hi - lo) <= tol * last.error_norm.abs().max(f64::MIN_POSITIVE))
}

/// How a vs3d value compares with the paper's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Verdict {
    /// Within the stated tolerance.
    Agrees,
    /// Same qualitative behaviour, numbers outside the tolerance (the scene differs).
    Qualitative,
    /// vs3d's runs contradict the paper's value or claim.
    Differs,
    /// The paper's text or equation is inconsistent (with itself or with exact computation).
    PaperInconsistent,
    /// The `--quick` report's run is too short to decide (the full report decides).
    NotComputed,
}

impl Verdict {
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Agrees => "agrees",
            Verdict::Qualitative => "agrees qualitatively",
            Verdict::Differs => "differs",
            Verdict::PaperInconsistent => "paper inconsistent",
            Verdict::NotComputed => "not computed in quick mode",
        }
    }
}

/// Compare a number: within `rel_tol` of the paper's → agrees; within a factor 3 → qualitative;
/// else differs (or a non-finite value).
pub fn compare(paper: f64, ours: f64, rel_tol: f64) -> Verdict {
    if !(paper.is_finite() && ours.is_finite()) {
        return Verdict::Differs;
    }
    let rel = (ours - paper).abs() / paper.abs().max(f64::MIN_POSITIVE);
    if rel <= rel_tol {
        Verdict::Agrees
    } else if ours != 0.0 && paper != 0.0 && (ours / paper) > 1.0 / 3.0 && (ours / paper) < 3.0 {
        Verdict::Qualitative
    } else {
        Verdict::Differs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::Sample;

    fn target() -> Vec<Vector3<f64>> {
        (0..12)
            .map(|i| {
                let a = i as f64 * 0.7;
                Vector3::new(
                    0.1 * a.cos() + 0.02,
                    0.06 * a.sin() - 0.01,
                    0.5 + 0.03 * (1.3 * a).sin(),
                )
            })
            .collect()
    }

    #[test]
    fn eq28_is_exact_and_eq29_only_for_a_centred_target() {
        let t = target();
        let c = section_ii_c(
            &t,
            &Vector3::new(0.3, -0.2, 0.9),
            1.1,
            &Vector3::new(0.01, 0.02, -0.1),
            0.3,
        )
        .unwrap();
        assert!(c.eq28.rel_error < 1e-9, "{}", c.eq28.rel_error);
        assert!(
            c.eq29.rel_error > 1e-3,
            "(29) should not hold off-centre: {}",
            c.eq29.rel_error
        );
        assert!(c.eq27.rel_error > 1e-3);
        let cc = centroid(&t);
        let centred: Vec<_> = t.iter().map(|s| s - cc).collect();
        let c0 = section_ii_c(
            &centred,
            &Vector3::new(0.3, -0.2, 0.9),
            1.1,
            &Vector3::new(0.01, 0.02, -0.1),
            0.3,
        )
        .unwrap();
        assert!(c0.eq29.rel_error < 1e-9, "{}", c0.eq29.rel_error);
        assert!(c0.eq27.rel_error < 1e-9, "{}", c0.eq27.rel_error);
    }

    #[test]
    fn eq30_is_not_a_rotation_near_pi_but_the_first_order_form_is() {
        let r = Vector3::new(0.0, 0.0, 1.0);
        let th = std::f64::consts::PI - 0.01;
        let rot = *nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), th).matrix();
        assert!((rot - r_tilde_eq30(&r, th)).norm() > 1.4);
        assert!((rot - r_first_order_at_pi(&r, th)).norm() < 1e-4);
    }

    #[test]
    fn eq33_has_the_wrong_sign_about_an_eigen_axis() {
        let t = target();
        let eq = crate::analysis::equilibria(&t).unwrap();
        let axis = Vector3::from(eq[2].axis);
        let c = section_ii_c(
            &t,
            &axis,
            178f64.to_radians(),
            &Vector3::new(0.0, 0.0, -0.12),
            0.2,
        )
        .unwrap();
        assert!(
            c.eq33_sign_of_32.rel_error < 1e-3,
            "{}",
            c.eq33_sign_of_32.rel_error
        );
        assert!(
            (c.eq33.rel_error - 2.0).abs() < 1e-2,
            "{}",
            c.eq33.rel_error
        );
    }

    #[test]
    fn eq32_second_term_vanishes_only_on_an_eigen_axis() {
        let t = target();
        let eq = crate::analysis::equilibria(&t).unwrap();
        let th = 178f64.to_radians();
        let first = 0.2 * (std::f64::consts::PI - th);
        for corrected in [false, true] {
            // On r̂_c: (32) is its first term λ(π − θ) r̂ (hence (33)).
            let axis = Vector3::from(eq[2].axis);
            let w = omega_eq32(&t, &axis, th, 0.2, corrected).unwrap();
            assert!((w - first * axis.normalize()).norm() < 1e-12 * first, "{w}");
        }
        // Off it (r = z, the paper's start): with the first-order R the second term predicts the
        // law's rotation (1.64 °/s, four times the first term); with R̃ of (30) as printed it
        // does not.
        let rot = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), th);
        let p = Vector3::new(0.0, 0.0, -0.12);
        let cur: Vec<Vector3<f64>> = t.iter().map(|s| rot * s + p).collect();
        let w_law = crate::control::law(&cur, &t, 0.2).unwrap().w.norm();
        let wc = omega_eq32(&t, &Vector3::z(), th, 0.2, true).unwrap().norm();
        let wp = omega_eq32(&t, &Vector3::z(), th, 0.2, false)
            .unwrap()
            .norm();
        assert!(w_law > 3.0 * first, "{w_law}");
        assert!((wc - w_law).abs() < 0.01 * w_law, "{wc} vs {w_law}");
        assert!((wp - w_law).abs() > 0.5 * w_law, "{wp} vs {w_law}");
    }

    fn sample(t: f64, v: f64, w: f64) -> Sample {
        Sample {
            t,
            error_norm: 1.0,
            e_i_norm: 0.5,
            e_n_norm: 0.5,
            twist: [v, 0.0, 0.0, 0.0, 0.0, w],
            visible: 3,
            n_features: 3,
            phase: 2,
            state: Default::default(),
            features_added: 0,
        }
    }

    #[test]
    fn slow_interval_needs_a_pick_up() {
        // ‖e‖ falls at rate 1 until t = 2, at rate 0.1 until t = 6, at rate 1 until t = 9.
        let e = |t: f64| {
            if t < 2.0 {
                10.0 - t
            } else if t < 6.0 {
                8.0 - 0.1 * (t - 2.0)
            } else {
                7.6 - (t - 6.0).min(3.0)
            }
        };
        let mut s: Vec<Sample> = (0..100).map(|i| sample(i as f64 * 0.1, 0.0, 0.0)).collect();
        for x in s.iter_mut() {
            x.error_norm = e(x.t);
        }
        let (a, b) = slow_interval(&s, 0.25).unwrap();
        assert!((a - 2.0).abs() < 0.11, "{a}");
        assert!((b - 6.0).abs() < 0.11, "{b}");
        // A plain exponential decay has none.
        for x in s.iter_mut() {
            x.error_norm = (-x.t).exp();
        }
        assert_eq!(slow_interval(&s, 0.25), None);
    }

    #[test]
    fn intervals_jumps_verdicts() {
        assert!((interval_iou((0.0, 2.0), (1.0, 3.0)) - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(interval_iou((0.0, 1.0), (2.0, 3.0)), 0.0);
        let mut s: Vec<Sample> = (0..10).map(|i| sample(i as f64, 0.1, 0.0)).collect();
        s[5].twist[0] = 0.6;
        s[6].twist[0] = 0.4;
        let ((t, j), med) = largest_velocity_jump(&s).unwrap();
        assert_eq!(t, 5.0);
        assert!((j - 0.5).abs() < 1e-12 && med == 0.0);
        assert_eq!(compare(2.0, 2.2, 0.2), Verdict::Agrees);
        assert_eq!(compare(2.0, 4.0, 0.2), Verdict::Qualitative);
        assert_eq!(compare(2.0, 40.0, 0.2), Verdict::Differs);
        assert_eq!(compare(2.0, f64::NAN, 0.2), Verdict::Differs);
    }

    #[test]
    fn slow_twist_interval_needs_both_speeds_small_before_the_rotation_peak() {
        // ‖v‖ 1 until t = 2, 0.1 until t = 6, then 1; ‖ω‖ small until t = 6, peaks at t = 7.
        let mut s: Vec<Sample> = (0..100)
            .map(|i| {
                let t = i as f64 * 0.1;
                let v = if (2.0..6.0).contains(&t) { 0.1 } else { 1.0 };
                let w = if t < 6.0 {
                    0.05
                } else {
                    1.0 - (t - 7.0).abs() * 0.1
                };
                sample(t, v, w)
            })
            .collect();
        let (a, b) = slow_twist_interval(&s, 0.25).unwrap();
        assert!((a - 2.0).abs() < 1e-9 && (b - 6.0).abs() < 1e-9, "{a} {b}");
        // ‖v‖ never small: none, even though ‖ω‖ is.
        for x in s.iter_mut() {
            x.twist[0] = 0.8 + 0.2 * (x.t).sin();
        }
        assert_eq!(slow_twist_interval(&s, 0.25), None);
        let (v0, v1, w0, w1) = speeds_over(&s, 1.0, 2.0).unwrap();
        assert!(v0 >= 0.6 && v1 <= 1.0 && (w0 - 0.05).abs() < 1e-12 && (w1 - 0.05).abs() < 1e-12);
        assert_eq!(speeds_over(&s, 20.0, 30.0), None);
        let ((_, vmax), (tw, wmax)) = peak_speeds(&s).unwrap();
        assert!(vmax <= 1.0 && (tw - 7.0).abs() < 1e-9 && (wmax - 1.0).abs() < 1e-12);
    }

    #[test]
    fn angular_jumps_and_settling() {
        let mut s: Vec<Sample> = (0..10).map(|i| sample(i as f64, 0.1, 0.0)).collect();
        for x in s.iter_mut().skip(4) {
            x.twist[5] = 0.3;
        }
        let ((t, j), _) = largest_twist_jump(&s, true).unwrap();
        assert_eq!(t, 4.0);
        assert!((j - 0.3).abs() < 1e-12);
        // ‖e‖ constant: settled over the last 5 s; a run shorter than the window: unknown.
        assert_eq!(settled(&s, 5.0, 0.01), Some(true));
        s[9].error_norm = 0.5;
        assert_eq!(settled(&s, 5.0, 0.01), Some(false));
        assert_eq!(settled(&s[..3], 5.0, 0.01), None);
    }

    #[test]
    fn proposition1_and_kernels_and_replay() {
        let t = target();
        let eq = crate::analysis::equilibria(&t).unwrap();
        let d = proposition1_deviation(&t, &eq, 50, 0.5, 3).unwrap();
        assert!(d < 1e-9, "{d}");
        // L is 3n×6 of rank 6: ker L = {0}, ker Lᵀ has dimension 3n − 6.
        assert_eq!(kernel_dims(&t), (0, 3 * t.len() - 6));
        // Replaying a geometric run's twists gives its final points and keeps ρ_s.
        let init: Vec<Vector3<f64>> = {
            let rot = crate::geometry::rotation_from_axis_angle(&Vector3::new(0.1, 0.2, 1.0), 0.7)
                .unwrap();
            t.iter()
                .map(|s| rot * s + Vector3::new(0.01, -0.02, 0.03))
                .collect()
        };
        let cfg = crate::sim::SimConfig {
            camera: crate::camera::Intrinsics::d435i(),
            law: crate::control::Law::paper(0.5),
            dt: 1.0 / 30.0,
            duration: 5.0,
            ignore_fov: true,
            fov_guard: false,
            fov_blend_s: 0.0,
            margin_px: 0.0,
            saturation: crate::control::Saturation::new(1.0, 1.5).unwrap(),
            noise: None,
            stop_when_converged: false,
            record_tracks: false,
        };
        let r = crate::sim::run(&cfg, &t, &init).unwrap();
        let pts = replay_points(&init, &r.samples, cfg.dt);
        assert_eq!(pts.len(), r.samples.len());
        // The loop does not move after its last sample: its final points are the replayed
        // points at the last sample.
        let last = pts.last().unwrap();
        assert!(stacked_distance(last, &r.final_points) < 1e-12);
        let rho = sphere_radius(&t);
        for p in &pts {
            assert!((sphere_radius(p) - rho).abs() < 1e-12 * rho.max(1.0));
        }
    }

    #[test]
    fn jerk_of_a_step_and_of_a_ramp() {
        let dt = 0.1;
        let mk = |w: &[f64]| -> Vec<Sample> {
            w.iter()
                .enumerate()
                .map(|(k, &x)| sample(k as f64 * dt, 0.0, x))
                .collect()
        };
        // A step of 1 rad/s: jerk 1/dt² = 100 rad/s³ on each side of it, none on v.
        let step = mk(&[0.0, 0.0, 1.0, 1.0, 1.0]);
        let ((t, j), rms) = twist_jerk(&step, true).unwrap();
        assert!(
            (j - 100.0).abs() < 1e-9 && (t - 0.1).abs() < 1e-12,
            "{t} {j}"
        );
        assert!(
            (rms - (2.0f64 * 100.0 * 100.0 / 3.0).sqrt()).abs() < 1e-9,
            "{rms}"
        );
        assert_eq!(twist_jerk(&step, false).unwrap().0 .1, 0.0);
        // A ramp has no jerk except where it starts and stops.
        let ramp = mk(&[0.0, 0.1, 0.2, 0.3, 0.4]);
        assert!(twist_jerk(&ramp, true).unwrap().0 .1 < 1e-9);
        assert!(twist_jerk(&step[..2], true).is_none());
    }
}
