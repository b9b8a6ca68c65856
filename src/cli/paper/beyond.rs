//! Beyond the paper: the vision loop with D435i-like depth noise and re-acquisition, and the
//! gain against the sampled-data bound λ·dt < 2.

use super::common::error_chart;
use super::scenario::Scenario;
use super::text::{num, times};
use super::Ctx;
use vs3d::report::plots::{self, Chart, Series, SeriesStyle};
use vs3d::trace::Sample;

/// The paper-like vision runs the noisy runs are compared with.
pub(super) const NOISE_NEEDS: &[&str] = &["178-vision", "122-vision"];

pub(super) fn noise(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Beyond: noise";
    let noise = |sc: Scenario| {
        sc.duration(ctx.budget.vision_noise)
            .arg("--d435i-noise")
            .flag("--seed", ctx.seed)
            .flag("--reacquire-every", "30")
            .flag("--keyframes", "2")
    };
    let (a178, a122) = (noise(Scenario::fig3()), noise(Scenario::start_122()));
    let (n178, _) = ctx.vision(fig, "beyond-178-d435i-noise", &a178)?;
    let (n122, _) = ctx.vision(fig, "beyond-122-d435i-noise", &a122)?;
    let k178 = ctx.kept.vision("178-vision")?.clone();
    let k122 = ctx.kept.vision("122-vision")?.clone();
    let (c178, i178) = (k178.samples.as_slice(), k178.inflections.as_slice());
    let (c122, i122) = (k122.samples.as_slice(), k122.inflections.as_slice());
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
        let (deg, m) = if name.starts_with("178") {
            k178.pose
        } else {
            k122.pose
        };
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
    let p1 = plain("178-vision", c178, i178);
    let p2 = plain("122-vision", c122, i122);
    ctx.push(&p1);
    ctx.push(&p2);
    error_chart(
        &ctx.out.join("beyond_noise_error_norm.png"),
        "Vision loop: paper-like runs vs D435i noise + re-acquisition",
        &[
            ("178°, paper-like".into(), c178, i178),
            (
                "178°, D435i noise + re-acquisition".into(),
                &n178.samples,
                &n178.summary.base.inflection_times,
            ),
            ("122°, paper-like".into(), c122, i122),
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

pub(super) fn lambda_sweep(ctx: &mut Ctx) -> anyhow::Result<()> {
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
        let base = Scenario::pose_122()
            .lambda(&lam)
            .duration(10.0)
            .args(["--ignore-fov", "--no-plots"]);
        let a = base
            .clone()
            .flag("--max-linear", "1000")
            .flag("--max-angular", "1000000");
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
