//! The ViSP side of the front end: match the target image to the first image (`vpKeyPoint`),
//! keep the 3D pairs that agree on one rigid motion (RANSAC), then track them frame to frame
//! (`vpKltOpencv`, forward–backward gate) with stable ids in a [`FeatureBook`].

use super::anchor::{align, local_warp, Grey};
use super::depth::DepthImage;
use super::ransac::{ransac_rigid, RANSAC_ITERATIONS};
use super::tracks::{FeatureBook, TrackedPixel};
use super::FrontendError;
use crate::camera::Intrinsics;
use crate::geometry::Rigid;
use crate::vision::{GreyImage, Keypoint, KeypointMatcher, KltParams, KltTracker};
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::BTreeMap;

/// Front-end settings.
#[derive(Debug, Clone)]
pub struct TrackingConfig {
    pub klt: KltParams,
    /// KLT forward–backward gate (px); `None` disables it.
    pub fb_gate_px: Option<f64>,
    /// RANSAC inlier threshold on the matched 3D pairs (m).
    pub ransac_threshold: f64,
    /// Per-frame rigid-consistency (drift) threshold (m); `None` disables the check.
    pub consistency: Option<f64>,
    /// Border (px) inside which a tracked feature counts as having left the image.
    pub border_px: f64,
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

/// KLT tracker + feature book, with the first frame kept to anchor the tracks (see
/// [`super::anchor`]).
pub struct VisualTracker {
    klt: KltTracker,
    pub book: FeatureBook,
    fb_gate_px: Option<f64>,
    width: u32,
    height: u32,
    k: Intrinsics,
    /// Half the KLT window (px): the anchored template has the KLT window's size.
    half: i32,
    grey0: Vec<u8>,
    depth0: DepthImage,
    /// Per id: its pixel and 3D point in the first frame.
    first: BTreeMap<u64, ((f64, f64), Vector3<f64>)>,
}

impl VisualTracker {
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
    /// The points as initialised (first frame).
    pub fn current(&self) -> Result<Vec<TrackedPixel>, FrontendError> {
        Ok(Self::to_pixels(&self.klt.features()?))
    }
    /// Track into the next grey frame (packed, the size of the first one) with its depth:
    /// KLT frame to frame, then each track re-aligned against its first-frame window
    /// ([`super::anchor`]), so that KLT's drift does not accumulate; the tracker continues from
    /// the re-aligned positions.
    pub fn track(
        &mut self,
        grey: &[u8],
        depth: &DepthImage,
    ) -> Result<Vec<TrackedPixel>, FrontendError> {
        let img = GreyImage::packed(grey, self.width, self.height)?;
        let kps = match self.fb_gate_px {
            Some(g) => self.klt.track_forward_backward(&img, g)?,
            None => self.klt.track(&img)?,
        };
        let mut px = Self::to_pixels(&kps);
        if self.anchor(grey, depth, &mut px) > 0 {
            let kps: Vec<Keypoint> = px
                .iter()
                .map(|p| Keypoint {
                    id: p.id as i64,
                    u: p.u,
                    v: p.v,
                })
                .collect();
            self.klt.init_with_points(&img, &kps)?;
        }
        Ok(px)
    }

