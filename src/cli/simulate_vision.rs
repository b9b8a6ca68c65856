//! `vs3d simulate` in vision mode: rendered RGB-D images, ViSP matching and KLT tracking.

use super::args::*;
use super::simulate::{finish_run, print_summary, Simulate};
use anyhow::{bail, Context};
use clap::Args;
use vs3d::control::Saturation;
use vs3d::pipeline::ransac::RIGID_INLIER_M;
use vs3d::report;
use vs3d::sim::vision::{run_vision, FrameView, VisionConfig};
use vs3d::sim::SimConfig;
use vs3d::vision::{KltParams, MatcherConfig, SceneRenderer};

/// Vision-mode options (ignored with --geometry).
#[derive(Debug, Args)]
pub struct VisionArgs {
    /// Keypoint detector/extractor for matching the target to the initial image. SIFT is the
    /// default here: its sub-pixel keypoints match with ~0.4 mm 3D residual on the rendered
    /// scene against ~1.5 mm for ORB, and its tracks survive the 178° run (see README).
    #[arg(long, value_enum, default_value_t = Detector::Sift, help_heading = "Vision mode")]
    pub detector: Detector,
    /// Lowe ratio-test threshold of the matcher, in ]0, 1].
    #[arg(long, default_value = "0.85", value_parser = parse_positive, help_heading = "Vision mode")]
    pub ratio: f64,
    /// Keypoints kept per image (strongest).
    #[arg(long, default_value = "500", help_heading = "Vision mode")]
    pub max_keypoints: u32,
    /// RANSAC inlier threshold on the matched 3D pairs (mm).
    #[arg(long, default_value_t = RIGID_INLIER_M * 1e3, value_parser = parse_positive, help_heading = "Vision mode")]
    pub ransac_mm: f64,
    /// Per-frame rigid-consistency threshold for tracks (mm); 0 disables the check.
    #[arg(long, default_value = "5", value_parser = parse_non_negative, help_heading = "Vision mode")]
    pub consistency_mm: f64,
    /// KLT forward–backward gate (px); 0 disables it.
    #[arg(long, default_value = "1.0", value_parser = parse_non_negative, help_heading = "Vision mode")]
    pub fb_gate: f64,
    /// KLT window size (px).
    #[arg(long, default_value = "15", help_heading = "Vision mode")]
    pub klt_window: i32,
    /// KLT pyramid levels.
    #[arg(long, default_value = "3", help_heading = "Vision mode")]
    pub klt_levels: i32,
    /// Border (px): a tracked feature closer to the image edge counts as lost.
    #[arg(long, default_value = "8", value_parser = parse_non_negative, help_heading = "Vision mode")]
    pub border: f64,
    /// D435i-like depth noise (σ ∝ z², 1 mm quantisation), seeded by --seed.
    #[arg(long, help_heading = "Vision mode")]
    pub d435i_noise: bool,
    /// Number of key frames written to OUT/frames/ (camera view with the features drawn).
    #[arg(long, default_value = "6", help_heading = "Vision mode")]
    pub keyframes: usize,
    /// Also write OUT/camera.avi (MJPG) with every frame.
    #[arg(long, help_heading = "Vision mode")]
    pub video: bool,
    /// Scene file (JSON: textured quads and the target view; see README). Default: the built-in
    /// table-top scene.
    #[arg(long, help_heading = "Vision mode")]
    pub scene: Option<std::path::PathBuf>,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum Detector {
    Orb,
    Fast,
    Sift,
    Akaze,
}

/// The vision-loop configuration from the simulate flags (shared with `record`).
pub(super) fn vision_config(s: &Simulate) -> anyhow::Result<VisionConfig> {
    vs3d::control::check_gain(s.lambda)?;
    let v = &s.vision;
    let mut matcher = match v.detector {
        Detector::Orb => MatcherConfig::orb(),
        Detector::Fast => MatcherConfig::fast_orb(),
        Detector::Sift => MatcherConfig::sift(),
        Detector::Akaze => MatcherConfig::akaze(),
    };
    if v.ratio > 1.0 {
        bail!("--ratio must be in ]0, 1], got {}", v.ratio);
    }
    matcher.ratio = v.ratio;
    matcher.max_features = v.max_keypoints;
    let klt = KltParams {
        window_size: v.klt_window,
        pyramid_levels: v.klt_levels,
        ..KltParams::default()
    };
    klt.validate()?;
    let base = SimConfig {
        camera: camera(&s.camera)?,
        lambda: s.lambda,
        dt: s.dt,
        duration: s.duration,
        ignore_fov: false,
        fov_guard: s.fov_guard,
        margin_px: s.margin,
        saturation: Saturation::new(s.max_linear, s.max_angular.to_radians())?,
        noise: None,
        stop_when_converged: false,
        record_tracks: true,
    };
    Ok(VisionConfig {
        base,
        matcher,
        klt,
        fb_gate_px: (v.fb_gate > 0.0).then_some(v.fb_gate),
        ransac_threshold: v.ransac_mm * 1e-3,
        consistency: (v.consistency_mm > 0.0).then_some(v.consistency_mm * 1e-3),
        depth_noise_seed: v.d435i_noise.then_some(s.seed),
        border_px: v.border,
        axis: v3(s.axis),
        angle: s.angle.to_radians(),
        translation: v3(s.translation),
        pivot: s.pivot.into(),
    })
}

/// The scene (`--scene FILE` or the built-in table top) and its target view.
pub(super) fn scene(v: &VisionArgs) -> anyhow::Result<(SceneRenderer, vs3d::geometry::Rigid)> {
    Ok(match &v.scene {
        Some(p) => vs3d::sim::scene_file::load_scene(p)?,
        None => (
            SceneRenderer::table_top().context("cannot build the table-top scene")?,
            SceneRenderer::table_top_view()?.to_rigid(),
        ),
    })
}

pub fn run(s: &Simulate) -> anyhow::Result<i32> {
    vs3d::control::check_gain(s.lambda)?;
    if s.target.is_some() {
        bail!("--target is a points file for --geometry; vision mode renders its own table-top scene (its target view is the scene's default view)");
    }
    if s.ignore_fov {
        bail!("--ignore-fov only applies to --geometry: a camera image always has borders");
    }
    if s.pixel_noise > 0.0 || s.depth_noise > 0.0 {
        bail!("--pixel-noise/--depth-noise apply to --geometry; in vision mode use --d435i-noise");
    }
    let cfg = vision_config(s)?;
    let k = cfg.base.camera;
    let v = &s.vision;
    let (renderer, world_from_des) = scene(v)?;
    let steps = (s.duration / s.dt).round().max(1.0) as usize;
    let frames_dir = s.out.as_ref().map(|d| d.join("frames"));
    if let Some(d) = &frames_dir {
        ensure_dir(d)?;
    }
    let key_steps: Vec<usize> = if v.keyframes == 0 {
        Vec::new()
    } else {
        (0..v.keyframes)
            .map(|i| {
                if v.keyframes == 1 {
                    0
                } else {
                    i * steps / (v.keyframes - 1)
                }
            })
            .collect()
    };
    let pb = progress(steps as u64);
    let mut video = match (&s.out, v.video) {
        (Some(d), true) => {
            ensure_dir(d)?;
            Some(report::frames::VideoSink::create(
                &d.join("camera.avi"),
                1.0 / s.dt,
                k.width,
                k.height,
            )?)
        }
        _ => None,
    };
    let mut keyframes_written = Vec::new();
    let mut sink = |f: &FrameView| -> Result<(), vs3d::sim::SimError> {
        pb.set_position(f.step as u64);
        let want_key = frames_dir.is_some()
            && (key_steps.contains(&f.step) || (f.last && !key_steps.is_empty()));
        if !want_key && video.is_none() {
            return Ok(());
        }
        let caption = match &f.sample {
            Some(sm) => format!(
                "t = {:.2} s   |e| = {:.4} m   n = {}   phase {}",
                f.t, sm.error_norm, sm.n_features, sm.phase
            ),
            None => format!("t = {:.2} s", f.t),
        };
        let o = report::frames::Overlay {
            grey: f.grey,
            width: f.width,
            height: f.height,
            stride: f.width,
            tracked: &f.tracked,
            target: &f.target,
            dropped: &f.dropped,
            current_ellipse: f.current_ellipse,
            target_ellipse: f.target_ellipse,
            swept: f.swept,
            caption: &caption,
        };
        let err = |e: report::ReportError| vs3d::sim::SimError::Invalid(e.to_string());
        if want_key {
            if let Some(d) = &frames_dir {
                let p = d.join(format!("frame_{:05}.png", f.step));
                report::frames::write_keyframe(&p, &o).map_err(err)?;
                keyframes_written.push(p);
            }
        }
        if let Some(vs) = video.as_mut() {
            vs.push(&o).map_err(err)?;
        }
        Ok(())
    };
    let res = run_vision(&cfg, &renderer, &world_from_des, &mut sink)?;
    drop(sink);
    pb.finish_and_clear();
    if let Some(vs) = video {
        vs.finish()?;
    }
    let sm = &res.summary;
    let mut summary = serde_json::to_value(sm)?;
    summary["n_features_initial"] = res.target_points.len().into();
    summary["keyframes"] = keyframes_written
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .into();
    // `summary.json` is written last, so add everything before handing it over.
    finish_run(
        s,
        "vision",
        summary,
        &k,
        &res.samples,
        &res.tracks,
        &res.target_points,
        &res.initial_points,
    )?;
    if !s.json {
        let m = &sm.matching;
        println!("matching:         {} reference keypoints, {} matches, {} with depth, {} RANSAC inliers (RMS {:.2} mm)", m.reference_keypoints, m.matches, m.with_depth, m.inliers, m.rms_residual * 1e3);
        print_summary(&sm.base, s.out.as_ref());
        println!(
            "final pose error: {:.3}° / {:.2} mm (ground truth)",
            sm.final_pose_error_deg,
            sm.final_pose_error_m * 1e3
        );
        let d = &sm.drops;
        println!("features dropped: {} lost by KLT, {} left the image, {} invalid depth, {} inconsistent", d.lost, d.outside, d.depth, d.inconsistent);
    }
    Ok(if sm.base.completed { 0 } else { 3 })
}

fn progress(len: u64) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    let pb = indicatif::ProgressBar::new(len);
    if std::io::stderr().is_terminal() {
        pb.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} frames  {elapsed} (eta {eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
    } else {
        pb.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    pb
}
