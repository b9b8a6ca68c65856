//! Beyond the paper: the interaction matrix (`--interaction current|desired|mean`) and ViSP's
//! adaptive gain (`--adaptive-gain L0,LINF,SLOPE0`), run and judged like the paper's law.
//!
//! The predictions come from `src/analysis/variants.rs`: on an eigen-axis at θ = π − δθ the
//! current and the desired law rotate at ‖ω‖ = λ sin θ (the slow start of eq. (33)), the mean
//! law at 2λ tan(θ/2) (fastest near π); all three have the paper's three undesired equilibria
//! and no other; an adaptive gain changes none of that, and near convergence it applies
//! λ(0) = λ₀, so the sampled loop is stable iff λ₀·dt < 2.

use super::super::simulate::GeometryRun;
use super::common::{clipped_cloud, eq_lines, error_chart, sci, target37};
use super::scenario::{Scenario, LAMBDA};
use super::text::{num, opt, row};
use super::Ctx;
use vs3d::analysis::equilibria;
use vs3d::analysis::paper::{peak_speeds, speeds, Verdict};
use vs3d::control::{AdaptiveGain, Gain, Interaction, Law};
use vs3d::report::plots;
use vs3d::trace::Sample;

const FIG: &str = "Beyond: interaction and gain";
const FIG_BASIN: &str = "Beyond: basin per interaction";
const FIG_GAIN: &str = "Beyond: adaptive gain";

/// ViSP's usual adaptive gain (λ₀, λ∞, λ'₀), the one of the parity tests.
const ADAPTIVE: (f64, f64, f64) = (4.0, 0.4, 30.0);

/// Runs of one start under the three interaction matrices, in [`Interaction::ALL`] order.
struct PerChoice {
    label: &'static str,
    runs: Vec<GeometryRun>,
}

pub(super) fn variants(ctx: &mut Ctx) -> anyhow::Result<()> {
    ctx.push("## Beyond the paper — the interaction matrix and the gain\n");
    ctx.push("ViSP's `vpServo` lets a user invert L(s) (`current`, the paper's law), L(s*) (`desired`, ViSP's default, constant) or L((s + s*)/2) (`mean`), and most use `vpAdaptiveGain`. vs3d implements the three (bit-for-bit with vpServo, `tests/parity_law.rs`) and derives their equilibria in `src/analysis/variants.rs` (README table \"Interaction matrix and gain\"): the same three undesired equilibria for every choice; `desired` has the current law's slow start (‖ω‖ = λ sin θ on an eigen-axis), `mean` has none (‖ω‖ = 2λ tan(θ/2), largest near π). Below, the paper's starts under each choice, the basin per choice, and the adaptive gain against a constant gain with the same initial speed.\n");
    let starts = interaction_runs(ctx)?;
    interaction_charts(ctx, &starts)?;
    interaction_rows(ctx, &starts)?;
    ctx.commands_of(FIG);
    basin_per_choice(ctx)?;
    ctx.commands_of(FIG_BASIN);
    adaptive_gain(ctx)?;
    gain_bound(ctx)?;
    ctx.commands_of(FIG_GAIN);
    Ok(())
}

fn interaction_runs(ctx: &mut Ctx) -> anyhow::Result<Vec<PerChoice>> {
    let t = target37()?;
    let eqs = equilibria(&t)?;
    let ax_c = Scenario::axis_word(&eqs[2].axis);
    let starts: [(&'static str, &'static str, Scenario); 3] = [
        ("178", "178°, r = z", Scenario::fig3()),
        ("122", "122°", Scenario::start_122()),
        (
            "178-c",
            "178°, r = r̂_c",
            Scenario::about_centroid(&ax_c, "178"),
        ),
    ];
    let mut out = Vec::new();
    for (name, label, sc) in starts {
        let mut runs = Vec::new();
        for i in Interaction::ALL {
            let mut a = sc.clone().duration(60.0).flag("--interaction", i.name());
            if name == "178-c" {
                a = a.arg("--no-plots");
            }
            runs.push(ctx.geometry(FIG, &format!("interaction-{name}-{}", i.name()), &a)?);
        }
        out.push(PerChoice { label, runs });
    }
    Ok(out)
}

