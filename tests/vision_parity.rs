#![cfg(feature = "vision")]
//! Parity of the pure-Rust core with ViSP 3.5, and smoke tests of the vision bridge.
//!
//! Run: `cargo test --features vision --test vision_parity` (needs libvisp-dev and
//! visp-images-data).
//!
//! Tolerances and why:
//! - control law vs `vpServo` (CURRENT, PSEUDO_INVERSE): 1e-9 relative to ‖v‖∞. Both are exact
//!   least-squares solutions of the same `3n × 6` system, one by a closed form and one by SVD;
//!   the difference is rounding, ~1e-14 for these well-conditioned sets.
//! - interaction matrix: 0 (same formula, entries are copies or negations of coordinates).
//! - `se3_exp` vs `vpExponentialMap::direct`: 1e-12 absolute per entry for twists with
//!   rotation angles `θ = ‖ω‖ dt ≥ 1e-3` and `|v| dt ≤ 0.2 m`; the same closed form. Below that
//!   both sides switch to approximations of `(1 − cos θ)/θ²` etc. at different thresholds and
//!   cancellation in `1 − cos θ` dominates: see `se3_exp_small_angles_vs_visp`.
//! - SimCamera over 100 steps vs composing `se3_exp`: 1e-10 (errors of 1e-13 per step add up).
//! - rendered depth vs Rust ray casting: 1e-5 m (f32 storage of the z-buffer, ~1e-7 relative);
//!   up to 1% of the pixels may disagree, on quad borders where ViSP's triangle test and the
//!   Rust rectangle test round differently.

