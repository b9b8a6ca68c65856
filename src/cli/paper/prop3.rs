//! Proposition 3: the basin of attraction by Monte-Carlo (`vs3d basin`).

use super::scenario::Scenario;
use super::text::{num, opt, row};
use super::Ctx;
use vs3d::analysis::paper::Verdict;
use vs3d::report::plots::{self, Chart, Series, SeriesStyle};

pub(super) fn prop3(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Proposition 3";
    let r = ctx.basin(
        fig,
        &Scenario::new()
            .flag("--trials", ctx.budget.basin_trials)
            .flag("--seed", ctx.seed)
            .lambda("1"),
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
