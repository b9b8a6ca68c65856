//! Fig. 4: the 170°, 160°, 180° (about z, exactly on N_e, perturbed) and 122° starts, and
//! Proposition 2's eq. (22) on the invariant manifold N_e.

use super::super::simulate::GeometryRun;
use super::common::{
    clipped_cloud, eq_lines, error_chart, first_time, flex_depth, kept_t1, round3,
};
use super::scenario::{Scenario, LAMBDA, TRANSLATION};
use super::text::{converges, num, one_percent_at, opt, row, times};
use super::Ctx;
use vs3d::analysis::paper::{speeds, Verdict};
use vs3d::analysis::{equilibria, Equilibrium};
use vs3d::report::plots::{self, Chart, Series, SeriesStyle};
use vs3d::trace::Sample;

/// Kept for the claims (Lemma 1, Prop. 2's eq. (26), (36)).
pub(super) const KEEPS: &[&str] = &["170", "160", "180-z", "122", "180-exact", "180-perturbed"];
/// The 178° curve of Fig. 3.
pub(super) const NEEDS: &[&str] = &["178"];

const FIG: &str = "Fig. 4";

/// The runs of Fig. 4.
struct Runs {
    /// 170°, 160°, 180° about z and 122°, with their labels.
    runs: Vec<(String, GeometryRun)>,
    /// 180° about r̂_c: exactly on N_e.
    exact: GeometryRun,
    /// The same with measurement noise.
    noisy: GeometryRun,
    /// The 178° run of Fig. 3 and its inflection times.
    s178: Vec<Sample>,
    i178: Vec<f64>,
    eqs: [Equilibrium; 3],
}

/// Eq. (22) on N_e, measured on the exact run.
struct Manifold {
    /// max |‖e_I‖/(e^(−λt)‖e_I(0)‖) − 1| and against (1 − λdt)^k.
    dev_c: f64,
    dev_d: f64,
    /// max |‖e_N‖ − ‖ê‖|/‖ê‖.
    dev_n: f64,
    /// max ‖ω‖ (rad/s).
    wmax: f64,
    ehat: f64,
}

pub(super) fn fig4(ctx: &mut Ctx) -> anyhow::Result<()> {
    let r = run(ctx)?;
    charts(ctx, &r)?;
    let m = manifold(ctx, &r)?;
    rows(ctx, &r, &m);
    section(ctx, &r, &m);
    ctx.commands_of(FIG);
    Ok(())
}

fn run(ctx: &mut Ctx) -> anyhow::Result<Runs> {
    let fig = FIG;
    let t37 = super::common::target37()?;
    let eqs = equilibria(&t37)?;
    let ax_c = Scenario::axis_word(&eqs[2].axis);
    let mut runs = Vec::new();
    for ang in ["170", "160", "180"] {
        let a = Scenario::new()
            .args(["--axis", "0,0,1", TRANSLATION])
            .lambda(LAMBDA)
            .duration(60.0)
            .flag("--angle", ang);
        runs.push((
            format!("{ang}°, r = z"),
            ctx.geometry(fig, &format!("fig4-{ang}"), &a)?,
        ));
    }
    runs.push((
        "122°, r = [0.2, −0.05, −0.98]".into(),
        ctx.geometry(fig, "fig4-122", &Scenario::start_122().duration(60.0))?,
    ));
    let exact = ctx.geometry(
        fig,
        "fig4-180-exact-manifold",
        &Scenario::about_centroid(&ax_c, "180").duration(60.0),
    )?;
    let noisy = ctx.geometry(
        fig,
        "fig4-180-perturbed",
        &Scenario::about_centroid(&ax_c, "180")
            .duration(60.0)
            .flag("--pixel-noise", "0.1")
            .flag("--depth-noise", "0.0005")
            .flag("--seed", ctx.seed),
    )?;
    for (name, r) in [
        ("170", &runs[0].1),
        ("160", &runs[1].1),
        ("180-z", &runs[2].1),
        ("122", &runs[3].1),
    ] {
        ctx.kept.keep_geom(name, r);
    }
    ctx.kept.keep_geom("180-exact", &exact);
    ctx.kept.keep_geom("180-perturbed", &noisy);
    let k178 = ctx.kept.geom("178")?;
    let (s178, i178) = (k178.samples.clone(), k178.inflections().to_vec());
    Ok(Runs {
        runs,
        exact,
        noisy,
        s178,
        i178,
        eqs,
    })
}

