//! The per-frame feature set with stable ids: tracked pixels + depth → `s_i`, paired by id with
//! the target's `s*_i`; invalid depth, leaving the image and rigid inconsistency drop a pair
//! from both `s` and `s*` (for good: a dropped track is not re-admitted).

use super::ransac::prune_inconsistent;
use crate::camera::Intrinsics;
use crate::depth_image::DepthImage;
use crate::features::{FeatureSet, MIN_FEATURES};
use crate::geometry::RigidFit;
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::BTreeMap;

/// A tracked pixel with its stable id.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackedPixel {
    pub id: u64,
    pub u: f64,
    pub v: f64,
}

/// Why pairs left the control (cumulative counts).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Drops {
    /// The tracker lost the point.
    pub lost: usize,
    /// The point left the image (with margin).
    pub outside: usize,
    /// Zero/missing depth or a depth edge at the point.
    pub depth: usize,
    /// Its 3D pair broke the rigid-motion constraint of the others.
    pub inconsistent: usize,
}

/// One frame's usable features.
#[derive(Debug, Clone)]
pub struct Frame {
    pub set: FeatureSet,
    /// Pixels of the features in `set`, same order.
    pub pixels: Vec<(f64, f64)>,
    /// Rigid fit `s ≈ R s* + p` over the kept pairs.
    pub rigid: Option<RigidFit>,
    /// The drift fit: `s ≈ R (s* + δ) + p` over the kept pairs, with the matching offsets `δ`
    /// (the motion every feature's offset is relative to; new features get theirs from it).
    pub drift_fit: Option<crate::geometry::Rigid>,
    /// Ids dropped in this frame (the tracker should forget them).
    pub dropped: Vec<u64>,
    /// The pairs the rigid-consistency check dropped in this frame: id and its residual
    /// `‖s_i − (R (s*_i + δ_i) + p)‖` (m) against the fit the check ended on (empty in most
    /// frames; for diagnostics against ground truth).
    pub inconsistent: Vec<(u64, f64)>,
}

/// When to match the current image to the target again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReacquireConfig {
    /// Re-acquire when fewer than this fraction of the initial matched count are tracked …
    pub below_fraction: f64,
    /// … or fewer than this many.
    pub below_count: usize,
    /// Also every this many frames (0: only on the thresholds and while holding).
    pub every: u64,
    /// Match on a background thread and merge the result on the first frame after it is ready
    /// (live use: a re-acquisition costs several frames of time). The merge tracks the new
    /// features from the snapshot to the current frame. Not deterministic in time, so
    /// simulation and replay match inline (`false`).
    pub background: bool,
}

impl Default for ReacquireConfig {
    fn default() -> Self {
        ReacquireConfig {
            below_fraction: 0.5,
            below_count: 40,
            every: 0,
            background: false,
        }
    }
}

/// The matched target features by id, and the rules that drop pairs.
#[derive(Debug, Clone)]
pub struct FeatureBook {
    targets: BTreeMap<u64, Vector3<f64>>,
    /// Per-feature matching offsets `δ_i` (target frame) removed before the consistency check,
    /// so that it measures tracking *drift* and not the constant error of the initial match.
    offsets: BTreeMap<u64, Vector3<f64>>,
    /// Rigid-consistency threshold (m); `None` disables the check.
    pub consistency: Option<f64>,
    /// Pixels kept from the border: a feature closer than this is treated as leaving the image.
    pub border_px: f64,
    pub drops: Drops,
}

impl FeatureBook {
    pub fn new(
        ids: &[u64],
        targets: &[Vector3<f64>],
        consistency: Option<f64>,
        border_px: f64,
    ) -> Self {
        FeatureBook {
            targets: ids.iter().copied().zip(targets.iter().copied()).collect(),
            offsets: BTreeMap::new(),
            consistency,
            border_px,
            drops: Drops::default(),
        }
    }

    /// Record the matching offsets from the initial rigid fit `(R₀, p₀)` of the initial features
    /// `s_i(0)`: `δ_i = R₀ᵀ (s_i(0) − R₀ s*_i − p₀)`. A keypoint mislocalised by a pixel or two in
    /// either image gives a pair that is off the rigid motion by a constant millimetre or two
    /// for the whole run: that is matching error (it stays in `e`, as in the paper's Fig. 3),
    /// not a drifting track, and must not get the track dropped.
    pub fn set_offsets(
        &mut self,
        ids: &[u64],
        initial: &[Vector3<f64>],
        fit: &crate::geometry::Rigid,
    ) {
        let rt = fit.rot().transpose();
        for (id, s0) in ids.iter().zip(initial) {
            if let Some(t) = self.targets.get(id) {
                self.offsets.insert(*id, rt * (s0 - fit.apply(t)));
            }
        }
    }

