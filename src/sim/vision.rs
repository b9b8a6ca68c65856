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
use crate::runner::FirstMatch;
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
    /// Why the first frame did not match the target (the run then held, zero twist, until a
    /// re-acquisition matched, if one did).
    pub initial_match_error: Option<String>,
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
            // Faults from the first frame on: one spanning t = 0 (a hand over the lens at the
            // start) makes the first match miss, and the loop holds until it can match.
            let k = &self.cfg.base.camera;
            self.cfg
                .faults
                .apply(step, t, &mut grey, &mut depth.data, k.width, k.height);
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

/// The checks of a vision run's settings, before anything is rendered.
fn check(cfg: &VisionConfig) -> Result<(), SimError> {
    cfg.base.validate()?;
    cfg.faults
        .validate()
        .map_err(|e| SimError::Invalid(format!("fault injection: {e}")))?;
    if !(cfg.reacquire_timeout.is_finite() && cfg.reacquire_timeout >= 0.0) {
        return Err(SimError::Invalid(format!(
            "re-acquisition timeout must be a finite number of seconds >= 0, got {}",
            crate::numfmt::Num(cfg.reacquire_timeout)
        )));
    }
    Ok(())
}

/// The initial camera pose from the displacement: `X_cur = R X_des + p'` (eq. 11; `p'` per
/// pivot: the camera's, or the centroid of the target keypoints with depth).
fn initial_pose(
    cfg: &VisionConfig,
    tracker: &VisualTracker,
    depth_t: &DepthImage,
    world_from_des: &Rigid,
) -> Result<Rigid, SimError> {
    let k = cfg.base.camera;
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
    Ok(world_from_des.compose(&cur_from_des.inverse()))
}

/// The simulated camera at `world_from_init`, as a frame source.
fn sim_source<'a>(
    cfg: &'a VisionConfig,
    renderer: &'a SceneRenderer,
    world_from_init: Rigid,
) -> Result<SimSource<'a>, SimError> {
    let base = &cfg.base;
    let steps = base.steps()?;
    let mut cam = SimCamera::new()?;
    cam.set_sampling_time(base.dt)?;
    // vpSimulatorCamera saturates by itself (1 m/s, 90°/s per component by default): give it
    // the same limits as vs3d's norm saturation, which is never looser, so ViSP never rescales.
    cam.set_max_translation_velocity(base.saturation.max_linear)?;
    cam.set_max_rotation_velocity(base.saturation.max_angular)?;
    cam.set_position(&pose_of(&world_from_init))?;
    Ok(SimSource {
        renderer,
        cfg,
        cam,
        info: crate::source::SourceInfo {
            colour: base.camera,
            depth_scale: 0.001,
            description: "simulation (vpImageSimulator + vpSimulatorCamera)".into(),
        },
        world_from_init,
        step: 0,
        steps: steps as u64,
        delivered: 0,
        last_cmd: [0.0; 6],
    })
}

/// What the overlays draw from the start: the wrapping radius shared by the current and
/// target sets, the target's FoV ellipse, and the region swept along the centroid segment.
struct StartGeometry {
    radius: f64,
    target_ellipse: Option<PixelEllipse>,
    swept: Vec<PixelEllipse>,
}

impl StartGeometry {
    fn new(k: &crate::camera::Intrinsics, init: &[Vector3<f64>], targets: &[Vector3<f64>]) -> Self {
        let radius = shared_radius(init, targets);
        StartGeometry {
            radius,
            target_ellipse: ellipse_at(k, centroid(targets), radius),
            swept: swept_region(k, &centroid(init), &centroid(targets), radius, 60)
                .into_iter()
                .flatten()
                .collect(),
        }
    }
}

/// Target and initial 3D points (camera frames), in the order of the feature ids.
type PointSets = (Vec<Vector3<f64>>, Vec<Vector3<f64>>);