use nalgebra::{DMatrix, DVector, Rotation3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use vs3d::camera::Intrinsics;
use vs3d::control::{interaction_matrix, law, stack};
use vs3d::geometry::{se3_exp, Rigid};
use vs3d::vision::{
    look_at, vp_exponential_map, GreyImage, InteractionMatrixKind, Keypoint, KeypointMatcher,
    KltParams, KltTracker, MatcherConfig, Pose, RenderedFrame, SceneRenderer, ServoReference,
    SimCamera, Texture, TexturedQuad, VisionError,
};

// ------------------------------------------------------------------------------------------
// helpers
// ------------------------------------------------------------------------------------------

/// D435i colour intrinsics (paper, Table I).
fn d435i() -> Intrinsics {
    Intrinsics::new(611.7402, 611.7601, 314.7, 246.49, 640, 480).expect("valid intrinsics")
}

fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

fn random_rotation(rng: &mut ChaCha8Rng, max_angle: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(
        &Unit::new_normalize(random_unit(rng)),
        rng.gen_range(-max_angle..max_angle),
    )
}

/// Points in front of the camera, `z ∈ [0.3, 1.5]` m.
fn random_points(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|_| {
            Vector3::new(
                rng.gen_range(-0.4..0.4),
                rng.gen_range(-0.3..0.3),
                rng.gen_range(0.3..1.5),
            )
        })
        .collect()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn inf_norm(a: &[f64]) -> f64 {
    a.iter().map(|x| x.abs()).fold(0.0, f64::max)
}

fn pose_diff(a: &Pose, b: &Pose) -> f64 {
    max_abs_diff(&a.m, &b.m)
}

fn cam_from_world(world_from_cam: &Pose) -> Pose {
    world_from_cam.inverse()
}

/// Offset a `world_from_cam` pose by a motion expressed in the camera frame.
fn moved(
    world_from_cam: &Pose,
    rot_axis_cam: Vector3<f64>,
    angle: f64,
    trans_cam: Vector3<f64>,
) -> Pose {
    let delta = Rigid {
        rot: *Rotation3::from_axis_angle(&Unit::new_normalize(rot_axis_cam), angle).matrix(),
        trans: trans_cam,
    };
    Pose::from_rigid(&world_from_cam.to_rigid().compose(&delta))
}

struct Views {
    scene: SceneRenderer,
    k: Intrinsics,
    ref_pose: Pose, // world_from_cam
    reference: RenderedFrame,
}

fn table_top_reference() -> Views {
    let scene = SceneRenderer::table_top().expect("table-top scene (needs visp-images-data)");
    let k = d435i();
    let ref_pose = SceneRenderer::table_top_view().expect("view");
    let reference = scene
        .render(&k, &cam_from_world(&ref_pose))
        .expect("render reference");
    Views {
        scene,
        k,
        ref_pose,
        reference,
    }
}

/// Where a pixel of view A (with its depth) appears in view B: `None` if no depth or behind.
fn transfer(
    k: &Intrinsics,
    depth_a: &RenderedFrame,
    a: &Pose,
    b: &Pose,
    u: f64,
    v: f64,
) -> Option<(f64, f64)> {
    let z = depth_a.depth_at(u.round() as u32, v.round() as u32)? as f64;
    let p_a = k.back_project(u, v, z).ok()?;
    let b_from_a = b.to_rigid().inverse().compose(&a.to_rigid());
    k.project(&b_from_a.apply(&p_a))
}

#[test]
fn bridge_objects_can_move_to_other_threads() {
    fn is_send<T: Send>() {}
    is_send::<KeypointMatcher>();
    is_send::<KltTracker>();
    is_send::<SimCamera>();
    is_send::<SceneRenderer>();
    is_send::<ServoReference>();
    let scene = std::thread::spawn(|| SceneRenderer::table_top().expect("scene"))
        .join()
        .expect("thread");
    let view = SceneRenderer::table_top_view().expect("view");
    assert!(
        scene
            .render(&d435i(), &cam_from_world(&view))
            .expect("render")
            .valid_depth_fraction()
            > 0.9
    );
}

// ------------------------------------------------------------------------------------------
// (a) control law vs vpServo
// ------------------------------------------------------------------------------------------

#[test]
fn servo_reference_matches_control_law_on_random_sets() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5e7f0);
    let mut servo = ServoReference::current().expect("vpServo");
    let mut worst = 0.0f64;
    for trial in 0..300 {
        let n = rng.gen_range(3..40);
        let target = random_points(&mut rng, n);
        // Current = rigid motion of the target plus non-rigid noise (matching/tracking errors).
        let r = random_rotation(&mut rng, 0.8);
        let p = Vector3::new(
            rng.gen_range(-0.1..0.1),
            rng.gen_range(-0.1..0.1),
            rng.gen_range(-0.1..0.1),
        );
        let noise = if trial % 3 == 0 { 0.0 } else { 0.02 };
        let current: Vec<Vector3<f64>> = target
            .iter()
            .map(|s| {
                let mut c = r * s + p + random_unit(&mut rng) * noise * rng.gen_range(0.0..1.0);
                c.z = c.z.max(0.05); // vpFeaturePoint3D refuses Z <= 0
                c
            })
            .collect();
        let lambda = rng.gen_range(0.05..3.0);
        let ours = match law(&current, &target, lambda) {
            Ok(t) => t.to_array(),
            Err(e) => panic!("trial {trial}: vs3d law failed: {e}"),
        };
        let visp = servo
            .compute(&current, &target, lambda)
            .expect("vpServo compute");
        let rel = max_abs_diff(&ours, &visp) / inf_norm(&visp).max(1e-300);
        worst = worst.max(rel);
        assert!(rel < 1e-9, "trial {trial} (n = {n}): relative difference {rel:e}\n vs3d  {ours:?}\n vpServo {visp:?}");

        // Same interaction matrix, same error vector (sign and ordering conventions).
        let l_visp = servo.interaction_matrix().expect("L");
        let l_ours = interaction_matrix(&current);
        assert_eq!(l_visp.shape(), l_ours.shape());
        assert!(
            (l_visp - l_ours).abs().max() == 0.0,
            "trial {trial}: interaction matrices differ"
        );
        let e_ours: Vec<f64> = current
            .iter()
            .zip(&target)
            .flat_map(|(s, t)| {
                let e = s - t;
                [e.x, e.y, e.z]
            })
            .collect();
        assert!(
            max_abs_diff(&servo.error().expect("e"), &e_ours) == 0.0,
            "trial {trial}: error vectors differ"
        );
    }
    eprintln!("control law vs vpServo: worst relative difference {worst:e}");
}

