//! Geometric closed-loop simulation (sampled data): the twist is computed from the current
//! features, held for `dt`, and the camera moves by the exact SE(3) exponential of the body
//! twist, as `vpSimulatorCamera` does. Features that leave the image are lost for good (as a KLT
//! track would be), unless the run ignores the FoV (`ignore_fov`, the idealised setting of
//! Section II).

pub mod basin;
pub mod faults;
#[cfg(feature = "vision")]
pub mod scene_file;
#[cfg(feature = "vision")]
pub mod vision;

use crate::camera::Intrinsics;
use crate::control::{projection_norms, Law, Saturation, Twist};
use crate::features::{validate_points, FeatureError};
use crate::fov::{FovError, FovGuard, RecoveryPlan};
use crate::geometry::{centroid, rotation_from_axis_angle, se3_exp, GeometryError};
use crate::trace::{FeatureTrack, Sample};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Serialize;
use thiserror::Error;

/// A run has converged when ‖e‖ falls to this fraction of ‖e(0)‖ (the `time_to_1pct` criterion).
pub const CONVERGED_FRACTION: f64 = 0.01;

#[derive(Debug, Error)]
pub enum SimError {
    #[error("invalid simulation parameter: {0}")]
    Invalid(String),
    #[error(transparent)]
    Features(#[from] FeatureError),
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    #[error(transparent)]
    Fov(#[from] FovError),
    #[error(transparent)]
    Law(#[from] crate::control::LawError),
    #[error(transparent)]
    Frontend(#[from] crate::frontend::FrontendError),
    #[error(transparent)]
    Step(#[from] crate::step::StepError),
}

/// Which point eq. (11) rotates about when building the initial features.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Pivot {
    /// `s_i = R s*_i + p` — eq. (11) literally: a rotation about the camera centre.
    Camera,
    /// `s_i = s*_Σ + p + R (s*_i − s*_Σ)`: a rotation about the target centroid.
    Centroid,
}

/// Build the initial features from the target and a displacement `(r, θ, p)`.
pub fn displace(
    target: &[Vector3<f64>],
    axis: &Vector3<f64>,
    angle: f64,
    p: &Vector3<f64>,
    pivot: Pivot,
) -> Result<Vec<Vector3<f64>>, GeometryError> {
    let r = rotation_from_axis_angle(axis, angle)?;
    Ok(match pivot {
        Pivot::Camera => target.iter().map(|s| r * s + p).collect(),
        Pivot::Centroid => {
            let c = centroid(target);
            target.iter().map(|s| c + p + r * (s - c)).collect()
        }
    })
}

/// Measurement noise of an RGB-D camera: pixel noise on (u, v) and depth noise on z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Noise {
    /// Standard deviation of the pixel noise (px).
    pub pixel_sigma: f64,
    /// Standard deviation of the depth noise (m).
    pub depth_sigma: f64,
    pub seed: u64,
}

#[derive(Debug, Clone)]
pub struct SimConfig {
    pub camera: Intrinsics,
    /// The law: the paper's `Law::paper(λ)`, or ViSP's other interaction matrices and gains.
    pub law: Law,
    pub dt: f64,
    pub duration: f64,
    /// No image bounds, no feature is ever lost (Section II's setting).
    pub ignore_fov: bool,
    /// Two-phase FoV recovery (Section III-B).
    pub fov_guard: bool,
    /// With `fov_guard`: time constant (s) of the blend from phase 1 into the law
    /// ([`FovGuard::with_blend`]); 0 = the paper's switch in one period.
    pub fov_blend_s: f64,
    /// Margin (px) used by the FoV guard and condition.
    pub margin_px: f64,
    pub saturation: Saturation,
    pub noise: Option<Noise>,
    /// Stop as soon as ‖e‖ ≤ 1% ‖e(0)‖ (used by `basin`).
    pub stop_when_converged: bool,
    /// Keep per-feature pixel tracks (for the image-plane plot).
    pub record_tracks: bool,
}

/// The most control steps (`duration / dt`) a run may have. At the default 30 Hz this is about
/// 3.9 days of simulated time, far beyond any experiment; every step keeps a [`Sample`]
/// (~100 bytes) and the vision loop renders a frame per step, so a run this long already needs
/// ~1 GB for its record. Anything beyond is a unit typo (`--dt` in ms, `--duration 1e300`) and is
/// refused before anything is allocated, instead of overflowing or exhausting memory.
/// Default hold time of the vision loop before giving up (s): long enough for an occluder to
/// pass, short enough that a lost target stops the run.
pub const DEFAULT_REACQUIRE_TIMEOUT_S: f64 = 5.0;

pub const MAX_STEPS: u64 = 10_000_000;

/// The number of control steps of a run (`round(duration / dt)`, at least 1; the loop records
/// `steps + 1` samples): checks that `dt` and `duration` are finite and > 0 and the step count
/// is at most [`MAX_STEPS`]. The one check every loop and CLI front end uses.
pub fn checked_steps(dt: f64, duration: f64) -> Result<usize, SimError> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(SimError::Invalid(format!(
            "dt must be a positive number of seconds, got {}",
            crate::numfmt::Num(dt)
        )));
    }
    if !(duration.is_finite() && duration > 0.0) {
        return Err(SimError::Invalid(format!(
            "duration must be positive, got {}",
            crate::numfmt::Num(duration)
        )));
    }
    let steps = (duration / dt).round().max(1.0);
    // Never NaN here (both finite and > 0); an infinite quotient (a subnormal dt) is caught too.
    if steps > MAX_STEPS as f64 {
        return Err(SimError::Invalid(format!(
            "duration/dt = {steps:.3e} steps is more than the {MAX_STEPS} allowed; increase dt or shorten the duration"
        )));
    }
    // In range [1, MAX_STEPS]: the conversion is exact.
    usize::try_from(steps as u64).map_err(|_| SimError::Invalid("too many steps".into()))
}

impl SimConfig {
    /// The number of control steps, validated ([`checked_steps`]).
    pub fn steps(&self) -> Result<usize, SimError> {
        checked_steps(self.dt, self.duration)
    }

