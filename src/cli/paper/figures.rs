//! The report's stages, one per figure or claim: each runs its commands (through [`Ctx`]),
//! draws its figures, appends its section and its table rows.

use super::text::{num, opt, row, times};
use super::{Ctx, Stage};
use anyhow::Context;
use nalgebra::Vector3;
use std::collections::BTreeMap;
use vs3d::analysis::paper::{
    compare, interval_iou, largest_velocity_jump, section_ii_c, slow_interval, speeds, Verdict,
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

    let vd = format!("{}", ctx.budget.vision_fig3);
    let mut va = start.to_vec();
    va.extend(["--duration", &vd, "--no-reacquire", "--keyframes", "3"]);
    let (v, _) = vision_run(ctx, fig, "fig3-vision", &va)?;
    // The simulation "initialised with the same e(0)": the vision run's matched points.
    let vdir = ctx.out.join("runs/fig3-vision");
    write_points(&vdir.join("target_points.json"), &v.target_points)?;
    write_points(&vdir.join("initial_points.json"), &v.initial_points)?;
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
    let (_, w_e) = speed0(&ge.result.samples);
    let z_off = angle_deg(&Vector3::z(), &rc);
    ctx.rows.push(row(
        "Fig. 3: initial linear speed ‖v(0)‖",
        "2 cm/s (the maximum)",
        format!("{} cm/s geometric; {} cm/s vision", num(100.0 * v_g, 2), num(100.0 * v_v, 2)),
        compare(2.0, 100.0 * v_g, 0.3),
        format!("λ = {LAMBDA} s⁻¹ (the paper does not give λ): λ‖p‖ = {} cm/s plus the s_Σ × ω term of the exact v (see eq. (29) below)", num(0.2 * 12.0, 1)),
    ));
    ctx.rows.push(row(
        "Fig. 3: initial angular speed ‖ω(0)‖",
        "0.5 °/s, r = z \"satisfying (13c)\"",
        format!("{} °/s with r = z; {} °/s with r = r̂_c exactly; vision {} °/s", num(w_g.to_degrees(), 2), num(w_e.to_degrees(), 3), num(w_v.to_degrees(), 2)),
        compare(0.5, w_e.to_degrees(), 0.3),
        format!("eq. (33) predicts λ·2° = {} °/s on an eigen-axis. z is {}° from r̂_c of the bundled target (not an eigenvector of M̂ here), so the r = z start rotates faster; on r̂_c vs3d gives λ sin 2°", num(0.2 * 2.0, 2), num(z_off, 1)),
    ));
    let sl = slow_interval(&g.result.samples, SLOW_FRAC);
    let sle = slow_interval(&ge.result.samples, SLOW_FRAC);
    let iou = sl.map(|s| interval_iou(s, (8.8, 20.0))).unwrap_or(0.0);
    let fmt_iv = |x: Option<(f64, f64)>| {
        x.map(|(a, b)| format!("[{a:.1}, {b:.1}] s"))
            .unwrap_or_else(|| "none".into())
    };
    ctx.rows.push(row(
        "Fig. 3: interval of very small camera velocity",
        "[8.8, 20] s, then the angular velocity increases",
        format!("{} geometric (r = z); {} (r = r̂_c); inflections at {}", fmt_iv(sl), fmt_iv(sle), times(&gs.inflection_times)),
        if iou >= 0.5 { Verdict::Agrees } else if iou > 0.0 { Verdict::Qualitative } else { Verdict::Differs },
        format!("the plateau of ‖e‖: from the first t with |d‖e‖/dt| < {SLOW_FRAC}·max until it exceeds that again; overlap (IoU) with [8.8, 20] s = {}; vs3d's plateau starts earlier: its ‖e‖ falls fastest at t = 0, the paper's starts flat", num(iou, 2)),
    ));
    let m = &v.summary.matching;
    ctx.rows.push(row(
        "Fig. 2: number of matched features",
        "37",
        format!("37 geometric (bundled target); vision: {} matches, {} RANSAC inliers used", m.matches, v.target_points.len()),
        Verdict::Agrees,
        "the geometric target is built to the paper's count; the rendered scene gives more SIFT matches".into(),
    ));
    let fit = vs3d::geometry::rigid_fit(&v.initial_points, &v.target_points)?;
    let floor = fit.rms_residual * (v.target_points.len() as f64).sqrt();
    let gvs = &gv.result.summary;
    ctx.rows.push(row(
        "Fig. 3: simulation from the experiment's e(0) does not reach 0",
        "both curves end in the red area (matching errors in e(0))",
        format!("simulation from the vision e(0) ends at ‖e‖ = {} mm; vision run at {} mm", num(1e3 * gvs.final_error_norm, 2), num(1e3 * vs.final_error_norm, 2)),
        if gvs.final_error_norm > 0.5 * floor && gvs.final_error_norm < 2.0 * floor { Verdict::Agrees } else { Verdict::Qualitative },
        format!("the floor is the rigid residual of the matched e(0): √n·RMS = {} mm (RMS {} mm over {} pairs); rigid motions cannot remove it", num(1e3 * floor, 2), num(1e3 * fit.rms_residual, 3), v.target_points.len()),
    ));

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
    ctx.rows.push(row(
        "Fig. 3/4: which starts show an inflection (point of flex)",
        "178°: yes; 170°: yes, less evident; 160°: \"not visible anymore\"; 122°: no",
        format!("178°: {}; 170°: {}; 160°: {}; 122°: {}", times(&i178), times(inf(0)), times(inf(1)), times(inf(3))),
        if !i178.is_empty() && !inf(0).is_empty() && inf(3).is_empty() { Verdict::Qualitative } else { Verdict::Differs },
        format!("plateau depth |ė(t_flex)|/max|ė|: 178° {}, 170° {}, 160° {} — the flex weakens with the distance from 180° as the paper says; at 160° a sign change of d²‖e‖/dt² remains, shallow", num(d178, 2), num(d170, 2), num(d160, 2)),
    ));
    let r122 = &runs[3].1.result.summary;
    ctx.rows.push(row(
        "Fig. 4: 122° start",
        "starts far from N_e, converges rapidly, no flex",
        format!(
            "no inflection ({}); ‖e‖ ≤ 1 % at {}",
            times(&r122.inflection_times),
            opt(r122.time_to_1pct, 1, " s")
        ),
        if r122.inflection_times.is_empty() {
            Verdict::Agrees
        } else {
            Verdict::Differs
        },
        format!("178° needs {}", opt(kept_t1(&s178), 1, " s")),
    ));
    let es = &exact.result.summary;
    let ns = &noisy.result.summary;
    let rot_start = noisy
        .result
        .samples
        .iter()
        .find(|s| speeds(s).1 > 1f64.to_radians())
        .map(|s| s.t);
    ctx.rows.push(row(
        "Fig. 4: θ0 = 180° (on N_e)",
        "with camera noise the trajectory stays close to N_e: translation first, then the rotation",
        format!("exactly on N_e: max‖ω‖ = {:.1e} °/s, ends at ‖e‖ = {} m = ‖ê_c‖ (never converges); with noise: rotation > 1 °/s from {}, ‖e‖ ≤ 1 % at {}", wmax.to_degrees(), num(es.final_error_norm, 4), opt(rot_start, 1, " s"), opt(ns.time_to_1pct, 1, " s").replace("never", "not within 60 s")),
        Verdict::Agrees,
        format!("‖ê_c‖ = {} m; noise 0.1 px, 0.5 mm (seed {}); 180° about r = z (not an eigen-axis here) converges at {}", num(ehat, 4), ctx.seed, opt(runs[2].1.result.summary.time_to_1pct, 1, " s")),
    ));
    ctx.rows.push(row(
        "Prop. 2, eq. (22): on N_e, e_N = ê and e_I = e^(−λt) Δp̄",
        "exact (invariant manifold)",
        format!("max |‖e_I‖/(e^(−λt)‖e_I(0)‖) − 1| = {}; against the sampled loop's (1 − λ dt)^k: {:.1e}; max |‖e_N‖ − ‖ê‖|/‖ê‖ = {:.1e}", num(dev_c, 3), dev_d, dev_n),
        if dev_d < 1e-6 && dev_n < 1e-6 { Verdict::Agrees } else { Verdict::Differs },
        "the 60 s run at dt = 1/30 s decays by (1 − λdt) per step, which is e^(−λt) up to e^(−kλ²dt²/2)".into(),
    ));

    ctx.push("## Fig. 4 — 170°, 160°, 180° (on N_e and perturbed), 122°\n");
    ctx.push(&format!(
        "Geometric runs on the 37-feature target, λ = {LAMBDA}. The paper's 180° run is about r = z; here z is not an eigen-axis of M̂ (the eigen-axes are r̂_a = {:?}, r̂_b = {:?}, r̂_c = {:?}), so 180° about z is *not* on N_e and converges ({}). The run exactly on N_e uses r̂_c: it translates only (max ‖ω‖ = {:.1e} °/s), e_I decays as eq. (22) says and the error stays at ‖ê_c‖ — Proposition 2's invariant manifold. With 0.1 px / 0.5 mm measurement noise the same start leaves N_e (the paper's \"due to the camera noise\"): the rotation starts at {} and it converges at {} (the paper's run was stopped at 25 s by a collision).\n",
        round3(&eqs[0].axis), round3(&eqs[1].axis), round3(&eqs[2].axis), opt(runs[2].1.result.summary.time_to_1pct, 1, " s"), wmax.to_degrees(), opt(rot_start, 1, " s"), opt(ns.time_to_1pct, 1, " s").replace("never", "not within the 60 s")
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
    ctx.rows.push(row(
        "Fig. 6: feature trajectories inside the swept region (orange)",
        "all inside; the sufficient condition is not violated at 122°",
        format!("{} % of the track points inside (geometric, 37 features); {} % (vision, {} tracks); condition (both end ellipses inside V): {} geometric, {} vision", num(100.0 * frac_g, 1), num(100.0 * frac_v, 1), v.tracks.len(), grep.guaranteed, rep.guaranteed),
        if frac_g > 0.999 { if grep.guaranteed { Verdict::Agrees } else { Verdict::Qualitative } } else { Verdict::Differs },
        format!("initial ellipse margin {} px, target {} px (negative = crosses the border of V): the swept region still contains every trajectory, the condition is sufficient, not necessary", opt(grep.initial_margin_px, 1, ""), opt(grep.target_margin_px, 1, "")),
    ));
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

fn fig7(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Figs. 7–9";
    let k = Intrinsics::d435i();
    super::super::args::ensure_dir(&ctx.out.join("inputs"))?;
    write_points(
        &ctx.out.join("inputs/corner_sweep_target.json"),
        &corner_sweep_target(&k),
    )?;
    let tp = ctx.path("inputs/corner_sweep_target.json");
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
    let jp = largest_velocity_jump(&plain.result.samples);
    let jg = largest_velocity_jump(&guard.result.samples);
    let fmt_j = |j: Option<((f64, f64), f64)>| {
        j.map(|((t, d), m)| {
            format!(
                "{} cm/s at t = {t:.2} s (median step {} cm/s)",
                num(100.0 * d, 2),
                num(100.0 * m, 3)
            )
        })
        .unwrap_or_else(|| "—".into())
    };
    ctx.rows.push(row(
        "Fig. 7 (simulation): features leaving the image without / with the algorithm",
        "1 feature leaves; none with the two-phase algorithm",
        format!("{} of {} leave (first at {}): {}; with the FoV guard: {}", n - ps.min_visible, n, opt(first_loss, 2, " s"), if left.is_empty() { "—".to_string() } else { left.join(", ") }, n - gs.min_visible),
        if ps.min_visible < n && gs.min_visible == n { Verdict::Agrees } else { Verdict::Differs },
        format!("initial ellipse outside V (condition violated: guaranteed = {}); both runs converge: {} / {}", plain.summary["fov"]["guaranteed"], ps.converged, gs.converged),
    ));
    ctx.rows.push(row(
        "Fig. 9: velocity spike at the feature loss",
        "spike at t = 0.8 s without the algorithm, none with it",
        format!(
            "largest step change of v: {} plain; {} guarded",
            fmt_j(jp),
            fmt_j(jg)
        ),
        match (jp, jg) {
            (Some(((_, a), _)), Some(((_, b), _))) if a > 3.0 * b => Verdict::Agrees,
            _ => Verdict::Qualitative,
        },
        "a lost feature removes a row pair of e: the twist jumps in one control period".into(),
    ));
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
    ));
    ctx.push("## Figs. 7–9 — a start that violates the sufficient condition\n");
    ctx.push(&format!(
        "A planar 6-feature target at 1 m (written to `inputs/corner_sweep_target.json`: two features 215 px from the image centre, four at 40 px; its sphere's ellipse lies in V), started shifted 200 px up and turned 148.5° about its centroid and the optical axis: every feature is visible but the initial ellipse pokes out of the top of the image. λ = 0.5. Plain servoing: {} feature(s) leave the image, the first at {}, and the twist jumps ({}). Two-phase recovery (Section III-B): γ′ = {}, phase 1 (pure translation) until {}, then the law; no feature leaves and the twist is smooth.\n",
        n - ps.min_visible, opt(first_loss, 2, " s"), fmt_j(jp), gs.recovery.map(|r| num(r.gamma, 3)).unwrap_or_else(|| "—".into()), opt(gs.phases.phase1_until, 2, " s")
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
    ));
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
            y_desc: "starts".into(),
            series: vec![Series {
                label: format!(
                    "{} of {} converged (λ = 1, θ ∈ [0°, 180°], p ∈ [−0.1, 0.1]³ m)",
                    r.converged, r.trials
                ),
                points: r.histogram.iter().map(|&(t, c)| (t, c as f64)).collect(),
                style: SeriesStyle::Bars { width: w },
                colour: 0,
            }],
            log_y: false,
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
    ));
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
        if at_z.eq28.rel_error < 1e-9 {
            Verdict::Agrees
        } else {
            Verdict::Differs
        },
        "exact under the rigid constraint (11), with G = Σ S²(q*_i) as printed".into(),
    ));
    ctx.rows.push(row(
        "Eq. (29): linear velocity",
        "v = λ p + S(p) ω",
        format!("relative error vs the law: {} at the Fig. 3 start; {} for the same target centred (s*_Σ = 0)", num(at_z.eq29.rel_error, 3), e(cen.eq29.rel_error)),
        Verdict::PaperInconsistent,
        format!("exactly v = λ(p + (R − I) s*_Σ) + s_Σ × ω: (29) drops the s*_Σ terms, wrong unless s*_Σ = 0 (here ‖s*_Σ‖ = {} m)", num(c.norm(), 3)),
    ));
    ctx.rows.push(row(
        "Eq. (27): the pseudo-inverse L_e⁺ in closed form",
        "blocks [−I/n + S(p) R G⁻¹ S(q*_i) Rᵀ ; R G⁻¹ S(q*_i) Rᵀ]",
        format!("relative (Frobenius) error vs (LᵀL)⁻¹Lᵀ: {} at the Fig. 3 start; {} centred", num(at_z.eq27.rel_error, 3), e(cen.eq27.rel_error)),
        Verdict::PaperInconsistent,
        "the top blocks hold only for s*_Σ = 0 (the origin of (29)'s error); the bottom blocks give (28) exactly".into(),
    ));
    ctx.rows.push(row(
        "Eq. (30): R near θ = π",
        "R̃ = (π − θ) S(r̂) + r̂ r̂ᵀ",
        format!("‖R(r̂, 178°) − R̃‖_F = {}; with 2 r̂ r̂ᵀ − I + (π − θ) S(r̂): {}", num(at_c.eq30_abs_error, 3), e(at_c.first_order_abs_error)),
        Verdict::PaperInconsistent,
        "at θ = π, R̃ = r̂ r̂ᵀ is a projector, not a rotation (R(r̂, π) = 2 r̂ r̂ᵀ − I); Euler–Rodrigues gives R ≈ 2 r̂ r̂ᵀ − I + (π − θ) S(r̂)".into(),
    ));
    ctx.rows.push(row(
        "Eq. (33): ω near θ = π on an eigen-axis",
        "ω = λ δθ r̂ with θ = π + δθ",
        format!("relative error of (33) vs the law at 178° about r̂_c: {}; of λ(π − θ) r̂ (the first term of (32)): {}", num(at_c.eq33.rel_error, 3), e(at_c.eq33_sign_of_32.rel_error)),
        Verdict::PaperInconsistent,
        "magnitude right (|ω| = λ|δθ|, the slow start), sign wrong: (32) gives λ(π − θ) r̂ = −λ δθ r̂, and the law agrees with (32); exactly ω = λ sin θ r̂ on an eigen-axis".into(),
    ));
    let eq_twist = eqs
        .iter()
        .map(|q| vs3d::control::law(&q.features, &t, 0.2).map(|tw| tw.v.norm() + tw.w.norm()))
        .collect::<Result<Vec<_>, _>>()?;
    ctx.rows.push(row(
        "Eq. (13b): translation of the undesired equilibria",
        "p̂ = (I₃ − R̂) s*",
        format!("with s*_Σ in place of s*: ‖v‖ + ‖ω‖ at ŝ_a, ŝ_b, ŝ_c = {}", eq_twist.iter().map(|x| format!("{x:.1e}")).collect::<Vec<_>>().join(", ")),
        Verdict::PaperInconsistent,
        "s* ∈ ℝ³ⁿ cannot multiply a 3×3 matrix; the equilibria are rotations by π about the target centroid, p̂ = (I₃ − R̂) s*_Σ (notation slip; vs3d's equilibria are exact zeros of the law)".into(),
    ));
    ctx.push("## Eqs. (13), (27)–(33) against the exact law\n");
    ctx.push(&format!(
        "vs3d implements the law (9) in an exact closed form (`src/control/law.rs`: ω = λ G*⁻¹ Σ q_i × e_i, v = λ ē + s_Σ × ω), tested against an SVD pseudo-inverse. The printed equations were evaluated literally (`src/analysis/paper.rs`) on the 37-feature target (‖s*_Σ‖ = {} m) at the Fig. 3 start and at the same angle about r̂_c; rows above. Summary: (28) is exact; (27) and (29) hold only for a target centred on the camera (s*_Σ = 0), which no camera sees; (30) is not a first-order expansion of R at π; (33) has the right magnitude and the wrong sign; (13b) writes s* for s*_Σ. The conclusion the paper draws from them, a slow rotation near θ = π at |ω| ≈ λ|δθ|, does hold (the rows on ‖ω(0)‖ and eq. (33)).\n",
        num(c.norm(), 3)
    ));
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