/// The vision loop's records, frame by frame: samples, feature tracks, the ground-truth
/// tracking error, and the start (matched on the first frame, or on the first re-acquisition
/// after a first frame that did not match).
struct VisionLoop<'a> {
    k: crate::camera::Intrinsics,
    steps: usize,
    world_from_init: Rigid,
    world_from_des: &'a Rigid,
    grey_t: &'a [u8],
    depth_t: &'a DepthImage,
    /// `None` until the first frame with features.
    start: Option<StartGeometry>,
    /// The first tracked set (target, current) when the first frame did not match.
    first_set: Option<PointSets>,
    /// Ground truth for the tracking-error diagnostic: each feature's world point. A
    /// re-acquired feature's is the surface point under its pixel when it was matched.
    world_pts: BTreeMap<u64, Vector3<f64>>,
    track_err_max: f64,
    track_err_sum: f64,
    track_err_n: usize,
    /// Per-feature squared error per step, to evaluate ‖e‖ over the features that survive the
    /// whole run (a curve without the jumps of feature loss, for the inflection analysis).
    per_id_err: BTreeMap<u64, Vec<(usize, f64)>>,
    samples: Vec<Sample>,
    tracks: BTreeMap<u64, FeatureTrack>,
    /// Ids below this came from the first match.
    n_initial: u64,
    saturated_steps: usize,
}

impl<'a> VisionLoop<'a> {
    fn new(
        k: crate::camera::Intrinsics,
        steps: usize,
        world_from_init: Rigid,
        world_from_des: &'a Rigid,
        grey_t: &'a [u8],
        depth_t: &'a DepthImage,
    ) -> Self {
        VisionLoop {
            k,
            steps,
            world_from_init,
            world_from_des,
            grey_t,
            depth_t,
            start: None,
            first_set: None,
            world_pts: BTreeMap::new(),
            track_err_max: 0.0,
            track_err_sum: 0.0,
            track_err_n: 0,
            per_id_err: BTreeMap::new(),
            samples: Vec::with_capacity(steps + 1),
            tracks: BTreeMap::new(),
            n_initial: 0,
            saturated_steps: 0,
        }
    }

    /// The first frame matched: the start, the features' world points and their tracks.
    fn matched(&mut self, m: &Matched) {
        self.start = Some(StartGeometry::new(&self.k, &m.initial, &m.targets));
        let w = self.world_from_init;
        self.world_pts = m
            .ids
            .iter()
            .zip(&m.initial)
            .map(|(id, p)| (*id, w.apply(p)))
            .collect();
        self.tracks = m
            .ids
            .iter()
            .map(|&id| {
                let target = m.target_px.get(&id).copied();
                (
                    id,
                    FeatureTrack {
                        id,
                        points: Vec::new(),
                        target,
                    },
                )
            })
            .collect();
        self.n_initial = m.ids.len() as u64;
    }
}

