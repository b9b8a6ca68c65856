//! The report's stages, one per figure or claim: each runs its commands (through [`Ctx`]),
//! draws its figures, appends its section and its table rows.

use super::text::{converges, count, num, one_percent_at, opt, row, times};
use super::{Ctx, Stage};
use anyhow::Context;
use nalgebra::Vector3;
use std::collections::BTreeMap;
use vs3d::analysis::paper::{
    compare, interval_iou, kernel_dims, largest_twist_jump, peak_speeds, proposition1_deviation,
    replay_points, section_ii_c, settled, slow_interval, slow_twist_interval, speeds, speeds_over,
    sphere_radius, stacked_distance, Verdict,
};
use vs3d::analysis::{equilibria, rigid_cloud, Equilibrium};
use vs3d::camera::Intrinsics;
use vs3d::fov::{self, PixelEllipse};
use vs3d::report::plots::{self, Chart, Series, SeriesStyle};
use vs3d::trace::{FeatureTrack, Sample};

/// Fraction of the speed peaks defining the slow-motion interval
/// ([`vs3d::analysis::paper::slow_interval`]).
const SLOW_FRAC: f64 = 0.25;
const LAMBDA: &str = "0.2";

pub(super) fn stages() -> Vec<Stage> {
    vec![
        ("Fig. 1: rigid-displacement cloud", fig1),
        ("Fig. 3: 178° geometric and vision", fig3),
        ("Fig. 4: 170°, 160°, 180°, 122°", fig4),
        ("Fig. 6: image plane, swept region", fig6),
        ("Figs. 7–9: FoV violation and recovery", fig7),
        ("Proposition 3: basin Monte-Carlo", prop3),
        ("Eqs. (13), (27)–(33)", equations),
        (
            "Claims: Lemma 1, Props. 1–2, Section III-A, two slips",
            claims,
        ),
        ("Beyond: D435i noise, re-acquisition", beyond_noise),
        ("Beyond: λ·dt sweep", lambda_sweep),
    ]
}

fn target37() -> anyhow::Result<Vec<Vector3<f64>>> {
    super::super::args::load_target(&None)
}

fn eq_lines(eqs: &[Equilibrium; 3]) -> Vec<(String, f64)> {
    eqs.iter()
        .map(|e| (format!("ρ{}", e.name), e.error_norm))
        .collect()
}