    pub fn validate(&self) -> Result<(), SimError> {
        self.law.gain.check()?;
        self.steps()?;
        if !(self.fov_blend_s.is_finite() && self.fov_blend_s >= 0.0) {
            return Err(SimError::Invalid(format!(
                "the FoV blend time constant must be ≥ 0 s, got {}",
                crate::numfmt::Num(self.fov_blend_s)
            )));
        }
        if !(self.margin_px.is_finite() && self.margin_px >= 0.0) {
            return Err(SimError::Invalid(format!(
                "margin must be ≥ 0 px, got {}",
                crate::numfmt::Num(self.margin_px)
            )));
        }
        if let Some(n) = self.noise {
            if !(n.pixel_sigma >= 0.0
                && n.pixel_sigma.is_finite()
                && n.depth_sigma >= 0.0
                && n.depth_sigma.is_finite())
            {
                return Err(SimError::Invalid(
                    "noise standard deviations must be finite and ≥ 0".into(),
                ));
            }
        }
        Ok(())
    }
}

/// Summary of a run (`summary.json`, `--json`).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// ‖e‖ ended at or below 1% of ‖e(0)‖ and the run was not stopped early for lack of features.
    pub converged: bool,
    /// First t with ‖e‖ ≤ 0.01 ‖e(0)‖; null if never.
    pub time_to_1pct: Option<f64>,
    pub initial_error_norm: f64,
    pub final_error_norm: f64,
    /// The first twist commanded, `[vx, vy, vz, wx, wy, wz]`.
    pub initial_twist: [f64; 6],
    /// Fewest features in the image at any step.
    pub min_visible: usize,
    /// Fewest features in the control law at any step.
    pub min_features: usize,
    /// Times where d²‖e‖/dt² changes sign.
    pub inflection_times: Vec<f64>,
    pub steps: usize,
    pub duration: f64,
    /// Why the loop stopped the camera early, if it did.
    pub stop_reason: Option<String>,
    /// The run covered the whole requested duration (or stopped on convergence when asked).
    pub completed: bool,
    /// FoV recovery: the waypoint plan (null if not needed) and when phase 2 started.
    pub recovery: Option<RecoveryPlan>,
    pub phase2_start: Option<f64>,
    /// Steps at which saturation scaled the twist down.
    pub saturated_steps: usize,
    /// Time spent in each phase of the FoV-guarded controller.
    pub phases: Phases,
}

