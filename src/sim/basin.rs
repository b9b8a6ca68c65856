//! Monte-Carlo basin of attraction (Proposition 3 checked numerically): random initial
//! displacements `(r, θ, p)` with `r` uniform on the sphere, `θ` uniform in a range and `p`
//! uniform in a box; each start is simulated until ‖e‖ ≤ 1% ‖e(0)‖ or the duration runs out.

use super::{displace, run, Pivot, SimConfig, SimError};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

/// The most starts one `run_basin` takes: every start's record is kept for the statistics
/// (≈ 130 B each, twice while the worst are sorted), so 10⁶ starts hold ≈ 260 MB and take
/// ≈ 10 min on 2 cores at λ = 0.2; more is split over seeds.
pub const MAX_TRIALS: usize = 1_000_000;

#[derive(Debug, Clone)]
pub struct BasinConfig {
    pub trials: usize,
    pub seed: u64,
    /// Angle range (radians), sampled uniformly.
    pub angle_min: f64,
    pub angle_max: f64,
    /// Half-widths of the translation box (m), sampled uniformly in `[-h, h]` per axis.
    pub translation_box: [f64; 3],
    pub pivot: Pivot,
    pub sim: SimConfig,
    /// How many of the worst starts to report.
    pub worst: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct Trial {
    pub index: usize,
    pub axis: [f64; 3],
    pub angle_deg: f64,
    pub translation: [f64; 3],
    pub converged: bool,
    pub time_to_1pct: Option<f64>,
    pub initial_error_norm: f64,
    pub final_error_norm: f64,
    pub stop_reason: Option<String>,
}

#[derive(Debug, Clone, Serialize)]
pub struct TimeStats {
    pub median: Option<f64>,
    pub p95: Option<f64>,
    pub max: Option<f64>,
    pub min: Option<f64>,
    pub mean: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct BasinResult {
    pub trials: usize,
    pub converged: usize,
    pub converged_fraction: f64,
    pub time_to_1pct: TimeStats,
    /// Histogram of convergence times: `(bin start s, count)`, 20 bins.
    pub histogram: Vec<(f64, usize)>,
    /// Non-converged starts first, then the slowest.
    pub worst: Vec<Trial>,
    pub seed: u64,
}

/// The `index`-th random start, independent of thread scheduling.
pub fn sample_start(cfg: &BasinConfig, index: usize) -> (Vector3<f64>, f64, Vector3<f64>) {
    let mut rng =
        ChaCha8Rng::seed_from_u64(cfg.seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let axis = loop {
        let v = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let n: f64 = v.norm();
        if n > 1e-3 && n <= 1.0 {
            break v / n; // rejection sampling: uniform on the sphere
        }
    };
    let angle = if cfg.angle_max > cfg.angle_min {
        rng.gen_range(cfg.angle_min..cfg.angle_max)
    } else {
        cfg.angle_min
    };
    let h = cfg.translation_box;
    let mut u = |h: f64| if h > 0.0 { rng.gen_range(-h..h) } else { 0.0 };
    let p = Vector3::new(u(h[0]), u(h[1]), u(h[2]));
    (axis, angle, p)
}

fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    Some(sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64))
}

/// The error for more than [`MAX_TRIALS`] starts.
pub fn too_many_trials(trials: usize) -> String {
    format!(
        "--trials {trials} is more than {MAX_TRIALS}, the most one run keeps in memory (each start's record is kept for the statistics); run several seeds (--seed) of at most {MAX_TRIALS} trials instead"
    )
}

/// Run the Monte-Carlo in parallel on all cores; `tick` is called once per finished trial.
pub fn run_basin(
    cfg: &BasinConfig,
    target: &[Vector3<f64>],
    tick: &(dyn Fn() + Sync),
) -> Result<BasinResult, SimError> {
    if cfg.trials == 0 {
        return Err(SimError::Invalid("--trials must be at least 1".into()));
    }
    if cfg.trials > MAX_TRIALS {
        return Err(SimError::Invalid(too_many_trials(cfg.trials)));
    }
    if !(cfg.angle_min.is_finite()
        && cfg.angle_max.is_finite()
        && cfg.angle_min >= 0.0
        && cfg.angle_max <= std::f64::consts::PI + 1e-12
        && cfg.angle_min <= cfg.angle_max)
    {
        return Err(SimError::Invalid(
            "angle range must satisfy 0 ≤ min ≤ max ≤ 180°".into(),
        ));
    }
    if !cfg
        .translation_box
        .iter()
        .all(|h| h.is_finite() && *h >= 0.0)
    {
        return Err(SimError::Invalid(
            "translation box half-widths must be finite and ≥ 0".into(),
        ));
    }
    cfg.sim.validate()?;
    let mut sim = cfg.sim.clone();
    sim.stop_when_converged = true;
    sim.record_tracks = false;
    let results: Result<Vec<Trial>, SimError> = (0..cfg.trials)
        .into_par_iter()
        .map(|i| {
            let (axis, angle, p) = sample_start(cfg, i);
            let init = displace(target, &axis, angle, &p, cfg.pivot)?;
            let r = run(&sim, target, &init);
            tick();
            let r = r?;
            Ok(Trial {
                index: i,
                axis: [axis.x, axis.y, axis.z],
                angle_deg: angle.to_degrees(),
                translation: [p.x, p.y, p.z],
                converged: r.summary.converged,
                time_to_1pct: r.summary.time_to_1pct,
                initial_error_norm: r.summary.initial_error_norm,
                final_error_norm: r.summary.final_error_norm,
                stop_reason: r.summary.stop_reason,
            })
        })
        .collect();
    let trials = results?;
    let converged = trials.iter().filter(|t| t.converged).count();
    let mut times: Vec<f64> = trials.iter().filter_map(|t| t.time_to_1pct).collect();
    times.sort_by(f64::total_cmp);
    let mean = if times.is_empty() {
        None
    } else {
        Some(times.iter().sum::<f64>() / times.len() as f64)
    };
    let mut histogram = Vec::new();
    if let (Some(&lo), Some(&hi)) = (times.first(), times.last()) {
        let bins = 20usize;
        let w = ((hi - lo) / bins as f64).max(1e-9);
        let mut counts = vec![0usize; bins];
        for t in &times {
            counts[(((t - lo) / w) as usize).min(bins - 1)] += 1;
        }
        histogram = counts
            .into_iter()
            .enumerate()
            .map(|(i, c)| (lo + w * i as f64, c))
            .collect();
    }
    let mut worst = trials.clone();
    worst.sort_by(|a, b| match (a.time_to_1pct, b.time_to_1pct) {
        (None, None) => b.final_error_norm.total_cmp(&a.final_error_norm),
        (None, Some(_)) => std::cmp::Ordering::Less,
        (Some(_), None) => std::cmp::Ordering::Greater,
        (Some(x), Some(y)) => y.total_cmp(&x),
    });
    worst.truncate(cfg.worst);
    Ok(BasinResult {
        trials: trials.len(),
        converged,
        converged_fraction: converged as f64 / trials.len() as f64,
        time_to_1pct: TimeStats {
            median: quantile(&times, 0.5),
            p95: quantile(&times, 0.95),
            max: times.last().copied(),
            min: times.first().copied(),
            mean,
        },
        histogram,
        worst,
        seed: cfg.seed,
    })
}
