//! The claims of Sections II–III the figures do not show, each checked on runs: Lemma 1,
//! Propositions 1 and 2, the radius invariance (36), a start where the FoV condition holds, and
//! two slips of the paper.

use super::common::{bundled_scene, inside_swept, sci, swept_of, target37};
use super::kept::{Geom, Vision};
use super::scenario::{Scenario, LAMBDA};
use super::section3;
use super::text::{converges, num, opt, row};
use super::Ctx;
use anyhow::Context;
use nalgebra::Vector3;
use vs3d::analysis::paper::{
    kernel_dims, proposition1_deviation, replay_points, sphere_radius, stacked_distance, Verdict,
};
use vs3d::analysis::{equilibria, Equilibrium};
use vs3d::report::plots::{self, Chart, Series, SeriesStyle};

/// Runs of Figs. 3 and 4.
pub(super) const NEEDS: &[&str] = &[
    "178",
    "170",
    "160",
    "180-z",
    "122",
    "180-exact",
    "180-perturbed",
    "178-vision",
    "122-vision",
];

/// The claims of Sections II–III the figures do not show, each checked on runs.
pub(super) fn claims(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Claims";
    let t = target37()?;
    let eqs = equilibria(&t)?;
    ctx.push("## Claims the figures do not show\n");
    lemma1(ctx)?;
    let count_p1 = proposition1(ctx, &t, &eqs)?;
    let t_bar = proposition2(ctx, &eqs)?;
    radius(ctx, &t)?;
    centroid_path(ctx, &t)?;
    let holds = fov_holds(ctx, fig)?;
    section3::ellipse_row(ctx);
    let holds_vision = section3::vision_holds(ctx, fig, &bundled_scene("central_object.json"))?;
    let geoms: Vec<(&str, Geom)> = vec![
        ("178°", ctx.kept.geom("178")?.clone()),
        ("122°", ctx.kept.geom("122")?.clone()),
        ("160°", ctx.kept.geom("160")?.clone()),
        ("the start where the condition holds", holds),
    ];
    let visions: Vec<(&str, Vision)> = vec![
        ("178° (Fig. 3)", ctx.kept.vision("178-vision")?.clone()),
        ("122° (Fig. 6)", ctx.kept.vision("122-vision")?.clone()),
        ("the vision start where the condition holds", holds_vision),
    ];
    section3::containment_row(
        ctx,
        &geoms.iter().map(|(l, g)| (*l, g)).collect::<Vec<_>>(),
        &visions.iter().map(|(l, v)| (*l, v)).collect::<Vec<_>>(),
    );
    slips(ctx)?;
    ctx.push(&format!(
        "Lemma 1 is checked at the end of the converging geometric runs, Proposition 1 on {count_p1} random translations of each undesired equilibrium, the second half of Proposition 2 on the perturbed 180° run (its ‖e − ê‖ falls while the camera translates and grows from t̄ = {} s, when the rotation the noise started takes over), the radius invariance (36) on the true features of three runs, the sufficient condition of Section III-A on a start where it holds, geometric and in the vision loop (so \"condition satisfied ⇒ features stay in view\" is exercised, not only its violation), the ellipse formulas (39)–(42) against a conic fitted to the projected contour of random spheres, and the convex-hull argument (every feature inside its step's projected sphere) on the geometric and vision runs. The γ′ search and the straight phase-1 paths of Section III-B are rows of Figs. 7–9. Rows above.\n",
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
    ctx.figure(
        "runs/fov-condition-holds-vision/image_plane.png",
        "Section III-A in the vision loop: a start where the sufficient condition holds (rendered central object)",
    );
    ctx.commands_of(fig);
    Ok(())
}

/// Lemma 1 / eq. (17) at the end of the converging runs.
fn lemma1(ctx: &mut Ctx) -> anyhow::Result<()> {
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
        let g = ctx.kept.geom(name)?.clone();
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
    let ex = ctx.kept.geom("180-exact")?.clone();
    let ex_last = ex.samples.last().context("empty run")?;
    let vis_ratio = ctx
        .kept
        .vision("178-vision")?
        .samples
        .last()
        .map(|x| x.error_norm / x.e_i_norm)
        .unwrap_or(f64::NAN);
    ctx.rows.push(row(
        "Lemma 1, eq. (17): ‖e‖/‖e_I‖ → 1",
        "for every trajectory starting in a neighbourhood of e = 0 without the points (13)",
        format!("|‖e‖/‖e_I‖ − 1| at the end of the geometric runs: {}", parts.join("; ")),
        if all_converged && worst <= 1e-3 { Verdict::Agrees } else { Verdict::Differs },
        format!("on N_e (180° about r̂_c, excluded by the lemma) the ratio ends at {}; the vision run (178°, {} s) ends at {} (its e_N keeps the residual of the non-rigid matched e(0): the red area)", sci(ex_last.error_norm / ex_last.e_i_norm), ctx.budget.vision_fig3, num(vis_ratio, 3)),
    ).rule("agrees iff every listed run converged and ends with |‖e‖/‖e_I‖ − 1| ≤ 1e-3; else differs"));

    Ok(())
}

/// Proposition 1 over random translations of the equilibria; returns the count per equilibrium.
fn proposition1(
    ctx: &mut Ctx,
    t: &[Vector3<f64>],
    eqs: &[Equilibrium; 3],
) -> anyhow::Result<usize> {
    // Proposition 1 over random translations.
    let count_p1 = if ctx.quick { 200 } else { 2000 };
    let dev1 = proposition1_deviation(t, eqs, count_p1, 0.5, ctx.seed)?;
    ctx.rows.push(row(
        "Prop. 1: a translation of ŝ keeps e_N = ê",
        "for any translation Δp̄ = 1_n ⊗ Δp of ŝ_a, ŝ_b, ŝ_c",
        format!("max ‖ẽ_N − ê‖/‖ê‖ over {count_p1} random Δp ∈ [−0.5, 0.5]³ m for each of ŝ_a, ŝ_b, ŝ_c: {}", sci(dev1)),
        if dev1 <= 1e-9 { Verdict::Agrees } else { Verdict::Differs },
        format!("seed {}; e_N from vs3d's closed-form projections (`control::projections`)", ctx.seed),
    ).rule("agrees iff the largest relative deviation is ≤ 1e-9; else differs"));

    Ok(count_p1)
}

/// Proposition 2's second half (eq. 26); returns t̄.
fn proposition2(ctx: &mut Ctx, eqs: &[Equilibrium; 3]) -> anyhow::Result<f64> {
    let ex = ctx.kept.geom("180-exact")?.clone();
    // Proposition 2, second half (eq. 26).
    let pe = ctx.kept.geom("180-perturbed")?.clone();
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

    Ok(t_bar)
}

/// The radius invariance (36).
fn radius(ctx: &mut Ctx, t: &[Vector3<f64>]) -> anyhow::Result<()> {
    // Radius invariance (36).
    let rho_star = sphere_radius(t);
    let mut rho_dev: f64 = 0.0;
    for name in ["178", "122", "180-perturbed"] {
        let g = ctx.kept.geom(name)?.clone();
        for p in replay_points(&g.initial, &g.samples, g.dt) {
            rho_dev = rho_dev.max((sphere_radius(&p) - rho_star).abs() / rho_star);
        }
    }
    let vis_rho = {
        let k = ctx.kept.vision("178-vision")?;
        let (a, b) = (&k.initial, &k.target);
        (sphere_radius(a) - sphere_radius(b)).abs() / sphere_radius(b).max(f64::MIN_POSITIVE)
    };
    ctx.rows.push(row(
        "Section III-A, (36): ρ_s is the same for s and s*",
        "ρ_s remains constant by the rigid motion constraint",
        format!("max |ρ_s(t) − ρ*_s|/ρ*_s over every step of the 178°, 122° and perturbed 180° runs: {} (ρ*_s = {} m)", sci(rho_dev), num(rho_star, 4)),
        if rho_dev <= 1e-9 { Verdict::Agrees } else { Verdict::Differs },
        format!("true features; on the vision run's matched points ρ_s(0) and ρ*_s differ by {} % (matching errors: the sphere of (36) is then only approximately the same)", num(100.0 * vis_rho, 2)),
    ).rule("agrees iff the relative change of ρ_s along the runs is ≤ 1e-9; else differs"));

    Ok(())
}

/// Section III-A, (37)–(38): the centroid of the features moves on the straight segment from
/// s_Σ(0) to s*_Σ (ṡ_Σ = −λ ē for the law (9), also when the twist is scaled by the
/// saturation), measured on the true features of the sampled loop (SE(3) steps held for dt).
fn centroid_path(ctx: &mut Ctx, t: &[Vector3<f64>]) -> anyhow::Result<()> {
    let cs = vs3d::geometry::centroid(t);
    let mut worst: f64 = 0.0;
    let mut back: f64 = 0.0;
    let mut parts = Vec::new();
    for (name, label) in [("178", "178°"), ("122", "122°"), ("160", "160°")] {
        let g = ctx.kept.geom(name)?.clone();
        let c0 = vs3d::geometry::centroid(&g.initial);
        let d = cs - c0;
        let len = d.norm().max(f64::MIN_POSITIVE);
        let u = d / len;
        let (mut dev, mut last_gamma, mut run_back) = (0.0f64, 0.0f64, 0.0f64);
        for p in replay_points(&g.initial, &g.samples, g.dt) {
            let c = vs3d::geometry::centroid(&p) - c0;
            let gamma = c.dot(&u) / len;
            dev = dev.max((c - u * c.dot(&u)).norm() / len);
            run_back = run_back.max(last_gamma - gamma);
            last_gamma = gamma;
        }
        worst = worst.max(dev);
        back = back.max(run_back);
        parts.push(format!("{label} {} (segment {} m)", sci(dev), num(len, 3)));
    }
    ctx.rows.push(row(
        "Section III-A, (37)–(38): the centroid moves on a straight line",
        "s_Σ(t) = s*_Σ + (s_Σ(0) − s*_Σ) e^(−λt): the segment from s_Σ(0) to s*_Σ",
        format!("largest distance of s_Σ(t) from the segment / its length, sampled loop (dt = 1/30 s): {}; largest step back along it (γ decreasing): {}", parts.join(", "), sci(back)),
        if worst <= 1e-3 && back <= 1e-9 { Verdict::Agrees } else { Verdict::Differs },
        "true features replayed from the recorded twists (each held for dt, the SE(3) exponential): within a step the features move on helices, so the centroid leaves the line only by what one step's rotation bends it".into(),
    ).rule("agrees iff on every listed run the centroid stays within 1e-3 of the segment's length from it and never moves back along it (by more than 1e-9); else differs"));
    Ok(())
}

/// A start where the sufficient condition of Section III-A holds: the 37-feature target
/// turned 90° about [0.2, −0.1, 0.97] through its centroid and moved 5 cm away (no gain).
pub(super) fn fov_holds_start() -> Scenario {
    Scenario::new().args([
        "--axis=0.2,-0.1,0.97",
        "--angle",
        "90",
        "--translation=0.02,-0.01,0.05",
        "--pivot",
        "centroid",
    ])
}

/// The sufficient condition holds ⇒ the features stay in view; returns the run.
fn fov_holds(ctx: &mut Ctx, fig: &str) -> anyhow::Result<Geom> {
    // A start where the FoV condition holds.
    let g = ctx.geometry(
        fig,
        "fov-condition-holds",
        &fov_holds_start().lambda(LAMBDA).duration(60.0),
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

    Ok(Geom::of(&g))
}

/// ker L_e = ker L_eᵀ and Fig. 2's 120° vs 122°.
fn slips(ctx: &mut Ctx) -> anyhow::Result<()> {
    // The two slips.
    let g178 = ctx.kept.geom("178")?.clone();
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

    Ok(())
}