#[test]
fn servo_reference_desired_kind_uses_target_interaction_matrix() {
    // ViSP's default (DESIRED) uses L(s*): check the kind is wired as documented, against an
    // SVD pseudo-inverse of our interaction matrix at the target.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut servo = ServoReference::new(InteractionMatrixKind::Desired).expect("vpServo");
    for _ in 0..20 {
        let target = random_points(&mut rng, 8);
        let current: Vec<Vector3<f64>> = target
            .iter()
            .map(|s| s + Vector3::new(0.01, -0.02, 0.03) + random_unit(&mut rng) * 0.01)
            .collect();
        let lambda = 0.7;
        let visp = servo.compute(&current, &target, lambda).expect("compute");
        let l: DMatrix<f64> = interaction_matrix(&target);
        let e: Vec<Vector3<f64>> = current.iter().zip(&target).map(|(s, t)| s - t).collect();
        let x: DVector<f64> = l.pseudo_inverse(1e-12).expect("pinv") * stack(&e) * (-lambda);
        let rel = max_abs_diff(x.as_slice(), &visp) / inf_norm(&visp);
        assert!(rel < 1e-9, "DESIRED: relative difference {rel:e}");
    }
}

#[test]
fn servo_reference_errors_are_results_not_aborts() {
    let mut servo = ServoReference::current().expect("vpServo");
    let target = vec![
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::new(0.1, 0.0, 1.0),
        Vector3::new(0.0, 0.1, 1.2),
    ];
    let behind = vec![
        Vector3::new(0.0, 0.0, -1.0),
        Vector3::new(0.1, 0.0, 1.0),
        Vector3::new(0.0, 0.1, 1.2),
    ];
    match servo.compute(&behind, &target, 0.5) {
        Err(VisionError::Cpp(msg)) => assert!(msg.contains("ServoReference::compute"), "{msg}"),
        other => panic!("a point behind the camera must be a ViSP error, got {other:?}"),
    }
    assert!(matches!(
        servo.compute(&target[..2], &target, 0.5),
        Err(VisionError::InvalidArgument(_))
    ));
    // Still usable afterwards.
    assert!(servo.compute(&target, &target, 0.5).is_ok());
}

// ------------------------------------------------------------------------------------------
// (b) exponential map and the simulated camera
// ------------------------------------------------------------------------------------------

fn random_twist(rng: &mut ChaCha8Rng, max_v: f64, max_w: f64) -> [f64; 6] {
    let v = random_unit(rng) * rng.gen_range(0.0..max_v);
    let w = random_unit(rng) * rng.gen_range(0.0..max_w);
    [v.x, v.y, v.z, w.x, w.y, w.z]
}

fn rust_exp(t: &[f64; 6], dt: f64) -> Pose {
    Pose::from_rigid(&se3_exp(
        &Vector3::new(t[0], t[1], t[2]),
        &Vector3::new(t[3], t[4], t[5]),
        dt,
    ))
}

