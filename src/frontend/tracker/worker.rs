//! Matching below the tracker: the 3D pairs of one image matched to the target's references
//! ([`match_pairs`]), and the background thread that runs it for live use ([`Worker`]). The
//! tracker ([`super::VisualTracker`], and its re-acquisition in [`super::reacquire`]) uses
//! these; nothing here uses the tracker.

use super::super::FrontendError;
use crate::camera::Intrinsics;
use crate::depth_image::DepthImage;
use crate::vision::{GreyImage, KeypointMatcher, Match};
use nalgebra::Vector3;
use std::collections::BTreeSet;
use std::sync::mpsc;

/// Matched 3D pairs: current and target points, current and target pixels, reference index.
#[derive(Default)]
pub(super) struct Pairs {
    pub(super) cur: Vec<Vector3<f64>>,
    pub(super) tgt: Vec<Vector3<f64>>,
    pub(super) px: Vec<((f64, f64), (f64, f64))>,
    pub(super) train: Vec<u32>,
}

/// Match `grey`/`depth` to the target reference of `matcher`: the 3D pairs whose KLT windows
/// have valid depth at both ends, skipping reference keypoints in `used` and detecting only
/// where `mask` allows. Returns the number of matches and the pairs.
#[allow(clippy::too_many_arguments)]
pub(super) fn match_pairs(
    matchers: &mut [(KeypointMatcher, u32)],
    k: &Intrinsics,
    half: i32,
    depth_t: &DepthImage,
    grey: &[u8],
    depth: &DepthImage,
    mask: &[u8],
    used: &BTreeSet<u32>,
) -> Result<(usize, Pairs), FrontendError> {
    // Every detector against its own reference; reference indices in the merged numbering.
    let img = GreyImage::packed(grey, k.width, k.height)?;
    let mut matches: Vec<Match> = Vec::new();
    for (m, off) in matchers.iter_mut() {
        matches.extend(
            m.match_image_masked(&img, Some(mask))?
                .into_iter()
                .map(|x| Match {
                    train_index: x.train_index + *off,
                    ..x
                }),
        );
    }
    let mut out = Pairs::default();
    let mut seen_train = BTreeSet::new();
    let r = half as u32;
    for m in &matches {
        if used.contains(&m.train_index) || !seen_train.insert(m.train_index) {
            continue; // one query per reference keypoint
        }
        // Both ends must sit inside one surface over the KLT window (see DepthImage::window_ok).
        if !(depth.window_ok(m.query_u, m.query_v, r, k)
            && depth_t.window_ok(m.train_u, m.train_v, r, k))
        {
            continue;
        }
        let c = depth
            .lookup(m.query_u, m.query_v)
            .ok()
            .and_then(|z| k.back_project(m.query_u, m.query_v, z).ok());
        let t = depth_t
            .lookup(m.train_u, m.train_v)
            .ok()
            .and_then(|z| k.back_project(m.train_u, m.train_v, z).ok());
        if let (Some(c), Some(t)) = (c, t) {
            out.cur.push(c);
            out.tgt.push(t);
            out.px
                .push(((m.query_u, m.query_v), (m.train_u, m.train_v)));
            out.train.push(m.train_index);
        }
    }
    Ok((matches.len(), out))
}

/// A re-acquisition handed to the background worker: a snapshot of the frame.
pub(super) struct Job {
    pub(super) frame_no: u64,
    pub(super) grey: Vec<u8>,
    pub(super) depth: DepthImage,
    pub(super) mask: Vec<u8>,
    pub(super) used: BTreeSet<u32>,
}

/// The worker's answer: the pairs at the snapshot's pixels.
pub(super) struct Done {
    pub(super) frame_no: u64,
    pub(super) grey: Vec<u8>,
    pub(super) pairs: Result<Pairs, String>,
}

/// The background re-acquisition thread: its own `vpKeyPoint` reference of the target, fed one
/// snapshot at a time. Dropping it closes the queue and joins the thread.
pub(super) struct Worker {
    pub(super) jobs: Option<mpsc::Sender<Job>>,
    pub(super) done: mpsc::Receiver<Done>,
    pub(super) busy: bool,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Worker {
    pub(super) fn spawn(
        mut matchers: Vec<(KeypointMatcher, u32)>,
        k: Intrinsics,
        half: i32,
        depth_t: DepthImage,
    ) -> Result<Self, FrontendError> {
        let (jobs, jobs_rx) = mpsc::channel::<Job>();
        let (done_tx, done) = mpsc::channel::<Done>();
        let thread = std::thread::Builder::new()
            .name("vs3d-reacquire".into())
            .spawn(move || {
                while let Ok(job) = jobs_rx.recv() {
                    let pairs = match_pairs(
                        &mut matchers,
                        &k,
                        half,
                        &depth_t,
                        &job.grey,
                        &job.depth,
                        &job.mask,
                        &job.used,
                    )
                    .map(|(_, p)| p)
                    .map_err(|e| e.to_string());
                    let answer = Done {
                        frame_no: job.frame_no,
                        grey: job.grey,
                        pairs,
                    };
                    if done_tx.send(answer).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| {
                FrontendError::Invalid(format!("cannot start the re-acquisition thread: {e}"))
            })?;
        Ok(Worker {
            jobs: Some(jobs),
            done,
            busy: false,
            thread: Some(thread),
        })
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.jobs.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Pairs {
    pub(super) fn extend(&mut self, o: &Pairs) {
        self.cur.extend_from_slice(&o.cur);
        self.tgt.extend_from_slice(&o.tgt);
        self.px.extend_from_slice(&o.px);
        self.train.extend_from_slice(&o.train);
    }
}