impl Summary {
    /// Everything the samples already hold is derived from them (time to 1 %, min counts,
    /// phase-2 start, ...); the loop only reports what it alone knows.
    pub fn from_samples(
        samples: &[Sample],
        stop_reason: Option<String>,
        recovery: Option<RecoveryPlan>,
        saturated_steps: usize,
        inflection_times: Vec<f64>,
    ) -> Summary {
        let initial_error_norm = samples.first().map(|s| s.error_norm).unwrap_or(0.0);
        let final_error_norm = samples.last().map(|s| s.error_norm).unwrap_or(0.0);
        let completed = stop_reason.is_none();
        Summary {
            converged: completed
                && !samples.is_empty()
                && final_error_norm <= CONVERGED_FRACTION * initial_error_norm,
            time_to_1pct: samples
                .iter()
                .find(|s| s.error_norm <= CONVERGED_FRACTION * initial_error_norm)
                .map(|s| s.t),
            initial_error_norm,
            final_error_norm,
            initial_twist: samples.first().map(|s| s.twist).unwrap_or([0.0; 6]),
            min_visible: samples.iter().map(|s| s.visible).min().unwrap_or(0),
            min_features: samples.iter().map(|s| s.n_features).min().unwrap_or(0),
            inflection_times,
            steps: samples.len(),
            duration: samples.last().map(|s| s.t).unwrap_or(0.0),
            stop_reason,
            completed,
            recovery,
            phase2_start: samples.iter().find(|s| s.phase == 2).map(|s| s.t),
            saturated_steps,
            phases: Phases::of(samples),
        }
    }
}

/// Steps and time in phase 1 (FoV recovery translation) and phase 2 (the law).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Phases {
    pub phase1_steps: usize,
    pub phase2_steps: usize,
    /// Time (s) of the last phase-1 step; null if phase 1 never ran.
    pub phase1_until: Option<f64>,
}

impl Phases {
    pub fn of(samples: &[Sample]) -> Self {
        let p1: Vec<&Sample> = samples.iter().filter(|s| s.phase == 1).collect();
        Phases {
            phase1_steps: p1.len(),
            phase2_steps: samples.len() - p1.len(),
            phase1_until: p1.last().map(|s| s.t),
        }
    }
}

pub struct SimResult {
    pub samples: Vec<Sample>,
    pub tracks: Vec<FeatureTrack>,
    pub summary: Summary,
    /// True feature positions at the end (camera frame).
    pub final_points: Vec<Vector3<f64>>,
}