impl VisionLoop<'_> {
    /// Features re-acquired on this frame: their world points and new tracks.
    fn note_added(&mut self, o: &crate::runner::Outcome, world_from_cam: &Rigid) {
        let (k, f) = (self.k, o.frame);
        for (id, (u, v)) in &o.step.added {
            if let Some(p) = f
                .depth
                .lookup(*u, *v)
                .ok()
                .and_then(|z| k.back_project(*u, *v, z).ok())
            {
                self.world_pts.insert(*id, world_from_cam.apply(&p));
            }
            self.tracks.insert(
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
    }

    /// A frame with features: its sample, the tracking error, the tracks.
    fn record_tracked(
        &mut self,
        o: &crate::runner::Outcome,
        fr: &crate::frontend::tracks::Frame,
        norms: (f64, f64, f64),
        visible: usize,
        world_from_cam: &Rigid,
    ) -> Sample {
        let k = self.k;
        if self.start.is_none() {
            // Held from the first frame: the start is this first tracked set.
            self.start = Some(StartGeometry::new(&k, &fr.set.current, &fr.set.target));
            self.first_set = Some((fr.set.target.clone(), fr.set.current.clone()));
        }
        if o.scale < 1.0 {
            self.saturated_steps += 1;
        }
        let cam_from_world = world_from_cam.inverse();
        for (id, (u, v)) in fr.set.ids.iter().zip(&fr.pixels) {
            if let Some((tu, tv)) = self
                .world_pts
                .get(id)
                .and_then(|w| k.project(&cam_from_world.apply(w)))
            {
                let e = ((u - tu).powi(2) + (v - tv).powi(2)).sqrt();
                self.track_err_max = self.track_err_max.max(e);
                self.track_err_sum += e;
                self.track_err_n += 1;
            }
        }
        let (en, ein, enn) = norms;
        let sample = Sample {
            t: o.frame.stamp,
            error_norm: en,
            e_i_norm: ein,
            e_n_norm: enn,
            twist: o.twist.to_array(),
            visible,
            n_features: fr.set.len(),
            phase: o.phase,
            state: o.step.state,
            features_added: o.step.added.len(),
        };
        self.samples.push(sample);
        for ((id, c), tg) in fr.set.ids.iter().zip(&fr.set.current).zip(&fr.set.target) {
            self.per_id_err
                .entry(*id)
                .or_default()
                .push((self.samples.len() - 1, (c - tg).norm_squared()));
        }
        for (id, (u, v)) in fr.set.ids.iter().zip(&fr.pixels) {
            if let Some(tr) = self.tracks.get_mut(id) {
                tr.points.push((*u, *v, o.phase));
            }
        }
        sample
    }

    /// A holding frame: zero twist while the front end re-acquires (the norms of the last
    /// tracked step are kept for the plots; trajectory.csv leaves them empty).
    fn record_holding(&mut self, o: &crate::runner::Outcome, visible: usize) -> Sample {
        let t = o.frame.stamp;
        let prev = self.samples.last().copied();
        let sample = Sample {
            t,
            twist: [0.0; 6],
            visible,
            n_features: 0,
            state: TrackState::Holding,
            features_added: o.step.added.len(),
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
        self.samples.push(sample);
        sample
    }

    /// One frame: record it, then hand its view to `sink`.
    fn observe(
        &mut self,
        o: &crate::runner::Outcome,
        sink: &mut dyn FnMut(&FrameView) -> Result<(), SimError>,
    ) -> Result<(), SimError> {
        let f = o.frame;
        let k = self.k;
        let world_from_cam = f.world_from_cam.unwrap_or(self.world_from_init);
        let st = o.step;
        self.note_added(o, &world_from_cam);
        let visible = st
            .before
            .iter()
            .filter(|(id, (u, v))| {
                st.frame.as_ref().is_none_or(|fr| !fr.dropped.contains(id))
                    && k.in_image(*u, *v, 0.0)
            })
            .count();
        let tracked = match (&st.frame, o.norms) {
            (Some(fr), Some(n)) => {
                Some((fr, self.record_tracked(o, fr, n, visible, &world_from_cam)))
            }
            _ => None,
        };
        let sample = match &tracked {
            Some((_, s)) => *s,
            None => self.record_holding(o, visible),
        };
        let (radius, target_ellipse, swept) = match &self.start {
            Some(g) => (g.radius, g.target_ellipse, g.swept.as_slice()),
            None => (0.0, None, &[][..]),
        };
        let before = &st.before;
        let mut view = FrameView {
            step: f.number as usize,
            t: f.stamp,
            grey: &f.grey,
            width: k.width,
            height: k.height,
            tracked: Vec::new(),
            target: Vec::new(),
            dropped: before.values().copied().collect(),
            inconsistent: Vec::new(),
            added: Vec::new(),
            reacquired: Vec::new(),
            state: TrackState::Holding,
            sample: Some(sample),
            last: f.number as usize == self.steps || o.stop.is_some(),
            current_ellipse: None,
            target_ellipse,
            swept,
            depth: &f.depth.data,
            world_from_cam,
            target_grey: self.grey_t,
            target_depth: &self.depth_t.data,
            world_from_target: *self.world_from_des,
        };
        if let Some((fr, _)) = tracked {
            let ids = &fr.set.ids;
            view.tracked = ids
                .iter()
                .zip(&fr.pixels)
                .map(|(id, (u, v))| (*id, *u, *v))
                .collect();
            view.target = o.target_px.clone();
            view.dropped = fr
                .dropped
                .iter()
                .filter_map(|id| before.get(id).copied())
                .collect();
            view.inconsistent = fr
                .inconsistent
                .iter()
                .filter_map(|(id, r)| before.get(id).map(|(u, v)| (*id, *u, *v, *r)))
                .collect();
            view.added = st.added.iter().map(|(id, _)| *id).collect();
            view.reacquired = ids
                .iter()
                .copied()
                .filter(|id| *id >= self.n_initial)
                .collect();
            view.state = st.state;
            view.current_ellipse = ellipse_at(&k, centroid(&fr.set.current), radius);
        }
        sink(&view)
    }

    /// ‖e‖'s inflection times, over the survivors (features present at every recorded step)
    /// when there are enough of them.
    fn inflections(&self, dt: f64) -> Vec<f64> {
        let m = self.samples.len();
        let survivors: Vec<&Vec<(usize, f64)>> =
            self.per_id_err.values().filter(|v| v.len() == m).collect();
        if survivors.len() >= crate::features::MIN_FEATURES {
            let kept: Vec<Sample> = (0..m)
                .map(|i| Sample {
                    error_norm: survivors.iter().map(|v| v[i].1).sum::<f64>().sqrt(),
                    n_features: survivors.len(),
                    ..self.samples[i]
                })
                .collect();
            inflection_times(&kept, true, dt)
        } else {
            inflection_times(&self.samples, true, dt)
        }
    }
}

/// Run the vision closed loop. `world_from_des` is the target view (`world_from_cam` of the
/// camera at the goal); `sink` receives every frame. A first frame that does not match the
/// target holds (zero twist, the camera still) and re-acquires on the following frames, as
/// `replay` and `live servo` do, when the front end re-acquires; the start of the run (the
/// FoV analysis, the points files) is then the first tracked set, and the FoV guard, planned
/// from the first match, is off.
pub fn run_vision(
    cfg: &VisionConfig,
    renderer: &SceneRenderer,
    world_from_des: &Rigid,
    sink: &mut dyn FnMut(&FrameView) -> Result<(), SimError>,
) -> Result<VisionResult, SimError> {
    check(cfg)?;
    let base = &cfg.base;
    let k = base.camera;
    // Target view.
    let (grey_t, depth_t) = render(renderer, cfg, world_from_des, u64::MAX)?;
    let mut tracker = VisualTracker::new(&cfg.tracking, &k, &cfg.matcher, &grey_t, &depth_t)
        .map_err(|e| SimError::Invalid(e.to_string()))?;
    let world_from_init = initial_pose(cfg, &tracker, &depth_t, world_from_des)?;
    let mut source = sim_source(cfg, renderer, world_from_init)?;
    let steps = source.steps as usize;
    // The shared start-up: the first frame and its match.
    let reacquire = cfg.tracking.reacquire.is_some();
    let started = crate::runner::start(&mut tracker, &mut source, reacquire, &mut |_| {}).map_err(
        |e| match e {
            crate::runner::StartError::NoFrames => {
                SimError::Invalid("the simulation delivered no frame".into())
            }
            e => SimError::Invalid(e.to_string()),
        },
    )?;
    let first = started.first;
    let mut lp = VisionLoop::new(k, steps, world_from_init, world_from_des, &grey_t, &depth_t);
    let (matching, initial_match_error, mut guard, points) = match started.matched {
        FirstMatch::Matched(m) => {
            let guard = if base.fov_guard {
                Some(
                    FovGuard::new(&k, &m.initial, &m.targets, base.margin_px)?
                        .with_blend(base.fov_blend_s, base.dt),
                )
            } else {
                None
            };
            lp.matched(&m);
            (m.report, None, guard, Some((m.targets, m.initial)))
        }
        FirstMatch::Holding { report, error } => (report, Some(error), None, None),
    };
    let recovery = guard.as_ref().and_then(|g| g.plan);
    let run_cfg = crate::runner::RunConfig {
        law: base.law,
        saturation: base.saturation,
        // Without re-acquisition there is nothing to wait for: stop at once.
        hold_timeout: Some(match cfg.tracking.reacquire {
            Some(_) => cfg.reacquire_timeout,
            None => 0.0,
        }),
        reacquire,
        blend_dt_from_stamps: false,
    };
    let mut sink_error: Option<SimError> = None;
    let end = crate::runner::run(
        &mut source,
        &mut tracker,
        first,
        &run_cfg,
        guard.as_mut(),
        &mut |o: &crate::runner::Outcome| {
            lp.observe(o, sink).map_err(|e| {
                let msg = e.to_string();
                sink_error = Some(e);
                msg
            })
        },
    );
    if let Some(e) = sink_error {
        return Err(e);
    }
    let world_from_cam = source.cam.position()?.to_rigid();
    let began = Began {
        matching,
        initial_match_error,
        recovery,
        points,
    };
    Ok(lp.finish(end, &tracker, began, &world_from_cam, base.dt))
}

/// How the run began, for its result.
struct Began {
    matching: MatchReport,
    initial_match_error: Option<String>,
    recovery: Option<crate::fov::RecoveryPlan>,
    /// Target and initial points of the first match (`None`: the first frame did not match).
    points: Option<PointSets>,
}

impl VisionLoop<'_> {
    /// The result of the run that ended with `end`, the camera at `world_from_cam`.
    fn finish(
        self,
        end: crate::runner::RunEnd,
        tracker: &VisualTracker,
        began: Began,
        world_from_cam: &Rigid,
        dt: f64,
    ) -> VisionResult {
        let stop_reason = end.stop_reason.map(|r| {
            let t = self.samples.last().map_or(0.0, |l| l.t);
            format!("t = {t:.3} s: {r}; camera stopped (zero twist)")
        });
        let pose_err = |w_c: &Rigid| {
            let d = self.world_from_des.inverse().compose(w_c);
            (axis_angle(d.rot()).1.to_degrees(), d.trans().norm())
        };
        let (fe_deg, fe_m) = pose_err(world_from_cam);
        let (ie_deg, ie_m) = pose_err(&self.world_from_init);
        let inflections = self.inflections(dt);
        // Held from the first frame: the run's error and twist start where tracking did.
        let from = match began.initial_match_error {
            Some(_) => self
                .samples
                .iter()
                .position(|x| x.state != TrackState::Holding)
                .unwrap_or(0),
            None => 0,
        };
        let base_summary = Summary::from_samples(
            &self.samples[from..],
            stop_reason,
            began.recovery,
            self.saturated_steps,
            inflections,
        );
        let (target_points, initial_points) = began.points.or(self.first_set).unwrap_or_default();
        VisionResult {
            samples: self.samples,
            tracks: self.tracks.into_values().collect(),
            summary: VisionSummary {
                base: base_summary,
                matching: began.matching,
                initial_match_error: began.initial_match_error,
                drops: tracker.book.drops,
                reacquisition: tracker.stats,
                holding_steps: end.holding_frames,
                holding_time_s: end.holding_time,
                final_pose_error_deg: fe_deg,
                final_pose_error_m: fe_m,
                initial_pose_error_deg: ie_deg,
                initial_pose_error_m: ie_m,
                tracking_error_mean_px: self.track_err_sum / self.track_err_n.max(1) as f64,
                tracking_error_max_px: self.track_err_max,
            },
            target_points,
            initial_points,
        }
    }
}