/// The cloud of Fig. 1 for `target`, translation box half-width `h`, clipped to the part of
/// the plane the trajectories use (so they stay readable), as in `simulate`'s plot.
fn clipped_cloud(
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
fn normalised(samples: &[Sample]) -> Vec<(f64, f64)> {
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
fn at_times(samples: &[Sample], ts: &[f64]) -> Vec<(f64, f64)> {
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
fn error_chart(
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

fn speed0(s: &[Sample]) -> (f64, f64) {
    s.first().map(speeds).unwrap_or((f64::NAN, f64::NAN))
}

/// Largest-magnitude slope of ‖e‖ and the slope at `t`: `|ė(t)| / max|ė|`, the depth of the
/// plateau at an inflection point (small = a visible flat stretch).
fn flex_depth(samples: &[Sample], t: f64) -> f64 {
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

fn write_points(path: &std::path::Path, pts: &[Vector3<f64>]) -> anyhow::Result<()> {
    let v: Vec<[f64; 3]> = pts.iter().map(|p| [p.x, p.y, p.z]).collect();
    vs3d::report::write_json(path, &serde_json::json!({ "points": v }))?;
    Ok(())
}

fn axis_arg(a: &[f64; 3]) -> String {
    format!("--axis={},{},{}", a[0], a[1], a[2])
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.normalize().dot(&b.normalize()).abs().min(1.0))
        .acos()
        .to_degrees()
}

// ------------------------------------------------------------------------------------------

fn fig1(ctx: &mut Ctx) -> anyhow::Result<()> {
    let t = target37()?;
    let eqs = equilibria(&t)?;
    let cloud = rigid_cloud(&t, ctx.budget.cloud, 0.5, ctx.seed);
    plots::projection_plane_multi(
        &ctx.out.join("fig1_projection_plane.png"),
        &[],
        &eq_lines(&eqs),
        &cloud,
        &format!(
            "Fig. 1: (‖e_N‖, ‖e_I‖) of {} random rigid displacements",
            cloud.len()
        ),
    )?;
    let min_ei = cloud.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
    ctx.push("## Fig. 1 — the plane (‖e_N‖, ‖e_I‖)\n");
    ctx.push(&format!(
        "{} random rigid displacements of the 37-feature target (axis uniform on the sphere, θ uniform in [−π, π], p uniform in the unit cube [−0.5, 0.5]³ m, seed {}), each mapped to (‖e_N‖, ‖e_I‖) with e_I = L L⁺ e at the displaced features. The grey points are the reachable part of the plane; the blank regions (the paper's red areas) are never generated. The dashed lines are ρ_a, ρ_b, ρ_c at ‖ê_x‖ = {} m (eigenvalues of M̂ in eq. (15): {}). Smallest ‖e_I‖ generated: {} m — the cloud reaches the horizontal axis only at the equilibria, as Lemma 1 and Proposition 1 imply. In-process: `vs3d::analysis::rigid_cloud(target, {}, 0.5, {})`.\n",
        cloud.len(),
        ctx.seed,
        eqs.iter().map(|e| num(e.error_norm, 3)).collect::<Vec<_>>().join(", "),
        eqs.iter().map(|e| format!("{:.2e}", e.eigenvalue)).collect::<Vec<_>>().join(", "),
        num(min_ei, 4),
        ctx.budget.cloud,
        ctx.seed
    ));
    ctx.figure("fig1_projection_plane.png", "Fig. 1: the (‖e_N‖, ‖e_I‖) plane, random rigid displacements (grey) and the equilibrium lines ρ_a, ρ_b, ρ_c");
    // The region near ‖e_I‖ = 0, where the boundaries touch the axes: small translations
    // (|p_k| ≤ 2 cm), the same rotations, the plane clipped to ‖e_I‖ ≤ 1.2 m.
    let (h_near, ei_cap) = (0.02, 1.2);
    let n_near = 3 * ctx.budget.cloud;
    let near: Vec<(f64, f64)> = rigid_cloud(&t, n_near, h_near, ctx.seed)
        .into_iter()
        .filter(|c| c.1 <= ei_cap)
        .collect();
    plots::projection_plane_multi(
        &ctx.out.join("fig1_near_axis.png"),
        &[],
        &eq_lines(&eqs),
        &near,
        &format!(
            "Fig. 1 near ‖e_I‖ = 0: {} displacements with |p_k| ≤ {} m, ‖e_I‖ ≤ {ei_cap} m",
            near.len(),
            h_near
        ),
    )?;
    let near_min = near.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
    // Closest approach of the cloud to the horizontal axis away from e = 0 and from the ρ lines.
    let gap = near
        .iter()
        .filter(|c| c.0 > 0.1 && eqs.iter().all(|e| (c.0 - e.error_norm).abs() > 0.05))
        .map(|c| c.1)
        .fold(f64::INFINITY, f64::min);
    let near_rho = near
        .iter()
        .filter(|c| eqs.iter().any(|e| (c.0 - e.error_norm).abs() <= 0.05))
        .map(|c| c.1)
        .fold(f64::INFINITY, f64::min);
    ctx.push(&format!(
        "\nThe plane above is dominated by the translations (‖e_I‖ ≥ {} m): the region near ‖e_I‖ = 0, where the paper's tangency claims live, is empty there. The second plot uses translations |p_k| ≤ {h_near} m ({} of {} displacements have ‖e_I‖ ≤ {ei_cap} m, smallest {} m). Near the origin the boundary of the reachable region is tangent to the ‖e_I‖ axis (‖e_N‖ is second order in the displacement, Lemma 1). Away from the origin and the ρ lines (‖e_N‖ > 0.1 m, more than 0.05 m from every line) the smallest ‖e_I‖ is {} m; within 0.05 m of a ρ line it is {} m — only θ ≈ π about an eigen-axis gets there, so random sampling reaches the lines only sparsely. In-process: `vs3d::analysis::rigid_cloud(target, {}, {h_near}, {})`.\n",
        num(min_ei, 3), near.len(), n_near, num(near_min, 4), num(gap, 3), num(near_rho, 3), n_near, ctx.seed
    ));
    ctx.figure(
        "fig1_near_axis.png",
        "Fig. 1, the region near ‖e_I‖ = 0: small translations; the boundary is tangent to the ‖e_I‖ axis at the origin",
    );
    Ok(())
}

/// Samples kept for later stages.
struct Kept {
    samples: Vec<Sample>,
    inflections: Vec<f64>,
}

thread_local! {
    static KEPT: std::cell::RefCell<BTreeMap<String, Kept>> = const { std::cell::RefCell::new(BTreeMap::new()) };
}

fn keep(name: &str, samples: &[Sample], inflections: &[f64]) {
    KEPT.with(|k| {
        k.borrow_mut().insert(
            name.into(),
            Kept {
                samples: samples.to_vec(),
                inflections: inflections.to_vec(),
            },
        )
    });
}

/// A geometric run kept for the claims checked after the figures: initial and target points,
/// samples, dt.
#[derive(Clone)]
struct Geom {
    initial: Vec<Vector3<f64>>,
    samples: Vec<Sample>,
    dt: f64,
    summary: vs3d::sim::Summary,
}

thread_local! {
    static GEOM: std::cell::RefCell<BTreeMap<String, Geom>> = const { std::cell::RefCell::new(BTreeMap::new()) };
}

fn keep_geom(name: &str, r: &super::super::simulate::GeometryRun) {
    let dt = r.summary["dt"].as_f64().unwrap_or(1.0 / 30.0);
    GEOM.with(|g| {
        g.borrow_mut().insert(
            name.into(),
            Geom {
                initial: r.initial.clone(),
                samples: r.result.samples.clone(),
                dt,
                summary: r.result.summary.clone(),
            },
        )
    });
}

fn kept_geom(name: &str) -> anyhow::Result<Geom> {
    GEOM.with(|g| g.borrow().get(name).cloned())
        .with_context(|| format!("internal: run {name} was not kept"))
}

thread_local! {
    static POSE: std::cell::RefCell<BTreeMap<String, (f64, f64)>> = const { std::cell::RefCell::new(BTreeMap::new()) };
}

/// Keep a vision run's final pose error (deg, m).
fn keep_pose(name: &str, s: &vs3d::sim::vision::VisionSummary) {
    POSE.with(|p| {
        p.borrow_mut()
            .insert(name.into(), (s.final_pose_error_deg, s.final_pose_error_m))
    });
}

/// A vision run's matched (initial, target) points.
type PointPair = (Vec<Vector3<f64>>, Vec<Vector3<f64>>);

thread_local! {
    static POINTS: std::cell::RefCell<BTreeMap<String, PointPair>> = const { std::cell::RefCell::new(BTreeMap::new()) };
}

/// Keep a vision run's matched (initial, target) points.
fn keep_points(name: &str, initial: &[Vector3<f64>], target: &[Vector3<f64>]) {
    POINTS.with(|p| {
        p.borrow_mut()
            .insert(name.into(), (initial.to_vec(), target.to_vec()))
    });
}

fn kept_points(name: &str) -> PointPair {
    POINTS
        .with(|p| p.borrow().get(name).cloned())
        .unwrap_or_default()
}

fn kept_pose(name: &str) -> (f64, f64) {
    POSE.with(|p| p.borrow().get(name).copied())
        .unwrap_or((f64::NAN, f64::NAN))
}

fn kept(name: &str) -> Option<(Vec<Sample>, Vec<f64>)> {
    KEPT.with(|k| {
        k.borrow()
            .get(name)
            .map(|k| (k.samples.clone(), k.inflections.clone()))
    })
}

fn fig3(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Fig. 3";
    let start = [
        "--axis",
        "0,0,1",
        "--angle",
        "178",
        "--translation=0,0,-0.12",
        "--lambda",
        LAMBDA,
    ];
    let mut a = start.to_vec();
    a.extend(["--duration", "60"]);
    let g = ctx.geometry(fig, "fig3-geometry", &a)?;
    let t37 = &g.target;
    let eqs = equilibria(t37)?;
    let rc = Vector3::from(eqs[2].axis);
    let ax_c = axis_arg(&eqs[2].axis);
    let ge = ctx.geometry(
        fig,
        "fig3-geometry-eigen-axis",
        &[
            &ax_c,
            "--angle",
            "178",
            "--translation=0,0,-0.12",
            "--pivot",
            "centroid",
            "--lambda",
            LAMBDA,
            "--duration",
            "60",
        ],
    )?;
    let gs = &g.result.summary;
    keep("178", &g.result.samples, &gs.inflection_times);
    keep_geom("178", &g);

    let vd = format!("{}", ctx.budget.vision_fig3);
    let mut va = start.to_vec();
    va.extend(["--duration", &vd, "--no-reacquire", "--keyframes", "3"]);
    let (v, _) = vision_run(ctx, fig, "fig3-vision", &va)?;
    // The simulation "initialised with the same e(0)": the vision run's matched points, which
    // `simulate` (vision mode) writes into its --out.
    let tp = ctx.path("runs/fig3-vision/target_points.json");
    let ip = ctx.path("runs/fig3-vision/initial_points.json");
    let gv = ctx.geometry(
        fig,
        "fig3-geometry-from-vision-e0",
        &[
            "--target",
            &tp,
            "--initial",
            &ip,
            "--lambda",
            LAMBDA,
            "--duration",
            "60",
        ],
    )?;
    let vs = &v.summary.base;
    keep("178-vision", &v.samples, &vs.inflection_times);
    keep_pose("178-vision", &v.summary);
    keep_points("178-vision", &v.initial_points, &v.target_points);

    // Figures.
    let veqs = equilibria(&v.target_points)?;
    let runs: Vec<(String, &[Sample])> = vec![
        (
            format!(
                "vision in the loop ({} features, {} s)",
                v.target_points.len(),
                ctx.budget.vision_fig3
            ),
            &v.samples,
        ),
        (
            "geometric simulation from the same e(0)".into(),
            &gv.result.samples,
        ),
    ];
    let cloud = clipped_cloud(
        &v.target_points,
        0.18,
        20000,
        ctx.seed,
        &[&v.samples, &gv.result.samples],
        &veqs,
    );
    plots::projection_plane_multi(
        &ctx.out.join("fig3_projection_plane.png"),
        &runs,
        &eq_lines(&veqs),
        &cloud,
        "Fig. 3 left: θ0 = 178°, r = z, vision run and simulation",
    )?;
    error_chart(
        &ctx.out.join("fig3_error_norm.png"),
        "Fig. 3: ‖e‖ with its inflection points, θ0 = 178°",
        &[
            (
                "geometric, 37 features".into(),
                &g.result.samples,
                &gs.inflection_times,
            ),
            (
                "geometric, 37 features, r = eigen-axis c".into(),
                &ge.result.samples,
                &ge.result.summary.inflection_times,
            ),
            (
                "vision in the loop".into(),
                &v.samples,
                &vs.inflection_times,
            ),
            (
                "geometric from the vision e(0)".into(),
                &gv.result.samples,
                &gv.result.summary.inflection_times,
            ),
        ],
    )?;

    // Rows 1–5.
    let (v_g, w_g) = speed0(&g.result.samples);
    let (v_v, w_v) = speed0(&v.samples);
    let (v_e, w_e) = speed0(&ge.result.samples);
    let z_off = angle_deg(&Vector3::z(), &rc);
    let lam: f64 = LAMBDA.parse().unwrap_or(0.2);
    let pk = |s: &[Sample]| peak_speeds(s).unwrap_or(((f64::NAN, f64::NAN), (f64::NAN, f64::NAN)));
    let (pk_g, pk_v) = (pk(&g.result.samples), pk(&v.samples));
    let off1 = (100.0 * v_g - 2.0) / 2.0;
    let v0_is_max = v_g >= 0.95 * pk_g.0 .1;
    ctx.rows.push(row(
        "Fig. 3: initial linear speed ‖v(0)‖",
        "2 cm/s, \"the maximum\"",
        format!("{} cm/s geometric (r = z), the run's max ‖v‖ is {} cm/s at t = {} s; vision {} cm/s (max {} cm/s at t = {} s{})", num(100.0 * v_g, 2), num(100.0 * pk_g.0 .1, 2), num(pk_g.0 .0, 1), num(100.0 * v_v, 2), num(100.0 * pk_v.0 .1, 2), num(pk_v.0 .0, 1), if ctx.quick { format!(", over its {} s", ctx.budget.vision_fig3) } else { String::new() }),
        if off1.abs() <= 0.10 && v0_is_max { Verdict::Agrees } else { Verdict::Differs },
        format!("‖v(0)‖ is {:+.0} % off 2 cm/s and {} the maximum; λ‖p‖ = {} cm/s alone (λ = {LAMBDA} s⁻¹; the paper gives no λ) already exceeds 2 cm/s; ‖v(0)‖ ∝ λ, so 2 cm/s needs λ = {} s⁻¹ on this start", 100.0 * off1, if v0_is_max { "is" } else { "is not" }, num(100.0 * lam * 0.12, 1), num(lam * 2.0 / (100.0 * v_g), 3)),
    ).rule("agrees iff ∣‖v(0)‖ − 2 cm/s∣ ≤ 10 % of 2 cm/s on the paper's start (geometric, r = z, λ = 0.2) and ‖v(0)‖ ≥ 95 % of the run's max ‖v‖; else differs"));
    let lam_w = lam * 0.5 / w_e.to_degrees();
    let lam_v = lam * 2.0 / (100.0 * v_e);
    ctx.rows.push(row(
        "Fig. 3: initial angular speed ‖ω(0)‖",
        "0.5 °/s, r = z \"satisfying (13c)\"",
        format!("{} °/s with r = z (the paper's start); {} °/s with r = r̂_c exactly; vision {} °/s", num(w_g.to_degrees(), 2), num(w_e.to_degrees(), 3), num(w_v.to_degrees(), 2)),
        if ((w_g.to_degrees() - 0.5) / 0.5).abs() <= 0.2 { Verdict::Agrees } else { Verdict::Differs },
        format!("z is {}° from r̂_c of the bundled target (not an eigenvector of M̂), so the r = z start rotates {}× faster than 0.5 °/s; eq. (33) gives λ·2° = {} °/s on an eigen-axis and vs3d gives λ sin 2° there. On r̂_c no single λ fits both paper speeds: 0.5 °/s needs λ = {} s⁻¹, ‖v(0)‖ = 2 cm/s needs λ = {} s⁻¹", num(z_off, 1), num(w_g.to_degrees() / 0.5, 1), num(lam * 2.0, 2), num(lam_w, 3), num(lam_v, 3)),
    ).rule("agrees iff ∣‖ω(0)‖ − 0.5 °/s∣ ≤ 20 % of 0.5 °/s on the paper's start (r = z, λ = 0.2); else differs"));
    let sl = slow_interval(&g.result.samples, SLOW_FRAC);
    let st = slow_twist_interval(&g.result.samples, SLOW_FRAC);
    let iou = st.map(|s| interval_iou(s, (8.8, 20.0))).unwrap_or(0.0);
    let fmt_iv = |x: Option<(f64, f64)>| {
        x.map(|(a, b)| format!("[{a:.1}, {b:.1}] s"))
            .unwrap_or_else(|| "none".into())
    };
    let over = |a: f64, b: f64| {
        speeds_over(&g.result.samples, a, b)
            .map(|(v0, v1, w0, w1)| {
                format!(
                    "‖v‖ {}–{} cm/s, ‖ω‖ {} → {} °/s",
                    num(100.0 * v0, 1),
                    num(100.0 * v1, 1),
                    num(w0.to_degrees(), 1),
                    num(w1.to_degrees(), 1)
                )
            })
            .unwrap_or_else(|| "no samples".into())
    };
    let plateau = sl
        .map(|(a, b)| format!("over the ‖e‖ plateau [{a:.1}, {b:.1}] s: {}", over(a, b)))
        .unwrap_or_else(|| "‖e‖ has no plateau".into());
    ctx.rows.push(row(
        "Fig. 3: interval of very small camera velocity",
        "[8.8, 20] s, then the angular velocity increases",
        format!("small-twist stretch: {} (geometric, r = z); {plateau}; over [8.8, 20] s: {}", fmt_iv(st), over(8.8, 20.0)),
        match st {
            Some(_) if iou >= 0.5 => Verdict::Agrees,
            Some(_) if iou > 0.0 => Verdict::Qualitative,
            _ => Verdict::Differs,
        },
        format!("measured on the velocity, as the paper states it: max ‖v‖ = {} cm/s, max ‖ω‖ = {} °/s (at {} s); only ‖e‖ plateaus (|d‖e‖/dt| < {SLOW_FRAC}·max over {}), while the camera keeps translating at 2–3 cm/s; IoU with [8.8, 20] s = {}", num(100.0 * pk_g.0 .1, 2), num(pk_g.1 .1.to_degrees(), 1), num(pk_g.1 .0, 1), fmt_iv(sl), num(iou, 2)),
    ).rule(format!("the first stretch before the ‖ω‖ peak with ‖v‖ < {SLOW_FRAC}·max‖v‖ and ‖ω‖ < {SLOW_FRAC}·max‖ω‖: agrees iff it overlaps [8.8, 20] s with IoU ≥ 0.5, qualitatively iff IoU > 0, differs iff there is none")));
    let m = &v.summary.matching;
    ctx.rows.push(row(
        "Fig. 2: number of matched features",
        "37",
        format!("37 geometric (bundled target); vision: {} matches, {} RANSAC inliers used", m.matches, v.target_points.len()),
        Verdict::Agrees,
        "the geometric target is built to the paper's count; the rendered scene gives more SIFT matches".into(),
    ).rule("agrees iff the geometric target has 37 features (by construction; the vision count depends on the scene)"));
    let fit = vs3d::geometry::rigid_fit(&v.initial_points, &v.target_points)?;
    let floor = fit.rms_residual * (v.target_points.len() as f64).sqrt();
    let gvs = &gv.result.summary;
    ctx.rows.push(row(
        "Fig. 3: simulation from the experiment's e(0) does not reach 0",
        "the simulation ends in the red area (matching errors in e(0))",
        format!("the geometric simulation from the vision e(0) ends at ‖e‖ = {} mm = {}× the floor", num(1e3 * gvs.final_error_norm, 2), num(gvs.final_error_norm / floor, 3)),
        if gvs.final_error_norm > 0.5 * floor && gvs.final_error_norm < 2.0 * floor { Verdict::Agrees } else { Verdict::Differs },
        format!("the floor is the rigid residual of the matched e(0): √n·RMS = {} mm (RMS {} mm over {} pairs); rigid motions cannot remove it", num(1e3 * floor, 2), num(1e3 * fit.rms_residual, 3), v.target_points.len()),
    ).rule("agrees iff the 60 s simulation ends between 0.5× and 2× the floor √n·RMS of the rigid fit of the matched e(0); else differs"));
    let vset = settled(&v.samples, 5.0, 0.01);
    let v_final = vs.final_error_norm;
    ctx.rows.push(row(
        "Fig. 3: the experiment (vision run) does not reach 0 either",
        "the experiment ends in the red area (matching and tracking errors)",
        format!("vision run ({} s) ends at ‖e‖ = {} mm ({} % of ‖e(0)‖), {} over its last 5 s", ctx.budget.vision_fig3, num(1e3 * v_final, 2), num(100.0 * v_final / vs.initial_error_norm.max(f64::MIN_POSITIVE), 3), match vset { Some(true) => "settled (changes < 1 %)", Some(false) => "still changing (≥ 1 %)", None => "too short to tell" }),
        match vset {
            Some(true) if v_final >= 0.5 * floor => Verdict::Agrees,
            Some(true) => Verdict::Differs,
            _ if ctx.quick => Verdict::NotComputed,
            _ => Verdict::Differs,
        },
        format!("floor of the matched e(0): {} mm; the vision run also accumulates tracking error (final pose error {}° / {} mm)", num(1e3 * floor, 2), num(v.summary.final_pose_error_deg, 3), num(1e3 * v.summary.final_pose_error_m, 2)),
    ).rule("agrees iff the vision run's ‖e‖ has settled (changes < 1 % over its last 5 s) at ≥ 0.5× the floor of its matched e(0); if it has not settled: not computed in quick mode (its run is too short), differs in the full report"));

    // Section.
    ctx.push("## Fig. 3 — θ0 = 178° about r = [0, 0, 1], p(0) = [0, 0, −0.12] m\n");
    ctx.push(&format!(
        "Geometric run (37 features): ‖v(0)‖ = {} cm/s, ‖ω(0)‖ = {} °/s, inflection points at {}, ‖e‖ ≤ 1 % of ‖e(0)‖ at {}. The vision-in-the-loop run ({} s, match once then track, {} features) starts at ‖v(0)‖ = {} cm/s, ‖ω(0)‖ = {} °/s (the matched e(0) breaks the rigid constraint, RMS {} mm, and its fitted axis is off the eigen-axis) with inflections at {}. The rendered images carry no sensor noise: the vision run's errors are those of matching and tracking, as in the paper's simulation-vs-experiment comparison (D435i-like depth noise is in the \"beyond\" section). As in the paper, the trajectory starts near the ρ_c line (‖e_N‖ almost constant while the camera mostly translates), leaves it as the rotation picks up, and ‖e‖ has a flex with a small slope.\n",
        num(100.0 * v_g, 2), num(w_g.to_degrees(), 2), times(&gs.inflection_times), opt(gs.time_to_1pct, 1, " s"),
        ctx.budget.vision_fig3, v.target_points.len(), num(100.0 * v_v, 2), num(w_v.to_degrees(), 2), num(1e3 * fit.rms_residual, 2), times(&vs.inflection_times)
    ));
    ctx.figure("fig3_projection_plane.png", "Fig. 3 left: the error trajectory on (‖e_N‖, ‖e_I‖), vision run (blue) and the geometric simulation from the same e(0) (red), with the ρ lines of the matched target");
    ctx.figure(
        "runs/fig3-geometry/projection_plane.png",
        "Fig. 3 left, geometric run on the 37-feature target",
    );
    ctx.figure(
        "fig3_error_norm.png",
        "Fig. 3: the error norm over time with its inflection points",
    );
    ctx.figure("runs/fig3-geometry/error_twist.png", "Fig. 3 right, geometric run: linear (cm/s) and angular (deg/s) velocity, ‖e‖ on the right axis");
    ctx.figure(
        "runs/fig3-vision/error_twist.png",
        "Fig. 3 right, vision-in-the-loop run",
    );
    if ctx
        .out
        .join("runs/fig3-vision/frames/frame_00000.png")
        .exists()
    {
        ctx.figure("runs/fig3-vision/frames/frame_00000.png", "Fig. 2 analogue: the initial camera view of the vision run with the matched features and their targets");
    }
    ctx.commands_of(fig);
    Ok(())
}

fn vision_run(
    ctx: &mut Ctx,
    fig: &str,
    name: &str,
    args: &[&str],
) -> anyhow::Result<(vs3d::sim::vision::VisionResult, serde_json::Value)> {
    ctx.vision(fig, name, args)
}

fn fig4(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Fig. 4";
    let t37 = target37()?;
    let eqs = equilibria(&t37)?;
    let ax_c = axis_arg(&eqs[2].axis);
    let z = [
        "--axis",
        "0,0,1",
        "--translation=0,0,-0.12",
        "--lambda",
        LAMBDA,
        "--duration",
        "60",
    ];
    let mut runs = Vec::new();
    for ang in ["170", "160", "180"] {
        let mut a = z.to_vec();
        a.extend(["--angle", ang]);
        runs.push((
            format!("{ang}°, r = z"),
            ctx.geometry(fig, &format!("fig4-{ang}"), &a)?,
        ));
    }
    runs.push((
        "122°, r = [0.2, −0.05, −0.98]".into(),
        ctx.geometry(
            fig,
            "fig4-122",
            &[
                "--axis=0.2,-0.05,-0.98",
                "--angle",
                "122",
                "--translation=0,0,-0.12",
                "--pivot",
                "centroid",
                "--lambda",
                LAMBDA,
                "--duration",
                "60",
            ],
        )?,
    ));
    let exact = ctx.geometry(
        fig,
        "fig4-180-exact-manifold",
        &[
            &ax_c,
            "--angle",
            "180",
            "--translation=0,0,-0.12",
            "--pivot",
            "centroid",
            "--lambda",
            LAMBDA,
            "--duration",
            "60",
        ],
    )?;
    let seed = ctx.seed.to_string();
    let noisy = ctx.geometry(
        fig,
        "fig4-180-perturbed",
        &[
            &ax_c,
            "--angle",
            "180",
            "--translation=0,0,-0.12",
            "--pivot",
            "centroid",
            "--lambda",
            LAMBDA,
            "--duration",
            "60",
            "--pixel-noise",
            "0.1",
            "--depth-noise",
            "0.0005",
            "--seed",
            &seed,
        ],
    )?;
    let (s178, i178) = kept("178").context("Fig. 3 runs first")?;
    for (name, r) in [
        ("170", &runs[0].1),
        ("160", &runs[1].1),
        ("180-z", &runs[2].1),
        ("122", &runs[3].1),
    ] {
        keep_geom(name, r);
    }
    keep_geom("180-exact", &exact);
    keep_geom("180-perturbed", &noisy);

    let mut chart: Vec<(String, &[Sample], &[f64])> = vec![("178°, r = z".into(), &s178, &i178)];
    for (l, r) in &runs {
        chart.push((
            l.clone(),
            &r.result.samples,
            &r.result.summary.inflection_times,
        ));
    }
    chart.push((
        "180°, r = eigen-axis c (on N_e)".into(),
        &exact.result.samples,
        &exact.result.summary.inflection_times,
    ));
    // The noisy run's plateau is all noise for the inflection detector: not marked.
    chart.push((
        "180°, r = eigen-axis c, with noise (inflections not marked)".into(),
        &noisy.result.samples,
        &[],
    ));
    error_chart(
        &ctx.out.join("fig4_error_norm.png"),
        "Fig. 4: ‖e‖/‖e(0)‖ of the starts, inflection points marked",
        &chart,
    )?;
    let plane: Vec<(String, &[Sample])> = chart.iter().map(|(l, s, _)| (l.clone(), *s)).collect();
    let all: Vec<&[Sample]> = plane.iter().map(|p| p.1).collect();
    let cloud = clipped_cloud(&t37, 0.18, 20000, ctx.seed, &all, &eqs);
    plots::projection_plane_multi(
        &ctx.out.join("fig4_projection_plane.png"),
        &plane,
        &eq_lines(&eqs),
        &cloud,
        "Fig. 4: error trajectories on (‖e_N‖, ‖e_I‖)",
    )?;

    // Eq. (22) on N_e: ‖e_I(t)‖ = e^{−λt} ‖e_I(0)‖, e_N = ê.
    let lam = 0.2;
    let dt = exact
        .result
        .samples
        .get(1)
        .map(|s| s.t)
        .unwrap_or(1.0 / 30.0);
    let ei0 = exact.result.samples[0].e_i_norm;
    let ehat = eqs[2].error_norm;
    let (mut dev_c, mut dev_d, mut dev_n, mut wmax) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for s in &exact.result.samples {
        if s.e_i_norm > 1e-6 * ei0 {
            let k = (s.t / dt).round();
            dev_c = dev_c.max((s.e_i_norm / (ei0 * (-lam * s.t).exp()) - 1.0).abs());
            dev_d = dev_d.max((s.e_i_norm / (ei0 * (1.0 - lam * dt).powf(k)) - 1.0).abs());
        }
        dev_n = dev_n.max((s.e_n_norm - ehat).abs() / ehat);
        wmax = wmax.max(speeds(s).1);
    }
    let curves: Vec<Series> = vec![
        Series {
            label: "‖e_I‖/‖e_I(0)‖, 180° about eigen-axis c (on N_e)".into(),
            points: exact
                .result
                .samples
                .iter()
                .map(|s| (s.t, s.e_i_norm / ei0))
                .collect(),
            style: SeriesStyle::Line(3),
            colour: 0,
        },
        Series {
            label: "eq. (22): e^(−λt)".into(),
            points: exact
                .result
                .samples
                .iter()
                .map(|s| (s.t, (-lam * s.t).exp()))
                .collect(),
            style: SeriesStyle::Dashed,
            colour: 1,
        },
        Series {
            label: "with noise".into(),
            points: noisy
                .result
                .samples
                .iter()
                .map(|s| (s.t, s.e_i_norm / noisy.result.samples[0].e_i_norm))
                .collect(),
            style: SeriesStyle::Line(2),
            colour: 2,
        },
        Series {
            label: "180° about r = z".into(),
            points: runs[2]
                .1
                .result
                .samples
                .iter()
                .map(|s| (s.t, s.e_i_norm / runs[2].1.result.samples[0].e_i_norm))
                .collect(),
            style: SeriesStyle::Line(2),
            colour: 3,
        },
    ];
    plots::xy_chart(
        &ctx.out.join("fig4_manifold.png"),
        &Chart {
            title: "Proposition 2, eq. (22): on N_e, e_I decays as e^(−λt) and e_N stays ê".into(),
            x_desc: "t (s)".into(),
            y_desc: "‖e_I(t)‖ / ‖e_I(0)‖ (log)".into(),
            series: curves,
            log_y: true,
            vlines: Vec::new(),
            size: (1100, 700),
        },
    )?;

    // Rows.
    let inf = |i: usize| &runs[i].1.result.summary.inflection_times;
    let depth =
        |s: &[Sample], ts: &[f64]| ts.first().map(|t| flex_depth(s, *t)).unwrap_or(f64::NAN);
    let d178 = depth(&s178, &i178);
    let d170 = depth(&runs[0].1.result.samples, inf(0));
    let d160 = depth(&runs[1].1.result.samples, inf(1));
    let has = |v: &[f64]| !v.is_empty();
    let mut broken = Vec::new();
    if !has(&i178) {
        broken.push("178° has none");
    }
    if !has(inf(0)) {
        broken.push("170° has none");
    }
    if has(inf(1)) {
        broken.push("160° has one (the paper: \"not visible anymore\")");
    }
    if has(inf(3)) {
        broken.push("122° has one");
    }
    ctx.rows.push(row(
        "Fig. 3/4: which starts show an inflection (point of flex)",
        "178°: yes; 170°: yes, less evident; 160°: \"not visible anymore\"; 122°: no",
        format!("178°: {}; 170°: {}; 160°: {}; 122°: {}", times(&i178), times(inf(0)), times(inf(1)), times(inf(3))),
        if broken.is_empty() { Verdict::Agrees } else { Verdict::Differs },
        format!("{}plateau depth ∣ė(t_flex)∣/max∣ė∣: 178° {}, 170° {}, 160° {} — the flex weakens away from 180° as the paper says, but at 160° it is still there", if broken.is_empty() { String::new() } else { format!("{}; ", broken.join(", ")) }, num(d178, 2), num(d170, 2), num(d160, 2)),
    ).rule("an inflection = a sign change of d²‖e‖/dt² (geometric runs, r = z): agrees iff 178° and 170° have one and 160° and 122° none; else differs"));
    let r122 = &runs[3].1.result.summary;
    let t178 = kept_t1(&s178);
    let faster = matches!((r122.time_to_1pct, t178), (Some(a), Some(b)) if a < b);
    ctx.rows.push(row(
        "Fig. 4: 122° start",
        "starts far from N_e, converges rapidly, no flex",
        format!(
            "inflections: {}; {}",
            times(&r122.inflection_times),
            one_percent_at(r122.time_to_1pct, 60.0)
        ),
        if r122.inflection_times.is_empty() && faster {
            Verdict::Agrees
        } else {
            Verdict::Differs
        },
        format!("the 178° start: {}", one_percent_at(t178, 60.0)),
    ).rule("agrees iff the 122° run has no inflection and reaches ‖e‖ ≤ 1 % sooner than the 178° run; else differs"));
    let es = &exact.result.summary;
    let ns = &noisy.result.summary;
    let rot_start = noisy
        .result
        .samples
        .iter()
        .find(|s| speeds(s).1 > 1f64.to_radians())
        .map(|s| s.t);
    let on_ne = wmax < 1e-9 && (es.final_error_norm - ehat).abs() <= 1e-6 * ehat;
    let late_rot = rot_start.is_some_and(|t| t > 1.0 / lam);
    ctx.rows.push(row(
        "Fig. 4: θ0 = 180° (on N_e)",
        "with camera noise the trajectory stays close to N_e: translation first, then the rotation",
        format!("exactly on N_e: max‖ω‖ = {:.1e} °/s, ends at ‖e‖ = {} m = ‖ê_c‖ (never converges); with noise: rotation > 1 °/s from {}, {}", wmax.to_degrees(), num(es.final_error_norm, 4), opt(rot_start, 1, " s"), one_percent_at(ns.time_to_1pct, 60.0)),
        if on_ne && late_rot { Verdict::Agrees } else { Verdict::Differs },
        format!("‖ê_c‖ = {} m; noise 0.1 px, 0.5 mm (seed {}); 180° about r = z (not an eigen-axis here) {}", num(ehat, 4), ctx.seed, converges(runs[2].1.result.summary.time_to_1pct, 60.0)),
    ).rule("agrees iff on N_e max‖ω‖ < 1e-9 rad/s and ‖e‖ ends within 1e-6 of ‖ê_c‖, and with noise ‖ω‖ first exceeds 1 °/s after 1/λ = 5 s (translation first); else differs"));
    ctx.rows.push(row(
        "Prop. 2, eq. (22): on N_e, e_N = ê and e_I = e^(−λt) Δp̄",
        "exact (invariant manifold)",
        format!("max |‖e_I‖/(e^(−λt)‖e_I(0)‖) − 1| = {}; against the sampled loop's (1 − λ dt)^k: {:.1e}; max |‖e_N‖ − ‖ê‖|/‖ê‖ = {:.1e}", num(dev_c, 3), dev_d, dev_n),
        if dev_d < 1e-6 && dev_n < 1e-6 { Verdict::Agrees } else { Verdict::Differs },
        "the 60 s run at dt = 1/30 s decays by (1 − λdt) per step, which is e^(−λt) up to e^(−kλ²dt²/2)".into(),
    ).rule("agrees iff both relative deviations (from the sampled-loop solution (1 − λdt)^k and of ‖e_N‖ from ‖ê‖) are < 1e-6; else differs"));

    ctx.push("## Fig. 4 — 170°, 160°, 180° (on N_e and perturbed), 122°\n");
    ctx.push(&format!(
        "Geometric runs on the 37-feature target, λ = {LAMBDA}. The paper's 180° run is about r = z; here z is not an eigen-axis of M̂ (the eigen-axes are r̂_a = {:?}, r̂_b = {:?}, r̂_c = {:?}), so 180° about z is *not* on N_e: it {}. The run exactly on N_e uses r̂_c: it translates only (max ‖ω‖ = {:.1e} °/s), e_I decays as eq. (22) says and the error stays at ‖ê_c‖ — Proposition 2's invariant manifold. With 0.1 px / 0.5 mm measurement noise the same start leaves N_e (the paper's \"due to the camera noise\"): the rotation starts at {} and it {} (the paper's run was stopped at 25 s by a collision).\n",
        round3(&eqs[0].axis), round3(&eqs[1].axis), round3(&eqs[2].axis), converges(runs[2].1.result.summary.time_to_1pct, 60.0), wmax.to_degrees(), opt(rot_start, 1, " s"), converges(ns.time_to_1pct, 60.0)
    ));
    ctx.figure(
        "fig4_error_norm.png",
        "Fig. 4: normalised error norm of each start with its inflection points",
    );
    ctx.figure(
        "fig4_projection_plane.png",
        "Fig. 4: the same runs on the (‖e_N‖, ‖e_I‖) plane",
    );
    ctx.figure(
        "fig4_manifold.png",
        "Proposition 2 / eq. (22): ‖e_I(t)‖ on and near N_e against e^(−λt) (log scale)",
    );
    ctx.commands_of(fig);
    Ok(())
}

fn kept_t1(s: &[Sample]) -> Option<f64> {
    let e0 = s.first()?.error_norm;
    s.iter().find(|x| x.error_norm <= 0.01 * e0).map(|x| x.t)
}

fn round3(a: &[f64; 3]) -> [f64; 3] {
    a.map(|x| (x * 1000.0).round() / 1000.0)
}

/// Fraction of the track points inside the union of the swept ellipses.
fn inside_swept(tracks: &[FeatureTrack], swept: &[PixelEllipse]) -> f64 {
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
fn coverage(k: &Intrinsics, swept: &[PixelEllipse]) -> f64 {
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
fn reaching_border(k: &Intrinsics, tracks: &[FeatureTrack], px: f64) -> usize {
    tracks
        .iter()
        .filter(|t| t.points.iter().any(|&(u, v, _)| !k.in_image(u, v, px)))
        .count()
}

fn swept_of(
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

fn fig6(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Fig. 6";
    let start = [
        "--axis=0.2,-0.05,-0.98",
        "--angle",
        "122",
        "--translation=0,0,-0.12",
        "--pivot",
        "centroid",
        "--lambda",
        LAMBDA,
    ];
    let d = format!("{}", ctx.budget.vision_122);
    let mut a = start.to_vec();
    a.extend(["--duration", &d, "--no-reacquire", "--keyframes", "2"]);
    let (v, _) = vision_run(ctx, fig, "fig6-vision-122", &a)?;
    keep("122-vision", &v.samples, &v.summary.base.inflection_times);
    keep_pose("122-vision", &v.summary);
    let k = Intrinsics::d435i();
    let (rep, swept) = swept_of(&k, &v.initial_points, &v.target_points);
    let usable: Vec<&FeatureTrack> = v.tracks.iter().filter(|t| t.points.len() >= 2).collect();
    let step = (usable.len() as f64 / 30.0).max(1.0);
    let picked: Vec<FeatureTrack> = (0..30.min(usable.len()))
        .map(|i| usable[(i as f64 * step) as usize].clone())
        .collect();
    plots::image_plane(
        &ctx.out.join("fig6_image_plane.png"),
        &k,
        &picked,
        &swept,
        rep.initial_ellipse,
        rep.target_ellipse,
        &format!(
            "Fig. 6: 30 of {} feature trajectories, vision run, θ0 = 122°",
            v.tracks.len()
        ),
    )?;
    let frac_v = inside_swept(&v.tracks, &swept);
    let mut ga = start.to_vec();
    ga.extend(["--duration", "60"]);
    let g = ctx.geometry(fig, "fig6-geometry-122", &ga)?;
    let (grep, gswept) = swept_of(&g.camera, &g.initial, &g.target);
    let frac_g = inside_swept(&g.result.tracks, &gswept);
    let cover_v = coverage(&k, &swept);
    let cover_g = coverage(&g.camera, &gswept);
    let border_g = reaching_border(&g.camera, &g.result.tracks, 2.0);
    let radius = |r: &fov::FovReport| {
        r.initial_ellipse
            .map(|e| format!("{}×{} px", num(e.ru, 0), num(e.rv, 0)))
            .unwrap_or_else(|| "—".into())
    };
    ctx.rows.push(row(
        "Fig. 6: the sufficient condition at 122°, trajectories inside the swept region (orange)",
        "the condition is not violated at 122°; all trajectories inside",
        format!("condition (initial and target ellipses inside V): {} geometric, {} vision; track points inside the swept region: {} % geometric (37 features), {} % vision ({} tracks{})", grep.guaranteed, rep.guaranteed, num(100.0 * frac_g, 1), num(100.0 * frac_v, 1), v.tracks.len(), if ctx.quick { format!(", {} s of the run", ctx.budget.vision_122) } else { String::new() }),
        if grep.guaranteed && rep.guaranteed && frac_g > 0.999 && frac_v > 0.999 { Verdict::Agrees } else { Verdict::Differs },
        format!("the condition fails: initial ellipse margin {} px geometric, {} px vision (negative = crosses the border of V; target {} px). The initial ellipse is {} geometric, {} vision: the swept region covers {} % (geometric) and {} % (vision) of the image, so \"inside\" says little; {} of the geometric run come within 2 px of the border or leave it; in the vision run {} reached the border (dropped by the tracker)", opt(grep.initial_margin_px, 1, ""), opt(rep.initial_margin_px, 1, ""), opt(grep.target_margin_px, 1, ""), radius(&grep), radius(&rep), num(100.0 * cover_g, 1), num(100.0 * cover_v, 1), count(border_g, "feature", "features"), count(v.summary.drops.outside, "feature", "features")),
    ).rule("agrees iff the condition holds for both runs (initial and target ellipses (42) inside V) and ≥ 99.9 % of the track points lie in the swept region; else differs"));
    ctx.push("## Fig. 6 — image plane and the region swept by the projected sphere\n");
    ctx.push(&format!(
        "θ0 = 122° about r = [0.2, −0.05, −0.98] (rotation about the target centroid). The orange region is the union of the circles (42) of the sphere (36) along the centroid segment (38), γ ∈ [0, 1]; crosses are the initial features, squares the targets. {} % of the geometric run's track points and {} % of the vision run's ({} s) lie inside it.\n",
        num(100.0 * frac_g, 1), num(100.0 * frac_v, 1), ctx.budget.vision_122
    ));
    ctx.figure(
        "fig6_image_plane.png",
        "Fig. 6: 30 feature trajectories of the vision run inside the swept region",
    );
    ctx.figure(
        "runs/fig6-geometry-122/image_plane.png",
        "Fig. 6, geometric run (37 features)",
    );
    ctx.commands_of(fig);
    Ok(())
}

/// The corner-sweep target of `sim::tests`: a planar set facing the camera at 1 m, two features
/// 215 px from the centre and four 40 px from it.
fn corner_sweep_target(k: &Intrinsics) -> Vec<Vector3<f64>> {
    let at = |r_px: f64, deg: f64| {
        let a = f64::to_radians(deg);
        Vector3::new(r_px * a.cos() / k.fx, r_px * a.sin() / k.fy, 1.0)
    };
    vec![
        at(215.0, 31.5),
        at(215.0, 211.5),
        at(40.0, 0.0),
        at(40.0, 90.0),
        at(40.0, 180.0),
        at(40.0, 270.0),
    ]
}

/// The corner-sweep target as bundled (the same points as [`corner_sweep_target`]).
const CORNER_TARGET: &str = "datasets/examples/corner_sweep_6.json";

fn fig7(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Figs. 7–9";
    let k = Intrinsics::d435i();
    // The bundled target file when run from the repository (the printed command then runs
    // anywhere in it), else a copy written into DIR/inputs.
    let tp = if std::path::Path::new(CORNER_TARGET).exists() {
        CORNER_TARGET.to_string()
    } else {
        super::super::args::ensure_dir(&ctx.out.join("inputs"))?;
        write_points(
            &ctx.out.join("inputs/corner_sweep_6.json"),
            &corner_sweep_target(&k),
        )?;
        ctx.path("inputs/corner_sweep_6.json")
    };
    let tr = format!("--translation=0,{},0", -200.0 / k.fy);
    let base = [
        "--target",
        &tp,
        "--axis",
        "0,0,1",
        "--angle",
        "148.5",
        &tr,
        "--pivot",
        "centroid",
        "--lambda",
        "0.5",
        "--duration",
        "30",
    ];
    let plain = ctx.geometry(fig, "fig7-plain", &base)?;
    let mut ga = base.to_vec();
    ga.push("--fov-guard");
    let guard = ctx.geometry(fig, "fig7-fov-guard", &ga)?;
    let mut ba = ga.clone();
    ba.extend(["--fov-blend", "1"]);
    let blend = ctx.geometry(fig, "fig7-fov-guard-blend", &ba)?;
    let n = plain.target.len();
    let ps = &plain.result.summary;
    let gs = &guard.result.summary;
    let first_loss = plain
        .result
        .samples
        .iter()
        .find(|s| s.visible < n)
        .map(|s| s.t);
    let left: Vec<String> = plain
        .result
        .tracks
        .iter()
        .filter(|t| t.points.iter().any(|&(u, v, _)| !k.in_image(u, v, 0.0)))
        .map(|t| {
            format!(
                "#{} ({} px from the centre)",
                t.id,
                if t.id < 2 { 215 } else { 40 }
            )
        })
        .collect();
    let jp = largest_twist_jump(&plain.result.samples, false);
    let jg = largest_twist_jump(&guard.result.samples, false);
    let wp = largest_twist_jump(&plain.result.samples, true);
    let wg = largest_twist_jump(&guard.result.samples, true);
    let fmt_j = |j: Option<((f64, f64), f64)>, angular: bool| {
        j.map(|((t, d), _)| {
            if angular {
                format!("‖Δω‖ {} °/s at t = {t:.2} s", num(d.to_degrees(), 2))
            } else {
                format!("‖Δv‖ {} cm/s at t = {t:.2} s", num(100.0 * d, 2))
            }
        })
        .unwrap_or_else(|| "—".into())
    };
    let lost = n - ps.min_visible;
    ctx.rows.push(row(
        "Fig. 7 (simulation): features leaving the image without / with the algorithm",
        "1 feature leaves; none with the two-phase algorithm",
        format!("{lost} of {n} leave (first at {}): {}; with the FoV guard: {} of {n}", opt(first_loss, 2, " s"), if left.is_empty() { "—".to_string() } else { left.join(", ") }, n - gs.min_visible),
        if ps.min_visible < n && gs.min_visible == n { Verdict::Agrees } else { Verdict::Differs },
        format!("initial ellipse outside V (condition violated: guaranteed = {}); both runs converge: {} / {}", plain.summary["fov"]["guaranteed"], ps.converged, gs.converged),
    ).rule("agrees iff the plain run loses ≥ 1 feature and the guarded run none; else differs"));
    let dv = |j: Option<((f64, f64), f64)>| j.map(|((_, d), _)| d).unwrap_or(f64::NAN);
    let dt_of = |j: Option<((f64, f64), f64)>| j.map(|((t, _), _)| t).unwrap_or(f64::NAN);
    let at_loss =
        first_loss.is_some_and(|tl| (dt_of(jp) - tl).abs() <= 0.1 && (dt_of(wp) - tl).abs() <= 0.1);
    let smooth_guard = dv(jg) < dv(jp) / 3.0 && dv(wg) < dv(wp) / 3.0;
    ctx.rows.push(row(
        "Fig. 9: velocity spike at the feature loss",
        "spike at t = 0.8 s without the algorithm, none with it",
        format!(
            "plain: {}, {}; guarded: {}, {}",
            fmt_j(jp, false),
            fmt_j(wp, true),
            fmt_j(jg, false),
            fmt_j(wg, true)
        ),
        if at_loss && smooth_guard { Verdict::Agrees } else { Verdict::Differs },
        format!("the plain run's largest steps are {} the loss; the guarded run has no loss, but at its phase switch ({}) ω jumps from 0 to the law's value in one period: its largest ‖Δω‖ is {}× the plain run's", if at_loss { "at" } else { "not at" }, opt(gs.phase2_start, 2, " s"), num(dv(wg) / dv(wp), 2)),
    ).rule("largest one-period change of v and of ω: agrees iff the plain run's are at the feature loss (±0.1 s) and the guarded run's are both < 1/3 of the plain run's; else differs"));
    // Beyond the paper: the blended guard, steps from the last phase-1 step on.
    let from_switch = |r: &super::super::simulate::GeometryRun| {
        let i = r
            .result
            .samples
            .iter()
            .position(|s| s.phase == 2)
            .unwrap_or(0)
            .saturating_sub(1);
        let s = &r.result.samples[i..];
        (
            dv(largest_twist_jump(s, false)),
            dv(largest_twist_jump(s, true)),
        )
    };
    let (sw_v, sw_w) = from_switch(&guard);
    let (bl_v, bl_w) = from_switch(&blend);
    let bs = &blend.result.summary;
    let blend_ok = bl_v * 5.0 <= sw_v && bl_w * 5.0 <= sw_w && bs.min_visible == n;
    ctx.rows.push(row(
        "Beyond the paper: a smooth FoV guard (phase 1 blended into the law, T = 1 s)",
        "the paper switches in one period (Section III-B)",
        format!("largest one-period twist change from the switch on: ‖Δv‖ {} → {} cm/s, ‖Δω‖ {} → {} °/s (paper's switch → blended); features in view: {} of {n}; {}", num(100.0 * sw_v, 2), num(100.0 * bl_v, 3), num(sw_w.to_degrees(), 2), num(bl_w.to_degrees(), 3), bs.min_visible, converges(bs.time_to_1pct, 30.0)),
        if blend_ok { Verdict::Agrees } else { Verdict::Differs },
        format!("`--fov-guard --fov-blend 1`: at the first phase-2 step the twist repeats the last phase-1 twist and its difference to the law decays as e^(−t/1 s) (continuous sequencing, as ViSP's computeControlLaw(t)); step reduced {}× in v and {}× in ω; `--fov-guard` alone keeps the paper's switch", num(sw_v / bl_v, 1), num(sw_w / bl_w, 1)),
    ).rule("agrees iff the blended run's largest ‖Δv‖ and ‖Δω‖ from the switch on are both ≤ 1/5 of the paper's switch and no feature leaves the image; else differs"));
    ctx.rows.push(row(
        "Fig. 9 right: duration of the corrective phase (v = λ(s_Σ − s′_Σ), ω = 0)",
        "up to t = 2 s",
        format!("phase 1 until {} (γ′ = {})", opt(gs.phases.phase1_until, 2, " s"), gs.recovery.map(|r| num(r.gamma, 3)).unwrap_or_else(|| "—".into())),
        match gs.phases.phase1_until {
            Some(t) if compare(2.0, t, 0.5) == Verdict::Agrees => Verdict::Agrees,
            Some(_) if gs.phase2_start.is_some() => Verdict::Qualitative,
            _ => Verdict::Differs,
        },
        "two phases as in the paper, ending when the ellipse is inside V; the duration depends on the scene, the start and λ (here 0.5), none of which the paper gives for Fig. 9".into(),
    ).rule("agrees iff phase 1 ends within 50 % of 2 s; qualitatively iff both phases run; differs iff phase 2 never starts"));
    ctx.push("## Figs. 7–9 — a start that violates the sufficient condition\n");
    ctx.push(&format!(
        "A planar 6-feature target at 1 m (`{tp}`: two features 215 px from the image centre, four at 40 px; its sphere's ellipse lies in V), started shifted 200 px up and turned 148.5° about its centroid and the optical axis: every feature is visible but the initial ellipse pokes out of the top of the image. λ = 0.5. Plain servoing: {} {} the image, the first at {}, and the twist jumps there ({}, {}). Two-phase recovery (Section III-B): γ′ = {}, phase 1 (pure translation, ω = 0) until {}, then the law; no feature leaves, but the switch itself is a step of the twist ({}, {}).\n",
        count(lost, "feature", "features"), if lost == 1 { "leaves" } else { "leave" }, opt(first_loss, 2, " s"), fmt_j(jp, false), fmt_j(wp, true), gs.recovery.map(|r| num(r.gamma, 3)).unwrap_or_else(|| "—".into()), opt(gs.phases.phase1_until, 2, " s"), fmt_j(jg, false), fmt_j(wg, true)
    ));
    ctx.push(&format!(
        "Beyond the paper, the blended guard (`--fov-guard --fov-blend 1`): the same phase 1, then at the switch the twist continues from the last phase-1 twist and approaches the law as e^(−t/1 s); the largest one-period change from the switch on falls from {} to {} cm/s in v and from {} to {} °/s in ω, with {} of {n} features in view throughout.\n",
        num(100.0 * sw_v, 2), num(100.0 * bl_v, 3), num(sw_w.to_degrees(), 2), num(bl_w.to_degrees(), 3), bs.min_visible
    ));
    ctx.figure(
        "runs/fig7-plain/image_plane.png",
        "Fig. 7 left: plain servoing, a feature leaves the image",
    );
    ctx.figure(
        "runs/fig7-fov-guard/image_plane.png",
        "Fig. 7 right: two-phase recovery, phase 1 (red/orange) then the law (blue)",
    );
    ctx.figure(
        "runs/fig7-plain/error_twist.png",
        "Fig. 9 left: twist without the algorithm (spike at the loss)",
    );
    ctx.figure(
        "runs/fig7-fov-guard/error_twist.png",
        "Fig. 9 right: twist with the algorithm (phase 1 shaded)",
    );
    ctx.figure(
        "runs/fig7-fov-guard-blend/error_twist.png",
        "Beyond the paper: twist with the blended guard (`--fov-blend 1`): no step at the switch",
    );
    fig8(ctx, fig)?;
    ctx.commands_of(fig);
    Ok(())
}

/// Fig. 8 (experiment): the vision loop on the central-object scene, plain and guarded (full
/// mode only).
fn fig8(ctx: &mut Ctx, fig: &str) -> anyhow::Result<()> {
    if ctx.budget.vision_fig8 <= 0.0 {
        ctx.push("Fig. 8 (the experiment) is run by the vision loop in the full report only (`--quick` skips it).\n");
        return Ok(());
    }
    let scene = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/datasets/scenes/central_object.json"
    );
    let scene = if std::path::Path::new("datasets/scenes/central_object.json").exists() {
        "datasets/scenes/central_object.json"
    } else {
        scene
    };
    let d = format!("{}", ctx.budget.vision_fig8);
    let base = [
        "--scene",
        scene,
        "--axis",
        "0,0,1",
        "--angle",
        "40",
        "--translation=0.3,0.18,-0.1",
        "--pivot",
        "centroid",
        "--lambda",
        "0.5",
        "--duration",
        &d,
        "--no-reacquire",
        "--keyframes",
        "2",
    ];
    let (p, _) = vision_run(ctx, fig, "fig8-vision-plain", &base)?;
    let mut ga = base.to_vec();
    ga.push("--fov-guard");
    let (g, _) = vision_run(ctx, fig, "fig8-vision-fov-guard", &ga)?;
    ctx.rows.push(row(
        "Fig. 8 (experiment): features leaving the image, vision loop",
        "3 features leave without the algorithm; none with it",
        format!("plain: {} left the image ({} lost by KLT); guarded: {} (phase 1 until {})", p.summary.drops.outside, p.summary.drops.lost, g.summary.drops.outside, opt(g.summary.base.phases.phase1_until, 2, " s")),
        if p.summary.drops.outside > 0 && g.summary.drops.outside == 0 { Verdict::Agrees } else { Verdict::Differs },
        if p.summary.drops.outside == 0 {
            "not reproduced in the vision loop: on vs3d's central-object scene the initial ellipse crosses the border, yet no feature leaves even without the guard (the condition is sufficient, not necessary); the geometric Fig. 7 start above does reproduce the loss".into()
        } else {
            "vs3d's central-object scene, its initial ellipse crossing the border of V".into()
        },
    ).rule("features that left the image (not lost by KLT): agrees iff ≥ 1 plain and 0 guarded; else differs"));
    ctx.push(&format!("Fig. 8 analogue (vision loop, `datasets/scenes/central_object.json`, {} s): plain run {} features left the image; with the guard {} (phase 1 until {}).\n", ctx.budget.vision_fig8, p.summary.drops.outside, g.summary.drops.outside, opt(g.summary.base.phases.phase1_until, 2, " s")));
    ctx.figure(
        "runs/fig8-vision-plain/image_plane.png",
        "Fig. 8 left (vision loop): plain servoing",
    );
    ctx.figure(
        "runs/fig8-vision-fov-guard/image_plane.png",
        "Fig. 8 right (vision loop): two-phase recovery",
    );
    Ok(())
}

fn prop3(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Proposition 3";
    let trials = ctx.budget.basin_trials.to_string();
    let seed = ctx.seed.to_string();
    let r = ctx.basin(
        fig,
        &["--trials", &trials, "--seed", &seed, "--lambda", "1"],
    )?;
    let w = if r.histogram.len() >= 2 {
        r.histogram[1].0 - r.histogram[0].0
    } else {
        1.0
    };
    plots::xy_chart(
        &ctx.out.join("prop3_times.png"),
        &Chart {
            title: format!(
                "Proposition 3: time to ‖e‖ ≤ 1 % ‖e(0)‖ over {} random starts",
                r.trials
            ),
            x_desc: "time to 1 % (s)".into(),
            y_desc: "starts (log scale: the tail near θ = π has few)".into(),
            series: vec![Series {
                label: format!(
                    "{} of {} converged (λ = 1, θ ∈ [0°, 180°], p ∈ [−0.1, 0.1]³ m)",
                    r.converged, r.trials
                ),
                points: r.histogram.iter().map(|&(t, c)| (t, c as f64)).collect(),
                style: SeriesStyle::Bars { width: w },
                colour: 0,
            }],
            log_y: true,
            vlines: r
                .time_to_1pct
                .median
                .map(|m| vec![(format!("median {m:.2} s"), m)])
                .unwrap_or_default(),
            size: (1000, 650),
        },
    )?;
    let worst = r.worst.first();
    ctx.rows.push(row(
        "Prop. 3: almost global asymptotic stability",
        "every start converges except a zero-measure set",
        format!("{} / {} converged ({} %); time to 1 %: median {}, p95 {}, max {}", r.converged, r.trials, num(100.0 * r.converged_fraction, 2), opt(r.time_to_1pct.median, 2, " s"), opt(r.time_to_1pct.p95, 2, " s"), opt(r.time_to_1pct.max, 2, " s")),
        if r.converged == r.trials { Verdict::Agrees } else if r.converged_fraction > 0.999 { Verdict::Qualitative } else { Verdict::Differs },
        worst.map(|t| format!("slowest start: θ = {:.2}°, r = [{:.3}, {:.3}, {:.3}] (near θ = π, as Section II-C predicts)", t.angle_deg, t.axis[0], t.axis[1], t.axis[2])).unwrap_or_default(),
    ).rule("agrees iff every trial reaches ‖e‖ ≤ 1 % within 60 s; qualitatively iff > 99.9 % do; else differs"));
    ctx.push("## Proposition 3 — the basin, numerically\n");
    ctx.push(&format!(
        "{} random starts (axis uniform on the sphere, θ uniform in [0°, 180°], p uniform in [−0.1, 0.1]³ m, rotation about the camera centre, image bounds ignored as in Section II), λ = 1 s⁻¹, dt = 1/30 s, each run until ‖e‖ ≤ 1 % ‖e(0)‖ or 60 s. {} converged. The slow tail of the distribution is the starts near θ = π (Section II-C).\n",
        r.trials, r.converged
    ));
    ctx.figure(
        "prop3_times.png",
        "Proposition 3: distribution of the convergence times",
    );
    ctx.commands_of(fig);
    Ok(())
}

fn equations(ctx: &mut Ctx) -> anyhow::Result<()> {
    let t = target37()?;
    let eqs = equilibria(&t)?;
    let rc = Vector3::from(eqs[2].axis);
    let p = Vector3::new(0.0, 0.0, -0.12);
    let th = 178f64.to_radians();
    let at_z = section_ii_c(&t, &Vector3::z(), th, &p, 0.2)?;
    let at_c = section_ii_c(&t, &rc, th, &p, 0.2)?;
    let c = vs3d::geometry::centroid(&t);
    let centred: Vec<_> = t.iter().map(|s| s - c).collect();
    let cen = section_ii_c(&centred, &Vector3::z(), th, &p, 0.2)?;
    let e = |x: f64| format!("{x:.1e}");
    ctx.rows.push(row(
        "Eq. (28): ω in closed form",
        "ω = −λ R G⁻¹ Σ S(q*_i)(I − Rᵀ) q*_i",
        format!(
            "relative error vs the law (9): {} (r = z), {} (r = r̂_c)",
            e(at_z.eq28.rel_error),
            e(at_c.eq28.rel_error)
        ),
        if at_z.eq28.rel_error < 1e-9 && at_c.eq28.rel_error < 1e-9 {
            Verdict::Agrees
        } else {
            Verdict::Differs
        },
        "exact under the rigid constraint (11), with G = Σ S²(q*_i) as printed".into(),
    ).rule("agrees iff the printed form is within 1e-9 (relative) of the law at both starts; else differs"));
    // A printed form is inconsistent when it is off at the paper's start and a stated
    // correction is exact.
    let judge = |printed: f64, corrected: f64, off: f64, exact: f64| {
        if printed <= exact {
            Verdict::Agrees
        } else if printed > off && corrected <= exact {
            Verdict::PaperInconsistent
        } else {
            Verdict::Differs
        }
    };
    ctx.rows.push(row(
        "Eq. (29): linear velocity",
        "v = λ p + S(p) ω",
        format!("relative error vs the law: {} at the Fig. 3 start; {} for the same target centred (s*_Σ = 0)", num(at_z.eq29.rel_error, 3), e(cen.eq29.rel_error)),
        judge(at_z.eq29.rel_error, cen.eq29.rel_error, 1e-3, 1e-9),
        format!("exactly v = λ(p + (R − I) s*_Σ) + s_Σ × ω: (29) drops the s*_Σ terms, wrong unless s*_Σ = 0 (here ‖s*_Σ‖ = {} m)", num(c.norm(), 3)),
    ).rule("paper inconsistent iff the printed form is > 1e-3 off the law at the Fig. 3 start while exact (< 1e-9) for the centred target; agrees iff < 1e-9 at the start"));
    ctx.rows.push(row(
        "Eq. (27): the pseudo-inverse L_e⁺ in closed form",
        "blocks [−I/n + S(p) R G⁻¹ S(q*_i) Rᵀ ; R G⁻¹ S(q*_i) Rᵀ]",
        format!("relative (Frobenius) error vs (LᵀL)⁻¹Lᵀ: {} at the Fig. 3 start; {} centred", num(at_z.eq27.rel_error, 3), e(cen.eq27.rel_error)),
        judge(at_z.eq27.rel_error, cen.eq27.rel_error, 1e-3, 1e-9),
        "the top blocks hold only for s*_Σ = 0 (the origin of (29)'s error); the bottom blocks give (28) exactly".into(),
    ).rule("as (29): > 1e-3 off (LᵀL)⁻¹Lᵀ at the Fig. 3 start, < 1e-9 for the centred target ⇒ paper inconsistent"));
    ctx.rows.push(row(
        "Eq. (30): R near θ = π",
        "R̃ = (π − θ) S(r̂) + r̂ r̂ᵀ",
        format!("‖R(r̂, 178°) − R̃‖_F = {}; with 2 r̂ r̂ᵀ − I + (π − θ) S(r̂): {}", num(at_c.eq30_abs_error, 3), e(at_c.first_order_abs_error)),
        judge(at_c.eq30_abs_error, at_c.first_order_abs_error, 0.1, 1e-2),
        "at θ = π, R̃ = r̂ r̂ᵀ is a projector, not a rotation (R(r̂, π) = 2 r̂ r̂ᵀ − I); Euler–Rodrigues gives R ≈ 2 r̂ r̂ᵀ − I + (π − θ) S(r̂)".into(),
    ).rule("a first-order form at 2° from π must be within 1e-2 (Frobenius; (π − θ)²/2 ≈ 6e-4): paper inconsistent iff (30) is > 0.1 off and the corrected form within 1e-2"));
    ctx.rows.push(row(
        "Eq. (33): ω near θ = π on an eigen-axis",
        "ω = λ δθ r̂ with θ = π + δθ",
        format!("relative error of (33) vs the law at 178° about r̂_c: {}; of λ(π − θ) r̂ (the first term of (32)): {}", num(at_c.eq33.rel_error, 3), e(at_c.eq33_sign_of_32.rel_error)),
        judge(at_c.eq33.rel_error, at_c.eq33_sign_of_32.rel_error, 1.0, 1e-2),
        "magnitude right (|ω| = λ|δθ|, the slow start), sign wrong: (32) gives λ(π − θ) r̂ = −λ δθ r̂, and the law agrees with (32); exactly ω = λ sin θ r̂ on an eigen-axis".into(),
    ).rule("first order in δθ = −2°: paper inconsistent iff (33) is > 100 % off the law while −(33) is within 1e-2; agrees iff (33) within 1e-2"));
    let eq_twist = eqs
        .iter()
        .map(|q| vs3d::control::law(&q.features, &t, 0.2).map(|tw| tw.v.norm() + tw.w.norm()))
        .collect::<Result<Vec<_>, _>>()?;
    ctx.rows.push(row(
        "Eq. (13b): translation of the undesired equilibria",
        "p̂ = (I₃ − R̂) s*",
        format!("with s*_Σ in place of s*: ‖v‖ + ‖ω‖ at ŝ_a, ŝ_b, ŝ_c = {}", eq_twist.iter().map(|x| format!("{x:.1e}")).collect::<Vec<_>>().join(", ")),
        if eq_twist.iter().all(|x| *x < 1e-12) { Verdict::PaperInconsistent } else { Verdict::Differs },
        "s* ∈ ℝ³ⁿ cannot multiply a 3×3 matrix; the equilibria are rotations by π about the target centroid, p̂ = (I₃ − R̂) s*_Σ (notation slip; vs3d's equilibria are exact zeros of the law)".into(),
    ).rule("dimensional: (I₃ − R̂) s* is undefined for s* ∈ ℝ³ⁿ; paper inconsistent iff the corrected p̂ = (I₃ − R̂) s*_Σ gives a zero twist (‖v‖ + ‖ω‖ < 1e-12) at all three"));
    ctx.push("## Eqs. (13), (27)–(33) against the exact law\n");
    ctx.push(&format!(
        "vs3d implements the law (9) in an exact closed form (`src/control/law.rs`: ω = λ G*⁻¹ Σ q_i × e_i, v = λ ē + s_Σ × ω), tested against an SVD pseudo-inverse. The printed equations were evaluated literally (`src/analysis/paper.rs`) on the 37-feature target (‖s*_Σ‖ = {} m) at the Fig. 3 start and at the same angle about r̂_c; rows above. Summary: (28) is exact; (27) and (29) hold only for a target centred on the camera (s*_Σ = 0), which no camera sees; (30) is not a first-order expansion of R at π; (33) has the right magnitude and the wrong sign; (13b) writes s* for s*_Σ. The conclusion the paper draws from them, a slow rotation near θ = π at |ω| ≈ λ|δθ|, does hold (the rows on ‖ω(0)‖ and eq. (33)).\n",
        num(c.norm(), 3)
    ));
    Ok(())
}

fn sci(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.1e}")
    } else {
        "—".into()
    }
}

/// The claims of Sections II–III the figures do not show, each checked on runs.
fn claims(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Claims";
    let t = target37()?;
    let eqs = equilibria(&t)?;
    ctx.push("## Claims the figures do not show\n");

    // Lemma 1 / eq. (17).
    let mut parts = Vec::new();
    let mut worst: f64 = 0.0;
    let mut all_converged = true;
    for (name, label) in [
        ("178", "178°"),
        ("170", "170°"),
        ("160", "160°"),
        ("180-z", "180° (r = z)"),
        ("122", "122°"),
    ] {
        let g = kept_geom(name)?;
        let last = g.samples.last().context("empty run")?;
        let dev = (last.error_norm / last.e_i_norm - 1.0).abs();
        if g.summary.converged {
            worst = worst.max(dev);
            parts.push(format!("{label} {}", sci(dev)));
        } else {
            all_converged = false;
            parts.push(format!("{label}: did not converge"));
        }
    }
    let ex = kept_geom("180-exact")?;
    let ex_last = ex.samples.last().context("empty run")?;
    let vis_ratio = kept("178-vision")
        .and_then(|(s, _)| s.last().map(|x| x.error_norm / x.e_i_norm))
        .unwrap_or(f64::NAN);
    ctx.rows.push(row(
        "Lemma 1, eq. (17): ‖e‖/‖e_I‖ → 1",
        "for every trajectory starting in a neighbourhood of e = 0 without the points (13)",
        format!("|‖e‖/‖e_I‖ − 1| at the end of the geometric runs: {}", parts.join("; ")),
        if all_converged && worst <= 1e-3 { Verdict::Agrees } else { Verdict::Differs },
        format!("on N_e (180° about r̂_c, excluded by the lemma) the ratio ends at {}; the vision run (178°, {} s) ends at {} (its e_N keeps the residual of the non-rigid matched e(0): the red area)", sci(ex_last.error_norm / ex_last.e_i_norm), ctx.budget.vision_fig3, num(vis_ratio, 3)),
    ).rule("agrees iff every listed run converged and ends with |‖e‖/‖e_I‖ − 1| ≤ 1e-3; else differs"));

    // Proposition 1 over random translations.
    let count_p1 = if ctx.quick { 200 } else { 2000 };
    let dev1 = proposition1_deviation(&t, &eqs, count_p1, 0.5, ctx.seed)?;
    ctx.rows.push(row(
        "Prop. 1: a translation of ŝ keeps e_N = ê",
        "for any translation Δp̄ = 1_n ⊗ Δp of ŝ_a, ŝ_b, ŝ_c",
        format!("max ‖ẽ_N − ê‖/‖ê‖ over {count_p1} random Δp ∈ [−0.5, 0.5]³ m for each of ŝ_a, ŝ_b, ŝ_c: {}", sci(dev1)),
        if dev1 <= 1e-9 { Verdict::Agrees } else { Verdict::Differs },
        format!("seed {}; e_N from vs3d's closed-form projections (`control::projections`)", ctx.seed),
    ).rule("agrees iff the largest relative deviation is ≤ 1e-9; else differs"));

    // Proposition 2, second half (eq. 26).
    let pe = kept_geom("180-perturbed")?;
    let hat = &eqs[2].features;
    let dist = |g: &Geom| -> Vec<(f64, f64)> {
        replay_points(&g.initial, &g.samples, g.dt)
            .iter()
            .zip(&g.samples)
            .map(|(p, s)| (s.t, stacked_distance(p, hat)))
            .collect()
    };
    let d_ex = dist(&ex);
    let d_pe = dist(&pe);
    let ehat = eqs[2].error_norm;
    let ex0 = d_ex.first().map(|x| x.1).unwrap_or(f64::NAN);
    let ex_end = d_ex.last().map(|x| x.1).unwrap_or(f64::NAN);
    let ex_mono = d_ex.windows(2).all(|w| w[1].1 <= w[0].1 + 1e-12);
    let pe0 = d_pe.first().map(|x| x.1).unwrap_or(f64::NAN);
    let (t_bar, pe_min) =
        d_pe.iter().copied().fold(
            (f64::NAN, f64::INFINITY),
            |a, b| if b.1 < a.1 { b } else { a },
        );
    let pe_end = d_pe.last().map(|x| x.1).unwrap_or(f64::NAN);
    let ok26 = ex_mono && ex_end < 0.01 * ex0 && pe_min < 0.5 * pe0 && pe_end >= 2.0 * pe_min;
    ctx.rows.push(row(
        "Prop. 2, eq. (26): off N_e, ‖e − ê‖ eventually grows",
        "V = ½‖e − ê‖² decreases, then V̇ > 0 for t > t̄: the trajectory leaves ê",
        format!("180° about r̂_c with 0.1 px / 0.5 mm noise: ‖e − ê‖ {} → min {} m at t̄ = {} s → {} m at 60 s; exactly on N_e: {} → {} m, never increasing", num(pe0, 4), num(pe_min, 4), num(t_bar, 1), num(pe_end, 4), num(ex0, 4), sci(ex_end)),
        if ok26 { Verdict::Agrees } else { Verdict::Differs },
        format!("‖e − ê‖ from the true features (replayed from the recorded twists), ‖ê_c‖ = {} m; on e = 0 it would be ‖ê_c‖", num(ehat, 4)),
    ).rule("agrees iff on N_e ‖e − ê‖ never increases and ends < 1 % of its start, and off N_e it falls below 50 % of its start and then grows to ≥ 2× its minimum; else differs"));
    plots::xy_chart(
        &ctx.out.join("prop2_lyapunov.png"),
        &Chart {
            title: "Proposition 2, eq. (26): ‖e − ê_c‖ on N_e and off it (noise)".into(),
            x_desc: "t (s)".into(),
            y_desc: "‖e − ê_c‖ (m, log)".into(),
            series: vec![
                Series {
                    label: "180° about r̂_c, exactly on N_e".into(),
                    points: d_ex.clone(),
                    style: SeriesStyle::Line(2),
                    colour: 0,
                },
                Series {
                    label: "the same start with 0.1 px / 0.5 mm noise".into(),
                    points: d_pe.clone(),
                    style: SeriesStyle::Line(2),
                    colour: 1,
                },
            ],
            log_y: true,
            vlines: if t_bar.is_finite() {
                vec![(format!("t̄ = {t_bar:.1} s"), t_bar)]
            } else {
                Vec::new()
            },
            size: (1100, 700),
        },
    )?;

    // Radius invariance (36).
    let rho_star = sphere_radius(&t);
    let mut rho_dev: f64 = 0.0;
    for name in ["178", "122", "180-perturbed"] {
        let g = kept_geom(name)?;
        for p in replay_points(&g.initial, &g.samples, g.dt) {
            rho_dev = rho_dev.max((sphere_radius(&p) - rho_star).abs() / rho_star);
        }
    }
    let vis_rho = {
        let (a, b) = kept_points("178-vision");
        (sphere_radius(&a) - sphere_radius(&b)).abs() / sphere_radius(&b).max(f64::MIN_POSITIVE)
    };
    ctx.rows.push(row(
        "Section III-A, (36): ρ_s is the same for s and s*",
        "ρ_s remains constant by the rigid motion constraint",
        format!("max |ρ_s(t) − ρ*_s|/ρ*_s over every step of the 178°, 122° and perturbed 180° runs: {} (ρ*_s = {} m)", sci(rho_dev), num(rho_star, 4)),
        if rho_dev <= 1e-9 { Verdict::Agrees } else { Verdict::Differs },
        format!("true features; on the vision run's matched points ρ_s(0) and ρ*_s differ by {} % (matching errors: the sphere of (36) is then only approximately the same)", num(100.0 * vis_rho, 2)),
    ).rule("agrees iff the relative change of ρ_s along the runs is ≤ 1e-9; else differs"));

    // A start where the FoV condition holds.
    let g = ctx.geometry(
        fig,
        "fov-condition-holds",
        &[
            "--axis=0.2,-0.1,0.97",
            "--angle",
            "90",
            "--translation=0.02,-0.01,0.05",
            "--pivot",
            "centroid",
            "--lambda",
            LAMBDA,
            "--duration",
            "60",
        ],
    )?;
    let (rep, swept) = swept_of(&g.camera, &g.initial, &g.target);
    let frac = inside_swept(&g.result.tracks, &swept);
    let n = g.target.len();
    let gsum = &g.result.summary;
    ctx.rows.push(row(
        "Section III-A: the sufficient condition holds ⇒ the features stay in view",
        "if the initial and the target ellipses lie in V, every feature stays in V for the whole task",
        format!("a start where it holds (initial margin {} px, target {} px): fewest features in view {} of {n}; {} % of the track points in the swept region; {}", opt(rep.initial_margin_px, 1, ""), opt(rep.target_margin_px, 1, ""), gsum.min_visible, num(100.0 * frac, 1), converges(gsum.time_to_1pct, 60.0)),
        if !rep.guaranteed { Verdict::Differs } else if gsum.min_visible == n && frac > 0.999 { Verdict::Agrees } else { Verdict::Differs },
        "37-feature target turned 90° about [0.2, −0.1, 0.97] through its centroid and moved 5 cm away: the condition holds (the other starts of this report all violate it)".into(),
    ).rule("differs if the condition does not hold at this start; agrees iff it holds, no feature leaves the image and ≥ 99.9 % of the track points lie in the swept region"));

    // The two slips.
    let g178 = kept_geom("178")?;
    let (k_l, k_lt) = kernel_dims(&g178.initial);
    ctx.rows.push(row(
        "Section II-B: ker(L_e) = ker(L_eᵀ)",
        "e ∈ ker(L_e) = ker(L_eᵀ) at the undesired equilibria",
        format!("at the Fig. 3 start (n = {}): dim ker L_e = {k_l} (a subspace of ℝ⁶), dim ker L_eᵀ = {k_lt} (of ℝ^{})", g178.initial.len(), 3 * g178.initial.len()),
        if k_l != k_lt { Verdict::PaperInconsistent } else { Verdict::Agrees },
        "L_e is 3n×6 of rank 6: ker L_e = {0} ⊂ ℝ⁶ while ker L_eᵀ ⊂ ℝ³ⁿ has dimension 3n − 6; an e ∈ ℝ³ⁿ can only be in ker L_eᵀ (what the rest of the paper uses)".into(),
    ).rule("kernel dimensions from the singular values of L (zero below 1e-9 σ_max): paper inconsistent iff they differ"));
    ctx.rows.push(row(
        "Fig. 2 caption vs the text: θ(0) of the second start",
        "caption: θ(0) = 120°; text (Secs. II-C, III-A, Fig. 4): 122°",
        "vs3d runs θ(0) = 122° (the text's value) in Figs. 4 and 6".into(),
        Verdict::PaperInconsistent,
        "the caption of Fig. 2 says \"θ(0) = 120°\", the text of Section II-C, the caption of Fig. 4 and Section III-A say 122°".into(),
    ).rule("textual: the caption's θ(0) must equal the text's; paper inconsistent iff they differ (120 ≠ 122)"));

    ctx.push(&format!(
        "Lemma 1 is checked at the end of the converging geometric runs, Proposition 1 on {count_p1} random translations of each undesired equilibrium, the second half of Proposition 2 on the perturbed 180° run (its ‖e − ê‖ falls while the camera translates and grows from t̄ = {} s, when the rotation the noise started takes over), the radius invariance (36) on the true features of three runs, and the sufficient condition of Section III-A on a start where it holds (so \"condition satisfied ⇒ features stay in view\" is exercised, not only its violation). Rows above.\n",
        num(t_bar, 1)
    ));
    ctx.figure(
        "prop2_lyapunov.png",
        "Proposition 2, eq. (26): ‖e − ê‖ decreases monotonically on N_e and grows after t̄ off it",
    );
    ctx.figure(
        "runs/fov-condition-holds/image_plane.png",
        "Section III-A: a start where the sufficient condition holds; the trajectories stay in the swept region",
    );
    ctx.commands_of(fig);
    Ok(())
}

fn beyond_noise(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Beyond: noise";
    let d = format!("{}", ctx.budget.vision_noise);
    let seed = ctx.seed.to_string();
    let (n178, _) = vision_run(
        ctx,
        fig,
        "beyond-178-d435i-noise",
        &[
            "--axis",
            "0,0,1",
            "--angle",
            "178",
            "--translation=0,0,-0.12",
            "--lambda",
            LAMBDA,
            "--duration",
            &d,
            "--d435i-noise",
            "--seed",
            &seed,
            "--reacquire-every",
            "30",
            "--keyframes",
            "2",
        ],
    )?;
    let (n122, _) = vision_run(
        ctx,
        fig,
        "beyond-122-d435i-noise",
        &[
            "--axis=0.2,-0.05,-0.98",
            "--angle",
            "122",
            "--translation=0,0,-0.12",
            "--pivot",
            "centroid",
            "--lambda",
            LAMBDA,
            "--duration",
            &d,
            "--d435i-noise",
            "--seed",
            &seed,
            "--reacquire-every",
            "30",
            "--keyframes",
            "2",
        ],
    )?;
    let (c178, i178) = kept("178-vision").context("Fig. 3 first")?;
    let (c122, i122) = kept("122-vision").context("Fig. 6 first")?;
    let e_at = |s: &[Sample], t: f64| {
        let e0 = s.first().map(|x| x.error_norm).unwrap_or(f64::NAN);
        s.iter()
            .rfind(|x| x.t <= t + 1e-9)
            .map(|x| x.error_norm / e0)
            .unwrap_or(f64::NAN)
    };
    let horizon = ctx.budget.vision_noise;
    ctx.push("## Beyond the paper — D435i-like depth noise and re-acquisition\n");
    ctx.push(&format!(
        "The Fig. 3 (178°) and Fig. 4/6 (122°) starts in the vision loop with D435i-like depth noise (σ = z²·0.08/(F·50 mm), 1 mm quantisation, seed {}) and vs3d's re-acquisition (the current image matched to the target again every 30 frames = 1 s, and whenever fewer than half of the matched features, or fewer than 40, are tracked; new matches that fit the rigid motion join the set), against the paper-like runs (no noise, match once). Compared at t = {horizon} s.\n\n| run | features at t = 0 → fewest | ‖e({horizon} s)‖/‖e(0)‖ | re-acquired | final pose error | inflections |\n|---|---|---|---|---|---|\n",
        ctx.seed
    ));
    let line = |name: &str, r: &vs3d::sim::vision::VisionResult| {
        format!(
            "| {name} | {} → {} | {} | {} features in {} attempts | {}° / {} mm | {} |\n",
            r.target_points.len(),
            r.summary.base.min_features,
            num(e_at(&r.samples, horizon), 4),
            r.summary.reacquisition.added,
            r.summary.reacquisition.attempts,
            num(r.summary.final_pose_error_deg, 3),
            num(1e3 * r.summary.final_pose_error_m, 2),
            times(&r.summary.base.inflection_times)
        )
    };
    let l1 = line("178°, D435i noise + re-acquisition", &n178);
    let l2 = line("122°, D435i noise + re-acquisition", &n122);
    ctx.push(&l1);
    ctx.push(&l2);
    let plain = |name: &str, s: &[Sample], infl: &[f64]| {
        let (deg, m) = kept_pose(name);
        let n0 = s.first().map(|x| x.n_features).unwrap_or(0);
        let nmin = s
            .iter()
            .filter(|x| x.t <= horizon + 1e-9)
            .map(|x| x.n_features)
            .min()
            .unwrap_or(0);
        format!(
            "| {} | {n0} → {nmin} | {} | none (match once) | {}° / {} mm (at the end of its run) | {} |\n",
            if name.starts_with("178") { "178°, paper-like (Fig. 3 run)" } else { "122°, paper-like (Fig. 6 run)" },
            num(e_at(s, horizon), 4), num(deg, 3), num(1e3 * m, 2), times(infl)
        )
    };
    let p1 = plain("178-vision", &c178, &i178);
    let p2 = plain("122-vision", &c122, &i122);
    ctx.push(&p1);
    ctx.push(&p2);
    error_chart(
        &ctx.out.join("beyond_noise_error_norm.png"),
        "Vision loop: paper-like runs vs D435i noise + re-acquisition",
        &[
            ("178°, paper-like".into(), &c178, &i178),
            (
                "178°, D435i noise + re-acquisition".into(),
                &n178.samples,
                &n178.summary.base.inflection_times,
            ),
            ("122°, paper-like".into(), &c122, &i122),
            (
                "122°, D435i noise + re-acquisition".into(),
                &n122.samples,
                &n122.summary.base.inflection_times,
            ),
        ],
    )?;
    ctx.push("\n‖e‖ is taken over the current feature set, so each re-acquisition that adds features makes it step up (the new features carry their whole remaining error); the final pose error (ground truth of the simulated camera) is the comparable measure. Depth noise enters s directly (3D features), which is what the paper's conclusion suggests avoiding by servoing on (u, v, z).\n");
    ctx.figure(
        "beyond_noise_error_norm.png",
        "Beyond the paper: the error norm of the vision runs with and without D435i-like noise",
    );
    ctx.commands_of(fig);
    Ok(())
}

fn lambda_sweep(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Beyond: λ·dt";
    let dt = 1.0 / 30.0;
    let products = [0.1, 0.5, 1.0, 1.5, 1.8, 1.95, 2.05, 2.2, 2.5];
    let horizon = 10.0;
    let mut free = Vec::new();
    let mut sat = Vec::new();
    let mut theory = Vec::new();
    let mut lines = String::from("| λ·dt | λ (s⁻¹) | ‖e(10 s)‖/‖e(0)‖, no saturation | same, saturated (1 m/s, 90 °/s) | linear model ∣1 − λdt∣^(10 s / dt) |\n|---|---|---|---|---|\n");
    let mut last_ok = None;
    let mut first_bad = None;
    for &x in &products {
        let lam = format!("{}", x / dt);
        let base = [
            "--axis=0.2,-0.05,-0.98",
            "--angle",
            "122",
            "--translation=0,0,-0.12",
            "--pivot",
            "centroid",
            "--lambda",
            &lam,
            "--duration",
            "10",
            "--ignore-fov",
            "--no-plots",
        ];
        let mut a = base.to_vec();
        a.extend(["--max-linear", "1000", "--max-angular", "1000000"]);
        let rf = ctx.geometry(fig, &format!("lambda-dt-{x}-unsaturated"), &a)?;
        let rs = ctx.geometry(fig, &format!("lambda-dt-{x}-saturated"), &base)?;
        let ratio = |r: &super::super::simulate::GeometryRun| {
            let s = &r.result.summary;
            let v = s.final_error_norm / s.initial_error_norm;
            if r.result.summary.completed {
                v
            } else {
                f64::INFINITY
            }
        };
        let (f, s) = (ratio(&rf), ratio(&rs));
        let th = (1.0f64 - x).abs().powf(horizon / dt);
        let conv = f.is_finite() && f < 1e-2;
        if conv {
            last_ok = Some(x);
        } else if first_bad.is_none() {
            first_bad = Some(x);
        }
        let fmt = |v: f64, r: &super::super::simulate::GeometryRun| {
            if v.is_finite() {
                format!("{v:.2e}")
            } else {
                format!(
                    "stopped: {}",
                    r.result.summary.stop_reason.clone().unwrap_or_default()
                )
            }
        };
        lines.push_str(&format!(
            "| {x} | {} | {} | {} | {th:.2e} |\n",
            num(x / dt, 1),
            fmt(f, &rf),
            fmt(s, &rs)
        ));
        let floor = 1e-16;
        if f.is_finite() {
            free.push((x, f.max(floor)));
        }
        if s.is_finite() {
            sat.push((x, s.max(floor)));
        }
        theory.push((x, th.clamp(floor, 1e6)));
    }
    plots::xy_chart(
        &ctx.out.join("lambda_dt_sweep.png"),
        &Chart {
            title: "Sampled loop at 30 fps: ‖e(10 s)‖/‖e(0)‖ against λ·dt (θ0 = 122°)".into(),
            x_desc: "λ·dt (dt = 1/30 s)".into(),
            y_desc: "‖e(10 s)‖ / ‖e(0)‖ (log)".into(),
            series: vec![
                Series {
                    label: "no saturation".into(),
                    points: free.clone(),
                    style: SeriesStyle::Line(2),
                    colour: 0,
                },
                Series {
                    label: String::new(),
                    points: free,
                    style: SeriesStyle::Markers,
                    colour: 0,
                },
                Series {
                    label: "saturated 1 m/s, 90 °/s".into(),
                    points: sat.clone(),
                    style: SeriesStyle::Line(2),
                    colour: 1,
                },
                Series {
                    label: String::new(),
                    points: sat,
                    style: SeriesStyle::Markers,
                    colour: 1,
                },
                Series {
                    label: "linear model |1 − λdt|^k (clipped at 1e6)".into(),
                    points: theory,
                    style: SeriesStyle::Dashed,
                    colour: 2,
                },
            ],
            log_y: true,
            vlines: vec![
                ("λdt = 1 (dead-beat)".into(), 1.0),
                ("λdt = 2 (bound)".into(), 2.0),
            ],
            size: (1100, 700),
        },
    )?;
    ctx.push("## Beyond the paper — the gain against the sampled-data bound\n");
    ctx.push(&format!(
        "Proposition 3 holds \"for any λ > 0\" in continuous time. A camera delivers features every dt (1/30 s at 30 fps) and the twist is held in between, so on Im(L) the error evolves as e_I(k+1) ≈ (1 − λ dt) e_I(k): monotone for λ dt < 1, oscillating for 1 < λ dt < 2, divergent beyond 2. The 122° start, image bounds ignored, 10 s, with and without the velocity saturation: the loop converged for λ·dt up to {} and stopped converging from λ·dt = {} (λ = {} s⁻¹ at 30 fps). Past the bound the saturation keeps the error bounded, chattering at the velocity limits, but the loop does not converge either (table). A user at 30 fps must keep λ well below 60 s⁻¹ (λ < 30 s⁻¹ for no overshoot); the paper's regime (λ ≈ 0.2 s⁻¹) is far inside.\n\n{lines}\n",
        last_ok.map(|x| x.to_string()).unwrap_or_else(|| "—".into()),
        first_bad.map(|x| x.to_string()).unwrap_or_else(|| "— (none in the sweep)".into()),
        first_bad.map(|x| num(x / dt, 1)).unwrap_or_else(|| "—".into())
    ));
    ctx.figure(
        "lambda_dt_sweep.png",
        "Beyond the paper: final error against λ·dt, with the bounds λdt = 1 and λdt = 2",
    );
    ctx.commands_of(fig);
    Ok(())
}
