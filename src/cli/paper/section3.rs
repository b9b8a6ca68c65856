//! Section III's remaining claims as rows: the ellipse formulas (39)–(42) against an
//! independent computation, the convex-hull argument counted on the runs, the γ′ search of
//! Section III-B against a brute-force scan, the straight image paths of phase 1, and a vision
//! run from a start where the sufficient condition holds.

use super::super::simulate::GeometryRun;
use super::common::{closest_to_border, inside_swept, sci, swept_of};
use super::kept::{Geom, Vision};
use super::scenario::Scenario;
use super::text::{converges, num, row};
use super::Ctx;
use vs3d::analysis::paper::{
    brute_gamma, chord_deviation, ellipse_formula_check, gamma_search_check, phase1_paths,
    random_recovery_cases, replay_points, Containment, Verdict, BRUTE_STEPS, CONTOUR_POINTS,
};
use vs3d::camera::Intrinsics;
use vs3d::fov::{ellipse_at, plan_recovery, shared_radius, RECOVERY_SLACK_PX};
use vs3d::geometry::centroid;
use vs3d::trace::FeatureTrack;

/// Eqs. (39)–(41) and (42) against the fitted image of the sphere's contour.
pub(super) fn ellipse_row(ctx: &mut Ctx) {
    let k = Intrinsics::d435i();
    let count = if ctx.quick { 300 } else { 2000 };
    let r = ellipse_formula_check(&k, count, ctx.seed);
    let formulas_ok = r.centre <= 1e-6 && r.major <= 1e-6 && r.minor <= 1e-6 && r.angle <= 1e-6;
    let wrap_ok = r.wrap_max <= 1.0 + 1e-9 && r.wrap_tight_min >= 1.0 - 1e-4;
    let verdict = if r.failed > 0 {
        Verdict::Differs
    } else if formulas_ok && wrap_ok {
        Verdict::Agrees
    } else {
        Verdict::PaperInconsistent
    };
    ctx.rows.push(row(
        "Section III-A, (39)–(42): the image of the sphere",
        "centre (39), semi-axes (40)–(41) from [20]; the circle of radius a_e wraps the ellipse, (42) in pixels",
        format!(
            "over {} random spheres, (39)–(41) against a conic fitted to {CONTOUR_POINTS} projected contour points: centre {} (of a), a_e {}, b_e {}, major axis radial within {} rad ({} elongated); (42) through the D435i intrinsics: largest normalised radius² of a contour point {} (≤ 1: wraps), smallest per-sphere maximum {} (1: tight)",
            r.spheres, sci(r.centre), sci(r.major), sci(r.minor), sci(r.angle), r.oriented,
            format_args!("{:.12}", r.wrap_max), format_args!("{:.6}", r.wrap_tight_min)
        ),
        verdict,
        format!("seed {}; z_s ∈ [0.2, 3] m, |x_s|, |y_s| ≤ 0.8 z_s, ρ ∈ [0.005, 0.7 z_s]; the contour is the circle where the tangent cone from the optical centre touches the sphere; re-derived: the cone (q·c)² = ‖q‖²(‖c‖² − ρ²) meets z = 1 in a conic of centre z_s/(z_s² − ρ²)[x_s, y_s], semi-axes ρ√(‖c‖² − ρ²)/(z_s² − ρ²) (radial, = (40)) and ρ/√(z_s² − ρ²) (= (41)); {} of the fits failed", ctx.seed, r.failed),
    ).rule("agrees iff (39)–(41) match the fit within 1e-6 (centre relative to a, a and b relative, axis direction in rad) and (42) wraps every projected contour point (≤ 1 + 1e-9) tightly (each sphere's maximum ≥ 1 − 1e-4); paper inconsistent iff a printed formula misses by more; differs iff a fit fails"));
}

/// Pixel tolerance of the vision runs' containment (tracking noise), px.
const VISION_TOL_PX: f64 = 2.0;

/// The containment of one geometric run: the true features replayed, their pixels, the sphere
/// of their centroid with the shared radius (36).
fn geom_containment(g: &Geom) -> Containment {
    let k = Intrinsics::d435i();
    let radius = shared_radius(&g.initial, &g.target);
    let mut c = Containment::default();
    for p in replay_points(&g.initial, &g.samples, g.dt) {
        let px: Vec<(f64, f64)> = p.iter().filter_map(|q| k.project(q)).collect();
        c.add_step(&k, &centroid(&p), radius, &p, &px, 1e-9);
    }
    c
}

