#![cfg(feature = "vision")]
//! Keypoint matching (`vpKeyPoint`) and KLT tracking (`vpKltOpencv`) through the bridge, checked
//! against the known geometry of rendered views.

mod common;

use common::*;
use nalgebra::Vector3;

use vs3d::vision::{
    GreyImage, Keypoint, KeypointMatcher, KltParams, KltTracker, MatcherConfig, VisionError,
};

/// Match `config` between the reference and a moved view; count matches consistent with the
/// known geometry (transfer through the reference depth, within 3 px).
fn geometric_inliers(config: &MatcherConfig) -> (usize, usize) {
    let Views {
        scene,
        k,
        ref_pose,
        reference,
    } = table_top_reference();
    let (cur_pose, current) = render_moved(
        &scene,
        &k,
        &ref_pose,
        Vector3::new(0.2, -0.3, 1.0),
        6f64.to_radians(),
        Vector3::new(0.03, -0.02, 0.04),
    );
    let mut m = KeypointMatcher::new(config).expect("vpKeyPoint");
    let n_ref = m
        .build_reference(&reference.grey_image().expect("img"))
        .expect("reference");
    assert!(
        n_ref > 50,
        "{}: only {n_ref} reference keypoints",
        config.detector
    );
    assert!(
        n_ref as usize <= config.max_features as usize,
        "{}: {n_ref} > max_features",
        config.detector
    );
    assert_eq!(m.reference_keypoints().expect("kps").len(), n_ref as usize);
    let matches = m
        .match_image(&current.grey_image().expect("img"))
        .expect("match");
    let inliers = matches
        .iter()
        .filter(|mt| {
            transfer(&k, &reference, &ref_pose, &cur_pose, mt.train_u, mt.train_v).is_some_and(
                |(u, v)| ((u - mt.query_u).powi(2) + (v - mt.query_v).powi(2)).sqrt() < 3.0,
            )
        })
        .count();
    (matches.len(), inliers)
}

#[test]
fn orb_matches_a_moved_view() {
    let (n, inl) = geometric_inliers(&MatcherConfig::orb());
    eprintln!("ORB: {n} matches, {inl} geometric inliers");
    assert!(inl >= 20, "ORB: {inl} inliers among {n} matches");
}

#[test]
fn fast_sift_akaze_match_a_moved_view() {
    for cfg in [
        MatcherConfig::fast_orb(),
        MatcherConfig::sift(),
        MatcherConfig::akaze(),
    ] {
        let (n, inl) = geometric_inliers(&cfg);
        eprintln!(
            "{}/{}: {n} matches, {inl} geometric inliers",
            cfg.detector, cfg.extractor
        );
        assert!(
            inl >= 20,
            "{}: {inl} inliers among {n} matches",
            cfg.detector
        );
    }
}

/// `cv::KeyPointsFilter::retainBest` keeps ties and SIFT returns one keypoint per orientation:
/// `max_features` must still be a strict cap, for every detector.
#[test]
fn matcher_max_features_is_a_strict_cap_for_sift_ties() {
    let Views { reference, .. } = table_top_reference();
    for cfg in [
        MatcherConfig::orb(),
        MatcherConfig::fast_orb(),
        MatcherConfig::sift(),
        MatcherConfig::akaze(),
    ] {
        for cap in [100u32, 1000] {
            let mut m = KeypointMatcher::new(&MatcherConfig {
                max_features: cap,
                ..cfg.clone()
            })
            .expect("matcher");
            let n = m
                .build_reference(&reference.grey_image().expect("img"))
                .expect("reference");
            assert!(
                n <= cap && n as f64 >= 0.8 * cap as f64,
                "{} with cap {cap}: {n} keypoints",
                cfg.detector
            );
        }
    }
}

