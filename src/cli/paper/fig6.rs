//! Fig. 6: the image plane of the 122° start and the region swept by the projected sphere
//! (Section III-A), vision and geometric.

use super::common::{coverage, inside_swept, reaching_border, swept_of};
use super::scenario::Scenario;
use super::text::{count, num, opt, row};
use super::Ctx;
use vs3d::analysis::paper::Verdict;
use vs3d::camera::Intrinsics;
use vs3d::fov;
use vs3d::report::plots;
use vs3d::trace::FeatureTrack;

/// Kept for the noise runs' comparison.
pub(super) const KEEPS: &[&str] = &["122-vision"];

pub(super) fn fig6(ctx: &mut Ctx) -> anyhow::Result<()> {
    let fig = "Fig. 6";
    let a = Scenario::start_122().duration(ctx.budget.vision_122).args([
        "--no-reacquire",
        "--keyframes",
        "2",
    ]);
    let (v, _) = ctx.vision(fig, "fig6-vision-122", &a)?;
    ctx.kept.keep_vision("122-vision", &v);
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
    let g = ctx.geometry(
        fig,
        "fig6-geometry-122",
        &Scenario::start_122().duration(60.0),
    )?;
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
