//! `vs3d simulate` in vision mode: rendered RGB-D images, ViSP matching and KLT tracking.

use super::args::*;
use super::common::{checked_steps, progress, SimArgs, VisionArgs};
use super::finish::{finish_run, print_summary};
use anyhow::{bail, Context};
use vs3d::control::Saturation;
use vs3d::frontend::tracker::TrackingConfig;
use vs3d::report;
use vs3d::sim::vision::{run_vision, FrameView, VisionConfig};
use vs3d::sim::SimConfig;
use vs3d::vision::{KltParams, SceneRenderer};

/// The vision-loop configuration from the simulate flags (shared with `record`).
pub fn vision_config(s: &SimArgs) -> anyhow::Result<VisionConfig> {
    super::common::checked_steps(s)?;
    let law = s.law()?;
    let v = &s.vision;
    let mut matcher = v.detector.matcher();
    if v.ratio > 1.0 {
        bail!(
            "--ratio must be in ]0, 1], got {}",
            vs3d::numfmt::Num(v.ratio)
        );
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
        law,
        dt: s.dt,
        duration: s.duration,
        ignore_fov: false,
        fov_guard: s.fov_guard,
        fov_blend_s: s.fov_blend,
        margin_px: s.margin,
        saturation: Saturation::new(s.max_linear, s.max_angular.to_radians())?,
        noise: None,
        stop_when_converged: false,
        record_tracks: true,
    };
    base.validate()?;
    Ok(VisionConfig {
        base,
        matcher,
        tracking: TrackingConfig {
            klt,
            fb_gate_px: (v.fb_gate > 0.0).then_some(v.fb_gate),
            ransac_threshold: v.ransac_mm * 1e-3,
            consistency: (v.consistency_mm > 0.0).then_some(v.consistency_mm * 1e-3),
            border_px: v.border,
            reacquire: v.reacquire.config()?,
            anchor_every: v.anchor_every,
        },
        depth_noise_seed: v.d435i_noise.then_some(s.seed),
        faults: v.faults()?,
        axis: v3(s.axis),
        angle: s.angle.to_radians(),
        translation: v3(s.translation),
        pivot: s.pivot.into(),
        reacquire_timeout: v.reacquire_timeout,
    })
}

/// The scene (`--scene FILE` or the built-in table top) and its target view.
pub fn scene(v: &VisionArgs) -> anyhow::Result<(SceneRenderer, vs3d::geometry::Rigid)> {
    Ok(match &v.scene {
        Some(p) => vs3d::sim::scene_file::load_scene(p)?,
        None => (
            SceneRenderer::table_top().context("cannot build the table-top scene")?,
            SceneRenderer::table_top_view()?.to_rigid(),
        ),
    })
}

pub fn run(s: &SimArgs) -> anyhow::Result<i32> {
    let (res, _) = execute(s)?;
    let sm = &res.summary;
    let never_matched = res.target_points.is_empty();
    if !s.json {
        let m = &sm.matching;
        match &sm.initial_match_error {
            None => outln!("matching:         {} reference keypoints, {} matches, {} with depth, {} RANSAC inliers (RMS {:.2} mm)", m.reference_keypoints, m.matches, m.with_depth, m.inliers, m.rms_residual * 1e3),
            Some(e) => {
                outln!("matching:         the first frame did not match the target ({} reference keypoints): {}", m.reference_keypoints, e.strip_prefix("matching: ").unwrap_or(e));
                match res.samples.iter().find(|x| x.state != vs3d::trace::TrackState::Holding) {
                    Some(x) => outln!("first frame:      held (zero twist) until t = {:.3} s, where a re-acquisition matched", x.t),
                    None => outln!("NEVER MATCHED:    every step held with a zero twist ({} re-acquisition attempts, none matched)", sm.reacquisition.attempts),
                }
            }
        }
        if never_matched {
            let r = &sm.reacquisition;
            outln!("re-acquisition:   {} attempts, none matched; held {:.2} s ({} steps), camera still", r.attempts, sm.holding_time_s, sm.holding_steps);
            if let Some(r) = &sm.base.stop_reason {
                outln!("stopped:          {r}");
            }
        }
    }
    if never_matched {
        // As replay: a run in which no frame matched is not a success (3 when it stopped,
        // else 4).
        let hint = if super::replay::blind_start(sm.initial_match_error.as_deref()) {
            "the camera saw nothing to match: check the --fault-* flags and the scene's textures"
        } else {
            "try a smaller displacement or another --detector"
        };
        errln!(
            "error: simulate NEVER MATCHED the target: the first frame did not match ({}), and every step held with a zero twist ({} re-acquisition attempts, none matched); {hint}",
            sm.initial_match_error.as_deref().unwrap_or("?"),
            sm.reacquisition.attempts
        );
        return Ok(if sm.base.stop_reason.is_some() { 3 } else { 4 });
    }
    if !s.json {
        print_summary(&sm.base, s.out.as_ref());
        outln!(
            "final pose error: {:.3}° / {:.2} mm (ground truth)",
            sm.final_pose_error_deg,
            sm.final_pose_error_m * 1e3
        );
        let d = &sm.drops;
        outln!("features dropped: {} lost by KLT, {} left the image, {} invalid depth, {} inconsistent", d.lost, d.outside, d.depth, d.inconsistent);
        let r = &sm.reacquisition;
        outln!(
            "re-acquisition:   {} attempts, {} of them added features ({} added in all); held {:.2} s ({} steps)",
            r.attempts, r.successes, r.added, sm.holding_time_s, sm.holding_steps
        );
    }
    Ok(if sm.base.completed { 0 } else { 3 })
}

