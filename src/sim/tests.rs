use super::*;
use crate::analysis::equilibria;
use crate::control::{law, Law};
use crate::step::{command, Command};

pub(crate) fn paper_target() -> Vec<Vector3<f64>> {
    let s = include_str!("../../datasets/paper_target_37.json");
    let v: serde_json::Value = serde_json::from_str(s).expect("bundled dataset parses");
    v["points"]
        .as_array()
        .expect("points")
        .iter()
        .map(|p| {
            Vector3::new(
                p[0].as_f64().unwrap(),
                p[1].as_f64().unwrap(),
                p[2].as_f64().unwrap(),
            )
        })
        .collect()
}

fn cfg(lambda: f64, duration: f64) -> SimConfig {
    SimConfig {
        camera: Intrinsics::d435i(),
        law: Law::paper(lambda),
        dt: 1.0 / 30.0,
        duration,
        ignore_fov: true,
        fov_guard: false,
        fov_blend_s: 0.0,
        margin_px: 0.0,
        saturation: Saturation::default(),
        noise: None,
        stop_when_converged: false,
        record_tracks: false,
    }
}

#[test]
fn converges_from_122_degrees_centroid_pivot() {
    let t = paper_target();
    let init = displace(
        &t,
        &Vector3::new(0.2, -0.05, -0.98),
        122f64.to_radians(),
        &Vector3::new(0.0, 0.0, -0.12),
        Pivot::Centroid,
    )
    .unwrap();
    let r = run(&cfg(0.5, 30.0), &t, &init).unwrap();
    assert!(r.summary.converged, "{:?}", r.summary);
    assert!(r.summary.final_error_norm < 1e-4);
}

/// Rotation about an eigen-axis obeys θ̇ = −λ sin θ exactly (analysis module doc): the
/// sampled loop must reproduce tan(θ/2) = tan(θ₀/2) e^{−λt} up to the O(dt) sampling error.
#[test]
fn rotation_angle_follows_closed_form() {
    let t = paper_target();
    let eqs = equilibria(&t).unwrap();
    let lambda = 0.5;
    for e in &eqs {
        let axis = Vector3::from(e.axis);
        let init = displace(
            &t,
            &axis,
            178f64.to_radians(),
            &Vector3::new(0.0, 0.0, -0.12),
            Pivot::Camera,
        )
        .unwrap();
        let mut c = cfg(lambda, 8.0);
        c.dt = 0.002;
        let r = run(&c, &t, &init).unwrap();
        let fit = crate::geometry::rigid_fit(&r.final_points, &t).unwrap();
        let expect = 2.0 * ((89f64.to_radians()).tan() * (-lambda * 8.0f64).exp()).atan();
        assert!(
            (fit.angle - expect).abs() < 0.02,
            "{}: θ(8 s) = {} vs {}",
            e.name,
            fit.angle.to_degrees(),
            expect.to_degrees()
        );
    }
}

/// The paper's Fig. 3 behaviour: a start at 178° about an eigen-axis is slow, with an inflection
/// in ‖e(t)‖; 122° is fast with none. Also checks the initial ω against λ sin θ (eq. 33, sign
/// corrected: +r for θ₀ < 180°).
#[test]
fn slow_start_near_pi_and_inflection() {
    let t = paper_target();
    let eqs = equilibria(&t).unwrap();
    let lambda = 0.5;
    let axis = Vector3::from(eqs[2].axis);
    let init = displace(
        &t,
        &axis,
        178f64.to_radians(),
        &Vector3::new(0.0, 0.0, -0.12),
        Pivot::Camera,
    )
    .unwrap();
    let slow = run(&cfg(lambda, 40.0), &t, &init).unwrap();
    let w0 = Vector3::new(
        slow.summary.initial_twist[3],
        slow.summary.initial_twist[4],
        slow.summary.initial_twist[5],
    );
    assert!(
        (w0 - axis * lambda * 178f64.to_radians().sin()).norm() < 1e-9,
        "{w0:?}"
    );
    assert!(!slow.summary.inflection_times.is_empty());
    let init = displace(
        &t,
        &axis,
        122f64.to_radians(),
        &Vector3::new(0.0, 0.0, -0.12),
        Pivot::Camera,
    )
    .unwrap();
    let fast = run(&cfg(lambda, 40.0), &t, &init).unwrap();
    let (ts, tf) = (
        slow.summary.time_to_1pct.unwrap(),
        fast.summary.time_to_1pct.unwrap(),
    );
    assert!(ts > 1.5 * tf, "178°: {ts} s vs 122°: {tf} s");
}