    pub fn len(&self) -> usize {
        self.targets.len()
    }
    pub fn is_empty(&self) -> bool {
        self.targets.is_empty()
    }
    pub fn target(&self, id: u64) -> Option<Vector3<f64>> {
        self.targets.get(&id).copied()
    }
    /// The offset-corrected target `s*_i + δ_i` (the point the drift fit maps to `s_i`).
    pub fn corrected(&self, id: u64) -> Option<Vector3<f64>> {
        let t = self.targets.get(&id)?;
        Some(
            t + self
                .offsets
                .get(&id)
                .copied()
                .unwrap_or_else(Vector3::zeros),
        )
    }
    /// The live ids, ascending.
    pub fn ids(&self) -> impl Iterator<Item = u64> + '_ {
        self.targets.keys().copied()
    }
    /// Admit a new pair (a re-acquired feature): its target `s*` and its current point `s`,
    /// with the offset `δ = Rᵀ (s − R s* − p)` against the drift fit `(R, p)` of the set it
    /// joins, so that it is consistent with the others by construction.
    pub fn add(
        &mut self,
        id: u64,
        target: Vector3<f64>,
        current: &Vector3<f64>,
        drift_fit: &crate::geometry::Rigid,
    ) {
        self.targets.insert(id, target);
        self.offsets.insert(
            id,
            drift_fit.rot().transpose() * (current - drift_fit.apply(&target)),
        );
    }

    /// Build this frame's set from the tracker output and the depth image. Returns `Err` with a
    /// reason when fewer than [`MIN_FEATURES`] usable (non-collinear) pairs remain: the caller
    /// must then stop the camera.
    pub fn frame(
        &mut self,
        k: &Intrinsics,
        depth: &DepthImage,
        tracked: &[TrackedPixel],
    ) -> Result<Frame, String> {
        let mut dropped = Vec::new();
        let seen: std::collections::BTreeSet<u64> = tracked.iter().map(|t| t.id).collect();
        for id in self.targets.keys().copied().collect::<Vec<_>>() {
            if !seen.contains(&id) {
                self.targets.remove(&id);
                self.drops.lost += 1;
            }
        }
        let mut ids = Vec::new();
        let mut cur = Vec::new();
        let mut tgt = Vec::new();
        let mut px = Vec::new();
        for t in tracked {
            let Some(st) = self.targets.get(&t.id).copied() else {
                continue;
            };
            if !k.in_image(t.u, t.v, self.border_px) {
                self.targets.remove(&t.id);
                self.drops.outside += 1;
                dropped.push(t.id);
                continue;
            }
            match depth
                .lookup(t.u, t.v)
                .ok()
                .and_then(|z| k.back_project(t.u, t.v, z).ok())
            {
                Some(s) => {
                    ids.push(t.id);
                    cur.push(s);
                    tgt.push(st);
                    px.push((t.u, t.v));
                }
                None => {
                    self.targets.remove(&t.id);
                    self.drops.depth += 1;
                    dropped.push(t.id);
                }
            }
        }
        if cur.len() < MIN_FEATURES {
            return Err(format!("only {} usable features remain (need {MIN_FEATURES}): {} lost by the tracker, {} left the image, {} without valid depth, {} inconsistent", cur.len(), self.drops.lost, self.drops.outside, self.drops.depth, self.drops.inconsistent));
        }
        let mut drift_fit = None;
        let mut inconsistent = Vec::new();
        if let Some(thr) = self.consistency {
            let corrected: Vec<Vector3<f64>> = ids
                .iter()
                .zip(&tgt)
                .map(|(id, t)| t + self.offsets.get(id).copied().unwrap_or_else(Vector3::zeros))
                .collect();
            let (keep, fit) = prune_inconsistent(&cur, &corrected, thr, MIN_FEATURES)
                .map_err(|e| e.to_string())?;
            drift_fit = Some(fit.cur_from_des);
            for (i, id) in ids.iter().enumerate() {
                if !keep[i] {
                    inconsistent
                        .push((*id, (cur[i] - fit.cur_from_des.apply(&corrected[i])).norm()));
                }
            }
            let mut i = 0;
            ids.retain(|id| {
                let k = keep[i];
                i += 1;
                if !k {
                    dropped.push(*id);
                }
                k
            });
            let filt = |v: &mut Vec<Vector3<f64>>| {
                let mut j = 0;
                v.retain(|_| {
                    j += 1;
                    keep[j - 1]
                });
            };
            filt(&mut cur);
            filt(&mut tgt);
            let mut j = 0;
            px.retain(|_| {
                j += 1;
                keep[j - 1]
            });
            // Ids dropped earlier in this frame are already gone from `targets`.
            for id in &dropped {
                if self.targets.remove(id).is_some() {
                    self.drops.inconsistent += 1;
                }
            }
        }
        let set = FeatureSet::with_ids(ids, cur, tgt)
            .map_err(|e| format!("the remaining features cannot drive 6 DoF: {e}"))?;
        let rigid = crate::geometry::rigid_fit(&set.current, &set.target).ok();
        if drift_fit.is_none() {
            let corrected: Vec<Vector3<f64>> = set
                .ids
                .iter()
                .filter_map(|id| self.corrected(*id))
                .collect();
            drift_fit = crate::geometry::rigid_fit(&set.current, &corrected)
                .ok()
                .map(|f| f.cur_from_des);
        }
        Ok(Frame {
            set,
            pixels: px,
            rigid,
            drift_fit,
            dropped,
            inconsistent,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drops_by_reason_and_keeps_ids_paired() {
        let k = Intrinsics::new(500.0, 500.0, 50.0, 50.0, 100, 100).unwrap();
        let depth = DepthImage::new(
            100,
            100,
            (0..10000)
                .map(|i| {
                    if i % 100 < 10 && i / 100 < 10 {
                        0.0
                    } else {
                        0.5
                    }
                })
                .collect(),
        )
        .unwrap();
        let pix: Vec<TrackedPixel> = (0..12)
            .map(|i| TrackedPixel {
                id: i,
                u: 15.0 + 6.0 * (i % 4) as f64,
                v: 15.0 + 20.0 * (i / 4) as f64,
            })
            .collect();
        let targets: Vec<_> = pix
            .iter()
            .map(|p| k.back_project(p.u, p.v, 0.5).unwrap())
            .collect();
        let ids: Vec<u64> = (0..12).collect();
        let mut book = FeatureBook::new(&ids, &targets, Some(0.005), 2.0);
        let mut tracked = pix.clone();
        tracked.retain(|t| t.id != 3); // lost by the tracker
        tracked[0].u = 5.0; // moved into the depth hole (id 0)
        tracked[0].v = 5.0;
        tracked[1].u = 99.5; // left the image (id 1)
        let f = book.frame(&k, &depth, &tracked).unwrap();
        assert_eq!(book.drops.lost, 1);
        assert_eq!(book.drops.depth, 1);
        assert_eq!(book.drops.outside, 1);
        assert_eq!(f.set.len(), 9);
        for (id, s) in f.set.ids.iter().zip(&f.set.current) {
            assert!((s - book.target(*id).unwrap()).norm() < 1e-12);
        }
    }

    /// A 100×100 camera looking at a fronto-parallel plane at 0.5 m: one pixel is 1 mm there.
    fn plane_setup() -> (Intrinsics, DepthImage, Vec<TrackedPixel>, Vec<Vector3<f64>>) {
        let k = Intrinsics::new(500.0, 500.0, 50.0, 50.0, 100, 100).unwrap();
        let depth = DepthImage::new(100, 100, vec![0.5; 10000]).unwrap();
        let pix: Vec<TrackedPixel> = (0..12)
            .map(|i| TrackedPixel {
                id: i,
                u: 20.0 + 15.0 * (i % 4) as f64,
                v: 20.0 + 25.0 * (i / 4) as f64,
            })
            .collect();
        let targets = pix
            .iter()
            .map(|p| k.back_project(p.u, p.v, 0.5).unwrap())
            .collect();
        (k, depth, pix, targets)
    }

    #[test]
    fn a_drifting_track_is_dropped_as_inconsistent_once_past_the_threshold() {
        let (k, depth, pix, targets) = plane_setup();
        let ids: Vec<u64> = (0..12).collect();
        let mut book = FeatureBook::new(&ids, &targets, Some(0.005), 2.0);
        book.set_offsets(&ids, &targets, &crate::geometry::Rigid::identity());
        // Id 5 drifts 1 px (1 mm) per frame while the others stay put.
        let mut dropped_at = None;
        for frame in 1..=10 {
            let mut tracked = pix.clone();
            tracked[5].u += frame as f64;
            let f = book.frame(&k, &depth, &tracked).unwrap();
            if f.dropped.contains(&5) {
                dropped_at = Some(frame);
                break;
            }
            assert!(f.set.ids.contains(&5), "frame {frame}");
        }
        // Kept while its drift is within 5 mm, dropped once it is clearly beyond.
        let at = dropped_at.expect("the drifting track was never dropped");
        assert!((5..=7).contains(&at), "dropped at {at} mm of drift");
        assert_eq!(book.drops.inconsistent, 1);
        assert_eq!(book.len(), 11);
        assert!(book.target(5).is_none());
    }

    #[test]
    fn a_constant_matching_offset_is_not_drift() {
        let (k, depth, pix, targets) = plane_setup();
        let ids: Vec<u64> = (0..12).collect();
        // Id 7 was matched 8 px (8 mm) off and keeps that offset: matching error, not drift.
        let mut tracked = pix.clone();
        tracked[7].u += 8.0;
        let initial: Vec<_> = tracked
            .iter()
            .map(|p| k.back_project(p.u, p.v, 0.5).unwrap())
            .collect();
        let mut with = FeatureBook::new(&ids, &targets, Some(0.005), 2.0);
        with.set_offsets(&ids, &initial, &crate::geometry::Rigid::identity());
        let mut without = FeatureBook::new(&ids, &targets, Some(0.005), 2.0);
        for _ in 0..3 {
            let f = with.frame(&k, &depth, &tracked).unwrap();
            assert_eq!(f.set.len(), 12);
        }
        assert_eq!(with.drops.inconsistent, 0);
        let f = without.frame(&k, &depth, &tracked).unwrap();
        assert_eq!(f.dropped, vec![7]);
        assert_eq!(without.drops.inconsistent, 1);
    }
}
