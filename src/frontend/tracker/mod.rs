//! The ViSP side of the front end: match the target image to the first image (`vpKeyPoint`),
//! keep the 3D pairs that agree on one rigid motion (RANSAC), then track them frame to frame
//! (`vpKltOpencv`, forward–backward gate, re-aligned against each feature's reference window:
//! [`super::anchor`]) with stable ids in a [`FeatureBook`]; match again when the set thins out
//! (re-acquisition), and hold (no features for the law) rather than fail when fewer than 3
//! remain.
//!
//! # Re-acquisition
//!
//! When the live set falls below `max(below_count, below_fraction · initial)` (tried at most
//! every [`REACQUIRE_RETRY_FRAMES`] frames), every `every` frames, or on every frame while
//! holding, the current image is matched to the target again with the same `vpKeyPoint`
//! reference. Keypoints are detected only where the depth window is complete and away from the
//! live tracks, and matches to reference keypoints already in use are skipped. The new 3D pairs
//! must agree with the rigid motion of the tracked set (within 3× its RMS residual, between
//! [`GATE_FLOOR_M`] and the RANSAC threshold) or, while holding (no usable tracked set) or when
//! fewer than [`FRESH_MIN_INLIERS`] tracks are left (too few to vouch for a motion), form a
//! fresh RANSAC consensus of at least [`FRESH_MIN_INLIERS`]. They join with new ids (never reused), their
//! matching offsets taken against the same motion so the consistency check sees them as part
//! of one rigid set. Everything is a function of the frames alone (RANSAC is seeded with the
//! frame number), so simulation and replay are deterministic.

mod reacquire;
mod refine;
mod worker;

use super::anchor::{Grey, Template};
use super::ransac::{ransac_rigid, RANSAC_ITERATIONS};
use super::tracks::{FeatureBook, Frame, TrackedPixel};
use super::FrontendError;
use crate::camera::Intrinsics;
use crate::depth_image::DepthImage;
use crate::geometry::Rigid;
use crate::vision::{GreyImage, Keypoint, KeypointMatcher, KltParams, KltTracker, MatcherConfig};
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;
use worker::{Job, Pairs, Worker};

/// A threshold-triggered re-acquisition that found nothing is retried after this many frames
/// (matching costs tens of ms; the view changes little in 5 frames at 30 fps).
pub const REACQUIRE_RETRY_FRAMES: u64 = 5;
/// The gate of re-acquired pairs never goes below this (m): depth noise and sub-pixel matching
/// error of one pair, even when the tracked set fits to a tenth of a millimetre (rendered depth).
pub const GATE_FLOOR_M: f64 = 0.001;
/// A fresh RANSAC (the first match, or a re-acquisition while holding) must gather at least
/// this many inliers: 3 pairs fit a rigid motion by chance too often, 6 well-spread agreeing
/// pairs do not.
pub const FRESH_MIN_INLIERS: usize = 6;

/// A track whose anchored alignment converged with an RMS intensity residual of at most this
/// (grey levels) skips KLT's forward–backward check on that frame.
pub const ANCHOR_TRUST_RMS: f64 = 15.0;

/// The pyramid levels KLT searches the tracks over from their predicted positions (`0..=0`:
/// full resolution only). The constant-velocity prediction has already taken up the frame's
/// motion, so what is left is its change from one frame to the next (at 30 Hz well under the
/// ≈ 7 px a 15 px window reaches at full resolution; a track without a past, predicted where it
/// is, moves that little between two frames at the start, when the robot is at rest), and
/// anchoring re-aligns every track afterwards. The coarser levels, built for large motions, are
/// searched only for a track that is lost there or that anchoring does not vouch for
/// ([`KltTracker::retrack`]). Searching level 1 too (session 9) cost ~45 % more LK time for the
/// same must-show figures.
pub const PREDICTED_KLT_LEVELS: i32 = 0;

/// When more than this fraction of the tracks searched over the finest levels is not vouched
/// for by anchoring, every track of the frame is searched again over all levels (normally
/// about 2 % are not: the prediction held).
pub const RETRACK_ALL_FRACTION: f64 = 0.125;

/// From this many tracks on, anchoring runs on all cores (rayon); below it the thread hand-off
/// costs more than the ~15 µs alignment of a track.
const PARALLEL_ANCHOR_MIN: usize = 16;

pub use super::tracks::ReacquireConfig;