/// What the diagnostics claim about the three equilibria (analysis module doc): with the axis
/// 10° off the eigen-axis, the start near `a` (axis-stable) keeps its slow phase, while near `c`
/// (axis-unstable) the axis error grows while θ is still near π.
#[test]
fn equilibria_axis_stability_matches_claims() {
    let t = paper_target();
    let eqs = equilibria(&t).unwrap();
    let lambda = 0.5;
    let axis_err_after = |k: usize, other: usize| {
        let a = Vector3::from(eqs[k].axis);
        let b = Vector3::from(eqs[other].axis);
        let tilt = (a * 10f64.to_radians().cos() + b * 10f64.to_radians().sin()).normalize();
        let init = displace(
            &t,
            &tilt,
            179f64.to_radians(),
            &Vector3::zeros(),
            Pivot::Centroid,
        )
        .unwrap();
        let mut c = cfg(lambda, 3.0);
        c.dt = 0.005;
        let r = run(&c, &t, &init).unwrap();
        let fit = crate::geometry::rigid_fit(&r.final_points, &t).unwrap();
        (
            fit.axis.dot(&a).abs().min(1.0).acos().to_degrees(),
            fit.angle.to_degrees(),
        )
    };
    let (err_a, th_a) = axis_err_after(0, 2);
    let (err_c, th_c) = axis_err_after(2, 0);
    assert!(
        th_a > 150.0 && th_c > 150.0,
        "θ should still be near π: {th_a} {th_c}"
    );
    assert!(err_a < 10.0, "axis error near a should shrink: {err_a}°");
    assert!(err_c > 10.0, "axis error near c should grow: {err_c}°");
}

/// A planar target facing the camera, centred on the optical axis at 1 m: two features 215 px
/// from the centre (at 31.5° and 211.5°) and four 40 px from it; its bounding sphere projects
/// inside the image. The start has the set shifted 200 px up and turned by 148.5° about its
/// centroid and the optical axis, so the far pair lies level with the centroid and every
/// feature is visible, but the sphere pokes out of the top of the image. The optical axis is an
/// eigen-axis of the set, so the law turns the set back about it while the centroid slides
/// down: one of the far pair swings up through the top edge on the way.
fn corner_sweep_start() -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let k = Intrinsics::d435i();
    let at = |r_px: f64, deg: f64| {
        let a = deg.to_radians();
        Vector3::new(r_px * a.cos() / k.fx, r_px * a.sin() / k.fy, 1.0)
    };
    let target = vec![
        at(215.0, 31.5),
        at(215.0, 211.5),
        at(40.0, 0.0),
        at(40.0, 90.0),
        at(40.0, 180.0),
        at(40.0, 270.0),
    ];
    let init = displace(
        &target,
        &Vector3::z(),
        148.5f64.to_radians(),
        &Vector3::new(0.0, -200.0 / k.fy, 0.0),
        Pivot::Centroid,
    )
    .unwrap();
    (target, init)
}

#[test]
fn features_lost_without_guard_and_kept_with_it() {
    let (t, init) = corner_sweep_start();
    let mut c = cfg(0.5, 30.0);
    c.ignore_fov = false;
    let k = c.camera;
    assert!(t.iter().all(|p| k.sees(p, 0.0)), "target must be visible");
    assert!(
        init.iter().all(|p| k.sees(p, 0.0)),
        "start must be fully visible"
    );
    let fov = crate::fov::analyse(&k, &init, &t, 0.0);
    assert!(!fov.guaranteed);
    let free = run(&c, &t, &init).unwrap();
    // Without the guard the far pair leaves the image on the way.
    assert!(
        free.summary.min_visible < t.len(),
        "unguarded run kept all {} features",
        t.len()
    );
    c.fov_guard = true;
    c.record_tracks = true;
    let guarded = run(&c, &t, &init).unwrap();
    assert_eq!(
        guarded.summary.min_visible,
        t.len(),
        "guard must keep every feature"
    );
    assert!(guarded.summary.converged);
    assert!(guarded.summary.recovery.is_some());
    assert!(guarded.samples.iter().any(|s| s.phase == 1));
    // Phase 1 is a pure translation.
    assert!(guarded
        .samples
        .iter()
        .filter(|s| s.phase == 1)
        .all(|s| s.twist[3..].iter().all(|w| *w == 0.0)));
}