/// The containment of one vision run: the matched 3D features replayed from the recorded
/// twists give the sphere, the tracked pixels are checked (with [`VISION_TOL_PX`]). Also the
/// largest distance (px) between a tracked pixel and its replayed point's projection. `None`
/// when the tracks do not follow the steps one to one (re-acquisition, or tracks that are not
/// the matched points in order).
fn vision_containment(v: &Vision) -> Option<(Containment, f64)> {
    let k = Intrinsics::d435i();
    if v.samples.iter().any(|s| s.features_added > 0) || v.tracks.len() != v.initial.len() {
        return None;
    }
    let replay = replay_points(&v.initial, &v.samples, v.dt);
    // The tracks are the matched points in order: each starts at its point's projection.
    let aligned =
        v.tracks
            .iter()
            .zip(&v.initial)
            .all(|(t, p)| match (t.points.first(), k.project(p)) {
                (Some(&(u, w, _)), Some((pu, pv))) => (u - pu).hypot(w - pv) < 2.0,
                _ => false,
            });
    if !aligned {
        return None;
    }
    let radius = shared_radius(&v.initial, &v.target);
    let mut c = Containment::default();
    let mut drift: f64 = 0.0;
    for (j, p) in replay.iter().enumerate() {
        let mut px = Vec::new();
        for (t, q) in v.tracks.iter().zip(p) {
            if let Some(&(u, w, _)) = t.points.get(j) {
                px.push((u, w));
                if let Some((pu, pv)) = k.project(q) {
                    drift = drift.max((u - pu).hypot(w - pv));
                }
            }
        }
        c.add_step(&k, &centroid(p), radius, p, &px, VISION_TOL_PX / k.fx);
    }
    Some((c, drift))
}

/// A cone margin (rad) as pixels inside or outside the edge of the sphere's image.
fn edge_px(margin_rad: f64) -> String {
    let px = margin_rad * Intrinsics::d435i().fx;
    if px >= 0.0 {
        format!("{} px inside", num(px, 2))
    } else {
        format!("{} px outside", num(-px, 2))
    }
}

/// The convex-hull argument on the runs: features inside the sphere project inside its image.
pub(super) fn containment_row(ctx: &mut Ctx, geoms: &[(&str, &Geom)], visions: &[(&str, &Vision)]) {
    let mut g_all = Containment::default();
    for (_, g) in geoms {
        g_all = g_all.merge(geom_containment(g));
    }
    let mut v_all = Containment::default();
    let mut v_parts = Vec::new();
    let mut v_ok = true;
    for (label, v) in visions {
        match vision_containment(v) {
            Some((c, drift)) => {
                v_parts.push(format!(
                    "{label} {} of {} pixels outside (closest to the edge: {}; tracked vs replayed ≤ {} px)",
                    c.violations,
                    c.pixels,
                    edge_px(c.min_cone_margin),
                    num(drift, 1)
                ));
                v_all = v_all.merge(c);
            }
            None => {
                v_ok = false;
                v_parts.push(format!("{label}: tracks not one per step (not checked)"));
            }
        }
    }
    let labels: Vec<&str> = geoms.iter().map(|(l, _)| *l).collect();
    let ok = g_all.violations == 0
        && g_all.outside_sphere == 0
        && g_all.outside_wrap == 0
        && v_all.violations == 0
        && v_ok;
    ctx.rows.push(row(
        "Section III-A: the projected sphere contains the projected features (convex hull)",
        "the features lie in the sphere (36), so their projections lie in its ellipse, hence in (42)",
        format!(
            "geometric ({}): {} feature pixels over {} steps, {} outside the sphere's exact image, {} outside (42), {} features outside the sphere in 3D (closest to the edge of the image: {}, largest (42) radius {}); vision (tracked pixels, tolerance {VISION_TOL_PX} px): {}",
            labels.join(", "), g_all.pixels, g_all.steps, g_all.outside_cone, g_all.outside_wrap, g_all.outside_sphere,
            edge_px(g_all.min_cone_margin), num(g_all.max_wrap_radius, 4), v_parts.join("; ")
        ),
        if ok { Verdict::Agrees } else { Verdict::Differs },
        "at every step the sphere B(s_Σ(t), ρ_s) of the features' centroid with the radius (36) shared by s(0) and s* (true features replayed from the recorded twists); the exact image is the tangent cone from the optical centre (a pixel is outside iff its ray leaves the cone); in the vision runs the sphere comes from the matched 3D points replayed, the pixels are KLT's (a pixel outside by more than the tolerance while every 3D point is inside the sphere counts)".into(),
    ).rule(format!("agrees iff no geometric feature is outside the sphere, no geometric pixel outside its step's exact image or (42), and no vision pixel more than {VISION_TOL_PX} px outside it while the premise holds; else differs")));
}