#[test]
fn matcher_rejects_bad_configs_and_images() {
    let bad = MatcherConfig {
        detector: "NOPE".into(),
        ..MatcherConfig::orb()
    };
    match KeypointMatcher::new(&bad) {
        Err(VisionError::Cpp(msg)) => eprintln!("unknown detector: {msg}"),
        Err(e) => panic!("expected a C++ error, got {e}"),
        Ok(_) => panic!("unknown detector accepted"),
    }
    assert!(matches!(
        KeypointMatcher::new(&MatcherConfig {
            ratio: 1.5,
            ..MatcherConfig::orb()
        }),
        Err(VisionError::InvalidArgument(_))
    ));
    let mut m = KeypointMatcher::new(&MatcherConfig::orb()).expect("orb");
    let img = vec![0u8; 100];
    assert!(matches!(
        GreyImage::new(&img, 10, 10, 9),
        Err(VisionError::InvalidImage(_))
    ));
    assert!(matches!(
        GreyImage::new(&img, 10, 11, 10),
        Err(VisionError::InvalidImage(_))
    ));
    // Matching before a reference exists is an error, not a crash.
    let g = GreyImage::packed(&img, 10, 10).expect("img");
    assert!(matches!(m.match_image(&g), Err(VisionError::Cpp(_))));
}

#[test]
fn klt_tracks_a_small_motion_with_stable_ids() {
    let Views {
        scene,
        k,
        ref_pose,
        reference,
    } = table_top_reference();
    let params = KltParams {
        max_features: 300,
        min_distance: 8.0,
        ..KltParams::default()
    };
    let mut klt = KltTracker::new(&params).expect("vpKltOpencv");
    assert_eq!(klt.params().expect("params").max_features, 300);
    let start = klt
        .init_detect(&reference.grey_image().expect("img"))
        .expect("init");
    assert!(start.len() > 100, "only {} KLT features", start.len());

    // Three small steps (≈ 4 mm and 0.4° each).
    let mut pose = ref_pose;
    let mut frames = vec![(ref_pose, reference)];
    for _ in 0..3 {
        let (next, f) = render_moved(
            &scene,
            &k,
            &pose,
            Vector3::new(0.1, 0.3, 1.0),
            0.4f64.to_radians(),
            Vector3::new(0.004, -0.002, 0.003),
        );
        pose = next;
        frames.push((pose, f));
    }
    let mut previous: Vec<Keypoint> = start.clone();
    for w in 1..frames.len() {
        let (p0, f0) = (&frames[w - 1].0, &frames[w - 1].1);
        let (p1, f1) = (&frames[w].0, &frames[w].1);
        let tracked = klt.track(&f1.grey_image().expect("img")).expect("track");
        assert!(
            tracked.len() as f64 > 0.8 * previous.len() as f64,
            "lost too many: {} -> {}",
            previous.len(),
            tracked.len()
        );
        // Ids are a subset of the previous ones, and positions follow the geometry.
        let (mut good, mut total) = (0, 0);
        for t in &tracked {
            let Some(prev) = previous.iter().find(|p| p.id == t.id) else {
                panic!("new id {} appeared", t.id)
            };
            if let Some((u, v)) = transfer(&k, f0, p0, p1, prev.u, prev.v) {
                total += 1;
                if ((u - t.u).powi(2) + (v - t.v).powi(2)).sqrt() < 1.0 {
                    good += 1;
                }
            }
        }
        assert!(
            good as f64 > 0.85 * total as f64,
            "frame {w}: only {good}/{total} tracks within 1 px"
        );
        previous = tracked;
    }

    // Backward tracking of the last step returns close to where the points were.
    let back = klt.track_backward(&previous).expect("backward");
    assert_eq!(back.len(), previous.len());
    let ok = back.iter().filter(|b| b.ok).count();
    assert!(ok as f64 > 0.9 * back.len() as f64);
}