#[test]
fn loop_stops_cleanly_when_too_few_features_remain() {
    // The target view has every feature 0.45 m to the right, i.e. outside the image, while the
    // start sees them all: converging drives each feature out of the image in turn, and the
    // loop must stop the camera once fewer than 3 remain.
    let start = paper_target();
    let t: Vec<_> = start
        .iter()
        .map(|p| p + Vector3::new(0.45, 0.0, 0.0))
        .collect();
    let init = start;
    let mut c = cfg(0.5, 20.0);
    c.ignore_fov = false;
    let r = run(&c, &t, &init).unwrap();
    let reason = r
        .summary
        .stop_reason
        .as_ref()
        .expect("the loop must stop for lack of features");
    assert!(!r.summary.completed && !r.summary.converged);
    assert!(reason.contains("camera stopped"));
    assert!(reason.contains("at least 3"), "{reason}");
    assert_eq!(r.samples.last().unwrap().twist, [0.0; 6]);
    assert!(r.summary.min_visible < 3);
    assert!(r
        .samples
        .iter()
        .all(|s| s.error_norm.is_finite() && s.twist.iter().all(|x| x.is_finite())));
}

#[test]
fn noise_is_reproducible_with_seed() {
    let t = paper_target();
    let init = displace(
        &t,
        &Vector3::z(),
        90f64.to_radians(),
        &Vector3::new(0.0, 0.0, -0.05),
        Pivot::Camera,
    )
    .unwrap();
    let mut c = cfg(0.5, 2.0);
    c.noise = Some(Noise {
        pixel_sigma: 0.5,
        depth_sigma: 0.001,
        seed: 7,
    });
    let a = run(&c, &t, &init).unwrap();
    let b = run(&c, &t, &init).unwrap();
    assert_eq!(a.samples, b.samples);
    c.noise = Some(Noise {
        pixel_sigma: 0.5,
        depth_sigma: 0.001,
        seed: 8,
    });
    let d = run(&c, &t, &init).unwrap();
    assert_ne!(a.samples, d.samples);
}

#[test]
fn invalid_parameters_are_errors() {
    let t = paper_target();
    let mut c = cfg(0.5, 2.0);
    c.dt = 0.0;
    assert!(run(&c, &t, &t).is_err());
    let c = cfg(-1.0, 2.0);
    assert!(run(&c, &t, &t).is_err());
}

#[test]
fn law_at_target_is_zero_and_sim_stays() {
    let t = paper_target();
    assert!(law(&t, &t, 1.0).unwrap().to_vector6().norm() < 1e-15);
    // Started at the target, the loop commands nothing and the features stay put.
    let r = run(&cfg(0.5, 2.0), &t, &t).unwrap();
    assert!(r
        .samples
        .iter()
        .all(|s| s.twist == [0.0; 6] && s.error_norm == 0.0));
    assert!(r.final_points.iter().zip(&t).all(|(a, b)| a == b));
}

#[test]
fn basin_converges_almost_everywhere() {
    let t = paper_target();
    let bc = basin::BasinConfig {
        trials: 64,
        seed: 1,
        angle_min: 0.0,
        angle_max: 179f64.to_radians(),
        translation_box: [0.1, 0.1, 0.1],
        pivot: Pivot::Camera,
        sim: cfg(1.0, 60.0),
        worst: 5,
    };
    let r = basin::run_basin(&bc, &t, &|| {}).unwrap();
    assert_eq!(r.converged, r.trials, "{:?}", r.worst);
    let again = basin::run_basin(&bc, &t, &|| {}).unwrap();
    assert_eq!(r.time_to_1pct.median, again.time_to_1pct.median);
}

