//! `vs3d basin`: Monte-Carlo check of almost-global convergence (Proposition 3).

use super::args::*;
use clap::Args;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;
use vs3d::control::Saturation;
use vs3d::sim::basin::{run_basin, BasinConfig};
use vs3d::sim::SimConfig;

/// Monte-Carlo over random initial displacements (axis uniform on the sphere, angle uniform in
/// a range, translation uniform in a box), each simulated until ‖e‖ ≤ 1% ‖e(0)‖; runs on all
/// cores. Image bounds are ignored unless `--respect-fov` (Proposition 3 is about the ideal
/// setting of Section II).
#[derive(Debug, Args)]
pub struct Basin {
    /// Target features s* (JSON points file); default: the bundled 37-point target.
    #[arg(long)]
    target: Option<PathBuf>,
    /// Number of random starts (at most 1000000: every start's record is kept in memory).
    #[arg(long, default_value = "1000")]
    trials: usize,
    /// Seed; trial i uses a generator derived from (seed, i), so results do not depend on threads.
    #[arg(long, default_value = "0")]
    seed: u64,
    /// Smallest initial angle (degrees).
    #[arg(long, default_value = "0", value_parser = parse_non_negative)]
    angle_min: f64,
    /// Largest initial angle (degrees, ≤ 180).
    #[arg(long, default_value = "180", value_parser = parse_non_negative)]
    angle_max: f64,
    /// Half-widths X,Y,Z of the translation box (m).
    #[arg(long, default_value = "0.1,0.1,0.1", value_parser = parse_vec3)]
    translation_box: [f64; 3],
    /// Rotation about the camera centre (eq. 11) or the target centroid.
    #[arg(long, value_enum, default_value_t = super::common::PivotArg::Camera)]
    pivot: super::common::PivotArg,
    #[command(flatten)]
    law: LawArgs,
    /// Control period (s).
    #[arg(long, default_value = "0.0333333333333", value_parser = parse_finite, allow_hyphen_values = true)]
    dt: f64,
    /// Give up on a start after this many simulated seconds.
    #[arg(long, default_value = "60", value_parser = parse_finite, allow_hyphen_values = true)]
    duration: f64,
    /// Lose features that leave the image (default: ignore image bounds).
    #[arg(long)]
    respect_fov: bool,
    /// How many of the worst starts to report.
    #[arg(long, default_value = "10")]
    worst: usize,
    /// Write basin.json into this directory.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the result as JSON.
    #[arg(long)]
    json: bool,
}

impl Basin {
    /// The validated Monte-Carlo configuration and target of these flags (shared with
    /// `paper`, which runs the same configuration in-process).
    pub fn config(&self) -> anyhow::Result<(BasinConfig, Vec<nalgebra::Vector3<f64>>)> {
        let law = self.law.law()?;
        if self.trials > vs3d::sim::basin::MAX_TRIALS {
            anyhow::bail!("{}", vs3d::sim::basin::too_many_trials(self.trials));
        }
        if self.angle_max > 180.0 {
            anyhow::bail!("--angle-max must be ≤ 180°, got {}", self.angle_max);
        }
        let target = load_target(&self.target)?;
        vs3d::features::validate_points("target", &target, true)?;
        let sim = SimConfig {
            camera: vs3d::camera::Intrinsics::d435i(),
            law,
            dt: self.dt,
            duration: self.duration,
            ignore_fov: !self.respect_fov,
            fov_guard: false,
            fov_blend_s: 0.0,
            margin_px: 0.0,
            saturation: Saturation::default(),
            noise: None,
            stop_when_converged: true,
            record_tracks: false,
        };
        let cfg = BasinConfig {
            trials: self.trials,
            seed: self.seed,
            angle_min: self.angle_min.to_radians(),
            angle_max: self.angle_max.to_radians(),
            translation_box: self.translation_box,
            pivot: self.pivot.into(),
            sim,
            worst: self.worst,
        };
        Ok((cfg, target))
    }

