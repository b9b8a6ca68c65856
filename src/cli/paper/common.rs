//! Helpers the figure groups share: the bundled target, charts of ‖e‖, the swept region of
//! Section III-A and small measurements on samples.

use nalgebra::Vector3;
use vs3d::analysis::paper::speeds;
use vs3d::analysis::{rigid_cloud, Equilibrium};
use vs3d::camera::Intrinsics;
use vs3d::fov::{self, PixelEllipse};
use vs3d::report::plots::{self, Chart, Series, SeriesStyle};
use vs3d::trace::{FeatureTrack, Sample};

/// Fraction of the speed peaks defining the slow-motion interval
/// ([`vs3d::analysis::paper::slow_interval`]).
pub const SLOW_FRAC: f64 = 0.25;

pub fn target37() -> anyhow::Result<Vec<Vector3<f64>>> {
    super::super::args::load_target(&None)
}

pub fn eq_lines(eqs: &[Equilibrium; 3]) -> Vec<(String, f64)> {
    eqs.iter()
        .map(|e| (format!("ρ{}", e.name), e.error_norm))
        .collect()
}

/// The cloud of Fig. 1 for `target`, translation box half-width `h`, clipped to the part of
/// the plane the trajectories use (so they stay readable), as in `simulate`'s plot.
pub fn clipped_cloud(
    target: &[Vector3<f64>],
    h: f64,
    count: usize,
    seed: u64,
    runs: &[&[Sample]],
    eqs: &[Equilibrium; 3],
) -> Vec<(f64, f64)> {
    let ei = runs
        .iter()
        .flat_map(|r| r.iter())
        .map(|s| s.e_i_norm)
        .filter(|x| x.is_finite())
        .fold(0.0, f64::max);
    let en = runs
        .iter()
        .flat_map(|r| r.iter())
        .map(|s| s.e_n_norm)
        .filter(|x| x.is_finite())
        .chain(eqs.iter().map(|e| e.error_norm))
        .fold(0.0, f64::max);
    rigid_cloud(target, count, h, seed)
        .into_iter()
        .filter(|(n, i)| *i <= 2.5 * ei && *n <= 1.1 * en)
        .collect()
}

/// `(t, ‖e‖/‖e(0)‖)`.
pub fn normalised(samples: &[Sample]) -> Vec<(f64, f64)> {
    let e0 = samples
        .first()
        .map(|s| s.error_norm)
        .unwrap_or(1.0)
        .max(f64::MIN_POSITIVE);
    samples
        .iter()
        .filter(|s| s.error_norm.is_finite())
        .map(|s| (s.t, s.error_norm / e0))
        .collect()
}

/// The points of `normalised` at the given times (nearest sample).
pub fn at_times(samples: &[Sample], ts: &[f64]) -> Vec<(f64, f64)> {
    let n = normalised(samples);
    ts.iter()
        .filter_map(|t| {
            n.iter()
                .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
                .copied()
        })
        .collect()
}

/// ‖e‖/‖e(0)‖ of several runs against time, inflection points as markers of the same colour.
pub fn error_chart(
    path: &std::path::Path,
    title: &str,
    runs: &[(String, &[Sample], &[f64])],
) -> anyhow::Result<()> {
    let mut series = Vec::new();
    for (i, (label, s, infl)) in runs.iter().enumerate() {
        series.push(Series {
            label: label.clone(),
            points: normalised(s),
            style: SeriesStyle::Line(2),
            colour: i,
        });
        series.push(Series {
            label: String::new(),
            points: at_times(s, infl),
            style: SeriesStyle::Markers,
            colour: i,
        });
    }
    series.push(Series {
        label: "inflection points, in each run's colour (d²‖e‖/dt² changes sign)".into(),
        points: Vec::new(),
        style: SeriesStyle::Markers,
        colour: 0,
    });
    plots::xy_chart(
        path,
        &Chart {
            title: title.into(),
            x_desc: "t (s)".into(),
            y_desc: "‖e(t)‖ / ‖e(0)‖".into(),
            series,
            log_y: false,
            vlines: Vec::new(),
            size: (1100, 700),
        },
    )?;
    Ok(())
}

pub fn speed0(s: &[Sample]) -> (f64, f64) {
    s.first().map(speeds).unwrap_or((f64::NAN, f64::NAN))
}