fn interaction_charts(ctx: &mut Ctx, starts: &[PerChoice]) -> anyhow::Result<()> {
    let t = target37()?;
    let eqs = equilibria(&t)?;
    let mut chart: Vec<(String, &[Sample], &[f64])> = Vec::new();
    for s in &starts[..2] {
        for (i, r) in Interaction::ALL.iter().zip(&s.runs) {
            chart.push((
                format!("{}, {}", s.label, i.name()),
                &r.result.samples,
                &r.result.summary.inflection_times,
            ));
        }
    }
    error_chart(
        &ctx.out.join("interaction_error_norm.png"),
        "‖e‖/‖e(0)‖ per interaction matrix: the Fig. 3 (178°) and Fig. 4 (122°) starts, λ = 0.2",
        &chart,
    )?;
    let plane: Vec<(String, &[Sample])> = chart.iter().map(|(l, s, _)| (l.clone(), *s)).collect();
    let all: Vec<&[Sample]> = plane.iter().map(|p| p.1).collect();
    let cloud = clipped_cloud(&t, 0.18, 20000, ctx.seed, &all, &eqs);
    plots::projection_plane_multi(
        &ctx.out.join("interaction_projection_plane.png"),
        &plane,
        &eq_lines(&eqs),
        &cloud,
        "(‖e_N‖, ‖e_I‖) per interaction matrix: 178° (r = z) and 122°",
    )?;
    Ok(())
}

/// ‖ω(0)‖ predicted on an eigen-axis at θ (rad) for each choice, before saturation (rad/s).
fn predicted_w0(i: Interaction, lam: f64, theta: f64) -> f64 {
    match i {
        Interaction::Current | Interaction::Desired => lam * theta.sin(),
        Interaction::Mean => 2.0 * lam * (theta / 2.0).tan(),
    }
}