#[test]
fn se3_exp_matches_vp_exponential_map() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut worst = 0.0f64;
    for i in 0..5000 {
        let dt: f64 = rng.gen_range(0.001..0.5);
        let mut t = random_twist(&mut rng, 0.2 / dt, 6.0);
        // Keep θ = ‖ω‖ dt ≥ 1e-3 (see the module doc for smaller angles).
        let theta = (t[3] * t[3] + t[4] * t[4] + t[5] * t[5]).sqrt() * dt;
        if theta < 1e-3 {
            let s = 1e-3 / theta.max(1e-300);
            for w in &mut t[3..] {
                *w *= s;
            }
        }
        let d = pose_diff(&rust_exp(&t, dt), &vp_exponential_map(&t, dt).expect("vp"));
        worst = worst.max(d);
        assert!(
            d < 1e-12,
            "twist {i}: {t:?}, dt {dt}: max entry difference {d:e}"
        );
    }
    eprintln!("se3_exp vs vpExponentialMap::direct: worst entry difference {worst:e}");
}

#[test]
fn se3_exp_small_angles_vs_visp() {
    // Pure rotation-free and tiny-rotation twists: both sides approximate, at different
    // thresholds (vs3d: Taylor series below θ = 1e-3; ViSP: sinc below 1e-8, (1 − cos θ)/θ² and
    // (θ − sin θ)/θ³ replaced by 1/2 and 1/6 below θ = 2.5e-4). Report the worst difference
    // over θ ∈ [1e-9, 1e-3] with |v| dt = 0.1 m, and require agreement to 1e-9 m.
    let mut worst = (0.0f64, 0.0f64);
    let mut theta = 1e-9;
    while theta <= 1e-3 {
        for axis in [
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.3, -0.5, 0.8).normalize(),
        ] {
            let w = axis * theta; // dt = 1
            let t = [0.06, -0.05, 0.0624, w.x, w.y, w.z];
            let d = pose_diff(
                &rust_exp(&t, 1.0),
                &vp_exponential_map(&t, 1.0).expect("vp"),
            );
            if d > worst.0 {
                worst = (d, theta);
            }
        }
        theta *= 1.25;
    }
    eprintln!(
        "small angles: worst entry difference {:e} at θ = {:e}",
        worst.0, worst.1
    );
    assert!(
        worst.0 < 1e-9,
        "small-angle exponential maps differ by {:e} at θ = {:e}",
        worst.0,
        worst.1
    );
}

#[test]
fn sim_camera_stepping_matches_composed_se3_exp() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut cam = SimCamera::new().expect("vpSimulatorCamera");
    // Defaults are ViSP's, and explicit.
    assert_eq!(cam.max_translation_velocity().expect("get"), 1.0);
    assert!((cam.max_rotation_velocity().expect("get") - 90f64.to_radians()).abs() < 1e-15);
    assert!((cam.sampling_time().expect("get") - 0.04).abs() < 1e-15);

    let dt = 0.02;
    cam.set_sampling_time(dt).expect("dt");
    let start = look_at(
        &Vector3::new(0.1, -0.2, 0.8),
        &Vector3::zeros(),
        &Vector3::new(0.0, 1.0, 0.0),
    )
    .expect("pose");
    cam.set_position(&start).expect("set");
    let mut ours = start.to_rigid();
    for step in 0..100 {
        // Below both limits (0.9 m/s, 1.5 rad/s per component): no saturation.
        let t = random_twist(&mut rng, 0.9, 1.5);
        cam.set_velocity(&t).expect("set_velocity");
        ours = ours.compose(&se3_exp(
            &Vector3::new(t[0], t[1], t[2]),
            &Vector3::new(t[3], t[4], t[5]),
            dt,
        ));
        let d = pose_diff(&cam.position().expect("get"), &Pose::from_rigid(&ours));
        assert!(d < 1e-10, "step {step}: world_from_cam differs by {d:e}");
    }
}