/// Run the geometric closed loop from `initial` (true features, camera frame) to `target`.
pub fn run(
    cfg: &SimConfig,
    target: &[Vector3<f64>],
    initial: &[Vector3<f64>],
) -> Result<SimResult, SimError> {
    cfg.validate()?;
    if target.len() != initial.len() {
        return Err(FeatureError::SizeMismatch {
            current: initial.len(),
            target: target.len(),
        }
        .into());
    }
    validate_points("target", target, true)?;
    validate_points("initial", initial, false)?;
    let k = &cfg.camera;
    let n = target.len();
    let steps = cfg.steps()?;
    let mut pts: Vec<Vector3<f64>> = initial.to_vec();
    let mut active = vec![true; n];
    let mut guard = if cfg.fov_guard {
        Some(FovGuard::new(k, initial, target, cfg.margin_px)?.with_blend(cfg.fov_blend_s, cfg.dt))
    } else {
        None
    };
    let recovery = guard.as_ref().and_then(|g| g.plan);
    let mut sensor = Sensor::new(cfg);
    let mut samples = Vec::with_capacity(steps + 1);
    let mut tracks = if cfg.record_tracks {
        initial_tracks(k, target)
    } else {
        Vec::new()
    };
    let mut cur = Vec::with_capacity(n);
    let mut tgt = Vec::with_capacity(n);
    let mut stop_reason = None;
    let mut e0 = None;
    let mut saturated_steps = 0;
    let mut n_active_prev = usize::MAX;
    for step in 0..=steps {
        let t = step as f64 * cfg.dt;
        let visible = update_visibility(cfg, &pts, &mut active);
        sensor.measure(&pts, &active, target, &mut cur, &mut tgt);
        let n_active = cur.len();
        // The set changes only when features are lost (or every step with noise): validate then.
        let valid = if n_active != n_active_prev || cfg.noise.is_some() {
            validate_points("current", &cur, false)
        } else {
            Ok(())
        };
        n_active_prev = n_active;
        if let Err(e) = valid {
            stop_reason = Some(format!("t = {t:.3} s: {e}; camera stopped (zero twist)"));
            push_stop_sample(&mut samples, t, visible, n_active);
            break;
        }
        let (en, ein, enn) = projection_norms(&cur, &tgt)?;
        let converged_now = en <= CONVERGED_FRACTION * *e0.get_or_insert(en);
        // Control.
        let step_twist =
            crate::step::twist(guard.as_mut(), k, &cur, &tgt, &cfg.law, &cfg.saturation)?;
        let (phase, sat) = (step_twist.phase, step_twist.saturated);
        if let Some(reason) = step_twist.stop {
            stop_reason = Some(format!(
                "t = {t:.3} s: {reason}; camera stopped (zero twist)"
            ));
        }
        if sat.scale < 1.0 {
            saturated_steps += 1;
        }
        let tw: Twist = sat.twist;
        samples.push(Sample {
            t,
            error_norm: en,
            e_i_norm: ein,
            e_n_norm: enn,
            twist: tw.to_array(),
            visible,
            n_features: n_active,
            phase,
            state: Default::default(),
            features_added: 0,
        });
        if cfg.record_tracks {
            for (i, p) in pts.iter().enumerate() {
                if let Some((u, v)) = k.project(p) {
                    tracks[i].points.push((u, v, phase));
                }
            }
        }
        if stop_reason.is_some() || (cfg.stop_when_converged && converged_now) || step == steps {
            break;
        }
        // Hold the twist for dt: points move into the new camera frame.
        let new_from_old = se3_exp(&tw.v, &tw.w, cfg.dt).inverse();
        for p in pts.iter_mut() {
            *p = new_from_old.apply(p);
        }
    }
    let inflections = inflection_times(&samples, cfg.noise.is_some(), cfg.dt);
    let summary = Summary::from_samples(
        &samples,
        stop_reason,
        recovery,
        saturated_steps,
        inflections,
    );
    Ok(SimResult {
        samples,
        tracks,
        summary,
        final_points: pts,
    })
}

/// One empty image track per target point, with its target pixel.
fn initial_tracks(k: &Intrinsics, target: &[Vector3<f64>]) -> Vec<FeatureTrack> {
    target
        .iter()
        .enumerate()
        .map(|(i, t)| FeatureTrack {
            id: i as u64,
            points: Vec::new(),
            target: k.project(t),
        })
        .collect()
}

/// Count the points the camera sees; unless FoV is ignored, a point out of view is lost for
/// good. Returns the visible count.
fn update_visibility(cfg: &SimConfig, pts: &[Vector3<f64>], active: &mut [bool]) -> usize {
    let mut visible = 0;
    for (p, a) in pts.iter().zip(active.iter_mut()) {
        let sees = cfg.camera.sees(p, 0.0);
        visible += sees as usize;
        if !cfg.ignore_fov && !sees {
            *a = false;
        }
    }
    visible
}

/// The simulated sensor: exact points, or with `cfg.noise` each active point re-measured from
/// its noisy pixel and depth (one seeded stream: depth, then u, then v, point by point).
struct Sensor<'a> {
    k: &'a Intrinsics,
    rng: ChaCha8Rng,
    px_noise: Option<Normal<f64>>,
    z_noise: Option<Normal<f64>>,
}

