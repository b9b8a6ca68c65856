//! The paper's vision pipeline in the loop: a rendered RGB-D camera (ViSP's `vpImageSimulator`
//! with its z-buffer as depth) on a simulated robot (`vpSimulatorCamera`), keypoint matching of
//! the target image to the initial image (`vpKeyPoint`) with RANSAC over rigid fits, KLT
//! tracking frame to frame (`vpKltOpencv`) with a per-frame rigid-consistency check, depth
//! lookup, and the law (9) with the optional FoV guard.
//!
//! The core never prints: every frame is pushed to a caller-supplied sink.

use super::{inflection_times, Pivot, SimConfig, SimError, Summary};

use crate::depth_image::{add_stereo_noise, DepthImage};
use crate::fov::{ellipse_at, shared_radius, swept_region, FovGuard, PixelEllipse};
pub use crate::frontend::tracker::{
    MatchReport, Matched, ReacquireStats, TrackingConfig, VisualTracker,
};
use crate::frontend::tracks::Drops;
use crate::geometry::{axis_angle, centroid, rotation_from_axis_angle, Rigid};
use crate::source::{FrameSource, SourceError, SourceFrame};
use crate::trace::TrackState;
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

/// The rendered RGB-D camera on `vpSimulatorCamera` as a [`FrameSource`]: frame `i` is
/// rendered at the camera's pose after `i` commands (step `i`, `t = i dt`), with the configured
/// faults; dropped steps deliver nothing and keep the last command in force; commands after
/// the last step are ignored.
struct SimSource<'a> {
    renderer: &'a SceneRenderer,
    cfg: &'a VisionConfig,
    cam: SimCamera,
    info: crate::source::SourceInfo,
    world_from_init: Rigid,
    /// The next step to deliver, the last one, the last delivered.
    step: u64,
    steps: u64,
    delivered: u64,
    last_cmd: [f64; 6],
}

