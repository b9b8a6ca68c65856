//! Fig. 3: the 178° start about r = z, geometric and with vision in the loop, and the
//! geometric run from the vision run's matched e(0) (rows 1–5 of the table).

use super::super::simulate::GeometryRun;
use super::common::{angle_deg, clipped_cloud, eq_lines, error_chart, speed0, SLOW_FRAC};
use super::scenario::{Scenario, LAMBDA};
use super::text::{num, opt, row, times};
use super::Ctx;
use nalgebra::Vector3;
use vs3d::analysis::equilibria;
use vs3d::analysis::paper::{
    interval_iou, peak_speeds, settled, slow_interval, slow_twist_interval, speeds_over, Verdict,
};
use vs3d::report::plots;
use vs3d::sim::vision::VisionResult;
use vs3d::trace::Sample;

/// Kept for Fig. 4 (the 178° curve), the claims (Lemma 1, (36), ker L) and the noise runs.
pub(super) const KEEPS: &[&str] = &["178", "178-vision"];

const FIG: &str = "Fig. 3";

/// The four runs of Fig. 3.
struct Runs {
    /// 178° about z, 37 features.
    g: GeometryRun,
    /// 178° about the eigen-axis r̂_c.
    ge: GeometryRun,
    /// The vision run.
    v: VisionResult,
    /// The geometric run from the vision run's matched points.
    gv: GeometryRun,
}

pub(super) fn fig3(ctx: &mut Ctx) -> anyhow::Result<()> {
    let r = run(ctx)?;
    charts(ctx, &r)?;
    speed_rows(ctx, &r)?;
    floor_rows(ctx, &r)?;
    section(ctx, &r)?;
    ctx.commands_of(FIG);
    Ok(())
}

fn run(ctx: &mut Ctx) -> anyhow::Result<Runs> {
    let fig = FIG;
    let g = ctx.geometry(fig, "fig3-geometry", &Scenario::fig3().duration(60.0))?;
    let eqs = equilibria(&g.target)?;
    let ax_c = Scenario::axis_word(&eqs[2].axis);
    let ge = ctx.geometry(
        fig,
        "fig3-geometry-eigen-axis",
        &Scenario::about_centroid(&ax_c, "178").duration(60.0),
    )?;
    ctx.kept.keep_geom("178", &g);
    let va = Scenario::fig3().duration(ctx.budget.vision_fig3).args([
        "--no-reacquire",
        "--keyframes",
        "3",
    ]);
    let (v, _) = ctx.vision(fig, "fig3-vision", &va)?;
    // The simulation "initialised with the same e(0)": the vision run's matched points, which
    // `simulate` (vision mode) writes into its --out.
    let tp = ctx.path("runs/fig3-vision/target_points.json");
    let ip = ctx.path("runs/fig3-vision/initial_points.json");
    let gv = ctx.geometry(
        fig,
        "fig3-geometry-from-vision-e0",
        &Scenario::new()
            .flag("--target", tp)
            .flag("--initial", ip)
            .lambda(LAMBDA)
            .duration(60.0),
    )?;
    ctx.kept.keep_vision("178-vision", &v);
    Ok(Runs { g, ge, v, gv })
}

fn charts(ctx: &mut Ctx, r: &Runs) -> anyhow::Result<()> {
    let Runs { g, ge, v, gv } = r;
    let gs = &g.result.summary;
    let vs = &v.summary.base;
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

    Ok(())
}

/// Rows 1–3: the initial speeds and the slow interval.
fn speed_rows(ctx: &mut Ctx, r: &Runs) -> anyhow::Result<()> {
    let Runs { g, ge, v, .. } = r;
    let eqs = equilibria(&g.target)?;
    let rc = Vector3::from(eqs[2].axis);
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
    Ok(())
}

/// The matched-feature count and the floors of the simulation and the vision run (rows 4–5).
fn floor_rows(ctx: &mut Ctx, r: &Runs) -> anyhow::Result<()> {
    let Runs { v, gv, .. } = r;
    let vs = &v.summary.base;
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

    Ok(())
}

fn section(ctx: &mut Ctx, r: &Runs) -> anyhow::Result<()> {
    let Runs { g, v, .. } = r;
    let gs = &g.result.summary;
    let vs = &v.summary.base;
    let (v_g, w_g) = speed0(&g.result.samples);
    let (v_v, w_v) = speed0(&v.samples);
    let fit = vs3d::geometry::rigid_fit(&v.initial_points, &v.target_points)?;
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
    Ok(())
}
