#![cfg(feature = "vision")]
//! The bridge objects are `Send` (an `unsafe impl` in `src/vision/ffi.rs`): each is built on
//! one thread and used on another, which would misbehave if ViSP/OpenCV kept thread-local or
//! shared state in them.

mod common;

use common::*;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use vs3d::control::law;
use vs3d::geometry::se3_exp;
use vs3d::vision::{
    GreyImage, Keypoint, KeypointMatcher, KltParams, KltTracker, MatcherConfig, Pose,
    SceneRenderer, ServoReference, SimCamera,
};

/// Each object is created (and its C++ state set up) on the main thread, moved to a worker
/// thread, used there, and its result compared with the same work done on the main thread by a
/// second object: a `Send` that lied would show as a crash or a different answer.
#[test]
fn bridge_objects_work_after_moving_to_another_thread() {
    let Views {
        scene,
        k,
        ref_pose,
        reference,
    } = table_top_reference();
    let (_, current) = render_moved(
        &scene,
        &k,
        &ref_pose,
        Vector3::new(0.0, 0.0, 1.0),
        2f64.to_radians(),
        Vector3::new(0.01, 0.0, 0.0),
    );
    let (ref_grey, cur_grey) = (reference.grey.clone(), current.grey.clone());
    let (w, h) = (reference.width, reference.height);

    // vpKeyPoint: reference built here, matching done on the worker.
    let mut here = KeypointMatcher::new(&MatcherConfig::orb()).expect("orb");
    let mut moved_m = KeypointMatcher::new(&MatcherConfig::orb()).expect("orb");
    here.build_reference(&GreyImage::packed(&ref_grey, w, h).expect("img"))
        .expect("reference");
    moved_m
        .build_reference(&GreyImage::packed(&ref_grey, w, h).expect("img"))
        .expect("reference");
    let expect = here
        .match_image(&GreyImage::packed(&cur_grey, w, h).expect("img"))
        .expect("match");
    let cur2 = cur_grey.clone();
    let got = std::thread::spawn(move || {
        moved_m
            .match_image(&GreyImage::packed(&cur2, w, h).expect("img"))
            .expect("match on worker")
    })
    .join()
    .expect("matcher thread");
    assert!(!expect.is_empty());
    assert_eq!(got, expect, "matching differs after moving the matcher");

    // vpKltOpencv: initialised here, tracked on the worker.
    let seeds: Vec<Keypoint> = here
        .reference_keypoints()
        .expect("kps")
        .into_iter()
        .take(100)
        .collect();
    let mut klt_here = KltTracker::new(&KltParams::default()).expect("klt");
    let mut klt_moved = KltTracker::new(&KltParams::default()).expect("klt");
    for t in [&mut klt_here, &mut klt_moved] {
        t.init_with_points(&GreyImage::packed(&ref_grey, w, h).expect("img"), &seeds)
            .expect("init");
    }
    let expect = klt_here
        .track(&GreyImage::packed(&cur_grey, w, h).expect("img"))
        .expect("track");
    let cur3 = cur_grey.clone();
    let got = std::thread::spawn(move || {
        klt_moved
            .track(&GreyImage::packed(&cur3, w, h).expect("img"))
            .expect("track on worker")
    })
    .join()
    .expect("klt thread");
    assert!(expect.len() > 50, "tracked {}", expect.len());
    assert_eq!(got, expect, "tracking differs after moving the tracker");

    // vpSimulatorCamera: positioned here, stepped on the worker.
    let mut cam = SimCamera::new().expect("camera");
    cam.set_sampling_time(0.04).expect("dt");
    cam.set_position(&ref_pose).expect("position");
    let twist = [0.01, -0.02, 0.03, 0.1, -0.05, 0.2];
    let stepped = std::thread::spawn(move || {
        cam.set_velocity(&twist).expect("velocity on worker");
        cam.position().expect("position")
    })
    .join()
    .expect("camera thread");
    let expect = ref_pose.to_rigid().compose(&se3_exp(
        &Vector3::new(twist[0], twist[1], twist[2]),
        &Vector3::new(twist[3], twist[4], twist[5]),
        0.04,
    ));
    assert!(pose_diff(&stepped, &Pose::from_rigid(&expect)) < 1e-10);

    // vpServo: created here, computed on the worker.
    let target = random_points(&mut ChaCha8Rng::seed_from_u64(7), 12);
    let cur: Vec<Vector3<f64>> = target
        .iter()
        .map(|s| s + Vector3::new(0.01, 0.0, 0.02))
        .collect();
    let mut servo = ServoReference::current().expect("vpServo");
    let (t2, c2) = (target.clone(), cur.clone());
    let visp = std::thread::spawn(move || servo.compute(&c2, &t2, 0.5).expect("compute"))
        .join()
        .expect("servo thread");
    let ours = law(&cur, &target, 0.5).expect("law").to_array();
    assert!(max_abs_diff(&ours, &visp) < 1e-9 * inf_norm(&visp).max(1e-12));

    // The renderer: built on a worker, rendering here.
    let built = std::thread::spawn(|| SceneRenderer::table_top().expect("scene"))
        .join()
        .expect("renderer thread");
    let again = built
        .render(&k, &cam_from_world(&ref_pose))
        .expect("render");
    assert_eq!(again.grey, reference.grey, "renderer differs after moving");
}
