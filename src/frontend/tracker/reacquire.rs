//! Re-acquisition: matching the current image to the target again (inline, or on a
//! background thread for live use: [`super::worker`]), gating the new pairs against the tracked set's motion, and
//! admitting them (see the parent module's doc for the rules).

use super::super::ransac::{ransac_rigid, RANSAC_ITERATIONS};
use super::super::tracks::{Frame, TrackedPixel};
use super::super::FrontendError;
use super::worker::{match_pairs, Done, Pairs};
use super::{Added, VisualTracker, FRESH_MIN_INLIERS, GATE_FLOOR_M, REACQUIRE_RETRY_FRAMES};
use crate::depth_image::DepthImage;
use crate::geometry::Rigid;
use crate::vision::{GreyImage, Keypoint, KltTracker};
use nalgebra::Vector3;
use std::collections::{BTreeMap, BTreeSet};

/// Two features closer than this (px, in u and in v) are one place: re-acquisition admits
/// only the first. Half a KLT window (7 px) would also drop distinct corners of a cluttered
/// edge (ViSP's Castle-simu from its last frame: 8 of 40 frames within 1° / 1 cm instead of 18).
pub(super) const DUPLICATE_PX: f64 = 1.0;

/// The detectors whose reference keypoints become guided candidates ([`VisualTracker::guided`]).
const GUIDED_DETECTORS: [&str; 2] = ["ORB", "FAST"];

impl VisualTracker {
    /// Match `grey`/`depth` to the target (see [`match_pairs`]).
    pub(super) fn pairs(
        &mut self,
        grey: &[u8],
        depth: &DepthImage,
        mask: &[u8],
        used: &BTreeSet<u32>,
    ) -> Result<(usize, Pairs), FrontendError> {
        match_pairs(
            &mut self.matchers,
            &self.k,
            self.half,
            &self.depth_t,
            grey,
            depth,
            mask,
            used,
        )
    }

    /// Is a re-acquisition due on this frame?
    pub(super) fn due(&self, holding: bool) -> bool {
        let Some(r) = &self.cfg.reacquire else {
            return false;
        };
        if holding {
            return true;
        }
        if self.frame_no == 0 {
            return false;
        }
        let since = self.last_attempt.map(|f| self.frame_no - f);
        if r.every > 0 && since.is_none_or(|s| s >= r.every) {
            return true;
        }
        let floor = (r.below_count as f64).max(r.below_fraction * self.initial_count as f64);
        (self.book.len() as f64) < floor && since.is_none_or(|s| s >= REACQUIRE_RETRY_FRAMES)
    }

    /// The detection mask (complete depth windows, away from the live tracks `kept`) and the
    /// reference keypoints in use, for a re-acquisition on this frame.
    pub(super) fn request(
        &self,
        depth: &DepthImage,
        kept: &[TrackedPixel],
    ) -> (Vec<u8>, BTreeSet<u32>) {
        let (w, h) = (self.width as i64, self.height as i64);
        let mut mask = depth.detection_mask(self.half as u32);
        // Not on top of a live track: the keypoint budget goes to the rest of the image.
        let r = self.half as i64;
        for p in kept {
            let (cu, cv) = (p.u.round() as i64, p.v.round() as i64);
            for y in (cv - r).max(0)..=(cv + r).min(h - 1) {
                for x in (cu - r).max(0)..=(cu + r).min(w - 1) {
                    mask[(y * w + x) as usize] = 0;
                }
            }
        }
        let used = kept
            .iter()
            .filter_map(|p| self.train_of.get(&p.id).copied())
            .collect();
        (mask, used)
    }

    /// Match again (inline) and admit the new pairs that agree with the tracked set's motion
    /// (or a fresh consensus). Returns the new ids with their pixels.
    pub(super) fn reacquire(
        &mut self,
        grey: &[u8],
        depth: &DepthImage,
        kept: &[TrackedPixel],
        frame: Option<&Frame>,
    ) -> Result<Added, FrontendError> {
        let (mask, used) = self.request(depth, kept);
        if mask.iter().all(|&b| b == 0) {
            return Ok(Vec::new());
        }
        let (_, pairs) = self.pairs(grey, depth, &mask, &used)?;
        Ok(self.gate_and_admit(&pairs, kept, grey, depth, frame))
    }