#[test]
fn klt_forward_backward_gate_and_seeded_points() {
    let Views {
        scene,
        k,
        ref_pose,
        reference,
    } = table_top_reference();
    let mut klt = KltTracker::new(&KltParams::default()).expect("vpKltOpencv");
    // Seed with our own ids (e.g. those of matched keypoints).
    let mut m = KeypointMatcher::new(&MatcherConfig::orb()).expect("orb");
    m.build_reference(&reference.grey_image().expect("img"))
        .expect("ref");
    let seeds: Vec<Keypoint> = m
        .reference_keypoints()
        .expect("kps")
        .into_iter()
        .map(|p| Keypoint {
            id: 1000 + p.id,
            ..p
        })
        .collect();
    klt.init_with_points(&reference.grey_image().expect("img"), &seeds)
        .expect("init");
    assert!(
        matches!(
            klt.add_points(&seeds[..1]),
            Err(VisionError::InvalidArgument(_))
        ),
        "duplicate id accepted"
    );
    let (_, f) = render_moved(
        &scene,
        &k,
        &ref_pose,
        Vector3::z(),
        0.5f64.to_radians(),
        Vector3::new(0.003, 0.0, 0.0),
    );
    let kept = klt
        .track_forward_backward(&f.grey_image().expect("img"), 0.5)
        .expect("fb");
    assert!(
        kept.len() as f64 > 0.5 * seeds.len() as f64,
        "fb gate kept {}/{}",
        kept.len(),
        seeds.len()
    );
    assert!(kept
        .iter()
        .all(|p| p.id >= 1000 && seeds.iter().any(|s| s.id == p.id)));
    assert_eq!(klt.features().expect("features"), kept);
    // Wrong image size is refused on the Rust side.
    let small = vec![0u8; 320 * 240];
    assert!(matches!(
        klt.track(&GreyImage::packed(&small, 320, 240).expect("img")),
        Err(VisionError::InvalidImage(_))
    ));
}

/// The KLT settings of the comparisons with the full calls below (15 px window, up to 200
/// corners 10 px apart) and the corners they detect on `img` (more than 100).
fn klt_corners(img: &GreyImage<'_>) -> (KltParams, Vec<Keypoint>) {
    let params = KltParams {
        window_size: 15,
        max_features: 200,
        min_distance: 10.0,
        ..KltParams::default()
    };
    let mut probe = KltTracker::new(&params).expect("klt");
    let start: Vec<Keypoint> = probe.init_detect(img).expect("detect");
    assert!(start.len() > 100, "only {} corners", start.len());
    (params, start)
}

/// vs3d's KLT builds one pyramid per image and shares it between the forward pass, the backward
/// pass and the next frame; `vpKltOpencv::track` rebuilds both pyramids on every call. The tracks
/// must be bit-identical to a plain `vpKltOpencv` (the C++ loop of the benchmarks) over a
/// sequence, including after `set_points` (which keeps the image and its pyramid) and with the
/// forward–backward pass run in between (which must not disturb the forward tracks).
#[test]
fn shared_pyramid_klt_is_bit_identical_to_plain_vpkltopencv() {
    use vs3d::depth_image::{DEPTH_EDGE_ABS, DEPTH_EDGE_REL, MAX_DEPTH, MIN_DEPTH};
    use vs3d::vision::bench::{BenchDepthRule, BenchReference};
    let Views {
        scene,
        k,
        ref_pose,
        reference,
    } = table_top_reference();
    let (params, start) = klt_corners(&reference.grey_image().expect("img"));
    let rule = BenchDepthRule {
        min_depth: MIN_DEPTH,
        max_depth: MAX_DEPTH,
        edge_abs: DEPTH_EDGE_ABS,
        edge_rel: DEPTH_EDGE_REL,
    };
    let targets: Vec<Vector3<f64>> = vec![Vector3::new(0.0, 0.0, 0.5); start.len()];
    let mut plain = BenchReference::new(&params, &k, rule, 0.5).expect("bench reference");
    plain
        .init(&reference.grey_image().expect("img"), &start, &targets)
        .expect("init");
    let mut ours = KltTracker::new(&params).expect("klt");
    ours.init_with_points(&reference.grey_image().expect("img"), &start)
        .expect("init");
    let mut pose = ref_pose;
    for frame in 1..=8 {
        let (next, f) = render_moved(
            &scene,
            &k,
            &pose,
            Vector3::new(0.2, 0.3, 1.0),
            0.6f64.to_radians(),
            Vector3::new(0.004, -0.003, 0.002),
        );
        pose = next;
        let img = f.grey_image().expect("img");
        let got = ours.track(&img).expect("track");
        plain.step(&img, &f.depth).expect("plain step");
        let want = plain.features().expect("features");
        assert!(
            want.len() > 50,
            "frame {frame}: plain KLT kept {}",
            want.len()
        );
        assert_eq!(got.len(), want.len(), "frame {frame}: point counts differ");
        for (a, b) in got.iter().zip(&want) {
            assert_eq!(a.id, b.id, "frame {frame}: ids differ");
            assert_eq!(
                (a.u.to_bits(), a.v.to_bits()),
                (b.u.to_bits(), b.v.to_bits()),
                "frame {frame}, id {}: ({}, {}) vs ({}, {})",
                a.id,
                a.u,
                a.v,
                b.u,
                b.v
            );
        }
        // A backward pass on the shared pyramids between frames changes nothing forward.
        let back = ours.track_backward(&got).expect("backward");
        assert!(back.iter().filter(|b| b.ok).count() as f64 > 0.9 * got.len() as f64);
        if frame == 4 {
            // Replacing the points in place (keeping the pyramid) = re-initialising on the same
            // image: do both, on the two trackers, with the same subset.
            let subset: Vec<Keypoint> = got.iter().step_by(2).copied().collect();
            ours.set_points(&subset).expect("set_points");
            let sub_targets = vec![Vector3::new(0.0, 0.0, 0.5); subset.len()];
            let renumbered: Vec<Keypoint> = subset
                .iter()
                .enumerate()
                .map(|(i, p)| Keypoint { id: i as i64, ..*p })
                .collect();
            ours.set_points(&renumbered).expect("set_points");
            plain
                .init(&img, &renumbered, &sub_targets)
                .expect("re-init");
        }
    }
}