impl<'a> Sensor<'a> {
    fn new(cfg: &'a SimConfig) -> Self {
        Sensor {
            k: &cfg.camera,
            rng: ChaCha8Rng::seed_from_u64(cfg.noise.map(|n| n.seed).unwrap_or(0)),
            px_noise: cfg.noise.and_then(|n| Normal::new(0.0, n.pixel_sigma).ok()),
            z_noise: cfg.noise.and_then(|n| Normal::new(0.0, n.depth_sigma).ok()),
        }
    }

    /// The measured active features into `cur`, their targets into `tgt`.
    fn measure(
        &mut self,
        pts: &[Vector3<f64>],
        active: &[bool],
        target: &[Vector3<f64>],
        cur: &mut Vec<Vector3<f64>>,
        tgt: &mut Vec<Vector3<f64>>,
    ) {
        cur.clear();
        tgt.clear();
        for i in (0..pts.len()).filter(|&i| active[i]) {
            let p = pts[i];
            let m = match (self.px_noise, self.z_noise, self.k.project(&p)) {
                (Some(pn), Some(zn), Some((u, v))) => {
                    let z = p.z + zn.sample(&mut self.rng);
                    let (u, v) = (u + pn.sample(&mut self.rng), v + pn.sample(&mut self.rng));
                    self.k.back_project(u, v, z).unwrap_or(p)
                }
                _ => p,
            };
            cur.push(m);
            tgt.push(target[i]);
        }
    }
}

/// The zero-twist sample of a stop on an invalid feature set, with the last finite norms (no
/// NaN in the record); none if the very first step stops.
fn push_stop_sample(samples: &mut Vec<Sample>, t: f64, visible: usize, n_features: usize) {
    let Some(prev) = samples.last().copied() else {
        return;
    };
    samples.push(Sample {
        t,
        error_norm: prev.error_norm,
        e_i_norm: prev.e_i_norm,
        e_n_norm: prev.e_n_norm,
        twist: [0.0; 6],
        visible,
        n_features,
        phase: 2,
        state: Default::default(),
        features_added: 0,
    });
}

/// Times at which the second difference of ‖e(t)‖ changes sign.
///
/// Exact data (`smooth = false`, the noise-free geometric loop): second differences smaller than
/// `1e-13 ‖e(0)‖` are round-off and ignored, as is the tail once ‖e‖ < 10⁻⁴ ‖e(0)‖.
///
/// Measured data (`smooth = true`: noise, or the vision loop): ‖e‖ is smoothed by a centred
/// moving average over ±0.5 s and differenced at that stride; samples within ±1 s of a change
/// in the number of features are skipped (a lost feature makes ‖e‖ jump: that is not
/// curvature), second differences below `10⁻⁶ ‖e(0)‖` or below 3 robust standard deviations
/// of the noise's own second difference (the residual of the smoothing, smoothed and
/// differenced the same way) are ignored, a new sign must hold for
/// 0.5 s before it counts, and the analysis stops at the noise floor (‖e‖ < 1 % ‖e(0)‖). The
/// time reported is where the new sign first appears. Finally sign changes closer than
/// [`INFLECTION_MERGE_S`] are merged ([`merge_inflections`]): tracking noise makes the
/// curvature flip and flip back (pairs such as 7.13/7.17 s), which is no change of concavity.
pub fn inflection_times(samples: &[Sample], smooth: bool, dt: f64) -> Vec<f64> {
    let raw = inflection_candidates(samples, smooth, dt);
    if smooth {
        merge_inflections(&raw, INFLECTION_MERGE_S)
    } else {
        raw
    }
}

/// Window (s) within which the sign changes of measured (smoothed) data are merged.
pub const INFLECTION_MERGE_S: f64 = 1.0;

/// Merge sign changes closer than `window`: consecutive times less than `window` apart form
/// a cluster; a cluster of an even number of sign changes (flip and flip back) is no net
/// change of concavity and is dropped, an odd one is one inflection, reported at its first
/// time. `times` must be sorted.
pub fn merge_inflections(times: &[f64], window: f64) -> Vec<f64> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < times.len() {
        let mut j = i + 1;
        while j < times.len() && times[j] - times[j - 1] < window {
            j += 1;
        }
        if (j - i) % 2 == 1 {
            out.push(times[i]);
        }
        i = j;
    }
    out
}

