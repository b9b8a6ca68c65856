//! The paper's vision pipeline in the loop: a rendered RGB-D camera (ViSP's `vpImageSimulator`
//! with its z-buffer as depth) on a simulated robot (`vpSimulatorCamera`), keypoint matching of
//! the target image to the initial image (`vpKeyPoint`) with RANSAC over rigid fits, KLT
//! tracking frame to frame (`vpKltOpencv`) with a per-frame rigid-consistency check, depth
//! lookup, and the law (9) with the optional FoV guard.
//!
//! The core never prints: every frame is pushed to a caller-supplied sink.

use super::{inflection_times, Pivot, SimConfig, SimError, Summary};
use crate::control::{projection_norms, Twist};
use crate::fov::{project_sphere, swept_region, FovGuard, PixelEllipse, Sphere};
use crate::frontend::depth::{add_stereo_noise, DepthImage};
pub use crate::frontend::tracker::{
    MatchReport, Matched, ReacquireStats, TrackingConfig, VisualTracker,
};
use crate::frontend::tracks::Drops;
use crate::trace::TrackState;
use crate::geometry::{axis_angle, centroid, rotation_from_axis_angle, Rigid};
use crate::trace::{FeatureTrack, Sample};
use crate::vision::{MatcherConfig, Pose, SceneRenderer, SimCamera, VisionError};
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::BTreeMap;

/// Vision-loop settings on top of the geometric ones (`base`: camera, λ, dt, duration, FoV
/// guard, margin, saturation).
#[derive(Debug, Clone)]
pub struct VisionConfig {
    pub base: SimConfig,
    pub matcher: MatcherConfig,
    /// The front end's settings (KLT, gates, RANSAC and consistency thresholds, border).
    pub tracking: TrackingConfig,
    /// D435i-like depth noise (σ ∝ z², 1 mm quantisation) with this seed.
    pub depth_noise_seed: Option<u64>,
    /// Faults injected into every frame after the first (occluder, brightness, blur, holes).
    pub faults: super::faults::Faults,
    /// Initial displacement (r, θ, p) of eq. (11) and its pivot.
    pub axis: Vector3<f64>,
    pub angle: f64,
    pub translation: Vector3<f64>,
    pub pivot: Pivot,
    /// Hold (zero twist, re-acquiring) at most this long (s) before stopping with a reason.
    pub reacquire_timeout: f64,
}

pub use super::DEFAULT_REACQUIRE_TIMEOUT_S;

/// Summary of a vision run: the geometric summary plus the vision-specific parts.
#[derive(Debug, Clone, Serialize)]
pub struct VisionSummary {
    #[serde(flatten)]
    pub base: Summary,
    pub matching: MatchReport,
    pub drops: Drops,
    /// Re-acquisition attempts, successes and features added.
    pub reacquisition: ReacquireStats,
    /// Steps (and time, s) spent holding: fewer than 3 usable features, zero twist.
    pub holding_steps: usize,
    pub holding_time_s: f64,
    /// Ground truth: the camera's final pose relative to the target pose.
    pub final_pose_error_deg: f64,
    pub final_pose_error_m: f64,
    /// Ground truth at t = 0: the commanded displacement's rotation (deg).
    pub initial_pose_error_deg: f64,
    pub initial_pose_error_m: f64,
    /// Ground truth: KLT positions of the features in the control vs the projection of their
    /// true 3D points (px): mean over all frames and features, and the worst.
    pub tracking_error_mean_px: f64,
    pub tracking_error_max_px: f64,
}