    /// Merge a background job: track its pairs from the snapshot to this frame (pyramidal LK,
    /// forward–backward gate), refresh their 3D points from this frame's depth, drop those now
    /// on top of a live track or on a reference keypoint in use, then gate and admit.
    pub(super) fn merge(
        &mut self,
        done: Done,
        grey: &[u8],
        depth: &DepthImage,
        kept: &[TrackedPixel],
        frame: Option<&Frame>,
    ) -> Result<Added, FrontendError> {
        let pairs = match done.pairs {
            Ok(p) => p,
            Err(e) => return Err(FrontendError::Invalid(format!("re-acquisition: {e}"))),
        };
        if pairs.cur.is_empty() {
            // Nothing matched: the guided candidates may still join.
            return Ok(self.gate_and_admit(&Pairs::default(), kept, grey, depth, frame));
        }
        let (w, h) = (self.width, self.height);
        let moved: BTreeMap<u64, (f64, f64)> = if done.frame_no == self.frame_no {
            (0..pairs.px.len())
                .map(|i| (i as u64, pairs.px[i].0))
                .collect()
        } else {
            let mut klt = KltTracker::new(&self.cfg.klt)?;
            let kps: Vec<Keypoint> = pairs
                .px
                .iter()
                .enumerate()
                .map(|(i, (c, _))| Keypoint {
                    id: i as i64,
                    u: c.0,
                    v: c.1,
                })
                .collect();
            klt.init_with_points(&GreyImage::packed(&done.grey, w, h)?, &kps)?;
            let img = GreyImage::packed(grey, w, h)?;
            let out = match self.cfg.fb_gate_px {
                Some(g) => klt.track_forward_backward(&img, g)?,
                None => klt.track(&img)?,
            };
            out.iter()
                .filter(|kp| kp.id >= 0)
                .map(|kp| (kp.id as u64, (kp.u, kp.v)))
                .collect()
        };
        let used: BTreeSet<u32> = kept
            .iter()
            .filter_map(|p| self.train_of.get(&p.id).copied())
            .collect();
        let r = self.half as f64;
        let k = self.k;
        let mut now = Pairs::default();
        for (i, (u, v)) in moved {
            let i = i as usize;
            if used.contains(&pairs.train[i])
                || near_kept(kept, u, v, r)
                || !depth.window_ok(u, v, self.half as u32, &k)
            {
                continue;
            }
            let Some(c) = point_at(depth, &k, u, v) else {
                continue;
            };
            now.cur.push(c);
            now.tgt.push(pairs.tgt[i]);
            now.px.push(((u, v), pairs.px[i].1));
            now.train.push(pairs.train[i]);
        }
        Ok(self.gate_and_admit(&now, kept, grey, depth, frame))
    }