#[test]
fn sim_camera_saturation_scales_the_whole_twist() {
    let mut cam = SimCamera::new().expect("vpSimulatorCamera");
    cam.set_sampling_time(0.1).expect("dt");
    cam.set_max_translation_velocity(0.5).expect("vmax");
    cam.set_max_rotation_velocity(0.25).expect("wmax");
    // v_x = 2 exceeds 0.5 by 4x, w_z = 0.5 exceeds 0.25 by 2x: ViSP scales everything by 1/4.
    let t = [2.0, 0.2, 0.0, 0.0, 0.1, 0.5];
    cam.set_velocity(&t).expect("set_velocity");
    let s = 0.25;
    let expected = rust_exp(
        &[t[0] * s, t[1] * s, t[2] * s, t[3] * s, t[4] * s, t[5] * s],
        0.1,
    );
    assert!(pose_diff(&cam.position().expect("get"), &expected) < 1e-12);
    // And no saturation at all when the limits are infinite.
    let mut free = SimCamera::new().expect("vpSimulatorCamera");
    free.set_sampling_time(0.1).expect("dt");
    free.set_max_translation_velocity(f64::INFINITY)
        .expect("vmax");
    free.set_max_rotation_velocity(f64::INFINITY).expect("wmax");
    free.set_velocity(&t).expect("set_velocity");
    assert!(pose_diff(&free.position().expect("get"), &rust_exp(&t, 0.1)) < 1e-12);
    assert!(matches!(
        free.set_max_rotation_velocity(0.0),
        Err(VisionError::InvalidArgument(_))
    ));
}

// ------------------------------------------------------------------------------------------
// (c) rendering, matching, tracking
// ------------------------------------------------------------------------------------------

#[test]
fn rendered_depth_covers_the_view_and_matches_the_planes() {
    let Views {
        scene,
        k,
        ref_pose,
        reference,
    } = table_top_reference();
    let c_w = cam_from_world(&ref_pose);
    assert_eq!((reference.width, reference.height), (640, 480));
    let valid = reference.valid_depth_fraction();
    assert!(
        valid > 0.97,
        "only {:.1}% of the pixels have depth",
        100.0 * valid
    );

    let (mut checked, mut mismatched) = (0usize, 0usize);
    let (mut zmin, mut zmax) = (f64::INFINITY, 0.0f64);
    for v in (0..480).step_by(3) {
        for u in (0..640).step_by(3) {
            let rendered = reference.depth_at(u, v).map(f64::from);
            let cast = scene.ray_cast_depth(&k, &c_w, u as f64, v as f64);
            checked += 1;
            match (rendered, cast) {
                (Some(a), Some(b)) if (a - b).abs() < 1e-5 => {
                    zmin = zmin.min(a);
                    zmax = zmax.max(a);
                }
                _ => mismatched += 1,
            }
        }
    }
    let frac = mismatched as f64 / checked as f64;
    assert!(
        frac < 0.01,
        "{mismatched}/{checked} pixels disagree with ray casting"
    );
    // Not one plane: the depths span the boxes and the floor.
    assert!(
        zmax - zmin > 0.15,
        "depth range {zmin}..{zmax} m is too flat"
    );
    // Textured, not blank.
    let mean = reference.grey.iter().map(|&g| g as f64).sum::<f64>() / reference.grey.len() as f64;
    let var = reference
        .grey
        .iter()
        .map(|&g| (g as f64 - mean).powi(2))
        .sum::<f64>()
        / reference.grey.len() as f64;
    assert!(var.sqrt() > 20.0, "grey std dev {} too low", var.sqrt());
}

#[test]
fn renderer_clips_quads_that_extend_behind_the_camera() {
    // A grazing view: the floor starts behind the camera (vpImageSimulator's near clipping).
    let scene = SceneRenderer::table_top().expect("scene");
    let k = d435i();
    let pose = look_at(
        &Vector3::new(0.0, -0.3, 0.08),
        &Vector3::new(0.0, 0.4, 0.02),
        &Vector3::z(),
    )
    .expect("pose");
    let c_w = cam_from_world(&pose);
    let f = scene.render(&k, &c_w).expect("render");
    assert!(
        f.valid_depth_fraction() > 0.3,
        "grazing view sees too little: {}",
        f.valid_depth_fraction()
    );
    let (mut checked, mut bad) = (0, 0);
    for v in (0..480).step_by(4) {
        for u in (0..640).step_by(4) {
            checked += 1;
            let a = f.depth_at(u, v).map(f64::from);
            let b = scene.ray_cast_depth(&k, &c_w, u as f64, v as f64);
            match (a, b) {
                (Some(a), Some(b)) if (a - b).abs() < 1e-5 * b.max(1.0) => {}
                (None, None) => {}
                _ => bad += 1,
            }
        }
    }
    assert!(
        (bad as f64) < 0.01 * checked as f64,
        "{bad}/{checked} pixels disagree with ray casting"
    );
}