impl FrameSource for SimSource<'_> {
    fn info(&self) -> &crate::source::SourceInfo {
        &self.info
    }
    fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError> {
        let e = |e: SimError| SourceError::Frame(e.to_string());
        let v = |e: VisionError| SourceError::Frame(e.to_string());
        loop {
            let step = self.step;
            if step > self.steps {
                return Ok(None);
            }
            self.step += 1;
            if step > 0 && step < self.steps && self.cfg.faults.dropped.contains(&step) {
                // A frame the camera does not deliver: no image, no new command; the robot
                // keeps the last one for another period, as a velocity controller does.
                self.cam.set_velocity(&self.last_cmd).map_err(v)?;
                continue;
            }
            let t = step as f64 * self.cfg.base.dt;
            let world_from_cam = if step > 0 {
                self.cam.position().map_err(v)?.to_rigid()
            } else {
                self.world_from_init
            };
            let (mut grey, mut depth) =
                render(self.renderer, self.cfg, &world_from_cam, step).map_err(e)?;
            if step > 0 {
                let k = &self.cfg.base.camera;
                self.cfg
                    .faults
                    .apply(step, t, &mut grey, &mut depth.data, k.width, k.height);
            }
            self.delivered = step;
            return Ok(Some(SourceFrame {
                number: step,
                stamp: t,
                grey,
                depth,
                world_from_cam: Some(world_from_cam),
            }));
        }
    }
    fn command(&mut self, twist: &[f64; 6]) -> Result<(), SourceError> {
        if self.delivered >= self.steps {
            return Ok(());
        }
        self.last_cmd = *twist;
        self.cam
            .set_velocity(twist)
            .map_err(|e| SourceError::Frame(e.to_string()))
    }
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
            crate::numfmt::Num(cfg.reacquire_timeout)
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
    let steps = base.steps()?;
    let mut cam = SimCamera::new()?;
    cam.set_sampling_time(base.dt)?;
    // vpSimulatorCamera saturates by itself (1 m/s, 90°/s per component by default): give it
    // the same limits as vs3d's norm saturation, which is never looser, so ViSP never rescales.
    cam.set_max_translation_velocity(base.saturation.max_linear)?;
    cam.set_max_rotation_velocity(base.saturation.max_angular)?;
    cam.set_position(&pose_of(&world_from_init))?;
    let mut source = SimSource {
        renderer,
        cfg,
        cam,
        info: crate::source::SourceInfo {
            colour: k,
            depth_scale: 0.001,
            description: "simulation (vpImageSimulator + vpSimulatorCamera)".into(),
        },
        world_from_init,
        step: 0,
        steps: steps as u64,
        delivered: 0,
        last_cmd: [0.0; 6],
    };
    let first = source
        .next_frame()
        .map_err(|e| SimError::Invalid(e.to_string()))?
        .ok_or_else(|| SimError::Invalid("the simulation delivered no frame".into()))?;
    // The shared first match; the rendered loop needs the matched features from its first
    // frame (its tracks and key frames start from them), so a miss is an error here.
    let matched = match crate::runner::first_match(&mut tracker, &first, false) {
        Ok(crate::runner::FirstMatch::Matched(m)) => m,
        Ok(crate::runner::FirstMatch::Holding { error, .. }) => {
            return Err(SimError::Invalid(error))
        }
        Err(e) => return Err(SimError::Invalid(e.to_string())),
    };
    let Matched {
        ids,
        targets,
        initial: init_pts,
        target_px,
        report: matching,
        ..
    } = matched;
    let mut guard = if base.fov_guard {
        Some(
            FovGuard::new(&k, &init_pts, &targets, base.margin_px)?
                .with_blend(base.fov_blend_s, base.dt),
        )
    } else {
        None
    };
    let recovery = guard.as_ref().and_then(|g| g.plan);
    let radius = shared_radius(&init_pts, &targets);
    let target_ellipse = ellipse_at(&k, centroid(&targets), radius);
    let swept: Vec<PixelEllipse> =
        swept_region(&k, &centroid(&init_pts), &centroid(&targets), radius, 60)
            .into_iter()
            .flatten()
            .collect();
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
    let mut saturated_steps = 0;
    let run_cfg = crate::runner::RunConfig {
        law: base.law,
        saturation: base.saturation,
        // Without re-acquisition there is nothing to wait for: stop at once.
        hold_timeout: Some(match cfg.tracking.reacquire {
            Some(_) => cfg.reacquire_timeout,
            None => 0.0,
        }),
        reacquire: cfg.tracking.reacquire.is_some(),
        blend_dt_from_stamps: false,
    };
    let mut sink_error: Option<SimError> = None;
    let mut observe = |o: &crate::runner::Outcome| -> Result<(), String> {
        let f = o.frame;
        let (step, t) = (f.number as usize, f.stamp);
        let world_from_cam = f.world_from_cam.unwrap_or(world_from_init);
        let st = o.step;
        for (id, (u, v)) in &st.added {
            if let Some(p) = f
                .depth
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
                    target: o
                        .target_px
                        .iter()
                        .find(|(i, _, _)| i == id)
                        .map(|(_, u, v)| (*u, *v)),
                },
            );
        }
        let visible = st
            .before
            .iter()
            .filter(|(id, (u, v))| {
                st.frame.as_ref().is_none_or(|fr| !fr.dropped.contains(id))
                    && k.in_image(*u, *v, 0.0)
            })
            .count();
        let before = &st.before;
        let last = step == steps || o.stop.is_some();
        let view = match (&st.frame, o.norms) {
            (Some(fr), Some((en, ein, enn))) => {
                if o.scale < 1.0 {
                    saturated_steps += 1;
                }
                let cam_from_world = world_from_cam.inverse();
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
                let sample = Sample {
                    t,
                    error_norm: en,
                    e_i_norm: ein,
                    e_n_norm: enn,
                    twist: o.twist.to_array(),
                    visible,
                    n_features: fr.set.len(),
                    phase: o.phase,
                    state: st.state,
                    features_added: st.added.len(),
                };
                samples.push(sample);
                for ((id, c), tg) in fr.set.ids.iter().zip(&fr.set.current).zip(&fr.set.target) {
                    per_id_err
                        .entry(*id)
                        .or_default()
                        .push((samples.len() - 1, (c - tg).norm_squared()));
                }
                for (id, (u, v)) in fr.set.ids.iter().zip(&fr.pixels) {
                    if let Some(tr) = tracks.get_mut(id) {
                        tr.points.push((*u, *v, o.phase));
                    }
                }
                FrameView {
                    step,
                    t,
                    grey: &f.grey,
                    width: w,
                    height: h,
                    tracked: fr
                        .set
                        .ids
                        .iter()
                        .zip(&fr.pixels)
                        .map(|(id, (u, v))| (*id, *u, *v))
                        .collect(),
                    target: o.target_px.clone(),
                    dropped: fr
                        .dropped
                        .iter()
                        .filter_map(|id| before.get(id).copied())
                        .collect(),
                    inconsistent: fr
                        .inconsistent
                        .iter()
                        .filter_map(|(id, r)| before.get(id).map(|(u, v)| (*id, *u, *v, *r)))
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
                    sample: Some(sample),
                    last,
                    current_ellipse: ellipse_at(&k, centroid(&fr.set.current), radius),
                    target_ellipse,
                    swept: &swept,
                    depth: &f.depth.data,
                    world_from_cam,
                    target_grey: &grey_t,
                    target_depth: &depth_t.data,
                    world_from_target: *world_from_des,
                }
            }
            _ => {
                // Holding: zero twist while the front end re-acquires (the norms of the last
                // tracked step are kept for the plots; trajectory.csv leaves them empty).
                let prev = samples.last().copied();
                let sample = Sample {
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
                samples.push(sample);
                FrameView {
                    step,
                    t,
                    grey: &f.grey,
                    width: w,
                    height: h,
                    tracked: Vec::new(),
                    target: Vec::new(),
                    dropped: before.values().copied().collect(),
                    inconsistent: Vec::new(),
                    added: Vec::new(),
                    reacquired: Vec::new(),
                    state: TrackState::Holding,
                    sample: Some(sample),
                    last,
                    current_ellipse: None,
                    target_ellipse,
                    swept: &swept,
                    depth: &f.depth.data,
                    world_from_cam,
                    target_grey: &grey_t,
                    target_depth: &depth_t.data,
                    world_from_target: *world_from_des,
                }
            }
        };
        if let Err(e) = sink(&view) {
            let msg = e.to_string();
            sink_error = Some(e);
            return Err(msg);
        }
        Ok(())
    };
    let end = crate::runner::run(
        &mut source,
        &mut tracker,
        first,
        &run_cfg,
        guard.as_mut(),
        &mut observe,
    );
    if let Some(e) = sink_error {
        return Err(e);
    }
    let holding_steps = end.holding_frames;
    let holding_time = end.holding_time;
    let stop_reason = end.stop_reason.map(|r| {
        let t = samples.last().map_or(0.0, |l| l.t);
        format!("t = {t:.3} s: {r}; camera stopped (zero twist)")
    });
    let cam = source.cam;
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
            holding_time_s: holding_time,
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