/// Item of issue #7: a run length that would overflow or exhaust memory is refused up front.
#[test]
fn run_length_is_checked_before_allocating() {
    assert_eq!(checked_steps(1.0 / 30.0, 60.0).unwrap(), 1800);
    assert_eq!(checked_steps(1.0, 0.1).unwrap(), 1, "at least one step");
    assert_eq!(
        checked_steps(1.0, MAX_STEPS as f64).unwrap() as u64,
        MAX_STEPS
    );
    for (dt, d) in [
        (0.0, 1.0),
        (-0.1, 1.0),
        (f64::NAN, 1.0),
        (0.1, 0.0),
        (0.1, -1.0),
        (0.1, f64::INFINITY),
        (0.1, 1e300),
        (f64::MIN_POSITIVE / 4.0, 1.0),
        (1.0, MAX_STEPS as f64 + 1.0),
    ] {
        let e = checked_steps(dt, d).expect_err(&format!("dt {dt}, duration {d}"));
        assert!(e.to_string().contains("dt") || e.to_string().contains("duration"));
    }
    let t = paper_target();
    let mut c = cfg(0.5, 1e300);
    assert!(run(&c, &t, &t).err().unwrap().to_string().contains("steps"));
    c.duration = 1.0;
    c.dt = 0.0;
    assert!(run(&c, &t, &t).err().unwrap().to_string().contains("dt"));
}