/// Front-end settings.
#[derive(Debug, Clone)]
pub struct TrackingConfig {
    pub klt: KltParams,
    /// KLT forward–backward gate (px); `None` disables it.
    pub fb_gate_px: Option<f64>,
    /// RANSAC inlier threshold on the matched 3D pairs (m); also the gate of re-acquired pairs.
    pub ransac_threshold: f64,
    /// Per-frame rigid-consistency (drift) threshold (m); `None` disables the check.
    pub consistency: Option<f64>,
    /// Border (px) inside which a tracked feature counts as having left the image.
    pub border_px: f64,
    /// Re-acquisition; `None` disables it (the paper's match-once-then-track).
    pub reacquire: Option<ReacquireConfig>,
    /// Re-align each track against its reference window every this many frames (≥ 1), round
    /// robin by id so every frame does 1/N of the work: 1 (the default) anchors every track
    /// every frame; larger values trade a few frames' worth of KLT drift for latency.
    pub anchor_every: u64,
}

/// What the matching stage found.
#[derive(Debug, Clone, Serialize)]
pub struct MatchReport {
    pub reference_keypoints: u32,
    pub matches: usize,
    /// Matches with valid depth over the KLT window at both ends (no hole, no depth edge).
    pub with_depth: usize,
    pub inliers: usize,
    /// RMS residual of the rigid fit over the inliers (m).
    pub rms_residual: f64,
    /// Rigid fit of the inliers `s ≈ R s* + p`: angle (deg), axis, translation (m).
    pub rotation_angle_deg: f64,
    pub rotation_axis: [f64; 3],
    pub translation: [f64; 3],
}

impl MatchReport {
    /// No match (the first frame did not match).
    pub fn none(reference_keypoints: u32) -> Self {
        MatchReport {
            reference_keypoints,
            matches: 0,
            with_depth: 0,
            inliers: 0,
            rms_residual: 0.0,
            rotation_angle_deg: 0.0,
            rotation_axis: [0.0; 3],
            translation: [0.0; 3],
        }
    }
}

/// The matched set: ids `0..n`, target and first-frame 3D points, target pixels.
#[derive(Debug, Clone)]
pub struct Matched {
    pub ids: Vec<u64>,
    pub targets: Vec<Vector3<f64>>,
    pub initial: Vec<Vector3<f64>>,
    pub target_px: BTreeMap<u64, (f64, f64)>,
    pub report: MatchReport,
    /// RANSAC's rigid fit `cur_from_des`.
    pub fit: Rigid,
}

pub use crate::trace::TrackState;

/// One frame through the front end.
#[derive(Debug, Clone)]
pub struct Step {
    /// The features for the law; `None` while holding.
    pub frame: Option<Frame>,
    pub state: TrackState,
    /// Why it holds (fewer than 3 usable features, or collinear).
    pub hold_reason: Option<String>,
    /// Ids added on this frame (re-acquired), with their pixels.
    pub added: Vec<(u64, (f64, f64))>,
    /// Every tracked pixel before this frame's drops (for views of what was dropped).
    pub before: BTreeMap<u64, (f64, f64)>,
    /// A re-acquisition was tried on this frame (whether or not it added features).
    pub attempted: bool,
    /// Where the frame's time went.
    pub timings: StepTimings,
}

/// Wall time of the stages of one [`VisualTracker::step`] (seconds).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct StepTimings {
    /// KLT (forward, and backward when gated).
    pub klt: f64,
    /// Anchoring against the reference windows (with the drift fit).
    pub anchor: f64,
    /// Depth, back-projection and the book's checks.
    pub book: f64,
    /// Re-acquisition (inline) or merging a background result, and the book again after it.
    pub reacquire: f64,
}

/// New features: id and pixel.
pub type Added = Vec<(u64, (f64, f64))>;

/// Re-acquisition counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ReacquireStats {
    /// Attempts (matchings after the first).
    pub attempts: usize,
    /// Attempts that added features.
    pub successes: usize,
    /// Features added in all.
    pub added: usize,
}

