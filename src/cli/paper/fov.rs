//! Figs. 7–9: a start that violates the sufficient condition, plain and with the two-phase
//! recovery (Section III-B), the blended guard beyond the paper, and Fig. 8 in the vision loop.

use super::super::simulate::GeometryRun;
use super::common::{bundled_scene, closest_to_border, first_time, write_points};
use super::scenario::Scenario;
use super::section3;
use super::text::{converges, count, num, opt, row};
use super::Ctx;
use nalgebra::Vector3;
use vs3d::analysis::paper::{compare, largest_twist_jump, twist_jerk, Verdict};
use vs3d::camera::Intrinsics;
use vs3d::sim::vision::VisionResult;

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

pub(super) fn fig7(ctx: &mut Ctx) -> anyhow::Result<()> {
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
    let base = Scenario::new()
        .flag("--target", &tp)
        .args([
            "--axis", "0,0,1", "--angle", "148.5", &tr, "--pivot", "centroid",
        ])
        .lambda("0.5")
        .duration(30.0);
    let plain = ctx.geometry(fig, "fig7-plain", &base)?;
    let ga = base.clone().arg("--fov-guard");
    let guard = ctx.geometry(fig, "fig7-fov-guard", &ga)?;
    let ba = ga.clone().flag("--fov-blend", "1");
    let blend = ctx.geometry(fig, "fig7-fov-guard-blend", &ba)?;
    let n = plain.target.len();
    let ps = &plain.result.summary;
    let gs = &guard.result.summary;
    let first_loss = first_time(&plain.result.samples, |s| s.visible < n);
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
    let (sw_v, sw_w, bl_v, bl_w) = blend_row(ctx, &guard, &blend, n);
    let bs = &blend.result.summary;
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
    let vision_guard = fig8(ctx, fig)?;
    section3::gamma_row(ctx, &guard);
    section3::phase1_row(ctx, &guard, vision_guard.as_ref());
    ctx.commands_of(fig);
    Ok(())
}

/// The samples of a guarded run from `before` steps before its first phase-2 step on (where
/// the paper's switch and the blend differ).
fn from_switch(r: &GeometryRun, before: usize) -> &[vs3d::trace::Sample] {
    let s = &r.result.samples;
    let i = s.iter().position(|x| x.phase == 2).unwrap_or(0);
    &s[i.saturating_sub(before)..]
}

/// Beyond the paper: the blended guard against the paper's switch, the largest one-period
/// twist changes from the last phase-1 step on; returns them (switch v, ω; blended v, ω).
fn blend_row(
    ctx: &mut Ctx,
    guard: &GeometryRun,
    blend: &GeometryRun,
    n: usize,
) -> (f64, f64, f64, f64) {
    let dv = |j: Option<((f64, f64), f64)>| j.map(|((_, d), _)| d).unwrap_or(f64::NAN);
    let steps_of = |r: &GeometryRun| {
        let s = from_switch(r, 1);
        (
            dv(largest_twist_jump(s, false)),
            dv(largest_twist_jump(s, true)),
        )
    };
    let (sw_v, sw_w) = steps_of(guard);
    let (bl_v, bl_w) = steps_of(blend);
    let bs = &blend.result.summary;
    let blend_ok = bl_v * 5.0 <= sw_v && bl_w * 5.0 <= sw_w && bs.min_visible == n;
    ctx.rows.push(row(
        "Beyond the paper: a smooth FoV guard (phase 1 blended into the law, T = 1 s)",
        "the paper switches in one period (Section III-B)",
        format!("largest one-period twist change from the switch on: ‖Δv‖ {} → {} cm/s, ‖Δω‖ {} → {} °/s (paper's switch → blended); features in view: {} of {n}; {}", num(100.0 * sw_v, 2), num(100.0 * bl_v, 3), num(sw_w.to_degrees(), 2), num(bl_w.to_degrees(), 3), bs.min_visible, converges(bs.time_to_1pct, 30.0)),
        if blend_ok { Verdict::Agrees } else { Verdict::Differs },
        format!("`--fov-guard --fov-blend 1`: at the first phase-2 step the twist repeats the last phase-1 twist and its difference to the law decays as e^(−t/1 s) (continuous sequencing, as ViSP's computeControlLaw(t)); step reduced {}× in v and {}× in ω; `--fov-guard` alone keeps the paper's switch", num(sw_v / bl_v, 1), num(sw_w / bl_w, 1)),
    ).rule("agrees iff the blended run's largest ‖Δv‖ and ‖Δω‖ from the switch on are both ≤ 1/5 of the paper's switch and no feature leaves the image; else differs"));
    jerk_row(ctx, guard, blend);
    (sw_v, sw_w, bl_v, bl_w)
}