/// One frame as seen by the loop, for key frames and video.
pub struct FrameView<'a> {
    pub step: usize,
    pub t: f64,
    pub grey: &'a [u8],
    pub width: u32,
    pub height: u32,
    /// (id, u, v) of the features in the control.
    pub tracked: Vec<(u64, f64, f64)>,
    /// (id, u*, v*) of their target pixels.
    pub target: Vec<(u64, f64, f64)>,
    /// Pixels of features dropped this frame.
    pub dropped: Vec<(f64, f64)>,
    /// (id, u, v, residual m) of the features the rigid-consistency check dropped this frame.
    pub inconsistent: Vec<(u64, f64, f64, f64)>,
    /// Ids of the features re-acquired on this frame.
    pub added: Vec<u64>,
    /// Ids among `tracked` that came from a re-acquisition (any frame).
    pub reacquired: Vec<u64>,
    pub state: TrackState,
    pub sample: Option<Sample>,
    /// Set on the last frame of the run.
    pub last: bool,
    /// FoV ellipse (42) of the current features' sphere (36), and of the target's.
    pub current_ellipse: Option<PixelEllipse>,
    pub target_ellipse: Option<PixelEllipse>,
    /// The swept region along the centroid segment (38) from the start.
    pub swept: &'a [PixelEllipse],
    /// Depth image (m, 0 = none), row-major, same size as `grey`.
    pub depth: &'a [f32],
    /// Ground-truth camera pose of this frame.
    pub world_from_cam: Rigid,
    /// The target view (image, depth, pose), the same in every frame (for recorders).
    pub target_grey: &'a [u8],
    pub target_depth: &'a [f32],
    pub world_from_target: Rigid,
}

pub struct VisionResult {
    pub samples: Vec<Sample>,
    pub tracks: Vec<FeatureTrack>,
    pub summary: VisionSummary,
    /// Target features (3D, target camera frame) and their pixels, by id.
    pub target_points: Vec<Vector3<f64>>,
    pub initial_points: Vec<Vector3<f64>>,
}

impl From<VisionError> for SimError {
    fn from(e: VisionError) -> Self {
        SimError::Invalid(e.to_string())
    }
}

fn pose_of(r: &Rigid) -> Pose {
    Pose::from_rigid(r)
}