#[test]
fn renderer_draws_quads_from_the_front_only_and_reports_missing_textures() {
    let mut scene = SceneRenderer::new().expect("renderer");
    let tex = Texture::Pixels {
        data: vs3d::vision::procedural_texture(64, 64, 9),
        width: 64,
        height: 64,
    };
    // Floor at z = 0 seen from above: right = +x, down = −y.
    scene
        .add_quad(TexturedQuad::rectangle(
            Vector3::new(-1.0, 1.0, 0.0),
            Vector3::new(2.0, 0.0, 0.0),
            Vector3::new(0.0, -2.0, 0.0),
            tex.clone(),
        ))
        .expect("add");
    let k = d435i();
    let above = look_at(
        &Vector3::new(0.0, 0.0, 0.5),
        &Vector3::zeros(),
        &Vector3::new(0.0, 1.0, 0.0),
    )
    .expect("pose");
    let f = scene.render(&k, &cam_from_world(&above)).expect("render");
    let z = f.depth_at(315, 246).expect("centre has depth") as f64;
    assert!((z - 0.5).abs() < 1e-6, "depth at the principal point {z}");
    let below = look_at(
        &Vector3::new(0.0, 0.0, -0.5),
        &Vector3::zeros(),
        &Vector3::new(0.0, 1.0, 0.0),
    )
    .expect("pose");
    let f = scene.render(&k, &cam_from_world(&below)).expect("render");
    assert_eq!(
        f.valid_depth_fraction(),
        0.0,
        "the back side must not be drawn"
    );

    let missing = TexturedQuad::rectangle(
        Vector3::zeros(),
        Vector3::x(),
        -Vector3::y(),
        Texture::File("/nonexistent/tex.pgm".into()),
    );
    assert!(matches!(
        scene.add_quad(missing),
        Err(VisionError::MissingTexture(_))
    ));
    let skewed = TexturedQuad {
        corners: [
            Vector3::zeros(),
            Vector3::x(),
            Vector3::new(1.5, 1.0, 0.0),
            Vector3::y(),
        ],
        texture: tex,
    };
    assert!(matches!(
        scene.add_quad(skewed),
        Err(VisionError::InvalidArgument(_))
    ));
}

/// Match `config` between the reference and a moved view; count matches consistent with the
/// known geometry (transfer through the reference depth, within 3 px).
fn geometric_inliers(config: &MatcherConfig) -> (usize, usize) {
    let Views {
        scene,
        k,
        ref_pose,
        reference,
    } = table_top_reference();
    let cur_pose = moved(
        &ref_pose,
        Vector3::new(0.2, -0.3, 1.0),
        6f64.to_radians(),
        Vector3::new(0.03, -0.02, 0.04),
    );
    let current = scene
        .render(&k, &cam_from_world(&cur_pose))
        .expect("render current");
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
        pose = moved(
            &pose,
            Vector3::new(0.1, 0.3, 1.0),
            0.4f64.to_radians(),
            Vector3::new(0.004, -0.002, 0.003),
        );
        let f = scene.render(&k, &cam_from_world(&pose)).expect("render");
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
    let pose = moved(
        &ref_pose,
        Vector3::z(),
        0.5f64.to_radians(),
        Vector3::new(0.003, 0.0, 0.0),
    );
    let f = scene.render(&k, &cam_from_world(&pose)).expect("render");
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