    fn pivot_name(&self) -> &'static str {
        match self.pivot {
            super::common::PivotArg::Camera => "camera",
            super::common::PivotArg::Centroid => "centroid",
        }
    }

    /// Every setting of this run, for `basin.json` and `--json`: with the same vs3d, `command`
    /// reproduces the result exactly (trial i's start depends only on the seed and i).
    fn settings(&self, cfg: &BasinConfig) -> serde_json::Value {
        let target = match &self.target {
            Some(p) => p.display().to_string(),
            None => "datasets/paper_target_37.json (bundled)".to_string(),
        };
        let b = cfg.translation_box;
        let pivot = self.pivot_name();
        let mut command = format!(
            "vs3d basin --trials {} --seed {} --angle-min {} --angle-max {} --translation-box {},{},{} --pivot {pivot} --lambda {} --dt {} --duration {}",
            self.trials, self.seed, self.angle_min, self.angle_max, b[0], b[1], b[2], self.law.lambda, self.dt, self.duration
        );
        if let Some(p) = &self.target {
            command.push_str(&format!(" --target {}", p.display()));
        }
        if self.respect_fov {
            command.push_str(" --respect-fov");
        }
        if self.law.interaction != InteractionArg::Current {
            command.push_str(&format!(
                " --interaction {}",
                vs3d::control::Interaction::from(self.law.interaction).name()
            ));
        }
        if let Some(g) = self.law.adaptive_gain {
            // --adaptive-gain replaces --lambda.
            command = command.replace(&format!(" --lambda {}", self.law.lambda), "");
            command.push_str(&format!(
                " --adaptive-gain {},{},{}",
                g.at_zero, g.at_infinity, g.slope_at_zero
            ));
        }
        serde_json::json!({
            "command": command,
            "vs3d_version": env!("CARGO_PKG_VERSION"),
            "target": target,
            "trials": self.trials,
            "seed": self.seed,
            "lambda": self.law.lambda,
            "law": cfg.sim.law,
            "dt": self.dt,
            "duration_s": self.duration,
            "angle_min_deg": self.angle_min,
            "angle_max_deg": self.angle_max,
            "translation_box_m": b,
            "pivot": pivot,
            "respect_fov": self.respect_fov,
            "camera": "d435i",
            "max_linear": cfg.sim.saturation.max_linear,
            "max_angular_deg": cfg.sim.saturation.max_angular.to_degrees(),
            "converged_when": "‖e‖ ≤ 1 % ‖e(0)‖ within duration_s",
            "sampling": "axis uniform on the sphere, angle uniform in [angle_min_deg, angle_max_deg], translation uniform in [−box, box] per axis; start i from a generator seeded by (seed, i)",
        })
    }

    pub fn run(self) -> anyhow::Result<i32> {
        let (cfg, target) = self.config()?;
        let pb = ProgressBar::new(self.trials as u64);
        if std::io::stderr().is_terminal() && !super::out::capturing() {
            pb.set_style(
                ProgressStyle::with_template("{bar:40} {pos}/{len} trials  {elapsed} (eta {eta})")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
        } else {
            pb.set_draw_target(ProgressDrawTarget::hidden());
        }
        let t0 = std::time::Instant::now();
        let res = run_basin(&cfg, &target, &|| pb.inc(1))?;
        pb.finish_and_clear();
        let mut v = serde_json::to_value(&res)?;
        v["wall_time_s"] = t0.elapsed().as_secs_f64().into();
        v["settings"] = self.settings(&cfg);
        if let Some(dir) = &self.out {
            ensure_dir(dir)?;
            vs3d::report::write_json(&dir.join("basin.json"), &v)?;
        }
        if self.json {
            outln!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            let f = |x: Option<f64>| x.map(|t| format!("{t:.2} s")).unwrap_or_else(|| "-".into());
            outln!(
                "{} / {} starts converged to 1% of ‖e(0)‖ ({:.2}%) in {:.1} s wall time",
                res.converged,
                res.trials,
                100.0 * res.converged_fraction,
                t0.elapsed().as_secs_f64()
            );
            outln!(
                "λ = {} 1/s, dt = {} s, at most {} s per start; θ ∈ [{}°, {}°], p ∈ ±[{}, {}, {}] m, pivot {}, seed {}",
                self.law.lambda,
                self.dt,
                self.duration,
                self.angle_min,
                self.angle_max,
                cfg.translation_box[0],
                cfg.translation_box[1],
                cfg.translation_box[2],
                self.pivot_name(),
                self.seed
            );
            outln!(
                "time to 1%: median {}, p95 {}, max {}",
                f(res.time_to_1pct.median),
                f(res.time_to_1pct.p95),
                f(res.time_to_1pct.max)
            );
            outln!("slowest starts:");
            for t in &res.worst {
                outln!("  #{:<6} θ = {:7.2}°  r = [{:+.3}, {:+.3}, {:+.3}]  p = [{:+.3}, {:+.3}, {:+.3}]  t1% = {}", t.index, t.angle_deg, t.axis[0], t.axis[1], t.axis[2], t.translation[0], t.translation[1], t.translation[2], f(t.time_to_1pct));
            }
        }
        Ok(0)
    }
}
