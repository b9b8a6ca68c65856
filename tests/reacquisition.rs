#![cfg(feature = "vision")]
//! The front end's re-acquisition through the library API, on ViSP's real castel frames:
//! new ids are fresh (greater than every id before, never reused), each re-acquired feature is
//! consistent with the tracked set's motion, and two runs over the same frames give the same
//! ids at the same pixels (simulation and replay must be deterministic for `regress`).

use vs3d::dataset::Sequence;
use vs3d::frontend::tracker::{ReacquireConfig, TrackState, TrackingConfig, VisualTracker};
use vs3d::vision::{KltParams, MatcherConfig};

const CASTEL: &str = "/usr/share/visp-images-data/ViSP-images/mbt-depth/castel";

fn config(reacquire: Option<ReacquireConfig>) -> TrackingConfig {
    TrackingConfig {
        klt: KltParams {
            window_size: 15,
            pyramid_levels: 3,
            ..KltParams::default()
        },
        fb_gate_px: Some(1.0),
        ransac_threshold: 0.005,
        consistency: Some(0.005),
        border_px: 8.0,
        reacquire,
        anchor_every: 1,
    }
}

/// The front end's duplicate radius (`reacquire::DUPLICATE_PX`).
const DUPLICATE_PX: f64 = 1.0;

/// The features a step added are distinct places: no two within a pixel of each other (session 7 saw ids 78/79 and 89/90 added at identical pixels after a background merge:
/// the book dropped one of each on that frame, but the step reported both as added).
fn assert_distinct(what: &str, added: &[(u64, (f64, f64))]) {
    for (i, (a, (au, av))) in added.iter().enumerate() {
        for (b, (bu, bv)) in &added[i + 1..] {
            assert!(
                (au - bu).abs() > DUPLICATE_PX || (av - bv).abs() > DUPLICATE_PX,
                "{what}: ids {a} and {b} added at ({au:.2}, {av:.2}) and ({bu:.2}, {bv:.2})"
            );
        }
    }
}

/// Per frame: state, and the (id, u, v) of the features in the law.
type Trace = Vec<(TrackState, Vec<(u64, f64, f64)>, Vec<u64>)>;

fn run(reacquire: Option<ReacquireConfig>) -> (Trace, usize) {
    let seq = Sequence::open(std::path::Path::new(CASTEL), None)
        .expect("ViSP's castel sequence is missing: install visp-images-data (scripts/setup does)");
    let k = seq.colour;
    let target = seq.load(seq.frames.last().unwrap(), "target").unwrap();
    let mut fe = VisualTracker::new(
        &config(reacquire),
        &k,
        &MatcherConfig::sift(),
        &target.grey,
        &target.depth,
    )
    .unwrap();
    let first = seq.load(&seq.frames[0], "frame 0").unwrap();
    let matched = fe.start(&first.grey, &first.depth).unwrap();
    let mut trace = Vec::new();
    for (i, meta) in seq.frames.iter().enumerate() {
        let f = if i == 0 {
            first.clone()
        } else {
            seq.load(meta, "frame").unwrap()
        };
        let st = fe.step(&f.grey, &f.depth).unwrap();
        assert_distinct(&format!("frame {i}"), &st.added);
        let fr = st.frame.expect("castel never holds");
        for (id, _) in &st.added {
            assert!(
                fr.set.ids.contains(id) || fr.dropped.contains(id),
                "frame {i}: added id {id} neither in the law's set nor dropped"
            );
        }
        let feats = fr
            .set
            .ids
            .iter()
            .zip(&fr.pixels)
            .map(|(id, (u, v))| (*id, *u, *v))
            .collect();
        trace.push((
            st.state,
            feats,
            st.added.iter().map(|(id, _)| *id).collect(),
        ));
        // Every feature in the law is within the consistency threshold of the set's motion:
        // every castel frame has its rigid fit (a frame without one would skip the check).
        let r = fr
            .rigid
            .as_ref()
            .unwrap_or_else(|| panic!("frame {i}: no rigid fit of the tracked set"));
        assert!(
            r.rms_residual < 3e-3,
            "frame {i}: rigid RMS {}",
            r.rms_residual
        );
    }
    (trace, matched.ids.len())
}