/// Centred moving average over ±`w` samples (truncated at the ends).
fn moving_average(x: &[f64], w: usize) -> Vec<f64> {
    let n = x.len();
    let mut prefix = vec![0.0; n + 1];
    for i in 0..n {
        prefix[i + 1] = prefix[i] + x[i];
    }
    (0..n)
        .map(|i| {
            let a = i.saturating_sub(w);
            let b = (i + w).min(n - 1);
            (prefix[b + 1] - prefix[a]) / (b - a + 1) as f64
        })
        .collect()
}

/// The sign changes of [`inflection_times`] before merging.
fn inflection_candidates(samples: &[Sample], smooth: bool, dt: f64) -> Vec<f64> {
    let n = samples.len();
    if n < 3 {
        return Vec::new();
    }
    let raw: Vec<f64> = samples.iter().map(|s| s.error_norm).collect();
    let e0 = raw[0].abs().max(f64::MIN_POSITIVE);
    let (w, eps, persist) = if smooth {
        (
            ((0.5 / dt).round() as usize).max(1),
            1e-6 * e0,
            ((0.5 / dt).round() as usize).max(1),
        )
    } else {
        (1, 1e-13 * e0, 1)
    };
    let mut eps = eps;
    let e: Vec<f64> = if smooth {
        let e = moving_average(&raw, w);
        // The noise's own curvature: the residual raw − e, smoothed and differenced the same
        // way; a second difference must exceed 3 of its robust standard deviations
        // (1.4826 · median absolute value) to have a sign.
        let resid: Vec<f64> = raw.iter().zip(&e).map(|(r, s)| r - s).collect();
        let rs = moving_average(&resid, w);
        let mut d2: Vec<f64> = (w..n.saturating_sub(w))
            .map(|i| (rs[i + w] - 2.0 * rs[i] + rs[i - w]).abs())
            .filter(|x| x.is_finite())
            .collect();
        if !d2.is_empty() {
            let mid = d2.len() / 2;
            d2.select_nth_unstable_by(mid, f64::total_cmp);
            eps = eps.max(3.0 * 1.4826 * d2[mid]);
        }
        e
    } else {
        raw
    };
    // Indices near a change in the feature count.
    let mut near_change = vec![false; n];
    if smooth {
        for i in 1..n {
            if samples[i].n_features != samples[i - 1].n_features {
                for flag in near_change
                    .iter_mut()
                    .take((i + 2 * w + 1).min(n))
                    .skip(i.saturating_sub(2 * w))
                {
                    *flag = true;
                }
            }
        }
    }
    let mut out = Vec::new();
    let mut last_sign = 0i8;
    let mut candidate: Option<(i8, usize, usize)> = None; // (sign, first index, run length)
                                                          // Smoothed: start where the averaging window is whole, stop at the noise floor (1 % ‖e(0)‖).
    let (start, floor) = if smooth { (2 * w, 1e-2) } else { (w, 1e-4) };
    for i in start..n.saturating_sub(2 * w - w) {
        if i + w >= n {
            break;
        }
        if e[i] < floor * e0 {
            break;
        }
        if near_change[i] {
            candidate = None;
            continue;
        }
        let d2 = e[i + w] - 2.0 * e[i] + e[i - w];
        if d2.abs() <= eps {
            continue;
        }
        let s = if d2 > 0.0 { 1 } else { -1 };
        if last_sign == 0 {
            last_sign = s;
            continue;
        }
        if s == last_sign {
            candidate = None;
            continue;
        }
        let c = match candidate {
            Some((cs, first, len)) if cs == s => (s, first, len + 1),
            _ => (s, i, 1),
        };
        if c.2 >= persist {
            out.push(samples[c.1].t);
            last_sign = s;
            candidate = None;
        } else {
            candidate = Some(c);
        }
    }
    out
}

#[cfg(test)]
pub(crate) mod tests;
