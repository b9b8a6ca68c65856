//! Sub-pixel refinement of matched keypoints against the target's own appearance.
//!
//! # Why
//!
//! A matched pair is two keypoints, one per image, each placed by its detector. Measured against
//! the simulator's ground truth on the paper's main job (`tests/detector_diagnosis.rs`), ORB's
//! pairs are off by a median 1.6 px (q90 4 px) at 178° and still 0.8 px at 5°: FAST corners
//! sit on the integer grid of the pyramid level they were found on (up to 1.2⁷ ≈ 3.6 px per
//! step at ORB's 8th level) and are never refined. That is 1.5 mm of 3D error at 0.5 m, so
//! 69 of ORB's 102 pairs with depth at the start lie between the re-acquisition gate's 1 mm
//! floor and RANSAC's 5 mm: re-acquisition admits almost nothing, and the initial set carries
//! millimetres of matching error into the law (ω(0) turned 5.7 °/s about x, not about z).
//!
//! # What
//!
//! Given a rigid motion `cur_from_des` that the pairs agree on (RANSAC's, or the tracked set's
//! during re-acquisition), the target keypoint's window is warped into the current image by
//! the linear part of that motion over the target's local surface ([`super::super::anchor`]'s
//! warp) and aligned there by Gauss–Newton, starting at the current keypoint. The aligned
//! pixel is, to the alignment's precision, the image of the *target* keypoint's point: the pair
//! no longer carries two detectors' localisation errors, whichever detector found it. Pairs
//! whose alignment fails (no convergence, ill-conditioned window, a shift above
//! [`ANCHOR_MAX_SHIFT_PX`](super::super::anchor::ANCHOR_MAX_SHIFT_PX)) or whose refined pixel
//! has no valid depth window keep their keypoints, and the rigid gates judge them as before.

use super::worker::Pairs;
use super::{VisualTracker, FRESH_MIN_INLIERS, GATE_FLOOR_M};
use crate::depth_image::DepthImage;
use crate::frontend::anchor::{Grey, Template};
use crate::frontend::ransac::{ransac_rigid, Consensus, RANSAC_ITERATIONS};
use crate::geometry::Rigid;
use nalgebra::Vector3;

/// A refined pair's current pixel and 3D point.
type Refined = Option<((f64, f64), Vector3<f64>)>;

impl VisualTracker {
    /// The pairs of `pairs` with their current pixels re-aligned onto their target windows
    /// under `cur_from_des`, and their current 3D points looked up again there.
    pub(super) fn refine(
        &self,
        pairs: &Pairs,
        grey: &[u8],
        depth: &DepthImage,
        cur_from_des: &Rigid,
    ) -> (Pairs, Vec<bool>) {
        let (k, grey_t, depth_t, half) = (&self.k, &self.grey_t, &self.depth_t, self.half);
        let cur = Grey {
            data: grey,
            width: self.width,
            height: self.height,
        };
        let refine_one = |i: usize| -> Refined {
            let (cpx, tpx) = pairs.px[i];
            let t = Template::cut(
                grey_t,
                depth_t,
                tpx,
                pairs.tgt[i].z,
                half,
                Rigid::identity(),
            );
            let (u, v) = t.realign(k, cur_from_des, &cur, cpx, half)?;
            if !depth.window_ok(u, v, half as u32, k) {
                return None;
            }
            let z = depth.lookup(u, v).ok()?;
            Some(((u, v), k.back_project(u, v, z).ok()?))
        };
        let refined: Vec<Refined> = if pairs.cur.len() >= super::PARALLEL_ANCHOR_MIN {
            use rayon::prelude::*;
            (0..pairs.cur.len())
                .into_par_iter()
                .map(refine_one)
                .collect()
        } else {
            (0..pairs.cur.len()).map(refine_one).collect()
        };
        let mut out = Pairs::default();
        let mut ok = Vec::with_capacity(refined.len());
        for (i, r) in refined.into_iter().enumerate() {
            // A pair the alignment cannot refine keeps its keypoints: the rigid gates judge it
            // (on real images lighting and blur defeat some alignments of good pairs).
            ok.push(r.is_some());
            let (px, c) = r.unwrap_or((pairs.px[i].0, pairs.cur[i]));
            out.cur.push(c);
            out.tgt.push(pairs.tgt[i]);
            out.px.push((px, pairs.px[i].1));
            out.train.push(pairs.train[i]);
        }
        (out, ok)
    }

    /// The consensus of refined pairs (`refined[i]`): RANSAC over the refined ones (at least
    /// [`FRESH_MIN_INLIERS`] of them), then the unrefined ones that agree with its motion
    /// within the refined set's spread, `3 × RMS` in `[GATE_FLOOR_M, threshold]` (the
    /// re-acquisition gate's rule). `None` when too few refined pairs agree.
    pub(super) fn refined_consensus(
        pairs: &Pairs,
        refined: &[bool],
        threshold: f64,
        seed: u64,
    ) -> Option<Consensus> {
        let idx: Vec<usize> = (0..pairs.cur.len()).filter(|i| refined[*i]).collect();
        if idx.len() < FRESH_MIN_INLIERS {
            return None;
        }
        let cur: Vec<_> = idx.iter().map(|i| pairs.cur[*i]).collect();
        let tgt: Vec<_> = idx.iter().map(|i| pairs.tgt[*i]).collect();
        let c = ransac_rigid(&cur, &tgt, threshold, RANSAC_ITERATIONS, seed).ok()?;
        if c.n_inliers < FRESH_MIN_INLIERS {
            return None;
        }
        let gate = (3.0 * c.fit.rms_residual).max(GATE_FLOOR_M).min(threshold);
        let mut inliers = vec![false; pairs.cur.len()];
        for (j, i) in idx.iter().enumerate() {
            inliers[*i] = c.inliers[j];
        }
        for i in 0..pairs.cur.len() {
            if !refined[i] {
                inliers[i] =
                    (pairs.cur[i] - c.fit.cur_from_des.apply(&pairs.tgt[i])).norm() <= gate;
            }
        }
        Some(Consensus {
            n_inliers: inliers.iter().filter(|b| **b).count(),
            inliers,
            fit: c.fit,
        })
    }
}