#[test]
fn reacquired_ids_are_fresh_and_runs_are_deterministic() {
    let every = Some(ReacquireConfig {
        every: 4,
        ..ReacquireConfig::default()
    });
    let (a, n0) = run(every);
    let mut seen: std::collections::BTreeSet<u64> = (0..n0 as u64).collect();
    let mut max_id = n0 as u64 - 1;
    let mut added_total = 0;
    for (i, (state, feats, added)) in a.iter().enumerate() {
        for id in added {
            assert!(
                *id > max_id,
                "frame {i}: id {id} is not fresh (max so far {max_id})"
            );
            assert!(seen.insert(*id), "frame {i}: id {id} reused");
            max_id = *id;
        }
        added_total += added.len();
        assert_eq!(
            *state == TrackState::Reacquired,
            !added.is_empty(),
            "frame {i}"
        );
        // Ids in the law are unique and known.
        let ids: std::collections::BTreeSet<u64> = feats.iter().map(|f| f.0).collect();
        assert_eq!(ids.len(), feats.len(), "frame {i}: duplicate ids");
        assert!(ids.iter().all(|id| seen.contains(id)), "frame {i}");
    }
    assert!(
        added_total >= 20,
        "only {added_total} features re-acquired over castel"
    );
    let last = a.last().unwrap().1.len();
    assert!(
        last > n0,
        "{last} features at the end, {n0} matched at first"
    );
    // Same inputs, same outputs, bit for bit.
    let (b, _) = run(every);
    assert_eq!(a.len(), b.len());
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(x.0, y.0, "frame {i}");
        assert_eq!(x.2, y.2, "frame {i}");
        assert_eq!(x.1.len(), y.1.len(), "frame {i}");
        for (p, q) in x.1.iter().zip(&y.1) {
            assert!(
                p.0 == q.0 && p.1.to_bits() == q.1.to_bits() && p.2.to_bits() == q.2.to_bits(),
                "frame {i}: {p:?} vs {q:?}"
            );
        }
    }
    // Without re-acquisition nothing is ever added.
    let (c, _) = run(None);
    assert!(c
        .iter()
        .all(|(s, _, added)| *s == TrackState::Tracking && added.is_empty()));
}

/// Background re-acquisition (live use): the frame that starts a re-acquisition returns without
/// its result; the result is merged on a later frame, tracked there from the snapshot, with
/// fresh ids and consistent with the set's motion.
#[test]
fn background_reacquisition_merges_on_a_later_frame() {
    let seq = Sequence::open(std::path::Path::new(CASTEL), None).unwrap();
    let k = seq.colour;
    let target = seq.load(seq.frames.last().unwrap(), "target").unwrap();
    let cfg = config(Some(ReacquireConfig {
        every: 6,
        background: true,
        ..ReacquireConfig::default()
    }));
    let mut fe = VisualTracker::new(
        &cfg,
        &k,
        &MatcherConfig::sift(),
        &target.grey,
        &target.depth,
    )
    .unwrap();
    let first = seq.load(&seq.frames[0], "frame 0").unwrap();
    let n0 = fe.start(&first.grey, &first.depth).unwrap().ids.len() as u64;
    let frames: Vec<_> = seq
        .frames
        .iter()
        .map(|m| seq.load(m, "frame").unwrap())
        .collect();
    // Each launch and the merge of its own result: one job is in flight at a time, so a merge
    // belongs to the latest launch before it, and a launch comes only after the previous
    // job's result came back (merged, possibly with nothing added).
    let mut launches: Vec<usize> = Vec::new();
    let mut merged_after: Vec<usize> = Vec::new();
    let mut merged_launch: Option<usize> = None;
    let mut max_id = n0 - 1;
    // The frames once, then the last frame again until two launches have each merged
    // (bounded: a slow machine may not have finished a job within 30 frames).
    let order = (0..frames.len()).chain(std::iter::repeat_n(frames.len() - 1, 800));
    for (step, i) in order.enumerate() {
        let st = fe.step(&frames[i].grey, &frames[i].depth).unwrap();
        let fr = st.frame.as_ref().expect("castel never holds");
        if st.attempted {
            assert!(
                st.added.is_empty(),
                "step {step}: the result came back on its own frame"
            );
            launches.push(step);
        }
        if !st.added.is_empty() {
            let at = *launches.last().expect("a merge before any launch");
            assert!(step > at, "merged on step {step}, launched on {at}");
            assert_ne!(
                merged_launch,
                Some(at),
                "step {step}: a second merge for the launch of step {at}"
            );
            merged_launch = Some(at);
            merged_after.push(step - at);
            assert_distinct(&format!("step {step}"), &st.added);
            for (id, _) in &st.added {
                assert!(*id > max_id, "id {id} not fresh");
                max_id = *id;
                // In the law's set, or dropped by the book on this very frame (and then said
                // so): never silently lost.
                assert!(
                    fr.set.ids.contains(id) || fr.dropped.contains(id),
                    "step {step}: added id {id} neither in the law's set nor dropped"
                );
            }
            assert!(fr.rigid.unwrap().rms_residual < 3e-3);
        }
        if step >= frames.len() && merged_after.len() >= 2 {
            break;
        }
        if step < frames.len() {
            continue;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    println!(
        "background: launched on steps {launches:?}; merged {} results, {:?} steps after their launch; {:?}",
        merged_after.len(),
        merged_after,
        fe.stats
    );
    assert!(
        launches.len() >= 2,
        "fewer than two background re-acquisitions were started: {launches:?}"
    );
    assert!(
        merged_after.len() >= 2,
        "fewer than two background results were merged: {merged_after:?}"
    );
    assert_eq!(fe.stats.attempts, launches.len(), "{:?}", fe.stats);
    assert!(
        fe.stats.added > 0 && fe.stats.successes >= 2,
        "{:?}",
        fe.stats
    );
}