    /// Re-align the tracks against the first frame; returns how many moved.
    fn anchor(&self, grey: &[u8], depth: &DepthImage, px: &mut [TrackedPixel]) -> usize {
        let k = &self.k;
        // The rigid motion first frame → this frame, from the tracks still in the book.
        let (mut cur, mut first) = (Vec::new(), Vec::new());
        for p in px.iter() {
            let Some((_, p0)) = self.first.get(&p.id) else {
                continue;
            };
            if self.book.target(p.id).is_none() {
                continue;
            }
            if let Some(c) = depth
                .lookup(p.u, p.v)
                .ok()
                .and_then(|z| k.back_project(p.u, p.v, z).ok())
            {
                cur.push(c);
                first.push(*p0);
            }
        }
        let Ok(fit) = crate::geometry::rigid_fit(&cur, &first) else {
            return 0;
        };
        let g0 = Grey {
            data: &self.grey0,
            width: self.width,
            height: self.height,
        };
        let g1 = Grey {
            data: grey,
            width: self.width,
            height: self.height,
        };
        let mut moved = 0;
        for p in px.iter_mut() {
            let Some((x0, p0)) = self.first.get(&p.id) else {
                continue;
            };
            let Some(a) = local_warp(
                k,
                &self.depth0,
                *x0,
                p0.z,
                &fit.cur_from_des,
                self.half as f64,
            ) else {
                continue;
            };
            if let Some((u, v)) = align(&g0, *x0, &a, &g1, (p.u, p.v), self.half) {
                p.u = u;
                p.v = v;
                moved += 1;
            }
        }
        moved
    }
}

/// Match the first image to the target (the matcher's reference must already be built from the
/// target image), RANSAC the 3D pairs, and start KLT on the inliers.
#[allow(clippy::too_many_arguments)]
pub fn start_tracking(
    cfg: &TrackingConfig,
    k: &Intrinsics,
    matcher: &mut KeypointMatcher,
    n_ref: u32,
    depth_t: &DepthImage,
    grey0: &[u8],
    depth0: &DepthImage,
) -> Result<(VisualTracker, Matched), FrontendError> {
    if !(cfg.ransac_threshold.is_finite() && cfg.ransac_threshold > 0.0) {
        return Err(FrontendError::Invalid(format!(
            "RANSAC threshold must be > 0 m, got {}",
            cfg.ransac_threshold
        )));
    }
    let (w, h) = (k.width, k.height);
    let matches = matcher.match_image(&GreyImage::packed(grey0, w, h)?)?;
    if matches.is_empty() {
        return Err(FrontendError::Matching("no keypoint matches between the target and the initial image: the views share too little of the scene; use a smaller displacement".into()));
    }
    let mut cur3 = Vec::new();
    let mut tgt3 = Vec::new();
    let mut pix = Vec::new();
    let mut seen_train = std::collections::HashSet::new();
    let r = (cfg.klt.window_size.max(1) / 2) as u32;
    for m in &matches {
        if !seen_train.insert(m.train_index) {
            continue; // one query per reference keypoint
        }
        // Both ends must sit inside one surface over the KLT window (see DepthImage::window_ok).
        if !(depth0.window_ok(m.query_u, m.query_v, r)
            && depth_t.window_ok(m.train_u, m.train_v, r))
        {
            continue;
        }
        let zc = depth0.lookup(m.query_u, m.query_v).ok();
        let zt = depth_t.lookup(m.train_u, m.train_v).ok();
        if let (Some(zc), Some(zt)) = (zc, zt) {
            if let (Ok(c), Ok(t)) = (
                k.back_project(m.query_u, m.query_v, zc),
                k.back_project(m.train_u, m.train_v, zt),
            ) {
                cur3.push(c);
                tgt3.push(t);
                pix.push((m.query_u, m.query_v, m.train_u, m.train_v));
            }
        }
    }
    let with_depth = cur3.len();
    let cons =
        ransac_rigid(&cur3, &tgt3, cfg.ransac_threshold, RANSAC_ITERATIONS, 1).map_err(|e| {
            FrontendError::Matching(format!(
                "matching: {} matches, {with_depth} with valid depth: {e}",
                matches.len()
            ))
        })?;
    let (ax, an) = (cons.fit.axis, cons.fit.angle);
    let report = MatchReport {
        reference_keypoints: n_ref,
        matches: matches.len(),
        with_depth,
        inliers: cons.n_inliers,
        rms_residual: cons.fit.rms_residual,
        rotation_angle_deg: an.to_degrees(),
        rotation_axis: [ax.x, ax.y, ax.z],
        translation: [
            cons.fit.cur_from_des.trans().x,
            cons.fit.cur_from_des.trans().y,
            cons.fit.cur_from_des.trans().z,
        ],
    };
    let mut ids = Vec::new();
    let mut targets = Vec::new();
    let mut initial = Vec::new();
    let mut kps = Vec::new();
    let mut target_px = BTreeMap::new();
    for (i, keep) in cons.inliers.iter().enumerate() {
        if *keep {
            let id = ids.len() as u64;
            ids.push(id);
            targets.push(tgt3[i]);
            initial.push(cur3[i]);
            kps.push(Keypoint {
                id: id as i64,
                u: pix[i].0,
                v: pix[i].1,
            });
            target_px.insert(id, (pix[i].2, pix[i].3));
        }
    }
    crate::features::validate_points("matched target", &targets, true).map_err(|e| {
        FrontendError::Matching(format!("after matching ({} inliers): {e}", targets.len()))
    })?;
    let mut klt = KltTracker::new(&cfg.klt)?;
    klt.init_with_points(&GreyImage::packed(grey0, w, h)?, &kps)?;
    let mut book = FeatureBook::new(&ids, &targets, cfg.consistency, cfg.border_px);
    book.set_offsets(&ids, &initial, &cons.fit.cur_from_des);
    let fit = cons.fit.cur_from_des;
    let first = kps
        .iter()
        .zip(&initial)
        .map(|(kp, p)| (kp.id as u64, ((kp.u, kp.v), *p)))
        .collect();
    Ok((
        VisualTracker {
            klt,
            book,
            fb_gate_px: cfg.fb_gate_px,
            width: w,
            height: h,
            k: *k,
            half: (cfg.klt.window_size.max(1) / 2),
            grey0: grey0.to_vec(),
            depth0: depth0.clone(),
            first,
        },
        Matched {
            ids,
            targets,
            initial,
            target_px,
            report,
            fit,
        },
    ))
}