/// The front end's KLT calls: the forward–backward gate on a subset after a forward `track`
/// (`drop_backward_failures`) drops exactly the points of that subset that
/// `track_forward_backward` drops, and no other; and a search seeded with each point's true
/// position in the next image (`set_points_with_guess`) ends where the unseeded search does.
/// How many of `got` end within `tol` px of the point with the same id in `reference` (every
/// id of `got` must be there).
fn near_count(got: &[Keypoint], reference: &[Keypoint], tol: f64) -> usize {
    got.iter()
        .filter(|p| {
            let q = reference.iter().find(|q| q.id == p.id).expect("same ids");
            (p.u - q.u).hypot(p.v - q.v) < tol
        })
        .count()
}

#[test]
fn backward_gate_on_a_subset_and_seeded_search_agree_with_the_full_calls() {
    let Views {
        scene,
        k,
        ref_pose,
        reference,
    } = table_top_reference();
    let img0 = reference.grey_image().expect("img");
    let (params, start) = klt_corners(&img0);
    let (_, f1) = render_moved(
        &scene,
        &k,
        &ref_pose,
        Vector3::new(0.2, 0.3, 1.0),
        1.5f64.to_radians(),
        Vector3::new(0.01, -0.008, 0.005),
    );
    let img1 = f1.grey_image().expect("img");
    // A tight gate so that some points fail it.
    let gate = 0.02;
    let mut full = KltTracker::new(&params).expect("klt");
    full.init_with_points(&img0, &start).expect("init");
    let kept: std::collections::BTreeSet<i64> = full
        .track_forward_backward(&img1, gate)
        .expect("fb")
        .iter()
        .map(|p| p.id)
        .collect();
    let mut ours = KltTracker::new(&params).expect("klt");
    ours.init_with_points(&img0, &start).expect("init");
    let fwd = ours.track(&img1).expect("track");
    let subset: Vec<i64> = fwd.iter().map(|p| p.id).filter(|id| id % 2 == 0).collect();
    let dropped = ours
        .drop_backward_failures(&subset, gate)
        .expect("subset gate");
    let want: Vec<i64> = subset
        .iter()
        .copied()
        .filter(|id| !kept.contains(id))
        .collect();
    assert!(!want.is_empty(), "the gate of {gate} px dropped no even id");
    assert!(want.len() < subset.len(), "the gate dropped every even id");
    let mut got = dropped.clone();
    got.sort();
    assert_eq!(got, want, "dropped ids");
    let left: Vec<i64> = ours
        .features()
        .expect("features")
        .iter()
        .map(|p| p.id)
        .collect();
    let expect_left: Vec<i64> = fwd
        .iter()
        .map(|p| p.id)
        .filter(|id| !dropped.contains(id))
        .collect();
    assert_eq!(left, expect_left, "only the dropped ids leave the tracker");
    // After set_points the lists of the forward pass are gone: the gate refuses.
    ours.set_points(&fwd).expect("set_points");
    assert!(ours.drop_backward_failures(&subset, gate).is_err());

    // Seeded search: the guess is where the unseeded search ends.
    let mut plain = KltTracker::new(&params).expect("klt");
    plain.init_with_points(&img0, &start).expect("init");
    let unseeded = plain.track(&img1).expect("track");
    let mut seeded = KltTracker::new(&params).expect("klt");
    seeded.init_with_points(&img0, &start).expect("init");
    let pts: Vec<Keypoint> = start
        .iter()
        .filter(|p| unseeded.iter().any(|q| q.id == p.id))
        .copied()
        .collect();
    seeded
        .set_points_with_guess(&pts, &unseeded, None)
        .expect("guess");
    let got = seeded.track(&img1).expect("seeded track");
    assert!(got.len() as f64 > 0.95 * unseeded.len() as f64);
    let within = near_count(&got, &unseeded, 0.05);
    assert!(
        within as f64 > 0.95 * got.len() as f64,
        "{within} of {} seeded tracks end within 0.05 px of the unseeded ones",
        got.len()
    );
    // Mismatched guesses and negative levels are refused.
    assert!(seeded.set_points_with_guess(&pts, &pts[1..], None).is_err());
    assert!(seeded
        .set_points_with_guess(&pts, &unseeded, Some(-1))
        .is_err());

    // A point searched over the finest levels only (here level 0 alone) from a good guess
    // ends where the full unseeded search does.
    let mut fine = KltTracker::new(&params).expect("klt");
    fine.init_with_points(&img0, &start).expect("init");
    fine.set_points_with_guess(&pts, &unseeded, Some(0))
        .expect("guess");
    let got = fine.track(&img1).expect("fine-level track");
    let close = near_count(&got, &unseeded, 0.05);
    assert!(
        close as f64 > 0.95 * unseeded.len() as f64,
        "{close} of {} fine-level tracks end within 0.05 px of the full search",
        unseeded.len()
    );

    // From a guess 25 px off, level 0 alone cannot find the points; `retrack` searches them
    // again over all levels from the same guesses, and then they are exactly where a track
    // over all levels from those guesses ends (the same LK call).
    let far: Vec<Keypoint> = unseeded
        .iter()
        .map(|q| Keypoint {
            u: q.u + 25.0,
            v: q.v - 25.0,
            ..*q
        })
        .collect();
    let mut lost = KltTracker::new(&params).expect("klt");
    lost.init_with_points(&img0, &start).expect("init");
    lost.set_points_with_guess(&pts, &far, Some(0))
        .expect("guess");
    let off = lost.track(&img1).expect("track from far guesses");
    let wrong: Vec<i64> = off
        .iter()
        .filter(|p| {
            unseeded
                .iter()
                .find(|q| q.id == p.id)
                .is_none_or(|q| (p.u - q.u).hypot(p.v - q.v) > 1.0)
        })
        .map(|p| p.id)
        .collect();
    assert!(
        wrong.len() as f64 > 0.5 * off.len() as f64,
        "only {} of {} tracks went wrong from guesses 25 px off",
        wrong.len(),
        off.len()
    );
    let mut full = KltTracker::new(&params).expect("klt");
    full.init_with_points(&img0, &start).expect("init");
    full.set_points_with_guess(&pts, &far, None).expect("guess");
    let all_levels = full.track(&img1).expect("track over all levels");
    let again = lost.retrack(&wrong).expect("retrack");
    for p in &again {
        let q = all_levels.iter().find(|q| q.id == p.id).expect("same ids");
        assert_eq!(
            (p.u, p.v),
            (q.u, q.v),
            "id {}: retrack ends where the track over all levels does",
            p.id
        );
    }
    let right = near_count(&again, &unseeded, 0.05);
    assert!(
        right as f64 > 0.9 * again.len() as f64,
        "{right} of {} retracked points found again",
        again.len()
    );
    let now = lost.features().expect("features");
    for p in now.iter().filter(|p| wrong.contains(&p.id)) {
        assert!(again
            .iter()
            .any(|q| q.id == p.id && (q.u, q.v) == (p.u, p.v)));
    }
    assert!(!again.is_empty());
}