    /// Keep the pairs that agree with the tracked set's motion (or, without one, a fresh
    /// consensus of at least [`FRESH_MIN_INLIERS`]) and admit them with new ids.
    pub(super) fn gate_and_admit(
        &mut self,
        pairs: &Pairs,
        kept: &[TrackedPixel],
        grey: &[u8],
        depth: &DepthImage,
        frame: Option<&Frame>,
    ) -> Vec<(u64, (f64, f64))> {
        let thr = self.cfg.ransac_threshold;
        let refined: Pairs;
        // A tracked set smaller than a fresh consensus does not vouch for a motion: what is
        // left after a collapse (a gap of many frames, a jerk) can be a few wrong tracks that
        // agree with each other, and gating by their motion would only ever admit pairs that
        // agree with them. The new pairs then need a fresh consensus, as while holding; joined
        // with it, wrong survivors are the minority the book's consistency check drops.
        let vouching = frame.filter(|f| f.set.ids.len() >= FRESH_MIN_INLIERS);
        let (accept, drift): (Vec<usize>, Rigid) = match vouching
            .and_then(|f| f.drift_fit.map(|d| (f, d)))
        {
            Some((f, drift)) => {
                // Gate by the tracked set's motion. Their raw targets carry their own matching
                // error, like the tracked set's, so the gate is the spread of the tracked set
                // (3× its RMS residual, at least GATE_FLOOR_M), never looser than RANSAC's.
                let (raw, rms) = match f.rigid {
                    Some(r) => (r.cur_from_des, r.rms_residual),
                    None => (drift, thr),
                };
                let gate = (3.0 * rms).max(GATE_FLOOR_M).min(thr);
                // Beside the matched pairs, every other reference keypoint where the tracked
                // set's motion puts it (guided: no descriptor involved, see [`Self::guided`]).
                let n_matched = pairs.cur.len();
                let mut all = Pairs::default();
                all.extend(pairs);
                all.extend(&self.guided(pairs, kept, depth, &raw));
                // Refined onto their target windows under the tracked set's motion first:
                // the gate then judges the match, not the detector's localisation. A guided
                // pair is kept only when its alignment succeeded (its prediction agrees with
                // the motion by construction).
                let flags;
                (refined, flags) = self.refine(&all, grey, depth, &raw);
                let ok = (0..refined.cur.len())
                    .filter(|i| *i < n_matched || flags[*i])
                    .filter(|i| (refined.cur[*i] - raw.apply(&refined.tgt[*i])).norm() <= gate)
                    .collect();
                (ok, drift)
            }
            _ => {
                if pairs.cur.is_empty() {
                    return Vec::new();
                }
                let Ok(cons) = ransac_rigid(
                    &pairs.cur,
                    &pairs.tgt,
                    thr,
                    RANSAC_ITERATIONS,
                    self.frame_no.wrapping_add(1),
                ) else {
                    return Vec::new();
                };
                if cons.n_inliers < FRESH_MIN_INLIERS {
                    return Vec::new();
                }
                // Refined under the consensus motion, then the consensus again.
                let flags;
                (refined, flags) = self.refine(pairs, grey, depth, &cons.fit.cur_from_des);
                let Some(cons) =
                    Self::refined_consensus(&refined, &flags, thr, self.frame_no.wrapping_add(1))
                else {
                    return Vec::new();
                };
                let ok: Vec<usize> = (0..refined.cur.len())
                    .filter(|i| cons.inliers[*i])
                    .collect();
                let tg: Vec<Vector3<f64>> = ok.iter().map(|i| refined.tgt[*i]).collect();
                if crate::features::validate_points("re-acquired", &tg, true).is_err() {
                    return Vec::new();
                }
                (ok, cons.fit.cur_from_des)
            }
        };
        // One feature per place and per reference keypoint: two accepted pairs within
        // DUPLICATE_PX of each other (a keypoint found twice, at two orientations or pyramid
        // levels, or two pairs aligned onto one spot) would be one track counted twice.
        let r = DUPLICATE_PX;
        let mut added: Added = Vec::new();
        let mut trains = BTreeSet::new();
        for i in accept {
            let (u, v) = refined.px[i].0;
            if !trains.insert(refined.train[i])
                || added
                    .iter()
                    .any(|(_, (au, av))| (au - u).abs() <= r && (av - v).abs() <= r)
            {
                continue;
            }
            let id = self.admit(&refined, i, grey, depth, &drift);
            added.push((id, (u, v)));
        }
        added
    }

    /// Guided candidates for a re-acquisition under the tracked set's motion `cur_from_des`:
    /// every reference keypoint not in `have`, not in use by a live track of `kept`, with a
    /// complete depth window in the target, put where the motion carries its target point; kept
    /// when that pixel is in the image (outside the border), has a complete depth window and is
    /// not on top of a live track. [`Self::refine`] then aligns each onto its target window.
    ///
    /// Why: on the paper's main job ORB's descriptor matches at re-acquisition were almost all
    /// wrong (median 3D residual against the tracked set's motion 140–410 mm, q10 above 60 mm
    /// in all but 3 of 34 attempts; at grazing views, after the camera turned about x), so 7 of
    /// 34 re-acquisitions added 11 features in all, while the tracked set's motion knew where
    /// the reference keypoints were to about a millimetre (guided, one attempt added 15).
    pub(super) fn guided(
        &self,
        have: &Pairs,
        kept: &[TrackedPixel],
        depth: &DepthImage,
        cur_from_des: &Rigid,
    ) -> Pairs {
        let k = &self.k;
        let (half, r) = (self.half as u32, self.half as f64);
        let used: BTreeSet<u32> = kept
            .iter()
            .filter_map(|p| self.train_of.get(&p.id).copied())
            .chain(have.train.iter().copied())
            .collect();
        let mut out = Pairs::default();
        for (m, off) in &self.matchers {
            // Corners only: a corner is well localised at the KLT window's scale. A blob (SIFT,
            // AKAZE) is found at its own scale, often wider than the window, whose centre is
            // then nearly flat: on the main job AKAZE's guided first set (216 features against
            // 107 matched) lost tracks in bursts (82 inconsistent, 61 lost; down to 35).
            if !GUIDED_DETECTORS.contains(&m.config().detector.as_str()) {
                continue;
            }
            let Ok(kps) = m.reference_keypoints() else {
                continue;
            };
            for kp in kps {
                let Ok(i) = u32::try_from(kp.id) else {
                    continue;
                };
                let train = i + off;
                if used.contains(&train) || !self.depth_t.window_ok(kp.u, kp.v, half, k) {
                    continue;
                }
                let Some(t) = point_at(&self.depth_t, k, kp.u, kp.v) else {
                    continue;
                };
                let Some((u, v)) = k.project(&cur_from_des.apply(&t)) else {
                    continue;
                };
                if !k.in_image(u, v, self.cfg.border_px)
                    || !depth.window_ok(u, v, half, k)
                    || near_kept(kept, u, v, r)
                {
                    continue;
                }
                let Some(c) = point_at(depth, k, u, v) else {
                    continue;
                };
                out.cur.push(c);
                out.tgt.push(t);
                out.px.push(((u, v), (kp.u, kp.v)));
                out.train.push(train);
            }
        }
        out
    }
}

