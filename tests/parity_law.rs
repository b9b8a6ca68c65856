#![cfg(feature = "vision")]
//! The control law (9) against ViSP's `vpServo` (CURRENT interaction matrix, pseudo-inverse).
//!
//! Tolerances and why:
//! - control law vs `vpServo` (CURRENT, PSEUDO_INVERSE): 1e-9 relative to ‖v‖∞. Both are exact
//!   least-squares solutions of the same `3n × 6` system, one by a closed form and one by SVD;
//!   the difference is rounding, ~1e-14 for these well-conditioned sets.
//! - interaction matrix: 0 (same formula, entries are copies or negations of coordinates).

mod common;

use common::*;
use nalgebra::{DMatrix, DVector, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use vs3d::control::{interaction_matrix, law, stack};
use vs3d::vision::{InteractionMatrixKind, ServoReference, VisionError};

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

/// vs3d's `--interaction current|desired|mean`, with a constant gain and with ViSP's
/// `vpAdaptiveGain`, against `vpServo` with the same interaction-matrix type and gain: both are
/// least-squares solutions of the same system (closed form vs SVD) times the same gain evaluated
/// at ‖L̂⁺e‖∞, so they agree to rounding (1e-9 relative; ViSP's pseudo-inverse threshold 1e-6 is
/// far below these sets' conditioning).
#[test]
fn every_interaction_kind_and_adaptive_gain_matches_vpservo() {
    use vs3d::control::{AdaptiveGain, Gain, Interaction, Law};
    let mut rng = ChaCha8Rng::seed_from_u64(0xada9);
    let kinds = [
        (Interaction::Current, InteractionMatrixKind::Current),
        (Interaction::Desired, InteractionMatrixKind::Desired),
        (Interaction::Mean, InteractionMatrixKind::Mean),
    ];
    for (ours_kind, visp_kind) in kinds {
        for adaptive in [false, true] {
            let mut servo = ServoReference::new(visp_kind).expect("vpServo");
            let g = AdaptiveGain::new(4.0, 0.4, 30.0).unwrap();
            if adaptive {
                servo
                    .set_adaptive_gain(4.0, 0.4, 30.0)
                    .expect("vpAdaptiveGain");
            }
            let mut worst = 0.0f64;
            for trial in 0..150 {
                let n = rng.gen_range(4..40);
                let target = random_points(&mut rng, n);
                let r = random_rotation(&mut rng, 2.5);
                let p = Vector3::new(
                    rng.gen_range(-0.1..0.1),
                    rng.gen_range(-0.1..0.1),
                    rng.gen_range(-0.1..0.1),
                );
                let noise = if trial % 2 == 0 { 0.0 } else { 0.01 };
                let current: Vec<Vector3<f64>> = target
                    .iter()
                    .map(|s| {
                        let mut c =
                            r * s + p + random_unit(&mut rng) * noise * rng.gen_range(0.0..1.0);
                        c.z = c.z.max(0.05);
                        c
                    })
                    .collect();
                let lambda = rng.gen_range(0.05..3.0);
                let law = Law {
                    interaction: ours_kind,
                    gain: if adaptive {
                        Gain::Adaptive(g)
                    } else {
                        Gain::Constant { lambda }
                    },
                };
                let Ok(ours) = law.twist(&current, &target) else {
                    // Only a (near-)collinear midpoint set, which random rotations close to π
                    // can make: vpServo then cuts a singular value and the two legitimately
                    // differ.
                    assert_eq!(ours_kind, Interaction::Mean, "trial {trial}");
                    continue;
                };
                let visp = servo.compute(&current, &target, lambda).expect("compute");
                let rel = max_abs_diff(&ours.to_array(), &visp) / inf_norm(&visp).max(1e-300);
                worst = worst.max(rel);
                assert!(
                    rel < 1e-9,
                    "{ours_kind:?} adaptive={adaptive} trial {trial}: {rel:e}\n vs3d {:?}\n ViSP {visp:?}",
                    ours.to_array()
                );
            }
            eprintln!("{ours_kind:?} adaptive={adaptive}: worst relative difference {worst:e}");
        }
    }
}
