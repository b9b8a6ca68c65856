//! Fig. 1: the (‖e_N‖, ‖e_I‖) plane of random rigid displacements, and its region near
//! ‖e_I‖ = 0.

use super::common::{eq_lines, target37};
use super::text::num;
use super::Ctx;
use vs3d::analysis::{equilibria, rigid_cloud};
use vs3d::report::plots;

pub(super) fn fig1(ctx: &mut Ctx) -> anyhow::Result<()> {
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
    // The region near ‖e_I‖ = 0, where the boundaries touch the axes: small translations
    // (|p_k| ≤ 2 cm), the same rotations, the plane clipped to ‖e_I‖ ≤ 1.2 m.
    let (h_near, ei_cap) = (0.02, 1.2);
    let n_near = 3 * ctx.budget.cloud;
    let near: Vec<(f64, f64)> = rigid_cloud(&t, n_near, h_near, ctx.seed)
        .into_iter()
        .filter(|c| c.1 <= ei_cap)
        .collect();
    plots::projection_plane_multi(
        &ctx.out.join("fig1_near_axis.png"),
        &[],
        &eq_lines(&eqs),
        &near,
        &format!(
            "Fig. 1 near ‖e_I‖ = 0: {} displacements with |p_k| ≤ {} m, ‖e_I‖ ≤ {ei_cap} m",
            near.len(),
            h_near
        ),
    )?;
    let near_min = near.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
    // Closest approach of the cloud to the horizontal axis away from e = 0 and from the ρ lines.
    let gap = near
        .iter()
        .filter(|c| c.0 > 0.1 && eqs.iter().all(|e| (c.0 - e.error_norm).abs() > 0.05))
        .map(|c| c.1)
        .fold(f64::INFINITY, f64::min);
    let near_rho = near
        .iter()
        .filter(|c| eqs.iter().any(|e| (c.0 - e.error_norm).abs() <= 0.05))
        .map(|c| c.1)
        .fold(f64::INFINITY, f64::min);
    ctx.push(&format!(
        "\nThe plane above is dominated by the translations (‖e_I‖ ≥ {} m): the region near ‖e_I‖ = 0, where the paper's tangency claims live, is empty there. The second plot uses translations |p_k| ≤ {h_near} m ({} of {} displacements have ‖e_I‖ ≤ {ei_cap} m, smallest {} m). Near the origin the boundary of the reachable region is tangent to the ‖e_I‖ axis (‖e_N‖ is second order in the displacement, Lemma 1). Away from the origin and the ρ lines (‖e_N‖ > 0.1 m, more than 0.05 m from every line) the smallest ‖e_I‖ is {} m; within 0.05 m of a ρ line it is {} m — only θ ≈ π about an eigen-axis gets there, so random sampling reaches the lines only sparsely. In-process: `vs3d::analysis::rigid_cloud(target, {}, {h_near}, {})`.\n",
        num(min_ei, 3), near.len(), n_near, num(near_min, 4), num(gap, 3), num(near_rho, 3), n_near, ctx.seed
    ));
    ctx.figure(
        "fig1_near_axis.png",
        "Fig. 1, the region near ‖e_I‖ = 0: small translations; the boundary is tangent to the ‖e_I‖ axis at the origin",
    );
    Ok(())
}
