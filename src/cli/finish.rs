//! What `simulate` does after either loop (geometric or vision): the Section II/III analysis of
//! the start, `trajectory.csv`, the three plots, `summary.json`, the printed summary.

use super::args::*;
use super::common::SimArgs;
use std::path::PathBuf;
use vs3d::analysis::{equilibria, rigid_cloud};
use vs3d::fov;
use vs3d::report::{self, plots};
use vs3d::sim;

pub fn print_summary(s: &sim::Summary, out: Option<&PathBuf>) {
    outln!("converged:        {}", s.converged);
    outln!(
        "time to 1% ‖e0‖:  {}",
        s.time_to_1pct
            .map(|t| format!("{t:.2} s"))
            .unwrap_or_else(|| "never".into())
    );
    outln!(
        "‖e‖:              {:.6} m → {:.3e} m",
        s.initial_error_norm,
        s.final_error_norm
    );
    let t = s.initial_twist;
    outln!(
        "initial twist:    v = [{:+.4}, {:+.4}, {:+.4}] m/s, ω = [{:+.4}, {:+.4}, {:+.4}] °/s",
        t[0],
        t[1],
        t[2],
        t[3].to_degrees(),
        t[4].to_degrees(),
        t[5].to_degrees()
    );
    outln!("min visible:      {}", s.min_visible);
    outln!(
        "inflections at:   {}",
        if s.inflection_times.is_empty() {
            "none".to_string()
        } else {
            s.inflection_times
                .iter()
                .map(|t| format!("{t:.2}"))
                .collect::<Vec<_>>()
                .join(", ")
                + " s"
        }
    );
    if let Some(p) = &s.recovery {
        outln!(
            "FoV recovery:     γ' = {:.3}, phase 2 from t = {}",
            p.gamma,
            s.phase2_start
                .map(|t| format!("{t:.2} s"))
                .unwrap_or_else(|| "never".into())
        );
    }
    if let Some(r) = &s.stop_reason {
        outln!("STOPPED:          {r}");
    }
    if let Some(d) = out {
        outln!("outputs in:       {}", d.display());
    }
}

/// The three plots of a run into `dir`.
#[allow(clippy::too_many_arguments)]
pub fn write_plots(
    dir: &std::path::Path,
    k: &vs3d::camera::Intrinsics,
    samples: &[vs3d::trace::Sample],
    tracks: &[vs3d::trace::FeatureTrack],
    target: &[nalgebra::Vector3<f64>],
    initial: &[nalgebra::Vector3<f64>],
    eqs: &[vs3d::analysis::Equilibrium; 3],
    fov0: &fov::FovReport,
    title: &str,
    translation: [f64; 3],
) -> anyhow::Result<()> {
    plots::error_and_twist(&dir.join("error_twist.png"), samples, title)?;
    let h = translation
        .iter()
        .fold(0.05f64, |a, x| a.max(x.abs() * 1.5));
    // Fig. 1's cloud, clipped to the part of the plane the trajectory lives in so the
    // trajectory stays readable.
    let ei_max = samples.iter().map(|s| s.e_i_norm).fold(0.0, f64::max);
    let en_max = samples
        .iter()
        .map(|s| s.e_n_norm)
        .chain(eqs.iter().map(|e| e.error_norm))
        .fold(0.0, f64::max);
    let cloud: Vec<_> = rigid_cloud(target, 20000, h, 1)
        .into_iter()
        .filter(|(en, ei)| *ei <= 2.5 * ei_max && *en <= 1.1 * en_max)
        .collect();
    let lines: Vec<(String, f64)> = eqs
        .iter()
        .map(|e| (format!("ρ{}", e.name), e.error_norm))
        .collect();
    plots::projection_plane(
        &dir.join("projection_plane.png"),
        samples,
        &lines,
        &cloud,
        title,
    )?;
    let c0 = vs3d::geometry::centroid(initial);
    let ct = vs3d::geometry::centroid(target);
    let swept: Vec<_> = fov::swept_region(k, &c0, &ct, fov0.radius, 60)
        .into_iter()
        .flatten()
        .collect();
    plots::image_plane(
        &dir.join("image_plane.png"),
        k,
        tracks,
        &swept,
        fov0.initial_ellipse,
        fov0.target_ellipse,
        title,
    )?;
    Ok(())
}

/// What both modes do after the loop: add the Section II/III analysis of the start to the
/// summary (warning on stderr for a slow start), write `trajectory.csv`, the plots and
/// `summary.json` into `--out`, and print the summary with `--json`.
#[allow(clippy::too_many_arguments)]
pub fn finish_run(
    s: &SimArgs,
    mode: &str,
    mut summary: serde_json::Value,
    k: &vs3d::camera::Intrinsics,
    samples: &[vs3d::trace::Sample],
    tracks: &[vs3d::trace::FeatureTrack],
    target: &[nalgebra::Vector3<f64>],
    initial: &[nalgebra::Vector3<f64>],
) -> anyhow::Result<serde_json::Value> {
    let eqs = equilibria(target)?;
    let fov0 = fov::analyse(k, initial, target, s.margin);
    summary["mode"] = mode.into();
    summary["pivot"] = format!("{:?}", s.pivot).to_lowercase().into();
    let law = s.law()?;
    summary["lambda"] = s.law.lambda.into();
    summary["law"] = serde_json::to_value(law)?;
    summary["dt"] = s.dt.into();
    summary["fov"] = serde_json::to_value(&fov0)?;
    // Section II-C's slow start holds for the current and the desired matrix (the same ω on an
    // eigen-axis); the mean law turns fastest near θ = π (analysis::variants).
    let slow = match law.interaction {
        vs3d::control::Interaction::Mean => None,
        _ => vs3d::analysis::slow_start(initial, target, law.gain.at(0.0), &eqs)
            .ok()
            .map(|(_, s)| s),
    };
    summary["slow_start"] = serde_json::to_value(&slow)?;
    if let Some(sl) = slow.as_ref().filter(|sl| sl.warning && !s.quiet) {
        errln!("warning: {}", sl.message);
    }
    summary["equilibria"] = eqs
        .iter()
        .map(|e| serde_json::json!({"name": e.name.to_string(), "axis": e.axis, "eigenvalue": e.eigenvalue, "error_norm": e.error_norm, "kind": e.kind}))
        .collect::<Vec<_>>()
        .into();
    if let Some(dir) = &s.out {
        ensure_dir(dir)?;
        report::write_trajectory_csv(&dir.join("trajectory.csv"), samples)?;
        if !s.no_plots {
            let prefix = if mode == "vision" { "vision: " } else { "" };
            let title = format!(
                "{prefix}θ0 = {}°, r = [{}, {}, {}], {}",
                s.angle,
                s.axis[0],
                s.axis[1],
                s.axis[2],
                if law.is_paper() {
                    format!("λ = {}", s.law.lambda)
                } else {
                    law.describe()
                }
            );
            write_plots(
                dir,
                k,
                samples,
                tracks,
                target,
                initial,
                &eqs,
                &fov0,
                &title,
                s.translation,
            )?;
        }
        report::write_json(&dir.join("summary.json"), &summary)?;
    }
    if s.json {
        outln!("{}", serde_json::to_string_pretty(&summary)?);
    }
    Ok(summary)
}