/// Section III-B's γ′ search against a brute-force scan: the Fig. 7 start and random cases.
pub(super) fn gamma_row(ctx: &mut Ctx, guard: &GeometryRun) {
    let k = guard.camera;
    let margin = guard.summary["fov"]["margin_px"].as_f64().unwrap_or(0.0) + RECOVERY_SLACK_PX;
    let radius = shared_radius(&guard.initial, &guard.target);
    let (c0, ct) = (centroid(&guard.initial), centroid(&guard.target));
    let fig7 = gamma_search_check(&k, &[(c0, ct, radius)], margin);
    let replanned = plan_recovery(&k, &c0, &ct, radius, margin).map(|p| p.gamma);
    let recorded = guard.result.summary.recovery.map(|p| p.gamma);
    let (brute, _) = brute_gamma(&k, &c0, &ct, radius, margin, BRUTE_STEPS);
    let n = if ctx.quick { 100 } else { 500 };
    let cases = random_recovery_cases(&k, n, ctx.seed, RECOVERY_SLACK_PX);
    let r = gamma_search_check(&k, &cases, RECOVERY_SLACK_PX);
    let ok_of = |c: &vs3d::analysis::paper::GammaCheck| {
        c.one_only == 0 && c.not_inside == 0 && c.min_excess >= 0.0 && c.max_excess <= 1e-3 + 1e-12
    };
    let ok = ok_of(&fig7) && ok_of(&r) && fig7.both == 1 && replanned == recorded;
    ctx.rows.push(row(
        "Section III-B: the γ′ search",
        "find γ′ (z_s fixed to z_s(0)) such that s′_Σ = [x_s(γ′), y_s(γ′), z_s(0)] generates an ellipse in V",
        format!(
            "Fig. 7 start: γ′ = {} (the run's {}), brute-force smallest γ = {} on {BRUTE_STEPS} steps; {} random cases: both found γ′ in {}, neither in {}, only one in {}; γ′ − γ′_brute ∈ [{}, {}]; waypoints not inside V: {}; cases whose inside set along γ is split: {}",
            replanned.map(|g| num(g, 3)).unwrap_or_else(|| "none".into()),
            recorded.map(|g| num(g, 3)).unwrap_or_else(|| "none".into()),
            brute.map(|g| num(g, 5)).unwrap_or_else(|| "none".into()),
            r.cases, r.both, r.neither, r.one_only, sci(r.min_excess), sci(r.max_excess), r.not_inside + fig7.not_inside, r.split
        ),
        if ok { Verdict::Agrees } else { Verdict::Differs },
        format!("the paper defines γ′ only by the ellipse being in V; vs3d takes the smallest such γ′ on a 10⁻³ grid (the shortest phase 1), the waypoint's ellipse inside with the margin + {RECOVERY_SLACK_PX} px; random cases (seed {}): target centroid at 0.4–1.2 m with its ellipse inside, start moved up to ±0.4 m across and ±0.2 m in depth with its ellipse outside; \"neither\": no waypoint at z_s(0) fits (the guard refuses the start)", ctx.seed),
    ).rule("agrees iff on the Fig. 7 start and every random case the search and the 10⁵-step scan both find a γ′ or both find none, the searched waypoint (z = z_s(0)) has its ellipse inside V with the margin, and 0 ≤ γ′ − γ′_brute ≤ 10⁻³ (the search's grid step); else differs"));
}

/// Largest chord deviation (px) and its ratio to the chord over the tracks' points of `phase`.
fn paths(tracks: &[FeatureTrack], phase: u8) -> (f64, f64, usize) {
    let (mut dist, mut ratio, mut n) = (0.0f64, 0.0f64, 0);
    for t in tracks {
        let pts: Vec<(f64, f64)> = t
            .points
            .iter()
            .filter(|p| p.2 == phase)
            .map(|p| (p.0, p.1))
            .collect();
        if let Some((d, len)) = chord_deviation(&pts) {
            dist = dist.max(d);
            ratio = ratio.max(d / len);
            n += 1;
        }
    }
    (dist, ratio, n)
}

