//! `vs3d simulate`: the closed-loop simulation of the paper's experiment.

use super::args::*;
use anyhow::{bail, Context};
use clap::Args;
use std::path::PathBuf;
use vs3d::analysis::{equilibria, rigid_cloud};
use vs3d::control::Saturation;
use vs3d::fov;
use vs3d::report::{self, plots};
use vs3d::sim::{self, displace, Noise, Pivot, SimConfig};

/// Closed-loop simulation of the paper's experiment (default θ0 = 178° about r = [0,0,1],
/// p = [0,0,−0.12] m). `--geometry` runs the geometric loop on 3D points: the initial features
/// are s_i(0) = R(r, θ) s*_i + p (eq. 11 literally, `--pivot camera`) or a rotation about the
/// target centroid (`--pivot centroid`).
#[derive(Debug, Args)]
pub struct Simulate {
    /// Geometric simulation on 3D points (no images).
    #[arg(long)]
    pub(super) geometry: bool,
    /// Target features s* (JSON points file); default: the bundled 37-point table-top target.
    #[arg(long)]
    pub(super) target: Option<PathBuf>,
    /// Rotation axis r of the initial displacement, X,Y,Z (normalised).
    #[arg(long, default_value = "0,0,1", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub(super) axis: [f64; 3],
    /// Rotation angle θ of the initial displacement (degrees).
    #[arg(long, default_value = "178", value_parser = parse_finite, allow_hyphen_values = true)]
    pub(super) angle: f64,
    /// Translation p of the initial displacement, X,Y,Z (m).
    #[arg(long, default_value = "0,0,-0.12", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub(super) translation: [f64; 3],
    /// Which point the initial rotation is about: the camera centre (eq. 11 literally) or the
    /// target centroid.
    #[arg(long, value_enum, default_value_t = PivotArg::Camera)]
    pub(super) pivot: PivotArg,
    /// Gain λ > 0 of the law v = −λ L⁺ e (1/s).
    #[arg(long, default_value = "0.2", value_parser = parse_finite, allow_hyphen_values = true)]
    pub(super) lambda: f64,
    /// Control period: the twist is held for dt seconds.
    #[arg(long, default_value = "0.0333333333333", value_parser = parse_finite, allow_hyphen_values = true)]
    pub(super) dt: f64,
    /// Simulated time (s).
    #[arg(long, default_value = "60", value_parser = parse_finite, allow_hyphen_values = true)]
    pub(super) duration: f64,
    /// Two-phase FoV recovery of Section III-B.
    #[arg(long, conflicts_with = "ignore_fov")]
    pub(super) fov_guard: bool,
    /// Ignore image bounds: no feature is ever lost (Section II's idealised setting).
    #[arg(long)]
    pub(super) ignore_fov: bool,
    /// Pixel margin kept by the FoV condition and guard.
    #[arg(long, default_value = "0", value_parser = parse_non_negative)]
    pub(super) margin: f64,
    /// Camera preset.
    #[arg(long, default_value = "d435i")]
    pub(super) camera: String,
    /// Linear velocity limit (m/s); the twist is scaled uniformly.
    #[arg(long, default_value = "1.0", value_parser = parse_positive)]
    pub(super) max_linear: f64,
    /// Angular velocity limit (deg/s); the twist is scaled uniformly.
    #[arg(long, default_value = "90", value_parser = parse_positive)]
    pub(super) max_angular: f64,
    /// Pixel noise standard deviation (px).
    #[arg(long, default_value = "0", value_parser = parse_non_negative)]
    pub(super) pixel_noise: f64,
    /// Depth noise standard deviation (m).
    #[arg(long, default_value = "0", value_parser = parse_non_negative)]
    pub(super) depth_noise: f64,
    /// Seed of the noise generator.
    #[arg(long, default_value = "0")]
    pub(super) seed: u64,
    /// Output directory: trajectory.csv, summary.json and the plots.
    #[arg(long)]
    pub(super) out: Option<PathBuf>,
    /// Skip the PNG plots (CSV and JSON only).
    #[arg(long)]
    pub(super) no_plots: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub(super) json: bool,
    #[command(flatten)]
    pub(super) vision: super::simulate_vision::VisionArgs,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum PivotArg {
    Camera,
    Centroid,
}

impl From<PivotArg> for Pivot {
    fn from(p: PivotArg) -> Pivot {
        match p {
            PivotArg::Camera => Pivot::Camera,
            PivotArg::Centroid => Pivot::Centroid,
        }
    }
}

impl Simulate {
    pub fn run(self) -> anyhow::Result<i32> {
        if !self.geometry {
            return super::simulate_vision::run(&self);
        }
        vs3d::control::check_gain(self.lambda)?;
        let k = camera(&self.camera)?;
        let target = load_target(&self.target)?;
        vs3d::features::validate_points("target", &target, true).context("invalid target")?;
        let initial = displace(
            &target,
            &v3(self.axis),
            self.angle.to_radians(),
            &v3(self.translation),
            self.pivot.into(),
        )?;
        let noise = (self.pixel_noise > 0.0 || self.depth_noise > 0.0).then_some(Noise {
            pixel_sigma: self.pixel_noise,
            depth_sigma: self.depth_noise,
            seed: self.seed,
        });
        let cfg = SimConfig {
            camera: k,
            lambda: self.lambda,
            dt: self.dt,
            duration: self.duration,
            ignore_fov: self.ignore_fov,
            fov_guard: self.fov_guard,
            margin_px: self.margin,
            saturation: Saturation::new(self.max_linear, self.max_angular.to_radians())?,
            noise,
            stop_when_converged: false,
            record_tracks: true,
        };
        if !self.ignore_fov {
            if let Some(i) = initial.iter().position(|p| !k.sees(p, 0.0)) {
                bail!("initial feature {i} does not project inside the {}×{} image; choose a smaller displacement, --pivot centroid, or --ignore-fov", k.width, k.height);
            }
        }
        let res = sim::run(&cfg, &target, &initial)?;
        let s = &res.summary;
        finish_run(
            &self,
            "geometry",
            serde_json::to_value(s)?,
            &k,
            &res.samples,
            &res.tracks,
            &target,
            &initial,
        )?;
        if !self.json {
            print_summary(s, self.out.as_ref());
        }
        Ok(if s.completed { 0 } else { 3 })
    }
}

pub(super) fn print_summary(s: &sim::Summary, out: Option<&PathBuf>) {
    println!("converged:        {}", s.converged);
    println!(
        "time to 1% ‖e0‖:  {}",
        s.time_to_1pct
            .map(|t| format!("{t:.2} s"))
            .unwrap_or_else(|| "never".into())
    );
    println!(
        "‖e‖:              {:.6} m → {:.3e} m",
        s.initial_error_norm, s.final_error_norm
    );
    let t = s.initial_twist;
    println!(
        "initial twist:    v = [{:+.4}, {:+.4}, {:+.4}] m/s, ω = [{:+.4}, {:+.4}, {:+.4}] °/s",
        t[0],
        t[1],
        t[2],
        t[3].to_degrees(),
        t[4].to_degrees(),
        t[5].to_degrees()
    );
    println!("min visible:      {}", s.min_visible);
    println!(
        "inflections at:   {:?} s",
        s.inflection_times
            .iter()
            .map(|t| (t * 100.0).round() / 100.0)
            .collect::<Vec<_>>()
    );
    if let Some(p) = &s.recovery {
        println!(
            "FoV recovery:     γ' = {:.3}, phase 2 from t = {}",
            p.gamma,
            s.phase2_start
                .map(|t| format!("{t:.2} s"))
                .unwrap_or_else(|| "never".into())
        );
    }
    if let Some(r) = &s.stop_reason {
        println!("STOPPED:          {r}");
    }
    if let Some(d) = out {
        println!("outputs in:       {}", d.display());
    }
}

/// The three plots of a run into `dir`.
#[allow(clippy::too_many_arguments)]
pub(super) fn write_plots(
    dir: &std::path::Path,
    k: &vs3d::camera::Intrinsics,
    samples: &[vs3d::report::Sample],
    tracks: &[vs3d::report::FeatureTrack],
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
pub(super) fn finish_run(
    s: &Simulate,
    mode: &str,
    mut summary: serde_json::Value,
    k: &vs3d::camera::Intrinsics,
    samples: &[vs3d::report::Sample],
    tracks: &[vs3d::report::FeatureTrack],
    target: &[nalgebra::Vector3<f64>],
    initial: &[nalgebra::Vector3<f64>],
) -> anyhow::Result<serde_json::Value> {
    let eqs = equilibria(target)?;
    let fov0 = fov::analyse(k, initial, target, s.margin);
    summary["mode"] = mode.into();
    summary["pivot"] = format!("{:?}", s.pivot).to_lowercase().into();
    summary["lambda"] = s.lambda.into();
    summary["dt"] = s.dt.into();
    summary["fov"] = serde_json::to_value(&fov0)?;
    let slow = vs3d::analysis::slow_start(initial, target, s.lambda, &eqs)
        .ok()
        .map(|(_, s)| s);
    summary["slow_start"] = serde_json::to_value(&slow)?;
    if let Some(sl) = slow.as_ref().filter(|s| s.warning) {
        eprintln!("warning: {}", sl.message);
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
                "{prefix}θ0 = {}°, r = [{}, {}, {}], λ = {}",
                s.angle, s.axis[0], s.axis[1], s.axis[2], s.lambda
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
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    Ok(summary)
}