/// `simulate` in vision mode up to its printed summary: the loop, key frames and video, then
/// the outputs of [`finish_run`] into `--out`; returns the loop's result and the summary as
/// written. Used by `simulate` and, in-process, by `paper`.
pub fn execute(
    s: &SimArgs,
) -> anyhow::Result<(vs3d::sim::vision::VisionResult, serde_json::Value)> {
    check_vision_flags(s)?;
    let cfg = vision_config(s)?;
    let k = cfg.base.camera;
    let v = &s.vision;
    let (renderer, world_from_des) = scene(v)?;
    let steps = checked_steps(s)?;
    let frames_dir = s.out.as_ref().map(|d| d.join("frames"));
    if let Some(d) = &frames_dir {
        ensure_dir(d)?;
    }
    let video = match (&s.out, v.video) {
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
    let mut out = Frames {
        pb: if s.quiet {
            indicatif::ProgressBar::hidden()
        } else {
            progress(steps as u64, "frames")
        },
        robot: super::common::RobotStream::open(&s.robot, cfg.base.saturation)?,
        key_steps: key_steps(v.keyframes, steps),
        frames_dir,
        video,
        keyframes_written: Vec::new(),
    };
    let res = run_vision(&cfg, &renderer, &world_from_des, &mut |f: &FrameView| {
        out.frame(f)
    });
    // The final zero twist, whatever happened in the loop.
    let robot_report = match out.robot.take() {
        Some(r) => Some(r.finish()?),
        None => None,
    };
    // A stop signal ended the loop: that is the run's error (exit 128 + the signal), and OUT
    // keeps nothing that looks like a finished run.
    if let Some(i) = vs3d::robot::signals::received() {
        out.pb.finish_and_clear();
        if let Some(d) = &out.frames_dir {
            remove_empty_dir(d);
        }
        return Err(anyhow::Error::new(i).context(format!(
            "simulate --robot {}: the run did not finish",
            s.robot.robot
        )));
    }
    let res = match res {
        Ok(r) => r,
        Err(e) => {
            if let Some(d) = &out.frames_dir {
                remove_empty_dir(d);
            }
            return Err(e.into());
        }
    };
    out.pb.finish_and_clear();
    if let Some(vs) = out.video {
        vs.finish()?;
    }
    let mut summary = serde_json::to_value(&res.summary)?;
    summary["n_features_initial"] = res.target_points.len().into();
    if let Some(r) = robot_report {
        summary["robot"] = r;
    }
    summary["keyframes"] = out
        .keyframes_written
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .into();
    let summary = write_outputs(s, &k, &res, summary)?;
    Ok((res, summary))
}

/// The flags that belong to `--geometry` only, refused in vision mode with the reason.
fn check_vision_flags(s: &SimArgs) -> anyhow::Result<()> {
    s.law()?;
    if s.initial.is_some() {
        bail!("--initial is a points file for --geometry; vision mode starts from the displacement of its scene's target view");
    }
    if s.target.is_some() {
        bail!("--target is a points file for --geometry; vision mode renders its own table-top scene (its target view is the scene's default view)");
    }
    if s.ignore_fov {
        bail!("--ignore-fov only applies to --geometry: a camera image always has borders");
    }
    if s.pixel_noise > 0.0 || s.depth_noise > 0.0 {
        bail!("--pixel-noise/--depth-noise apply to --geometry; in vision mode use --d435i-noise");
    }
    Ok(())
}

/// The steps of `n` keyframes spread evenly over `0..=steps` (the first alone for 1).
fn key_steps(n: usize, steps: usize) -> Vec<usize> {
    (0..n)
        .map(|i| if n == 1 { 0 } else { i * steps / (n - 1) })
        .collect()
}

/// What each frame of the loop feeds: the progress bar, the robot stream, the keyframes and
/// the video.
struct Frames {
    pb: indicatif::ProgressBar,
    robot: Option<super::common::RobotStream>,
    frames_dir: Option<std::path::PathBuf>,
    key_steps: Vec<usize>,
    video: Option<report::frames::VideoSink>,
    keyframes_written: Vec<std::path::PathBuf>,
}

impl Frames {
    fn frame(&mut self, f: &FrameView) -> Result<(), vs3d::sim::SimError> {
        self.pb.set_position(f.step as u64);
        // The command of this frame, once the wall clock reaches its time (a frame without a
        // sample, e.g. a dropped one, sends nothing: the last command stays, the watchdog
        // covers a gap).
        if let (Some(r), Some(sm)) = (self.robot.as_mut(), &f.sample) {
            r.send(sm.t, f.step as u64, sm.state.into(), &sm.twist)
                .map_err(|e| vs3d::sim::SimError::Invalid(format!("--robot: {e:#}")))?;
        }
        let want_key = self.frames_dir.is_some()
            && (self.key_steps.contains(&f.step) || (f.last && !self.key_steps.is_empty()));
        if !want_key && self.video.is_none() {
            return Ok(());
        }
        let caption = caption(f);
        let o = report::frames::Overlay {
            grey: f.grey,
            width: f.width,
            height: f.height,
            stride: f.width,
            tracked: &f.tracked,
            target: &f.target,
            dropped: &f.dropped,
            reacquired: &f.reacquired,
            current_ellipse: f.current_ellipse,
            target_ellipse: f.target_ellipse,
            swept: f.swept,
            caption: &caption,
        };
        let err = |e: report::ReportError| vs3d::sim::SimError::Invalid(e.to_string());
        if want_key {
            if let Some(d) = &self.frames_dir {
                let p = d.join(format!("frame_{:05}.png", f.step));
                report::frames::write_keyframe(&p, &o).map_err(err)?;
                self.keyframes_written.push(p);
            }
        }
        if let Some(vs) = self.video.as_mut() {
            vs.push(&o).map_err(err)?;
        }
        Ok(())
    }
}

/// The caption of a keyframe or video frame.
fn caption(f: &FrameView) -> String {
    match &f.sample {
        Some(_) if f.state == vs3d::trace::TrackState::Holding => {
            format!("t = {:.2} s   HOLDING (zero twist, re-acquiring)", f.t)
        }
        Some(sm) => format!(
            "t = {:.2} s   |e| = {:.4} m   n = {}{}   phase {}",
            f.t,
            sm.error_norm,
            sm.n_features,
            match f.added.len() {
                0 => String::new(),
                a => format!(" (+{a} re-acquired)"),
            },
            sm.phase
        ),
        None => format!("t = {:.2} s", f.t),
    }
}

/// The run's files: with no match ever, the trajectory (every step holding) and the summary
/// only; else the matched points files and the finished run (plots, summary last).
fn write_outputs(
    s: &SimArgs,
    k: &vs3d::camera::Intrinsics,
    res: &vs3d::sim::vision::VisionResult,
    mut summary: serde_json::Value,
) -> anyhow::Result<serde_json::Value> {
    // No frame ever matched: there is no start to analyse (no features); the summary and the
    // trajectory (every step holding) say so.
    if res.target_points.is_empty() {
        summary["mode"] = "vision".into();
        if let Some(d) = &s.out {
            ensure_dir(d)?;
            report::write_trajectory_csv(&d.join("trajectory.csv"), &res.samples)?;
            report::write_json(&d.join("summary.json"), &summary)?;
        }
        if s.json {
            outln!("{}", serde_json::to_string_pretty(&summary)?);
        }
        return Ok(summary);
    }
    // The matched 3D points (the target view's and the initial view's, in the order of the
    // feature ids): `simulate --geometry --target DIR/target_points.json --initial
    // DIR/initial_points.json` re-runs the geometric loop from this run's e(0).
    if let Some(d) = &s.out {
        ensure_dir(d)?;
        write_points(
            &d.join("target_points.json"),
            "matched features, target view (camera frame, m)",
            &res.target_points,
        )?;
        write_points(
            &d.join("initial_points.json"),
            "matched features, initial view (camera frame, m)",
            &res.initial_points,
        )?;
    }
    // `summary.json` is written last, so add everything before handing it over.
    finish_run(
        s,
        "vision",
        summary,
        k,
        &res.samples,
        &res.tracks,
        &res.target_points,
        &res.initial_points,
    )
}

/// A points file (`{"description", "points"}`, as `--target`/`--initial` read it).
fn write_points(
    path: &std::path::Path,
    description: &str,
    pts: &[nalgebra::Vector3<f64>],
) -> anyhow::Result<()> {
    let v: Vec<[f64; 3]> = pts.iter().map(|p| [p.x, p.y, p.z]).collect();
    report::write_json(
        path,
        &serde_json::json!({ "description": description, "points": v }),
    )?;
    Ok(())
}

/// Remove `d` if it is an empty directory (key frames that were never written).
fn remove_empty_dir(d: &std::path::Path) {
    if std::fs::read_dir(d).is_ok_and(|mut it| it.next().is_none()) {
        let _ = std::fs::remove_dir(d);
    }
}