/// Phase 1 (v = λ(s_Σ − s′_Σ), ω = 0) moves every feature on a straight image path.
pub(super) fn phase1_row(
    ctx: &mut Ctx,
    guard: &GeometryRun,
    vision: Option<&vs3d::sim::vision::VisionResult>,
) {
    let (d1, r1, n1) = paths(&guard.result.tracks, 1);
    let (_, r2, _) = paths(&guard.result.tracks, 2);
    let vis = match vision {
        Some(v) => {
            let (d, r, n) = paths(&v.tracks, 1);
            format!(
                "vision Fig. 8 guarded run: {n} tracks, largest distance from the chord {} px ({} of the chord; KLT noise)",
                num(d, 2),
                sci(r)
            )
        }
        None => "vision Fig. 8 guarded run: full report only".into(),
    };
    let k = Intrinsics::d435i();
    let n = if ctx.quick { 40 } else { 200 };
    let cases = random_recovery_cases(&k, n, ctx.seed + 1, RECOVERY_SLACK_PX);
    let (rr, rn) = phase1_paths(&k, &cases, 12, ctx.seed, 0.5, 1.0 / 30.0);
    let ok = n1 > 0 && r1 <= 1e-9 && rn > 0 && rr <= 1e-9;
    ctx.rows.push(row(
        "Section III-B: straight image paths in phase 1",
        "the centroid moves on a straight line and ω = 0, so all the features follow a straight line",
        format!(
            "Fig. 7 guarded run (geometric), {n1} features: largest distance of a phase-1 path from its chord {} of the chord ({} px); in phase 2 the paths bend ({} of the chord); the guard's phase 1 on {} random starts (12 features each, {rn} paths): {} of the chord; {vis}",
            sci(r1), sci(d1), num(r2, 3), cases.len(), sci(rr)
        ),
        if ok { Verdict::Agrees } else { Verdict::Differs },
        format!("the image path of each feature during phase 1 (its pixels at every step) against the chord from its first to its last phase-1 pixel (the Fig. 7 start moves straight up the image, so its paths are exactly straight; the random starts, seed {}, move in every direction: a rigid cloud inside the sphere of the γ′ row's random cases, λ = 0.5, dt = 1/30 s); a pure translation along a fixed direction (v ∥ s_Σ − s′_Σ, which keeps its direction as s_Σ approaches s′_Σ) moves each point on a 3D line, whose image is a line", ctx.seed + 1),
    ).rule("agrees iff every feature's phase-1 path in the geometric run and on the random starts stays within 1e-9 of its chord's length from the chord; else differs (the vision run is shown, not judged: tracking noise)"));
}

/// A vision-loop start where the sufficient condition holds: the central object turned 30°
/// about the optical axis through its centroid and moved across, its ellipse inside V.
pub(super) fn vision_holds_start(scene: &str) -> Scenario {
    Scenario::fig8_pose(scene, "30", "--translation=0.2,0.12,-0.05")
        .lambda("1")
        .args(["--no-reacquire", "--keyframes", "2"])
}

/// The vision loop from [`vision_holds_start`]: features lost (expect 0) and margins.
pub(super) fn vision_holds(ctx: &mut Ctx, fig: &str, scene: &str) -> anyhow::Result<Vision> {
    let d = ctx.budget.vision_holds;
    let (v, _) = ctx.vision(
        fig,
        "fov-condition-holds-vision",
        &vision_holds_start(scene).duration(d),
    )?;
    let k = Intrinsics::d435i();
    let (rep, swept) = swept_of(&k, &v.initial_points, &v.target_points);
    let frac = inside_swept(&v.tracks, &swept);
    let border = closest_to_border(&k, &v.tracks);
    let kept = Vision::of(&v);
    // The sphere's ellipse along the run (matched points replayed): its smallest margin.
    let radius = shared_radius(&v.initial_points, &v.target_points);
    let along = replay_points(&v.initial_points, &v.samples, kept.dt)
        .iter()
        .map(|p| {
            ellipse_at(&k, centroid(p), radius)
                .map(|e| e.min_margin(&k))
                .unwrap_or(f64::NEG_INFINITY)
        })
        .fold(f64::INFINITY, f64::min);
    let s = &v.summary;
    let n = v.target_points.len();
    let ok = rep.guaranteed && s.drops.outside == 0 && frac > 0.999;
    ctx.rows.push(row(
        "Section III-A in the vision loop: the condition holds ⇒ the features stay in view",
        "if the initial and the target ellipses lie in V, every feature stays in V for the whole task",
        format!(
            "rendered central object, {n} matched features: initial ellipse margin {} px, target {} px, smallest along the run {} px; features that left the image {}, lost by KLT {}, fewest tracked {}; closest approach of a track to the border {} px; {} % of the track points in the swept region; {}",
            num(rep.initial_margin_px.unwrap_or(f64::NAN), 1), num(rep.target_margin_px.unwrap_or(f64::NAN), 1), num(along, 1),
            s.drops.outside, s.drops.lost, s.base.min_features, num(border, 1), num(100.0 * frac, 1), converges(s.base.time_to_1pct, d)
        ),
        if !rep.guaranteed { Verdict::Differs } else if ok { Verdict::Agrees } else { Verdict::Differs },
        format!("closed loop on rendered frames (SIFT once, KLT, --no-reacquire), λ = 1, {d} s: 30° about the optical axis through the centroid and (0.2, 0.12, −0.05) m; the ellipses are those of the matched 3D points (36)"),
    ).rule("differs if the condition does not hold at this start; agrees iff it holds, no feature leaves the image and ≥ 99.9 % of the track points lie in the swept region (KLT losses are counted apart); else differs"));
    Ok(kept)
}