/// The jerk of the commanded twist with the paper's switch and with the blend, from the last
/// phase-1 step on (where the two differ).
fn jerk_row(ctx: &mut Ctx, guard: &GeometryRun, blend: &GeometryRun) {
    let jerk_of = |r: &GeometryRun, angular: bool| {
        twist_jerk(from_switch(r, 2), angular)
            .map(|((_, j), rms)| (j, rms))
            .unwrap_or((f64::NAN, f64::NAN))
    };
    let (gv, gw) = (jerk_of(guard, false), jerk_of(guard, true));
    let (bv, bw) = (jerk_of(blend, false), jerk_of(blend, true));
    let ok = bv.0 * 5.0 <= gv.0 && bw.0 * 5.0 <= gw.0;
    ctx.rows.push(row(
        "Beyond the paper: jerk of the twist at the FoV guard's switch (paper's switch vs blended, T = 1 s)",
        "the paper switches in one period (Section III-B)",
        format!(
            "largest ‖Δ²v‖/dt² {} → {} m/s³, ‖Δ²ω‖/dt² {} → {} °/s³; RMS from the switch on {} → {} m/s³, {} → {} °/s³",
            num(gv.0, 3),
            num(bv.0, 4),
            num(gw.0.to_degrees(), 1),
            num(bw.0.to_degrees(), 2),
            num(gv.1, 4),
            num(bv.1, 4),
            num(gw.1.to_degrees(), 2),
            num(bw.1.to_degrees(), 2)
        ),
        if ok { Verdict::Agrees } else { Verdict::Differs },
        format!("second differences of the commanded twist at dt = 1/30 s (a one-period step Δ gives Δ/dt² twice); reduced {}× in v and {}× in ω", num(gv.0 / bv.0, 1), num(gw.0 / bw.0, 1)),
    ).rule("agrees iff the blended run's largest jerk from the switch on is ≤ 1/5 of the paper's switch, in v and in ω; else differs"));
}

/// Fig. 8 (experiment): the vision loop on the central-object scene, plain and guarded, and on
/// a wide textured plane (full mode only); returns the guarded run.
fn fig8(ctx: &mut Ctx, fig: &str) -> anyhow::Result<Option<VisionResult>> {
    if ctx.budget.vision_fig8 <= 0.0 {
        ctx.push("Fig. 8 (the experiment) is run by the vision loop in the full report only (`--quick` skips it).\n");
        return Ok(None);
    }
    let k = Intrinsics::d435i();
    let duration = ctx.budget.vision_fig8;
    let vision_run = |sc: Scenario, keyframes: &str| {
        sc.duration(duration)
            .args(["--no-reacquire", "--keyframes", keyframes])
    };
    let base = vision_run(
        Scenario::fig8_central(&bundled_scene("central_object.json")),
        "2",
    );
    let (p, _) = ctx.vision(fig, "fig8-vision-plain", &base)?;
    let ga = base.clone().arg("--fov-guard");
    let (g, _) = ctx.vision(fig, "fig8-vision-fov-guard", &ga)?;
    // A scene whose features spread over most of the image: the Fig. 7 start (148.5° about the
    // optical axis through the centroid) makes one leave in the vision loop too.
    let wa = vision_run(
        Scenario::fig8_pose(
            &bundled_scene("wide_plane.json"),
            "148.5",
            "--translation=0,-0.1,0",
        )
        .lambda("0.5"),
        "1",
    );
    let (w, _) = ctx.vision(fig, "fig8-vision-wide-plain", &wa)?;
    let wrep = vs3d::fov::analyse(&k, &w.initial_points, &w.target_points, 0.0);
    let (po, go, wo) = (
        p.summary.drops.outside,
        g.summary.drops.outside,
        w.summary.drops.outside,
    );
    let central_ok = po > 0 && go == 0;
    let d_central = closest_to_border(&k, &p.tracks);
    ctx.rows.push(row(
        "Fig. 8 (experiment): features leaving the image, vision loop",
        "3 features leave without the algorithm; none with it",
        format!("central object: plain {po} left the image ({} lost by KLT; closest approach of a track to the border {} px), guarded {go} (phase 1 until {}); wide plane, Fig. 7's 148.5° start: plain {wo} left (of {} matched), the guard {}", p.summary.drops.lost, num(d_central, 1), opt(g.summary.base.phases.phase1_until, 2, " s"), w.target_points.len(), if wrep.target_inside { "can run".to_string() } else { format!("refuses the start: the target's ellipse is {} px outside V", num(-wrep.target_margin_px.unwrap_or(f64::NAN), 1)) }),
        if central_ok { Verdict::Agrees } else { Verdict::Differs },
        if central_ok {
            "vs3d's central-object scene, its initial ellipse crossing the border of V".into()
        } else {
            format!("not reproduced with the guard: on the central-object scene the matched features lie within ~{} px of their centroid, so their paths stay in the band swept by the sphere (the centroid moves on a straight line, (37)–(38)) and none leaves, though the initial ellipse crosses the border (the condition is sufficient, not necessary); on a plane whose features spread over the image, {} in the plain run, but its target view's sphere does not fit in the image, so the sufficient condition cannot hold at the target and the guard refuses (a scene needs features wide enough to leave and a target sphere inside V: the two pull against each other at this view distance); the geometric Fig. 7 start reproduces both halves", num(vs3d::fov::analyse(&k, &p.initial_points, &p.target_points, 0.0).initial_ellipse.map(|e| e.ru).unwrap_or(f64::NAN), 0), count(wo, "feature leaves", "features leave"))
        },
    ).rule("features that left the image (not lost by KLT): agrees iff ≥ 1 plain and 0 guarded on the same start; else differs"));
    ctx.push(&format!("Fig. 8 analogue (vision loop, {} s): on `datasets/scenes/central_object.json` the plain run lost {po} features to the border, the guarded one {go} (phase 1 until {}); on `datasets/scenes/wide_plane.json` from Fig. 7's start {wo} left without the guard.\n", ctx.budget.vision_fig8, opt(g.summary.base.phases.phase1_until, 2, " s")));
    ctx.figure(
        "runs/fig8-vision-plain/image_plane.png",
        "Fig. 8 left (vision loop): plain servoing",
    );
    ctx.figure(
        "runs/fig8-vision-fov-guard/image_plane.png",
        "Fig. 8 right (vision loop): two-phase recovery",
    );
    ctx.figure(
        "runs/fig8-vision-wide-plain/image_plane.png",
        "Fig. 8, wide textured plane, Fig. 7's start without the guard: a feature leaves",
    );
    Ok(Some(g))
}