fn interaction_rows(ctx: &mut Ctx, starts: &[PerChoice]) -> anyhow::Result<()> {
    let lam: f64 = LAMBDA.parse().unwrap_or(0.2);
    let theta = 178f64.to_radians();
    // The runs are saturated at 90 °/s (uniform scaling of the twist): the prediction too.
    let w_max = 90f64.to_radians();
    let on_axis = &starts[2];
    let mut parts = Vec::new();
    let mut worst: f64 = 0.0;
    for (i, r) in Interaction::ALL.iter().zip(&on_axis.runs) {
        let w0 = r
            .result
            .samples
            .first()
            .map(speeds)
            .map(|x| x.1)
            .unwrap_or(f64::NAN);
        let pred = predicted_w0(*i, lam, theta);
        let pred_sat = pred.min(w_max);
        let dev = (w0 - pred_sat).abs() / pred_sat;
        worst = worst.max(if dev.is_finite() { dev } else { f64::INFINITY });
        parts.push(format!(
            "{} {} °/s (predicted {} °/s{})",
            i.name(),
            num(w0.to_degrees(), 3),
            num(pred.to_degrees(), 3),
            if pred > w_max {
                ", saturated to 90 °/s"
            } else {
                ""
            }
        ));
    }
    ctx.rows.push(row(
        "Beyond the paper: ‖ω(0)‖ at 178° about r̂_c per interaction matrix",
        "(analysis, src/analysis/variants.rs) current and desired: λ sin θ (slow start); mean: 2λ tan(θ/2)",
        parts.join("; "),
        if worst <= 0.01 { Verdict::Agrees } else { Verdict::Differs },
        format!("λ = {LAMBDA}, θ0 = 178°, p(0) = [0, 0, −0.12] m about the centroid; largest relative deviation {}; the mean law's start is {}× the current law's before saturation", sci(worst), num(predicted_w0(Interaction::Mean, lam, theta) / predicted_w0(Interaction::Current, lam, theta), 0)),
    ).rule("agrees iff every measured ‖ω(0)‖ is within 1 % of its prediction (the mean law's capped at the 90 °/s saturation); else differs"));

    let t1 = |r: &GeometryRun| r.result.summary.time_to_1pct;
    let fmt = |s: &PerChoice| {
        Interaction::ALL
            .iter()
            .zip(&s.runs)
            .map(|(i, r)| {
                let pk = peak_speeds(&r.result.samples);
                format!(
                    "{} {} (peak ‖ω‖ {} °/s)",
                    i.name(),
                    opt(t1(r), 1, " s"),
                    pk.map(|p| num(p.1 .1.to_degrees(), 1))
                        .unwrap_or_else(|| "—".into())
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let s178 = &starts[0];
    let (c, d, m) = (t1(&s178.runs[0]), t1(&s178.runs[1]), t1(&s178.runs[2]));
    let mean_first = matches!((c, d, m), (Some(c), Some(d), Some(m)) if m < c && m < d);
    let all_conv = starts[..2]
        .iter()
        .all(|s| s.runs.iter().all(|r| r.result.summary.converged));
    ctx.rows.push(row(
        "Beyond the paper: time to ‖e‖ ≤ 1 % per interaction matrix (Fig. 3 and Fig. 4 starts)",
        "(analysis) every choice converges from these starts; mean has no slow start near π",
        format!("178° (r = z): {}; 122°: {}", fmt(s178), fmt(&starts[1])),
        if all_conv && mean_first { Verdict::Agrees } else { Verdict::Differs },
        "λ = 0.2, 60 s, saturation 1 m/s and 90 °/s; the image trajectories differ: desired and mean move the features on other paths than current (figures)".into(),
    ).rule("agrees iff all six runs converge within 60 s and at 178° (r = z) mean reaches 1 % before current and desired; else differs"));

    ctx.push("\n### The Fig. 3 and Fig. 4 starts under each interaction matrix\n");
    ctx.push("Geometric runs on the 37-feature target, λ = 0.2, 60 s. The rows \"‖ω(0)‖ at 178° about r̂_c\" and \"time to ‖e‖ ≤ 1 %\" of the table hold the figures.\n");
    ctx.figure(
        "interaction_error_norm.png",
        "‖e‖/‖e(0)‖ per interaction matrix, 178° (r = z) and 122°",
    );
    ctx.figure(
        "interaction_projection_plane.png",
        "The same runs on the (‖e_N‖, ‖e_I‖) plane",
    );
    for (s, name) in starts[..2].iter().zip(["178", "122"]) {
        for i in Interaction::ALL {
            ctx.figure(
                &format!("runs/interaction-{name}-{}/image_plane.png", i.name()),
                &format!(
                    "Feature trajectories in the image, {}, {}",
                    s.label,
                    i.name()
                ),
            );
        }
    }
    Ok(())
}

fn basin_per_choice(ctx: &mut Ctx) -> anyhow::Result<()> {
    let mut parts = Vec::new();
    let mut all = true;
    for i in Interaction::ALL {
        let r = ctx.basin(
            FIG_BASIN,
            &Scenario::new()
                .flag("--trials", ctx.budget.basin_trials)
                .flag("--seed", ctx.seed)
                .lambda("1")
                .flag("--interaction", i.name()),
        )?;
        all &= r.converged == r.trials;
        parts.push(format!(
            "{}: {} / {} converged, median {}, p95 {}, max {}",
            i.name(),
            r.converged,
            r.trials,
            opt(r.time_to_1pct.median, 2, " s"),
            opt(r.time_to_1pct.p95, 2, " s"),
            opt(r.time_to_1pct.max, 2, " s")
        ));
    }
    ctx.rows.push(row(
        "Beyond the paper: the basin Monte-Carlo per interaction matrix",
        "(analysis) the same three undesired equilibria for every choice: almost global convergence for each",
        parts.join("; "),
        if all { Verdict::Agrees } else { Verdict::Differs },
        format!("the Proposition 3 set-up (λ = 1, θ ∈ [0°, 180°], p ∈ [−0.1, 0.1]³ m, seed {}) under each choice", ctx.seed),
    ).rule("agrees iff every trial converges (‖e‖ ≤ 1 % within 60 s) under each of the three choices; else differs"));
    ctx.push("\n### The basin per interaction matrix\n");
    ctx.push("The Monte-Carlo of Proposition 3 with `--interaction` (row \"the basin Monte-Carlo per interaction matrix\").\n");
    Ok(())
}

/// The adaptive gain against the constant gain λ_c = λ(‖L⁺e(0)‖∞) that gives the same initial
/// twist, on the Fig. 3 and Fig. 4 starts.
fn adaptive_gain(ctx: &mut Ctx) -> anyhow::Result<()> {
    let (l0, linf, slope) = ADAPTIVE;
    let g = AdaptiveGain::new(l0, linf, slope)?;
    let spec = format!("{l0},{linf},{slope}");
    let mut parts = Vec::new();
    let mut ok = true;
    for (name, label, pose) in [
        ("178", "178° (r = z)", Scenario::fig3_pose()),
        ("122", "122°", Scenario::pose_122()),
    ] {
        let ad = ctx.geometry(
            FIG_GAIN,
            &format!("gain-{name}-adaptive"),
            &pose
                .clone()
                .flag("--adaptive-gain", &spec)
                .duration(60.0)
                .arg("--no-plots"),
        )?;
        let unit = Law {
            interaction: Interaction::Current,
            gain: Gain::Constant { lambda: 1.0 },
        };
        let x0 = unit.pinv_times_error(&ad.initial, &ad.target)?;
        let inf = x0.to_array().iter().fold(0.0f64, |a, c| a.max(c.abs()));
        let lam_c = format!("{:.6}", g.at(inf));
        let co = ctx.geometry(
            FIG_GAIN,
            &format!("gain-{name}-constant"),
            &pose.lambda(&lam_c).duration(60.0).arg("--no-plots"),
        )?;
        let s0 = |r: &GeometryRun| {
            r.result
                .samples
                .first()
                .map(speeds)
                .unwrap_or((f64::NAN, f64::NAN))
        };
        let ((va, wa), (vc, wc)) = (s0(&ad), s0(&co));
        let same = ((va - vc).abs() / vc).max((wa - wc).abs() / wc);
        let (ta, tc) = (
            ad.result.summary.time_to_1pct,
            co.result.summary.time_to_1pct,
        );
        let pk = |r: &GeometryRun| {
            peak_speeds(&r.result.samples)
                .map(|p| (p.0 .1, p.1 .1))
                .unwrap_or((f64::NAN, f64::NAN))
        };
        let ((pva, pwa), (pvc, pwc)) = (pk(&ad), pk(&co));
        ok &= same <= 1e-5 && matches!((ta, tc), (Some(a), Some(c)) if a < c);
        parts.push(format!(
            "{label}: λ_c = {lam_c} s⁻¹ (initial twists within {}); time to 1 % {} adaptive vs {} constant; peak ‖v‖ {} vs {} cm/s, peak ‖ω‖ {} vs {} °/s",
            sci(same),
            opt(ta, 1, " s"),
            opt(tc, 1, " s"),
            num(100.0 * pva, 2),
            num(100.0 * pvc, 2),
            num(pwa.to_degrees(), 1),
            num(pwc.to_degrees(), 1)
        ));
    }
    ctx.rows.push(row(
        &format!("Beyond the paper: adaptive gain {spec} against a constant gain with the same initial speed"),
        "(vpAdaptiveGain's purpose) a low gain far away, a high one near convergence: faster convergence for the same start speed",
        parts.join("; "),
        if ok { Verdict::Agrees } else { Verdict::Differs },
        format!("λ_c = λ(‖L⁺e(0)‖∞) (printed to 6 digits) so both runs start with the same twist; current interaction matrix, saturation 1 m/s and 90 °/s. {}", if ok { "".to_string() } else { format!("Near θ = π the unscaled twist L⁺e is small (the slow start of Section II-C), so the adaptive gain reads the start as near convergence and applies almost λ₀ = {l0}; as the rotation picks up ‖L⁺e‖∞ grows and the gain falls towards λ∞ = {linf}, so the run slows down where the constant gain keeps going: x = ‖L⁺e‖∞ does not tell a slow start from convergence") }),
    ).rule("agrees iff on both starts the initial twists agree within 1e-5 (relative) and the adaptive run reaches ‖e‖ ≤ 1 % sooner; else differs"));
    ctx.push("\n### The adaptive gain\n");
    ctx.push(&format!("`--adaptive-gain {spec}` (λ₀ = {l0}, λ∞ = {linf}, λ'₀ = {slope}, evaluated at ‖L⁺e‖∞ as vpServo does) against the constant gain that gives the same initial twist (row \"adaptive gain … same initial speed\"), and the sampled-data bound on λ(0) = λ₀ (row \"λ₀·dt\").\n"));
    Ok(())
}

/// Sampled-data stability of the adaptive gain: near convergence it applies λ₀, so the loop at
/// dt converges iff λ₀·dt < 2 (the λ·dt row above, with λ₀ in place of λ).
fn gain_bound(ctx: &mut Ctx) -> anyhow::Result<()> {
    let dt = 1.0 / 30.0;
    let (_, linf, slope) = ADAPTIVE;
    let mut parts = Vec::new();
    let mut ok = true;
    for x in [0.5, 1.5, 1.9, 2.1, 2.5] {
        let l0 = x / dt;
        let spec = format!("{},{linf},{slope}", num(l0, 1));
        let r = ctx.geometry(
            FIG_GAIN,
            &format!("gain-bound-{x}"),
            &Scenario::pose_122()
                .flag("--adaptive-gain", &spec)
                .duration(10.0)
                .args(["--ignore-fov", "--no-plots"])
                .flag("--max-linear", "1000")
                .flag("--max-angular", "1000000"),
        )?;
        let s = &r.result.summary;
        let ratio = if s.completed {
            s.final_error_norm / s.initial_error_norm
        } else {
            f64::INFINITY
        };
        let conv = ratio < 1e-2;
        ok &= conv == (x < 2.0);
        parts.push(format!(
            "λ₀·dt = {x}: {}",
            if ratio.is_finite() {
                format!("{ratio:.1e}")
            } else {
                "stopped".into()
            }
        ));
    }
    ctx.rows.push(row(
        "Beyond the paper: sampled-data stability of the adaptive gain against λ₀·dt",
        "(sampled loop near convergence) e(k+1) = (1 − λ₀ dt) e(k): converges iff λ₀·dt < 2",
        format!("‖e(10 s)‖/‖e(0)‖ with λ∞ = {linf}, λ'₀ = {slope}: {}", parts.join(", ")),
        if ok { Verdict::Agrees } else { Verdict::Differs },
        "122° start, dt = 1/30 s, image bounds ignored, no saturation: far away the gain is near λ∞ and the error falls; once ‖L⁺e‖∞ is small enough that λ(‖L⁺e‖∞)·dt > 2 it stops falling".into(),
    ).rule("converged = ‖e(10 s)‖/‖e(0)‖ < 1e-2: agrees iff the runs with λ₀·dt < 2 converge and those with λ₀·dt > 2 do not; else differs"));
    Ok(())
}