/// A non-finite twist of either phase is never commanded: the step is a stop with the reason.
#[test]
fn non_finite_twist_stops_instead_of_commanding() {
    let k = Intrinsics::d435i();
    let t = paper_target();
    let init = displace(
        &t,
        &Vector3::z(),
        60f64.to_radians(),
        &Vector3::new(0.05, 0.03, -0.02),
        Pivot::Centroid,
    )
    .unwrap();
    let mut g = FovGuard::new(&k, &init, &t, 0.0).unwrap();
    assert!(matches!(
        command(Some(&mut g), &k, &init, &t, &Law::paper(0.5)).unwrap(),
        Command::Move { phase: 1, .. }
    ));
    // A corrupted plan: the phase-1 twist is NaN.
    g.plan.as_mut().unwrap().waypoint[1] = f64::NAN;
    match command(Some(&mut g), &k, &init, &t, &Law::paper(0.5)).unwrap() {
        Command::Stop { reason, phase } => {
            assert_eq!(phase, 1);
            assert!(reason.contains("recovery"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    // Without a guard the law is used; features 10¹⁶⁰ m away overflow its twist.
    assert!(matches!(
        command(None, &k, &init, &t, &Law::paper(0.5)).unwrap(),
        Command::Move { phase: 2, .. }
    ));
    let far: Vec<_> = init.iter().map(|p| p * 1e160).collect();
    match command(None, &k, &far, &t, &Law::paper(0.5)).unwrap() {
        Command::Stop { reason, phase } => {
            assert_eq!(phase, 2);
            assert!(reason.contains("non-finite"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
}

fn signal(dt: f64, duration: f64, e: impl Fn(f64) -> f64) -> Vec<Sample> {
    let n = (duration / dt).round() as usize;
    (0..=n)
        .map(|i| {
            let t = i as f64 * dt;
            Sample {
                t,
                error_norm: e(t),
                e_i_norm: 0.0,
                e_n_norm: 0.0,
                twist: [0.0; 6],
                visible: 10,
                n_features: 10,
                phase: 2,
                state: Default::default(),
                features_added: 0,
            }
        })
        .collect()
}

/// `inflection_times` on signals whose inflections are known analytically.
///
/// Exact data (`smooth = false`): the sign of the second difference at sample i changes at the
/// first sample past the inflection, so the time reported is within one dt of it.
#[test]
fn inflection_times_on_analytic_signals() {
    let dt = 1.0 / 30.0;
    // Logistic ‖e‖ = 1 / (1 + e^{k (t − t0)}): concave (slow start) then convex, one inflection
    // at t0 exactly.
    let (k, t0) = (1.5, 4.0);
    let logistic = signal(dt, 20.0, |t| 1.0 / (1.0 + (k * (t - t0)).exp()));
    let got = inflection_times(&logistic, false, dt);
    assert_eq!(got.len(), 1, "{got:?}");
    assert!((got[0] - t0).abs() <= dt + 1e-9, "{got:?} vs {t0}");
    // Sum of exponentials 2e^{−t} − e^{−2t}: e'' = 2e^{−t} − 4e^{−2t} = 0 at t = ln 2.
    let sum = signal(dt, 20.0, |t| 2.0 * (-t).exp() - (-2.0 * t).exp());
    let got = inflection_times(&sum, false, dt);
    assert_eq!(got.len(), 1, "{got:?}");
    assert!((got[0] - 2f64.ln()).abs() <= dt + 1e-9, "{got:?}");
    // Pure exponential decay: convex throughout, no inflection, exact or smoothed.
    let decay = signal(dt, 20.0, |t| 0.3 * (-0.5 * t).exp());
    assert!(inflection_times(&decay, false, dt).is_empty());
    assert!(inflection_times(&decay, true, dt).is_empty());
    // Smoothed (measured-data path) on the clean logistic: the centred moving average keeps the
    // logistic's antisymmetry about t0, so the inflection stays at t0 (within one dt).
    let got = inflection_times(&logistic, true, dt);
    assert_eq!(got.len(), 1, "{got:?}");
    assert!((got[0] - t0).abs() <= dt + 1e-9, "{got:?} vs {t0}");
}

/// The smoothed analysis on a noisy logistic (seeded Gaussian noise of 0.2 % of ‖e(0)‖): one
/// inflection, near t0. Tolerance 0.25 s: the ±0.5 s moving average leaves residual noise in
/// the second difference taken at 0.5 s stride, which can shift where the new sign first shows.
/// Also a noisy exponential decay has none (the 0.5 s persistence rule rejects noise flips).
#[test]
fn inflection_times_on_noisy_signals() {
    let dt = 1.0 / 30.0;
    let (k, t0) = (1.5, 4.0);
    for seed in 0..5u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, 2e-3).unwrap();
        let mut noisy = signal(dt, 20.0, |t| 1.0 / (1.0 + (k * (t - t0)).exp()));
        for s in noisy.iter_mut() {
            s.error_norm += noise.sample(&mut rng);
        }
        let got = inflection_times(&noisy, true, dt);
        assert_eq!(got.len(), 1, "seed {seed}: {got:?}");
        assert!((got[0] - t0).abs() <= 0.25, "seed {seed}: {got:?} vs {t0}");
        let mut decay = signal(dt, 20.0, |t| 0.3 * (-0.5 * t).exp());
        for s in decay.iter_mut() {
            s.error_norm += 0.3 * noise.sample(&mut rng);
        }
        let got = inflection_times(&decay, true, dt);
        assert!(got.is_empty(), "seed {seed}: {got:?}");
    }
}

/// `merge_inflections`: a flip and flip back within the window cancel, an odd cluster is one
/// inflection at its first time, isolated ones are kept.
#[test]
fn merge_inflections_cancels_flip_pairs() {
    let w = INFLECTION_MERGE_S;
    assert_eq!(
        merge_inflections(&[7.13, 7.17, 9.33, 9.37], w),
        Vec::<f64>::new()
    );
    assert_eq!(
        merge_inflections(&[3.0, 7.13, 7.17, 12.0], w),
        vec![3.0, 12.0]
    );
    assert_eq!(merge_inflections(&[5.0, 5.4, 5.8], w), vec![5.0]);
    // A chain of gaps each below the window is one cluster (here even: none).
    assert_eq!(
        merge_inflections(&[1.0, 1.9, 2.8, 3.7], w),
        Vec::<f64>::new()
    );
    assert_eq!(merge_inflections(&[1.0, 2.5], w), vec![1.0, 2.5]);
    assert!(merge_inflections(&[], w).is_empty());
}

/// Tracking-like noise (AR(1), correlation time 0.3 s, σ = 0.2 % of ‖e(0)‖) on the logistic:
/// exactly one inflection, near t0, on every seed (the noise's own curvature sets the
/// threshold: without it, flat stretches flip sign on noise).
#[test]
fn inflection_times_on_correlated_noise() {
    let dt = 1.0 / 30.0;
    let (k, t0) = (1.5, 6.0);
    let a = (-dt / 0.3f64).exp();
    for seed in 0..20u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let white = Normal::new(0.0, 2e-3 * (1.0 - a * a).sqrt()).unwrap();
        let mut x = 0.0;
        let mut s = signal(dt, 20.0, |t| 1.0 / (1.0 + (k * (t - t0)).exp()));
        for smp in s.iter_mut() {
            x = a * x + white.sample(&mut rng);
            smp.error_norm += x;
        }
        let got = inflection_times(&s, true, dt);
        assert_eq!(got.len(), 1, "seed {seed}: {got:?}");
        assert!((got[0] - t0).abs() <= 0.25, "seed {seed}: {got:?}");
    }
}

/// The largest one-period change of the twist (linear m/s, angular rad/s) over the steps from
/// `from` on.
fn max_steps(s: &[Sample], from: usize) -> (f64, f64) {
    let d = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    s[from..].windows(2).fold((0.0, 0.0), |m, w| {
        (
            f64::max(m.0, d(&w[1].twist[..3], &w[0].twist[..3])),
            f64::max(m.1, d(&w[1].twist[3..], &w[0].twist[3..])),
        )
    })
}

/// The smooth FoV guard (`fov_blend_s` > 0) on the corner-sweep start: the twist step at the
/// phase switch is at least 5× smaller than with the paper's switch (linear and angular), no
/// feature is lost, the sufficient condition's ellipse of the current features stays inside
/// the image at every phase-2 step, and the run converges.
#[test]
fn blended_guard_smooths_the_switch_and_keeps_every_feature() {
    let (t, init) = corner_sweep_start();
    let mut c = cfg(0.5, 30.0);
    c.ignore_fov = false;
    c.fov_guard = true;
    let k = c.camera;
    let switch = run(&c, &t, &init).unwrap();
    c.fov_blend_s = 1.0;
    let blended = run(&c, &t, &init).unwrap();
    let i_sw = switch.samples.iter().position(|s| s.phase == 2).unwrap();
    let i_bl = blended.samples.iter().position(|s| s.phase == 2).unwrap();
    // Phase 1 is the same in both (the blend acts after the switch).
    assert_eq!(i_sw, i_bl);
    // Steps from the last phase-1 step on (the switch and after).
    let (sv, sw) = max_steps(&switch.samples, i_sw - 1);
    let (bv, bw) = max_steps(&blended.samples, i_bl - 1);
    assert!(sw > 0.2, "the paper's switch should jump in ω: {sw}");
    assert!(
        bv * 5.0 <= sv && bw * 5.0 <= sw,
        "switch {sv} / {sw}, blended {bv} / {bw}"
    );
    assert_eq!(blended.summary.min_visible, t.len());
    assert!(blended.summary.converged);
    // The condition of Section III-A holds along the blended phase 2 (replayed true points).
    let pts = crate::analysis::paper::replay_points(&init, &blended.samples, c.dt);
    let radius = crate::fov::Sphere::wrapping(&t)
        .radius
        .max(crate::fov::Sphere::wrapping(&init).radius);
    for (p, s) in pts.iter().zip(&blended.samples).skip(i_bl) {
        let e = crate::fov::project_sphere(
            &k,
            &crate::fov::Sphere {
                centre: centroid(p),
                radius,
            },
        )
        .unwrap();
        assert!(
            e.inside(&k, 0.0),
            "t = {}: ellipse {e:?} leaves the image",
            s.t
        );
    }
    // 0 is the paper's switch exactly.
    c.fov_blend_s = 0.0;
    let again = run(&c, &t, &init).unwrap();
    assert_eq!(again.samples.len(), switch.samples.len());
    assert!(again
        .samples
        .iter()
        .zip(&switch.samples)
        .all(|(a, b)| a.twist == b.twist));
}
