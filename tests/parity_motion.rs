#![cfg(feature = "vision")]
//! The SE(3) exponential map and the simulated camera against ViSP (`vpExponentialMap`,
//! `vpSimulatorCamera`).
//!
//! Tolerances and why:
//! - `se3_exp` vs `vpExponentialMap::direct`: 1e-12 absolute per entry for twists with
//!   rotation angles `θ = ‖ω‖ dt ≥ 1e-3` and `|v| dt ≤ 0.2 m`; the same closed form. Below that
//!   both sides switch to approximations of `(1 − cos θ)/θ²` etc. at different thresholds and
//!   cancellation in `1 − cos θ` dominates: see `se3_exp_small_angles_vs_visp`.
//! - SimCamera over 100 steps vs composing `se3_exp`: 1e-10 (errors of 1e-13 per step add up).

mod common;

use common::*;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use vs3d::geometry::se3_exp;
use vs3d::vision::{look_at, vp_exponential_map, Pose, SimCamera, VisionError};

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

/// The hand-eye velocity twist transform against ViSP's `vpVelocityTwistMatrix(bMc) · v`, over
/// random transforms and twists: the same 6×6 product, 1e-14 absolute.
#[test]
fn twist_in_frame_matches_vp_velocity_twist_matrix() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..200 {
        let rot = random_rotation(&mut rng, std::f64::consts::PI);
        let p = random_unit(&mut rng) * rng.gen_range(0.0..0.5);
        let b_from_cam = vs3d::geometry::Rigid::new(*rot.matrix(), p);
        let t = random_twist(&mut rng, 0.5, 2.0);
        let ours = vs3d::control::twist_in_frame(&b_from_cam, &vs3d::control::Twist::from_array(t))
            .to_array();
        let visp = vs3d::vision::vp_velocity_twist(&Pose::from_rigid(&b_from_cam), &t).unwrap();
        for i in 0..6 {
            assert!((ours[i] - visp[i]).abs() < 1e-14, "{ours:?} vs {visp:?}");
        }
    }
}
