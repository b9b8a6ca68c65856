//! `vs3d simulate`: the closed-loop simulation of the paper's experiment.

use super::args::*;
use super::common::SimArgs;
use super::finish::{finish_run, print_summary};
use anyhow::{bail, Context};
use clap::Args;
use vs3d::control::Saturation;
use vs3d::sim::{self, displace, Noise, SimConfig};

/// Closed-loop simulation of the paper's experiment (default θ0 = 178° about r = [0,0,1],
/// p = [0,0,−0.12] m). `--geometry` runs the geometric loop on 3D points: the initial features
/// are s_i(0) = R(r, θ) s*_i + p (eq. 11 literally, `--pivot camera`) or a rotation about the
/// target centroid (`--pivot centroid`).
#[derive(Debug, Args)]
pub struct Simulate {
    #[command(flatten)]
    pub args: SimArgs,
}

impl Simulate {
    pub fn run(self) -> anyhow::Result<i32> {
        let a = &self.args;
        super::common::checked_steps(a)?;
        if !a.geometry {
            return vision_mode(a);
        }
        let g = run_geometry(a)?;
        let s = &g.result.summary;
        if !a.json {
            print_summary(s, a.out.as_ref());
        }
        Ok(if s.completed { 0 } else { 3 })
    }
}

/// A finished `simulate --geometry` run: the loop's result, its inputs and the summary as
/// written to `summary.json` (with the Section II/III analysis of the start).
#[cfg_attr(not(feature = "vision"), allow(dead_code))] // `paper` reads them (vision builds)
pub struct GeometryRun {
    pub result: sim::SimResult,
    pub target: Vec<nalgebra::Vector3<f64>>,
    pub initial: Vec<nalgebra::Vector3<f64>>,
    pub camera: vs3d::camera::Intrinsics,
    pub summary: serde_json::Value,
}

/// `simulate --geometry` up to its printed summary: the loop, then the outputs of
/// [`finish_run`] into `--out`. Used by `simulate` and, in-process, by `paper`.
pub fn run_geometry(a: &SimArgs) -> anyhow::Result<GeometryRun> {
    super::common::checked_steps(a)?;
    let law = a.law()?;
    let k = camera(&a.camera)?;
    let target = load_target(&a.target)?;
    vs3d::features::validate_points("target", &target, true).context("invalid target")?;
    let initial = match &a.initial {
        Some(path) => {
            let p = load_points(path)?;
            if p.len() != target.len() {
                bail!(
                    "--initial has {} points and the target {}: they are matched by order",
                    p.len(),
                    target.len()
                );
            }
            p
        }
        None => displace(
            &target,
            &v3(a.axis),
            a.angle.to_radians(),
            &v3(a.translation),
            a.pivot.into(),
        )?,
    };
    let noise = (a.pixel_noise > 0.0 || a.depth_noise > 0.0).then_some(Noise {
        pixel_sigma: a.pixel_noise,
        depth_sigma: a.depth_noise,
        seed: a.seed,
    });
    let cfg = SimConfig {
        camera: k,
        law,
        dt: a.dt,
        duration: a.duration,
        ignore_fov: a.ignore_fov,
        fov_guard: a.fov_guard,
        fov_blend_s: a.fov_blend,
        margin_px: a.margin,
        saturation: Saturation::new(a.max_linear, a.max_angular.to_radians())?,
        noise,
        stop_when_converged: false,
        record_tracks: true,
    };
    if !a.ignore_fov {
        if let Some(i) = initial.iter().position(|p| !k.sees(p, 0.0)) {
            bail!("initial feature {i} does not project inside the {}×{} image; choose a smaller displacement, --pivot centroid, or --ignore-fov", k.width, k.height);
        }
    }
    let mut robot = super::common::RobotStream::open(&a.robot, cfg.saturation)?;
    let result = sim::run(&cfg, &target, &initial)?;
    // The geometric loop runs far faster than real time: its commands are streamed after it,
    // one per trajectory.csv row at the pace of --dt.
    let mut summary = serde_json::to_value(&result.summary)?;
    if let Some(mut r) = robot.take() {
        let mut streamed = Ok(());
        for (i, sm) in result.samples.iter().enumerate() {
            streamed = r.send(sm.t, i as u64, sm.state.into(), &sm.twist);
            if streamed.is_err() {
                break;
            }
        }
        // The final zero twist, whatever ended the stream; a signal or a failed link is then
        // the run's error (no summary passed off as a complete stream).
        let report = r.finish();
        streamed?;
        summary["robot"] = report?;
    }
    let summary = finish_run(
        a,
        "geometry",
        summary,
        &k,
        &result.samples,
        &result.tracks,
        &target,
        &initial,
    )?;
    Ok(GeometryRun {
        result,
        target,
        initial,
        camera: k,
        summary,
    })
}

#[cfg(feature = "vision")]
fn vision_mode(a: &SimArgs) -> anyhow::Result<i32> {
    super::simulate_vision::run(a)
}

#[cfg(not(feature = "vision"))]
fn vision_mode(_: &SimArgs) -> anyhow::Result<i32> {
    bail!(
        "{}",
        super::common::NO_VISION.replace(
            "CMD",
            "simulate (vision mode; use --geometry for the geometric loop)"
        )
    )
}