/// The front end: target reference (`vpKeyPoint`), KLT tracker, feature book, templates.
pub struct VisualTracker {
    cfg: TrackingConfig,
    /// One `vpKeyPoint` reference per detector ([`MatcherConfig::each`]), with the offset of
    /// its reference indices in the merged numbering.
    matchers: Vec<(KeypointMatcher, u32)>,
    n_ref: u32,
    /// The target view (grey and depth): the reference windows of matched keypoints.
    grey_t: Vec<u8>,
    depth_t: DepthImage,
    klt: KltTracker,
    pub book: FeatureBook,
    width: u32,
    height: u32,
    k: Intrinsics,
    /// Half the KLT window (px): the anchored template has the KLT window's size.
    half: i32,
    /// Per live id: its reference window.
    templates: BTreeMap<u64, Template>,
    /// Per live id: the reference keypoint it was matched to.
    train_of: BTreeMap<u64, u32>,
    /// Target pixels of every id ever matched.
    pub target_px: BTreeMap<u64, (f64, f64)>,
    next_id: u64,
    initial_count: usize,
    /// Frames processed (0 = the first), and the frame of the last attempt.
    frame_no: u64,
    last_attempt: Option<u64>,
    started: bool,
    pub stats: ReacquireStats,
    /// The background re-acquisition thread (`ReacquireConfig::background`).
    worker: Option<Worker>,
    /// Per tracked id: its pixel as handed to KLT at the end of the last frame, and of the frame
    /// before (KLT's motion prediction).
    last_px: std::collections::HashMap<u64, (f64, f64)>,
    prev_px: std::collections::HashMap<u64, (f64, f64)>,
}

fn to_pixels(kps: &[Keypoint]) -> Vec<TrackedPixel> {
    kps.iter()
        .filter(|kp| kp.id >= 0)
        .map(|kp| TrackedPixel {
            id: kp.id as u64,
            u: kp.u,
            v: kp.v,
        })
        .collect()
}

fn to_keypoints(px: &[TrackedPixel]) -> Vec<Keypoint> {
    px.iter()
        .map(|p| Keypoint {
            id: p.id as i64,
            u: p.u,
            v: p.v,
        })
        .collect()
}

/// The ids of the tracks anchoring did not vouch for: not re-aligned, or re-aligned with an RMS
/// residual above [`ANCHOR_TRUST_RMS`].
fn untrusted(px: &[TrackedPixel], rms: &[Option<f64>]) -> Vec<i64> {
    px.iter()
        .zip(rms)
        .filter(|(_, r)| !r.is_some_and(|r| r <= ANCHOR_TRUST_RMS))
        .map(|(p, _)| p.id as i64)
        .collect()
}

/// The tracks this frame keeps: the book's features when it made a frame, else (holding) every
/// tracked pixel still in the book.
fn kept_pixels(
    fr: &Result<Frame, String>,
    px: &[TrackedPixel],
    book: &FeatureBook,
) -> Vec<TrackedPixel> {
    match fr {
        Ok(f) => f
            .set
            .ids
            .iter()
            .zip(&f.pixels)
            .map(|(id, (u, v))| TrackedPixel {
                id: *id,
                u: *u,
                v: *v,
            })
            .collect(),
        Err(_) => px
            .iter()
            .filter(|p| book.target(p.id).is_some())
            .copied()
            .collect(),
    }
}