impl VisualTracker {
    /// The first set with guided candidates (see [`Self::guided`]) beside the matched inliers:
    /// those whose alignment succeeded, that agree with the consensus within its spread
    /// (`3 × RMS` in `[GATE_FLOOR_M, threshold]`) and that are not within half a KLT window of
    /// a feature already in the set join as inliers. On the main job ORB's first set grows from
    /// 95 matched inliers to 149 (SIFT's and AKAZE's keypoints are not used this way, see [`Self::guided`]): ORB's matches alone were too few
    /// for the drops at grazing views.
    pub(super) fn start_guided(
        &self,
        mut pairs: Pairs,
        mut cons: crate::frontend::ransac::Consensus,
        grey: &[u8],
        depth: &DepthImage,
    ) -> (Pairs, crate::frontend::ransac::Consensus) {
        let motion = cons.fit.cur_from_des;
        let inl = Pairs {
            cur: Vec::new(),
            tgt: Vec::new(),
            px: Vec::new(),
            train: (0..pairs.cur.len())
                .filter(|i| cons.inliers[*i])
                .map(|i| pairs.train[i])
                .collect(),
        };
        let kept: Vec<TrackedPixel> = (0..pairs.cur.len())
            .filter(|i| cons.inliers[*i])
            .map(|i| TrackedPixel {
                id: u64::MAX,
                u: pairs.px[i].0 .0,
                v: pairs.px[i].0 .1,
            })
            .collect();
        let cand = self.guided(&inl, &kept, depth, &motion);
        let (refined, ok) = self.refine(&cand, grey, depth, &motion);
        let gate = (3.0 * cons.fit.rms_residual)
            .max(GATE_FLOOR_M)
            .min(self.cfg.ransac_threshold);
        let r = self.half as f64;
        let mut taken: Vec<(f64, f64)> = kept.iter().map(|p| (p.u, p.v)).collect();
        for (i, good) in ok.iter().enumerate() {
            let (u, v) = refined.px[i].0;
            if !good
                || (refined.cur[i] - motion.apply(&refined.tgt[i])).norm() > gate
                || taken
                    .iter()
                    .any(|(au, av)| (au - u).abs() <= r && (av - v).abs() <= r)
            {
                continue;
            }
            taken.push((u, v));
            pairs.cur.push(refined.cur[i]);
            pairs.tgt.push(refined.tgt[i]);
            pairs.px.push(refined.px[i]);
            pairs.train.push(refined.train[i]);
            cons.inliers.push(true);
            cons.n_inliers += 1;
        }
        (pairs, cons)
    }
}

/// `(u, v)` within `r` px (in u and in v) of a kept track.
fn near_kept(kept: &[TrackedPixel], u: f64, v: f64, r: f64) -> bool {
    kept.iter()
        .any(|p| (p.u - u).abs() <= r && (p.v - v).abs() <= r)
}

/// The 3D point under pixel `(u, v)`: its depth back-projected, if it has one.
fn point_at(
    depth: &DepthImage,
    k: &crate::camera::Intrinsics,
    u: f64,
    v: f64,
) -> Option<Vector3<f64>> {
    depth
        .lookup(u, v)
        .ok()
        .and_then(|z| k.back_project(u, v, z).ok())
}