/// Largest-magnitude slope of ‖e‖ and the slope at `t`: `|ė(t)| / max|ė|`, the depth of the
/// plateau at an inflection point (small = a visible flat stretch).
pub fn flex_depth(samples: &[Sample], t: f64) -> f64 {
    let n = samples.len();
    if n < 3 {
        return f64::NAN;
    }
    let slope: Vec<(f64, f64)> = (1..n - 1)
        .map(|i| {
            (
                samples[i].t,
                ((samples[i + 1].error_norm - samples[i - 1].error_norm)
                    / (samples[i + 1].t - samples[i - 1].t))
                    .abs(),
            )
        })
        .collect();
    let max = slope.iter().map(|s| s.1).fold(0.0, f64::max);
    let at = slope
        .iter()
        .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
        .map(|s| s.1)
        .unwrap_or(f64::NAN);
    at / max
}

pub fn write_points(path: &std::path::Path, pts: &[Vector3<f64>]) -> anyhow::Result<()> {
    let v: Vec<[f64; 3]> = pts.iter().map(|p| [p.x, p.y, p.z]).collect();
    vs3d::report::write_json(path, &serde_json::json!({ "points": v }))?;
    Ok(())
}

pub fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.normalize().dot(&b.normalize()).abs().min(1.0))
        .acos()
        .to_degrees()
}

// ------------------------------------------------------------------------------------------
pub fn kept_t1(s: &[Sample]) -> Option<f64> {
    let e0 = s.first()?.error_norm;
    s.iter().find(|x| x.error_norm <= 0.01 * e0).map(|x| x.t)
}

pub fn round3(a: &[f64; 3]) -> [f64; 3] {
    a.map(|x| (x * 1000.0).round() / 1000.0)
}

/// Fraction of the track points inside the union of the swept ellipses.
pub fn inside_swept(tracks: &[FeatureTrack], swept: &[PixelEllipse]) -> f64 {
    let (mut n, mut inside) = (0usize, 0usize);
    for t in tracks {
        for &(u, v, _) in &t.points {
            n += 1;
            if swept
                .iter()
                .any(|e| ((u - e.u) / e.ru).powi(2) + ((v - e.v) / e.rv).powi(2) <= 1.0 + 1e-9)
            {
                inside += 1;
            }
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        inside as f64 / n as f64
    }
}

/// Fraction of the image (pixel centres on a 4 px grid) inside the union of the ellipses.
pub fn coverage(k: &Intrinsics, swept: &[PixelEllipse]) -> f64 {
    let (mut n, mut inside) = (0usize, 0usize);
    for j in (0..k.height).step_by(4) {
        for i in (0..k.width).step_by(4) {
            let (u, v) = (i as f64 + 0.5, j as f64 + 0.5);
            n += 1;
            if swept
                .iter()
                .any(|e| ((u - e.u) / e.ru).powi(2) + ((v - e.v) / e.rv).powi(2) <= 1.0)
            {
                inside += 1;
            }
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        inside as f64 / n as f64
    }
}

/// Tracks with a point within `px` of the image border or outside it.
pub fn reaching_border(k: &Intrinsics, tracks: &[FeatureTrack], px: f64) -> usize {
    tracks
        .iter()
        .filter(|t| t.points.iter().any(|&(u, v, _)| !k.in_image(u, v, px)))
        .count()
}

pub fn swept_of(
    k: &Intrinsics,
    initial: &[Vector3<f64>],
    target: &[Vector3<f64>],
) -> (fov::FovReport, Vec<PixelEllipse>) {
    let rep = fov::analyse(k, initial, target, 0.0);
    let c0 = vs3d::geometry::centroid(initial);
    let ct = vs3d::geometry::centroid(target);
    let swept: Vec<_> = fov::swept_region(k, &c0, &ct, rep.radius, 60)
        .into_iter()
        .flatten()
        .collect();
    (rep, swept)
}
pub fn sci(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1e}")
    } else {
        "—".into()
    }
}

/// The closest approach of any tracked feature to the image border (px; negative = outside).
pub fn closest_to_border(k: &Intrinsics, tracks: &[FeatureTrack]) -> f64 {
    tracks
        .iter()
        .flat_map(|t| t.points.iter())
        .map(|&(u, v, _)| u.min(v).min(k.width as f64 - u).min(k.height as f64 - v))
        .fold(f64::INFINITY, f64::min)
}

/// A bundled scene `datasets/scenes/NAME`: relative to the repository root when run from it
/// (the printed command then runs as printed there), else absolute.
pub fn bundled_scene(name: &str) -> String {
    let rel = format!("datasets/scenes/{name}");
    if std::path::Path::new(&rel).exists() {
        rel
    } else {
        format!("{}/{rel}", env!("CARGO_MANIFEST_DIR"))
    }
}

/// The time of the first sample that satisfies `pred`.
pub fn first_time(samples: &[Sample], pred: impl Fn(&Sample) -> bool) -> Option<f64> {
    samples.iter().find(|s| pred(s)).map(|s| s.t)
}