impl VisualTracker {
    /// Build the `vpKeyPoint` reference from the target view, detecting only where the target's
    /// depth window is complete ([`DepthImage::detection_mask`]).
    pub fn new(
        cfg: &TrackingConfig,
        k: &Intrinsics,
        matcher: &MatcherConfig,
        grey_t: &[u8],
        depth_t: &DepthImage,
    ) -> Result<Self, FrontendError> {
        if !(cfg.ransac_threshold.is_finite() && cfg.ransac_threshold > 0.0) {
            return Err(FrontendError::Invalid(format!(
                "RANSAC threshold must be > 0 m, got {}",
                crate::numfmt::Num(cfg.ransac_threshold)
            )));
        }
        if let Some(r) = &cfg.reacquire {
            if !(r.below_fraction.is_finite() && (0.0..=1.0).contains(&r.below_fraction)) {
                return Err(FrontendError::Invalid(format!(
                    "re-acquisition fraction must be in [0, 1], got {}",
                    crate::numfmt::Num(r.below_fraction)
                )));
            }
        }
        let (w, h) = (k.width, k.height);
        let half = cfg.klt.window_size.max(1) / 2;
        let mask = depth_t.detection_mask(half as u32);
        if mask.iter().all(|&b| b == 0) {
            return Err(FrontendError::Matching(format!(
                "the target's depth image has no {0}×{0} window with depth everywhere: no keypoint can become a 3D feature (check the depth image and its scale)",
                2 * half + 1
            )));
        }
        // One reference per detector; the reference indices of detector j follow those of
        // detectors 0..j, so one index names one reference keypoint across detectors.
        let build = || -> Result<(Vec<(KeypointMatcher, u32)>, u32), FrontendError> {
            let mut ms = Vec::new();
            let mut n = 0u32;
            for c in matcher.each() {
                let mut m = KeypointMatcher::new(&c)?;
                // A detector that finds nothing where the target has depth adds nothing (the
                // other detectors may); fewer than 3 in all is refused below.
                let k = match m
                    .build_reference_masked(&GreyImage::packed(grey_t, w, h)?, Some(&mask))
                {
                    Ok(k) => k,
                    Err(_) if !matcher.also.is_empty() => continue,
                    Err(e) => return Err(e.into()),
                };
                ms.push((m, n));
                n += k;
            }
            Ok((ms, n))
        };
        let (matchers, n_ref) = build()?;
        if n_ref < 3 {
            return Err(FrontendError::Matching(format!(
                "only {n_ref} keypoints in the target image where it has depth: the target view shows too little texture"
            )));
        }
        let worker = match &cfg.reacquire {
            Some(r) if r.background => {
                // The worker's own reference: the same detector on the same image and mask
                // gives the same keypoints, so reference indices mean the same on both sides.
                let (wm, n) = build()?;
                if n != n_ref {
                    return Err(FrontendError::Invalid(format!(
                        "the background matcher's reference has {n} keypoints, the main one {n_ref}"
                    )));
                }
                Some(Worker::spawn(wm, *k, half, depth_t.clone())?)
            }
            _ => None,
        };
        Ok(VisualTracker {
            cfg: cfg.clone(),
            matchers,
            n_ref,
            grey_t: grey_t.to_vec(),
            depth_t: depth_t.clone(),
            klt: KltTracker::new(&cfg.klt)?,
            book: FeatureBook::new(&[], &[], cfg.consistency, cfg.border_px),
            width: w,
            height: h,
            k: *k,
            half,
            templates: BTreeMap::new(),
            train_of: BTreeMap::new(),
            target_px: BTreeMap::new(),
            next_id: 0,
            initial_count: 0,
            frame_no: 0,
            last_attempt: None,
            started: false,
            stats: ReacquireStats::default(),
            worker,
            last_px: Default::default(),
            prev_px: Default::default(),
        })
    }

    /// Keypoints of the target reference (`id` = reference index).
    pub fn reference_keypoints(&self) -> Result<Vec<Keypoint>, FrontendError> {
        let mut out = Vec::new();
        for (m, off) in &self.matchers {
            out.extend(m.reference_keypoints()?.into_iter().map(|kp| Keypoint {
                id: kp.id + *off as i64,
                ..kp
            }));
        }
        Ok(out)
    }

    /// Keypoints in the target reference.
    pub fn reference_keypoints_count(&self) -> u32 {
        self.n_ref
    }

    /// Features in the book.
    pub fn live(&self) -> usize {
        self.book.len()
    }