fn render(
    renderer: &SceneRenderer,
    cfg: &VisionConfig,
    world_from_cam: &Rigid,
    seed_step: u64,
) -> Result<(Vec<u8>, DepthImage), SimError> {
    let k = &cfg.base.camera;
    let f = renderer.render(k, &pose_of(&world_from_cam.inverse()))?;
    let mut depth = DepthImage::new(f.width, f.height, f.depth)
        .map_err(|e| SimError::Invalid(e.to_string()))?;
    if let Some(seed) = cfg.depth_noise_seed {
        add_stereo_noise(
            &mut depth,
            k.fx,
            0.001,
            seed ^ seed_step.wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
    }
    Ok((f.grey, depth))
}

/// Run the vision closed loop. `target_from_world` is the target view (`world_from_cam` of the
/// camera at the goal); `sink` receives every frame.
pub fn run_vision(
    cfg: &VisionConfig,
    renderer: &SceneRenderer,
    world_from_des: &Rigid,
    sink: &mut dyn FnMut(&FrameView) -> Result<(), SimError>,
) -> Result<VisionResult, SimError> {
    let base = &cfg.base;
    base.validate()?;
    cfg.faults
        .validate()
        .map_err(|e| SimError::Invalid(format!("fault injection: {e}")))?;
    let k = base.camera;
    // Target view.
    let (grey_t, depth_t) = render(renderer, cfg, world_from_des, u64::MAX)?;
    let (w, h) = (k.width, k.height);
    if !(cfg.reacquire_timeout.is_finite() && cfg.reacquire_timeout >= 0.0) {
        return Err(SimError::Invalid(format!(
            "re-acquisition timeout must be a finite number of seconds >= 0, got {}",
            cfg.reacquire_timeout
        )));
    }
    let mut tracker = VisualTracker::new(&cfg.tracking, &k, &cfg.matcher, &grey_t, &depth_t)
        .map_err(|e| SimError::Invalid(e.to_string()))?;
    // Initial pose from the displacement: X_cur = R X_des + p' (eq. 11; p' per pivot).
    let rot = rotation_from_axis_angle(&cfg.axis, cfg.angle)?;
    let p_cur = match cfg.pivot {
        Pivot::Camera => cfg.translation,
        Pivot::Centroid => {
            let refs = tracker
                .reference_keypoints()
                .map_err(|e| SimError::Invalid(e.to_string()))?;
            let pts: Vec<Vector3<f64>> = refs
                .iter()
                .filter_map(|kp| {
                    depth_t
                        .lookup(kp.u, kp.v)
                        .ok()
                        .and_then(|z| k.back_project(kp.u, kp.v, z).ok())
                })
                .collect();
            if pts.is_empty() {
                return Err(SimError::Invalid(
                    "no target keypoint has valid depth".into(),
                ));
            }
            let c = centroid(&pts);
            c + cfg.translation - rot * c
        }
    };
    let cur_from_des = Rigid::new(rot, p_cur);
    let world_from_init = world_from_des.compose(&cur_from_des.inverse());
    let (grey0, depth0) = render(renderer, cfg, &world_from_init, 0)?;
    let matched = tracker
        .start(&grey0, &depth0)
        .map_err(|e| SimError::Invalid(e.to_string()))?;
    let Matched {
        ids,
        targets,
        initial: init_pts,
        target_px,
        report: matching,
        ..
    } = matched;
    let mut guard = if base.fov_guard {
        Some(FovGuard::new(&k, &init_pts, &targets, base.margin_px)?)
    } else {
        None
    };
    let recovery = guard.as_ref().and_then(|g| g.plan);
    let radius = Sphere::wrapping(&init_pts)
        .radius
        .max(Sphere::wrapping(&targets).radius);
    let target_ellipse = project_sphere(
        &k,
        &Sphere {
            centre: centroid(&targets),
            radius,
        },
    );
    let swept: Vec<PixelEllipse> =
        swept_region(&k, &centroid(&init_pts), &centroid(&targets), radius, 60)
            .into_iter()
            .flatten()
            .collect();
    let mut cam = SimCamera::new()?;
    cam.set_sampling_time(base.dt)?;
    // vpSimulatorCamera saturates by itself (1 m/s, 90°/s per component by default): give it
    // the same limits as vs3d's norm saturation, which is never looser, so ViSP never rescales.
    cam.set_max_translation_velocity(base.saturation.max_linear)?;
    cam.set_max_rotation_velocity(base.saturation.max_angular)?;
    cam.set_position(&pose_of(&world_from_init))?;

    // Ground truth for the tracking-error diagnostic: each feature's world point.
    // A re-acquired feature's is the surface point under its pixel when it was matched.
    let mut world_pts: BTreeMap<u64, Vector3<f64>> = ids
        .iter()
        .zip(&init_pts)
        .map(|(id, p)| (*id, world_from_init.apply(p)))
        .collect();
    let mut track_err_max: f64 = 0.0;
    let mut track_err_sum = 0.0;
    let mut track_err_n = 0usize;
    let steps = base.steps()?;
    // Per-feature squared error per step, to evaluate ‖e‖ over the features that survive the
    // whole run (a curve without the jumps of feature loss, for the inflection analysis).
    let mut per_id_err: BTreeMap<u64, Vec<(usize, f64)>> = BTreeMap::new();
    let mut samples: Vec<Sample> = Vec::with_capacity(steps + 1);
    let mut tracks: BTreeMap<u64, FeatureTrack> = ids
        .iter()
        .map(|&id| {
            (
                id,
                FeatureTrack {
                    id,
                    points: Vec::new(),
                    target: target_px.get(&id).copied(),
                },
            )
        })
        .collect();
    let n_initial = ids.len() as u64;
    let mut stop_reason = None;
    let mut saturated_steps = 0;
    let mut hold_since: Option<f64> = None;
    let mut last_cmd = [0.0f64; 6];
    let (mut holding_steps, mut holding_time) = (0usize, 0.0f64);
    let mut frame = (grey0, depth0);
    for step in 0..=steps {
        let t = step as f64 * base.dt;
        let world_from_cam = if step > 0 {
            cam.position()?.to_rigid()
        } else {
            world_from_init
        };
        if step > 0 && step < steps && cfg.faults.dropped.contains(&(step as u64)) {
            // A frame the camera does not deliver: no image, no new command; the robot keeps
            // the last one for another period, as a velocity controller does.
            cam.set_velocity(&last_cmd)?;
            continue;
        }
        if step > 0 {
            frame = render(renderer, cfg, &world_from_cam, step as u64)?;
            cfg.faults
                .apply(step as u64, t, &mut frame.0, &mut frame.1.data, w, h);
        }
        let st = tracker
            .step(&frame.0, &frame.1)
            .map_err(|e| SimError::Invalid(format!("t = {t:.3} s: front end: {e}")))?;
        for (id, (u, v)) in &st.added {
            if let Some(p) = frame
                .1
                .lookup(*u, *v)
                .ok()
                .and_then(|z| k.back_project(*u, *v, z).ok())
            {
                world_pts.insert(*id, world_from_cam.apply(&p));
            }
            tracks.insert(
                *id,
                FeatureTrack {
                    id: *id,
                    points: Vec::new(),
                    target: tracker.target_px.get(id).copied(),
                },
            );
        }
        let book = &tracker.book;
        let visible = st
            .before
            .iter()
            .filter(|(id, (u, v))| book.target(**id).is_some() && k.in_image(*u, *v, 0.0))
            .count();
        let before = &st.before;
        let Some(fr) = st.frame else {
            // Holding: zero twist while the front end re-acquires, up to the timeout.
            cam.set_velocity(&[0.0; 6])?;
            let since = *hold_since.get_or_insert(t);
            holding_steps += 1;
            let reason = st.hold_reason.clone().unwrap_or_default();
            let give_up = cfg.tracking.reacquire.is_none() || t - since >= cfg.reacquire_timeout;
            if give_up {
                stop_reason = Some(match cfg.tracking.reacquire {
                    None => format!("t = {t:.3} s: {reason}; camera stopped (zero twist)"),
                    Some(_) => format!(
                        "t = {t:.3} s: {reason}; no re-acquisition within {:.3} s (--reacquire-timeout); camera stopped (zero twist)",
                        cfg.reacquire_timeout
                    ),
                });
            }
            let prev = samples.last().copied();
            let s = Sample {
                t,
                twist: [0.0; 6],
                visible,
                n_features: 0,
                state: TrackState::Holding,
                features_added: st.added.len(),
                ..prev.unwrap_or(Sample {
                    t,
                    error_norm: 0.0,
                    e_i_norm: 0.0,
                    e_n_norm: 0.0,
                    twist: [0.0; 6],
                    visible,
                    n_features: 0,
                    phase: 2,
                    state: TrackState::Holding,
                    features_added: 0,
                })
            };
            samples.push(s);
            let last = give_up || step == steps;
            sink(&FrameView {
                step,
                t,
                grey: &frame.0,
                width: w,
                height: h,
                tracked: Vec::new(),
                target: Vec::new(),
                dropped: before.values().copied().collect(),
                inconsistent: Vec::new(),
                added: Vec::new(),
                reacquired: Vec::new(),
                state: TrackState::Holding,
                sample: Some(s),
                last,
                current_ellipse: None,
                target_ellipse,
                swept: &swept,
                depth: &frame.1.data,
                world_from_cam,
                target_grey: &grey_t,
                target_depth: &depth_t.data,
                world_from_target: *world_from_des,
            })?;
            if last {
                break;
            }
            continue;
        };
        if let Some(since) = hold_since.take() {
            holding_time += t - since;
        }
        let n_active = fr.set.len();
        {
            let cam_from_world = cam.position()?.to_rigid().inverse();
            for (id, (u, v)) in fr.set.ids.iter().zip(&fr.pixels) {
                if let Some((tu, tv)) = world_pts
                    .get(id)
                    .and_then(|w| k.project(&cam_from_world.apply(w)))
                {
                    let e = ((u - tu).powi(2) + (v - tv).powi(2)).sqrt();
                    track_err_max = track_err_max.max(e);
                    track_err_sum += e;
                    track_err_n += 1;
                }
            }
        }
        let (en, ein, enn) = projection_norms(&fr.set.current, &fr.set.target)?;
        let mut stopped = false;
        let (raw, phase) = match super::command(
            guard.as_mut(),
            &k,
            &fr.set.current,
            &fr.set.target,
            base.lambda,
        )? {
            super::Command::Move { raw, phase } => (raw, phase),
            super::Command::Stop { reason, phase } => {
                stop_reason = Some(format!(
                    "t = {t:.3} s: {reason}; camera stopped (zero twist)"
                ));
                cam.set_velocity(&[0.0; 6])?;
                stopped = true;
                (Twist::default(), phase)
            }
        };
        let sat = base.saturation.apply(&raw);
        if sat.scale < 1.0 {
            saturated_steps += 1;
        }
        let tw: Twist = sat.twist;
        let sample = Sample {
            t,
            error_norm: en,
            e_i_norm: ein,
            e_n_norm: enn,
            twist: tw.to_array(),
            visible,
            n_features: n_active,
            phase,
            state: st.state,
            features_added: st.added.len(),
        };
        samples.push(sample);
        for ((id, c), t) in fr.set.ids.iter().zip(&fr.set.current).zip(&fr.set.target) {
            per_id_err
                .entry(*id)
                .or_default()
                .push((samples.len() - 1, (c - t).norm_squared()));
        }
        for (id, (u, v)) in fr.set.ids.iter().zip(&fr.pixels) {
            if let Some(tr) = tracks.get_mut(id) {
                tr.points.push((*u, *v, phase));
            }
        }
        let view = FrameView {
            step,
            t,
            grey: &frame.0,
            width: w,
            height: h,
            tracked: fr
                .set
                .ids
                .iter()
                .zip(&fr.pixels)
                .map(|(id, (u, v))| (*id, *u, *v))
                .collect(),
            target: fr
                .set
                .ids
                .iter()
                .filter_map(|id| tracker.target_px.get(id).map(|(u, v)| (*id, *u, *v)))
                .collect(),
            dropped: fr
                .dropped
                .iter()
                .filter_map(|id| before.get(id).copied())
                .collect(),
            added: st.added.iter().map(|(id, _)| *id).collect(),
            reacquired: fr
                .set
                .ids
                .iter()
                .copied()
                .filter(|id| *id >= n_initial)
                .collect(),
            state: st.state,
            inconsistent: fr
                .inconsistent
                .iter()
                .filter_map(|(id, r)| before.get(id).map(|(u, v)| (*id, *u, *v, *r)))
                .collect(),
            sample: Some(sample),
            last: step == steps || stopped,
            current_ellipse: project_sphere(
                &k,
                &Sphere {
                    centre: centroid(&fr.set.current),
                    radius,
                },
            ),
            target_ellipse,
            swept: &swept,
            depth: &frame.1.data,
            world_from_cam,
            target_grey: &grey_t,
            target_depth: &depth_t.data,
            world_from_target: *world_from_des,
        };
        sink(&view)?;
        if step == steps || stopped {
            break;
        }
        last_cmd = tw.to_array();
        cam.set_velocity(&last_cmd)?;
    }
    let last_t = samples.last().map_or(0.0, |l| l.t);
    let world_from_cam = cam.position()?.to_rigid();
    let pose_err = |w_c: &Rigid| {
        let d = world_from_des.inverse().compose(w_c);
        (axis_angle(d.rot()).1.to_degrees(), d.trans().norm())
    };
    let (fe_deg, fe_m) = pose_err(&world_from_cam);
    let (ie_deg, ie_m) = pose_err(&world_from_init);
    let base_summary = Summary::from_samples(&samples, stop_reason, recovery, saturated_steps, {
        // ‖e‖ over the survivors (features present at every recorded step).
        let m = samples.len();
        let survivors: Vec<&Vec<(usize, f64)>> =
            per_id_err.values().filter(|v| v.len() == m).collect();
        if survivors.len() >= crate::features::MIN_FEATURES {
            let kept: Vec<Sample> = (0..m)
                .map(|i| Sample {
                    error_norm: survivors.iter().map(|v| v[i].1).sum::<f64>().sqrt(),
                    n_features: survivors.len(),
                    ..samples[i]
                })
                .collect();
            inflection_times(&kept, true, base.dt)
        } else {
            inflection_times(&samples, true, base.dt)
        }
    });
    Ok(VisionResult {
        samples,
        tracks: tracks.into_values().collect(),
        summary: VisionSummary {
            base: base_summary,
            matching,
            drops: tracker.book.drops,
            reacquisition: tracker.stats,
            holding_steps,
            holding_time_s: holding_time + hold_since.map_or(0.0, |s| last_t - s),
            final_pose_error_deg: fe_deg,
            final_pose_error_m: fe_m,
            initial_pose_error_deg: ie_deg,
            initial_pose_error_m: ie_m,
            tracking_error_mean_px: track_err_sum / track_err_n.max(1) as f64,
            tracking_error_max_px: track_err_max,
        },
        target_points: targets,
        initial_points: init_pts,
    })
}