/// ‖e‖ over time and the (‖e_N‖, ‖e_I‖) plane of every start.
fn charts(ctx: &mut Ctx, r: &Runs) -> anyhow::Result<()> {
    let Runs {
        runs,
        exact,
        noisy,
        s178,
        i178,
        eqs,
    } = r;
    let t37 = super::common::target37()?;
    let mut chart: Vec<(String, &[Sample], &[f64])> = vec![("178°, r = z".into(), s178, i178)];
    for (l, r) in runs {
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
    let cloud = clipped_cloud(&t37, 0.18, 20000, ctx.seed, &all, eqs);
    plots::projection_plane_multi(
        &ctx.out.join("fig4_projection_plane.png"),
        &plane,
        &eq_lines(eqs),
        &cloud,
        "Fig. 4: error trajectories on (‖e_N‖, ‖e_I‖)",
    )?;

    Ok(())
}

/// Eq. (22) on N_e: the deviations and the chart.
fn manifold(ctx: &mut Ctx, r: &Runs) -> anyhow::Result<Manifold> {
    let Runs {
        runs,
        exact,
        noisy,
        eqs,
        ..
    } = r;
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

    Ok(Manifold {
        dev_c,
        dev_d,
        dev_n,
        wmax,
        ehat,
    })
}

fn rows(ctx: &mut Ctx, r: &Runs, m: &Manifold) {
    let Runs {
        runs,
        exact,
        noisy,
        s178,
        i178,
        ..
    } = r;
    let Manifold {
        dev_c,
        dev_d,
        dev_n,
        wmax,
        ehat,
    } = *m;
    let (s178, i178) = (s178.as_slice(), i178.as_slice());
    // Rows.
    let inf = |i: usize| &runs[i].1.result.summary.inflection_times;
    let depth =
        |s: &[Sample], ts: &[f64]| ts.first().map(|t| flex_depth(s, *t)).unwrap_or(f64::NAN);
    let d178 = depth(s178, i178);
    let d170 = depth(&runs[0].1.result.samples, inf(0));
    let d160 = depth(&runs[1].1.result.samples, inf(1));
    let has = |v: &[f64]| !v.is_empty();
    let mut broken = Vec::new();
    if !has(i178) {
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
        format!("178°: {}; 170°: {}; 160°: {}; 122°: {}", times(i178), times(inf(0)), times(inf(1)), times(inf(3))),
        if broken.is_empty() { Verdict::Agrees } else { Verdict::Differs },
        format!("{}plateau depth ∣ė(t_flex)∣/max∣ė∣: 178° {}, 170° {}, 160° {} — the flex weakens away from 180° as the paper says, but at 160° it is still there", if broken.is_empty() { String::new() } else { format!("{}; ", broken.join(", ")) }, num(d178, 2), num(d170, 2), num(d160, 2)),
    ).rule("an inflection = a sign change of d²‖e‖/dt² (geometric runs, r = z): agrees iff 178° and 170° have one and 160° and 122° none; else differs"));
    let r122 = &runs[3].1.result.summary;
    let t178 = kept_t1(s178);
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
    let rot_start = rotation_start(&noisy.result.samples);
    let on_ne = wmax < 1e-9 && (es.final_error_norm - ehat).abs() <= 1e-6 * ehat;
    let lam = 0.2;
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
}

/// When the perturbed 180° run starts to rotate: the first ‖ω‖ above 1 °/s.
fn rotation_start(samples: &[Sample]) -> Option<f64> {
    first_time(samples, |s| speeds(s).1 > 1f64.to_radians())
}

fn section(ctx: &mut Ctx, r: &Runs, m: &Manifold) {
    let Runs {
        runs, noisy, eqs, ..
    } = r;
    let wmax = m.wmax;
    let ns = &noisy.result.summary;
    let rot_start = rotation_start(&noisy.result.samples);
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
}