    /// Admit pair `i` of `pairs` with a new id; returns the id.
    fn admit(
        &mut self,
        pairs: &Pairs,
        i: usize,
        grey: &[u8],
        depth: &DepthImage,
        drift: &Rigid,
    ) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        let (cpx, tpx) = pairs.px[i];
        self.book.add(id, pairs.tgt[i], &pairs.cur[i], drift);
        self.target_px.insert(id, tpx);
        self.train_of.insert(id, pairs.train[i]);
        self.templates.insert(
            id,
            Template::cut(grey, depth, cpx, pairs.cur[i].z, self.half, *drift),
        );
        id
    }

    /// Match the first image to the target, RANSAC the 3D pairs, and start KLT on the inliers.
    pub fn start(&mut self, grey0: &[u8], depth0: &DepthImage) -> Result<Matched, FrontendError> {
        let mask = depth0.detection_mask(self.half as u32);
        let (n_matches, pairs) = self.pairs(grey0, depth0, &mask, &BTreeSet::new())?;
        if n_matches == 0 {
            // Too few keypoints to match in the image itself (where it has depth): the camera
            // sees nothing, so moving it is not the cure; else the views share too little.
            let detected: u32 = self
                .matchers
                .iter()
                .map(|(m, _)| m.last_query_keypoints())
                .sum();
            if (detected as usize) < super::BLIND_KEYPOINTS {
                let with_depth = mask.iter().filter(|&&b| b != 0).count() as f64;
                return Err(FrontendError::Matching(format!(
                    "{} ({detected} keypoints detected where it has depth, {:.0} % of the image): no texture there, a covered lens or too dark an image; check the camera",
                    super::BLIND_START,
                    100.0 * with_depth / mask.len().max(1) as f64
                )));
            }
            return Err(FrontendError::Matching(format!("no keypoint matches between the target and the initial image ({detected} keypoints detected in it): the views share too little of the scene; use a smaller displacement")));
        }
        let with_depth = pairs.cur.len();
        let cons = ransac_rigid(
            &pairs.cur,
            &pairs.tgt,
            self.cfg.ransac_threshold,
            RANSAC_ITERATIONS,
            1,
        )
        .map_err(|e| {
            FrontendError::Matching(format!(
                "matching: {n_matches} matches, {with_depth} with valid depth: {e}"
            ))
        })?;
        if cons.n_inliers < FRESH_MIN_INLIERS {
            return Err(FrontendError::Matching(format!(
                "matching: {n_matches} matches, {with_depth} with valid depth, only {} agree on one rigid motion (need {FRESH_MIN_INLIERS}: 3 pairs fit a rigid motion by chance too often)",
                cons.n_inliers
            )));
        }
        // Re-align every pair's current pixel onto its target window under the consensus
        // motion (see `refine`), then the consensus again on the refined pairs.
        let (refined, ok) = self.refine(&pairs, grey0, depth0, &cons.fit.cur_from_des);
        let (pairs, cons) =
            match Self::refined_consensus(&refined, &ok, self.cfg.ransac_threshold, 1) {
                Some(c) => (refined, c),
                None => (pairs, cons),
            };
        // The reference keypoints the matching missed, where the consensus puts them (see
        // `reacquire::guided`).
        let (pairs, cons) = self.start_guided(pairs, cons, grey0, depth0);
        let fit = cons.fit.cur_from_des;
        let (ax, an) = (cons.fit.axis, cons.fit.angle);
        let report = MatchReport {
            reference_keypoints: self.n_ref,
            matches: n_matches,
            with_depth,
            inliers: cons.n_inliers,
            rms_residual: cons.fit.rms_residual,
            rotation_angle_deg: an.to_degrees(),
            rotation_axis: [ax.x, ax.y, ax.z],
            translation: [fit.trans().x, fit.trans().y, fit.trans().z],
        };
        let keep: Vec<usize> = (0..pairs.cur.len()).filter(|i| cons.inliers[*i]).collect();
        let targets: Vec<Vector3<f64>> = keep.iter().map(|i| pairs.tgt[*i]).collect();
        crate::features::validate_points("matched target", &targets, true).map_err(|e| {
            FrontendError::Matching(format!("after matching ({} inliers): {e}", targets.len()))
        })?;
        let mut ids = Vec::new();
        let mut kps = Vec::new();
        for &i in &keep {
            let id = self.admit(&pairs, i, grey0, depth0, &fit);
            ids.push(id);
            kps.push(Keypoint {
                id: id as i64,
                u: pairs.px[i].0 .0,
                v: pairs.px[i].0 .1,
            });
        }
        self.klt
            .init_with_points(&GreyImage::packed(grey0, self.width, self.height)?, &kps)?;
        // The first search as every later one (no past: each predicted where it is).
        self.prev_px.clear();
        self.set_points_predicted(&to_pixels(&kps))?;
        self.initial_count = ids.len();
        Ok(Matched {
            target_px: ids.iter().map(|id| (*id, self.target_px[id])).collect(),
            ids,
            targets,
            initial: keep.iter().map(|i| pairs.cur[*i]).collect(),
            report,
            fit,
        })
    }

    /// Process one frame: the first frame as matched by [`start`](Self::start), later frames
    /// tracked; then the book's checks; then re-acquisition when due. Errors are failures of
    /// the libraries or of the frame itself; running out of features is [`TrackState::Holding`].
    pub fn step(&mut self, grey: &[u8], depth: &DepthImage) -> Result<Step, FrontendError> {
        let img = GreyImage::packed(grey, self.width, self.height)?;
        if depth.width != self.width || depth.height != self.height {
            return Err(FrontendError::Invalid(format!(
                "depth image is {}×{}, the colour image {}×{}",
                depth.width, depth.height, self.width, self.height
            )));
        }
        let mut timings = StepTimings::default();
        let (px, klt_on_this_frame) = self.track(&img, grey, depth, &mut timings)?;
        let before: BTreeMap<u64, (f64, f64)> = px.iter().map(|p| (p.id, (p.u, p.v))).collect();
        let t2 = Instant::now();
        let mut fr = self.book.frame(&self.k, depth, &px);
        timings.book = t2.elapsed().as_secs_f64();
        let t3 = Instant::now();
        let (attempted, added, kept_px) = self.reacquire_when_due(grey, depth, &px, &fr)?;
        if !added.is_empty() {
            fr = self.join(&img, depth, kept_px, &added, fr, klt_on_this_frame)?;
        }
        // Forget the templates of features that left the book.
        let live: BTreeSet<u64> = self.book.ids().collect();
        self.templates.retain(|id, _| live.contains(id));
        self.train_of.retain(|id, _| live.contains(id));
        timings.reacquire = t3.elapsed().as_secs_f64();
        let (frame, state, hold_reason) = match fr {
            Ok(frame) => {
                let state = if added.is_empty() {
                    TrackState::Tracking
                } else {
                    TrackState::Reacquired
                };
                (Some(frame), state, None)
            }
            Err(reason) => (None, TrackState::Holding, Some(reason)),
        };
        Ok(Step {
            frame,
            state,
            hold_reason,
            added,
            before,
            attempted,
            timings,
        })
    }

    /// The tracked pixels of this frame: the first frame's as matched by
    /// [`start`](Self::start); later frames through KLT (forward, and backward when gated) and
    /// anchoring, with KLT continuing from the re-aligned positions. Also whether KLT's last
    /// image is now this frame (then its points can be replaced in place, keeping the pyramid).
    fn track(
        &mut self,
        img: &GreyImage<'_>,
        grey: &[u8],
        depth: &DepthImage,
        timings: &mut StepTimings,
    ) -> Result<(Vec<TrackedPixel>, bool), FrontendError> {
        if !self.started {
            self.started = true;
            return Ok((to_pixels(&self.klt.features()?), false));
        }
        self.frame_no += 1;
        if self.book.is_empty() {
            return Ok((Vec::new(), false));
        }
        self.prev_px = std::mem::take(&mut self.last_px);
        let t0 = Instant::now();
        let kps = self.klt.track(img)?;
        timings.klt = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let mut px = to_pixels(&kps);
        px.retain(|p| self.book.target(p.id).is_some());
        let g1 = Grey {
            data: grey,
            width: self.width,
            height: self.height,
        };
        let fit = self.drift_fit(depth, &px);
        let mut rms = self.anchor(&g1, fit.as_ref(), &mut px);
        timings.anchor = t1.elapsed().as_secs_f64();
        if self.predicted_levels().is_some() {
            let t2 = Instant::now();
            (px, rms) = self.retrack_untrusted(&g1, depth, fit, px, rms)?;
            timings.klt += t2.elapsed().as_secs_f64();
        }
        // The forward–backward gate, on the tracks that anchoring did not vouch for: an
        // alignment against the reference window that converged within ANCHOR_TRUST_RMS is a
        // stronger check of the track than KLT's own way back.
        if let Some(g) = self.cfg.fb_gate_px {
            let t2 = Instant::now();
            let check = untrusted(&px, &rms);
            if !check.is_empty() {
                let dropped: BTreeSet<i64> = self
                    .klt
                    .drop_backward_failures(&check, g)?
                    .into_iter()
                    .collect();
                if !dropped.is_empty() {
                    px.retain(|p| !dropped.contains(&(p.id as i64)));
                }
            }
            timings.klt += t2.elapsed().as_secs_f64();
        }
        // KLT continues from the re-aligned positions (and forgets dropped ids), its next
        // search starting where each track's last displacement takes it.
        self.set_points_predicted(&px)?;
        Ok((px, true))
    }

    /// After KLT searched the tracks over the finest levels ([`PREDICTED_KLT_LEVELS`]) and
    /// anchoring re-aligned them: the tracks anchoring does not vouch for are searched again over
    /// all levels from their predictions ([`KltTracker::retrack`], as the full search would) and
    /// anchored again, under the drift motion fitted again to the tracks as they are then (the
    /// first fit also had the positions the finest levels misled); those LK loses are dropped.
    /// When more than [`RETRACK_ALL_FRACTION`] of the tracks are not vouched for, the
    /// prediction did not hold for this frame (a jerk, dropped frames): every track is searched
    /// again.
    fn retrack_untrusted(
        &mut self,
        g1: &Grey,
        depth: &DepthImage,
        fit: Option<Rigid>,
        px: Vec<TrackedPixel>,
        rms: Vec<Option<f64>>,
    ) -> Result<(Vec<TrackedPixel>, Vec<Option<f64>>), FrontendError> {
        let doubt = untrusted(&px, &rms);
        if doubt.is_empty() {
            return Ok((px, rms));
        }
        let all = doubt.len() as f64 > RETRACK_ALL_FRACTION * px.len() as f64;
        let ids: Vec<i64> = if all {
            px.iter().map(|p| p.id as i64).collect()
        } else {
            doubt
        };
        let found: BTreeMap<i64, (f64, f64)> = self
            .klt
            .retrack(&ids)?
            .into_iter()
            .map(|k| (k.id, (k.u, k.v)))
            .collect();
        let wanted: BTreeSet<i64> = ids.into_iter().collect();
        let mut again = Vec::new();
        let (mut keep_px, mut keep_rms) = (Vec::with_capacity(px.len()), Vec::new());
        for (p, r) in px.into_iter().zip(rms) {
            let id = p.id as i64;
            if !wanted.contains(&id) {
                keep_px.push(p);
                keep_rms.push(r);
            } else if let Some(&(u, v)) = found.get(&id) {
                again.push(keep_px.len());
                keep_px.push(TrackedPixel { id: p.id, u, v });
                keep_rms.push(None);
            }
        }
        // The drift motion again, from the tracks as they are now (the first fit also had the
        // positions the finest levels misled).
        let fit = self.drift_fit(depth, &keep_px).or(fit);
        let mut sub: Vec<TrackedPixel> = again.iter().map(|&i| keep_px[i]).collect();
        let sub_rms = self.anchor(g1, fit.as_ref(), &mut sub);
        for ((&i, p), r) in again.iter().zip(sub).zip(sub_rms) {
            keep_px[i] = p;
            keep_rms[i] = r;
        }
        Ok((keep_px, keep_rms))
    }

    /// The pyramid levels KLT searches predicted tracks over: [`PREDICTED_KLT_LEVELS`] when
    /// that is fewer than the configured ones and anchoring checks every track on every frame
    /// (then a track the finest levels lost or misled is caught and searched again); `None`
    /// (all levels) otherwise.
    fn predicted_levels(&self) -> Option<i32> {
        (self.cfg.anchor_every <= 1 && self.cfg.klt.pyramid_levels > PREDICTED_KLT_LEVELS)
            .then_some(PREDICTED_KLT_LEVELS)
    }

    /// Hand `px` (this frame's positions) to KLT with each track's predicted position in the
    /// next frame (constant image velocity: `p + (p − p_prev)`, or `p` for a track without a
    /// position in the previous frame) as the start of its next search, and remember `px`.
    fn set_points_predicted(&mut self, px: &[TrackedPixel]) -> Result<(), FrontendError> {
        let guesses: Vec<Keypoint> = px
            .iter()
            .map(|p| {
                let (du, dv) = match self.prev_px.get(&p.id) {
                    Some(&(u0, v0)) => (p.u - u0, p.v - v0),
                    None => (0.0, 0.0),
                };
                Keypoint {
                    id: p.id as i64,
                    u: p.u + du,
                    v: p.v + dv,
                }
            })
            .collect();
        let levels = self.predicted_levels();
        self.klt
            .set_points_with_guess(&to_keypoints(px), &guesses, levels)?;
        self.last_px = px.iter().map(|p| (p.id, (p.u, p.v))).collect();
        Ok(())
    }

    /// Re-acquire when due: inline, or on the background worker (merge a finished job, else
    /// start one). Returns whether an attempt started on this frame, the features added, and
    /// the kept tracks they join (empty when nothing was added).
    fn reacquire_when_due(
        &mut self,
        grey: &[u8],
        depth: &DepthImage,
        px: &[TrackedPixel],
        fr: &Result<Frame, String>,
    ) -> Result<(bool, Added, Vec<TrackedPixel>), FrontendError> {
        let mut attempted = false;
        let mut added = Vec::new();
        let mut kept_px = Vec::new();
        if self.worker.is_some() {
            // Background: merge a finished job, else start one when due.
            let done = self.worker.as_mut().and_then(|w| match w.done.try_recv() {
                Ok(d) => {
                    w.busy = false;
                    Some(d)
                }
                Err(_) => None,
            });
            if let Some(d) = done {
                kept_px = kept_pixels(fr, px, &self.book);
                added = self.merge(d, grey, depth, &kept_px, fr.as_ref().ok())?;
                if !added.is_empty() {
                    self.stats.successes += 1;
                }
            } else if !self.worker.as_ref().is_some_and(|w| w.busy) && self.due(fr.is_err()) {
                attempted = true;
                self.last_attempt = Some(self.frame_no);
                self.stats.attempts += 1;
                let k = kept_pixels(fr, px, &self.book);
                let (mask, used) = self.request(depth, &k);
                let job = Job {
                    frame_no: self.frame_no,
                    grey: grey.to_vec(),
                    depth: depth.clone(),
                    mask,
                    used,
                };
                let sent = self
                    .worker
                    .as_mut()
                    .is_some_and(|w| w.jobs.as_ref().is_some_and(|j| j.send(job).is_ok()));
                if !sent {
                    return Err(FrontendError::Invalid(
                        "the re-acquisition thread has stopped".into(),
                    ));
                }
                if let Some(w) = self.worker.as_mut() {
                    w.busy = true;
                }
            }
        } else if self.due(fr.is_err()) {
            attempted = true;
            self.last_attempt = Some(self.frame_no);
            self.stats.attempts += 1;
            kept_px = kept_pixels(fr, px, &self.book);
            added = self.reacquire(grey, depth, &kept_px, fr.as_ref().ok())?;
            if !added.is_empty() {
                self.stats.successes += 1;
            }
        }
        Ok((attempted, added, kept_px))
    }

    /// The book's frame again with the `added` features beside the `kept` tracks (the drops of
    /// the first pass carried over), and KLT given every point.
    fn join(
        &mut self,
        img: &GreyImage<'_>,
        depth: &DepthImage,
        kept: Vec<TrackedPixel>,
        added: &Added,
        fr: Result<Frame, String>,
        klt_on_this_frame: bool,
    ) -> Result<Result<Frame, String>, FrontendError> {
        self.stats.added += added.len();
        let mut all = kept;
        all.extend(added.iter().map(|(id, (u, v))| TrackedPixel {
            id: *id,
            u: *u,
            v: *v,
        }));
        let (dropped_before, inconsistent_before) = match &fr {
            Ok(f) => (f.dropped.clone(), f.inconsistent.clone()),
            Err(_) => Default::default(),
        };
        let fr = self.book.frame(&self.k, depth, &all).map(|mut f| {
            f.dropped.extend(dropped_before);
            f.inconsistent.extend(inconsistent_before);
            f
        });
        if klt_on_this_frame {
            self.set_points_predicted(&all)?;
        } else {
            self.klt.init_with_points(img, &to_keypoints(&all))?;
            self.set_points_predicted(&all)?;
        }
        Ok(fr)
    }

    /// The drift motion target → this frame (`cur_from_des`), fitted to the tracks of `px`
    /// still in the book (at their KLT positions); `None` when it cannot be fitted.
    fn drift_fit(&self, depth: &DepthImage, px: &[TrackedPixel]) -> Option<Rigid> {
        let k = &self.k;
        let (mut cur, mut cor) = (Vec::new(), Vec::new());
        for p in px {
            let Some(c) = self.book.corrected(p.id) else {
                continue;
            };
            if let Some(s) = depth
                .lookup(p.u, p.v)
                .ok()
                .and_then(|z| k.back_project(p.u, p.v, z).ok())
            {
                cur.push(s);
                cor.push(c);
            }
        }
        crate::geometry::rigid_fit(&cur, &cor)
            .ok()
            .map(|f| f.cur_from_des)
    }

    /// Re-align the tracks against their reference windows under the drift motion `fit`;
    /// returns, per track of `px`, the RMS residual of its alignment when it was re-aligned
    /// (`None`: no fit, not due this frame, no template, or the alignment failed; the track
    /// keeps its KLT position).
    fn anchor(&self, g1: &Grey, fit: Option<&Rigid>, px: &mut [TrackedPixel]) -> Vec<Option<f64>> {
        let k = &self.k;
        let Some(fit) = fit else {
            return vec![None; px.len()];
        };
        let every = self.cfg.anchor_every.max(1);
        let frame_no = self.frame_no;
        let (templates, half) = (&self.templates, self.half);
        // Each track's alignment is independent of the others: run them on all cores (the
        // result does not depend on the order or the thread).
        let realign = |p: &mut TrackedPixel| -> Option<f64> {
            if !(p.id + frame_no).is_multiple_of(every) {
                return None;
            }
            let t = templates.get(&p.id)?;
            let cur_from_ref = fit.compose(&t.ref_from_des.inverse());
            let ((u, v), rms) = t.realign_rms(k, &cur_from_ref, g1, (p.u, p.v), half)?;
            p.u = u;
            p.v = v;
            Some(rms)
        };
        if px.len() >= PARALLEL_ANCHOR_MIN {
            use rayon::prelude::*;
            px.par_iter_mut().map(realign).collect()
        } else {
            px.iter_mut().map(realign).collect()
        }
    }
}
