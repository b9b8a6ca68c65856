#![cfg(feature = "vision")]
//! Ground-truth diagnosis of the front end per detector on the paper's main job (178° about z,
//! p = (0, 0, −0.12) m, the rendered table-top), issue #16 item 1. Slow, so ignored:
//! `cargo test --release --test detector_diagnosis -- --ignored --nocapture` (set
//! `VS3D_DETECTORS=orb,sift` to choose).
//!
//! - **Matching along the path.** At poses from the initial 178° view to the goal, render, match
//!   with the ratio test off (ratio 1) and on (0.85), and for every match compute its true pixel
//!   error (the target keypoint carried into the view by the true motion and projected) and its
//!   true 3D error `‖s − (R s* + p)‖` against the true motion; then which gate refuses it: the
//!   ratio test, depth validity (the KLT window at either end), or the rigid gates (RANSAC's
//!   5 mm and the re-acquisition gate, 1 mm at the floor).
//! - **The closed loop.** Every frame, the true pixel error of every live track (its target
//!   pixel carried by the true motion), of the tracks dropped in that frame, by reason, and of
//!   the features a re-acquisition added.

mod common;

use nalgebra::Vector3;
use vs3d::camera::Intrinsics;
use vs3d::depth_image::DepthImage;
use vs3d::frontend::ransac::RIGID_INLIER_M;
use vs3d::geometry::{rotation_from_axis_angle, Rigid};
use vs3d::sim::vision::run_vision;
use vs3d::vision::{GreyImage, KeypointMatcher, MatcherConfig, SceneRenderer};

fn quantiles(mut x: Vec<f64>) -> String {
    if x.is_empty() {
        return "-".into();
    }
    x.sort_by(f64::total_cmp);
    let q = |p: f64| x[((x.len() - 1) as f64 * p).round() as usize];
    format!(
        "n {:4}  q10 {:.3}  q25 {:.3}  median {:.3}  q75 {:.3}  q90 {:.3}  max {:.3}",
        x.len(),
        q(0.1),
        q(0.25),
        q(0.5),
        q(0.75),
        q(0.9),
        q(1.0)
    )
}

fn matcher_of(name: &str) -> MatcherConfig {
    match name {
        "orb" => MatcherConfig::orb(),
        "sift" => MatcherConfig::sift(),
        "akaze" => MatcherConfig::akaze(),
        "fast" => MatcherConfig::fast_orb(),
        other => panic!("unknown detector {other}"),
    }
}

fn render(r: &SceneRenderer, k: &Intrinsics, world_from_cam: &Rigid) -> (Vec<u8>, DepthImage) {
    let f = r
        .render(
            k,
            &vs3d::vision::Pose::from_rigid(&world_from_cam.inverse()),
        )
        .unwrap();
    (f.grey, DepthImage::new(f.width, f.height, f.depth).unwrap())
}

/// The true 3D point (world) of target pixel `(u, v)`.
fn world_point(
    k: &Intrinsics,
    depth_t: &DepthImage,
    world_from_des: &Rigid,
    (u, v): (f64, f64),
) -> Option<Vector3<f64>> {
    let z = depth_t.lookup(u, v).ok()?;
    Some(world_from_des.apply(&k.back_project(u, v, z).ok()?))
}

fn matching_along_the_path(name: &str) {
    let k = Intrinsics::d435i();
    let r = SceneRenderer::table_top().unwrap();
    let world_from_des = SceneRenderer::table_top_view().unwrap().to_rigid();
    let (grey_t, depth_t) = render(&r, &k, &world_from_des);
    let half = 7u32;
    let mask_t = depth_t.detection_mask(half);
    println!("--- {name}: matching along the path (ratio 1 vs 0.85) ---");
    let mut all_px = Vec::new();
    for deg in [178.0f64, 150.0, 120.0, 90.0, 60.0, 30.0, 5.0] {
        let rot = rotation_from_axis_angle(&Vector3::z(), deg.to_radians()).unwrap();
        let cur_from_des = Rigid::new(rot, Vector3::new(0.0, 0.0, -0.12) * (deg / 178.0));
        let world_from_cur = world_from_des.compose(&cur_from_des.inverse());
        let (grey, depth) = render(&r, &k, &world_from_cur);
        let mask = depth.detection_mask(half);
        let run = |ratio: f64| {
            let mut cfg = matcher_of(name);
            cfg.ratio = ratio;
            cfg.max_features = 500;
            let mut m = KeypointMatcher::new(&cfg).unwrap();
            m.build_reference_masked(
                &GreyImage::packed(&grey_t, k.width, k.height).unwrap(),
                Some(&mask_t),
            )
            .unwrap();
            m.match_image_masked(
                &GreyImage::packed(&grey, k.width, k.height).unwrap(),
                Some(&mask),
            )
            .unwrap()
        };
        let all = run(1.0);
        // Query indices are of the filtered keypoints: key on the pixels and the reference index.
        let key =
            |m: &vs3d::vision::Match| (m.train_index, m.query_u.to_bits(), m.query_v.to_bits());
        let kept: std::collections::BTreeSet<(u32, u64, u64)> = run(0.85).iter().map(key).collect();
        let cam_from_world = world_from_cur.inverse();
        let (mut px_ok, mut px_ratio, mut e3_ok) = (vec![], vec![], vec![]);
        let (mut n_ratio, mut n_depth, mut n_5mm, mut n_1mm, mut n_pass, mut wrong) =
            (0, 0, 0, 0, 0, 0);
        for m in &all {
            let Some(x) = world_point(&k, &depth_t, &world_from_des, (m.train_u, m.train_v)) else {
                continue;
            };
            let xc = cam_from_world.apply(&x);
            let Some((tu, tv)) = k.project(&xc) else {
                continue;
            };
            let e_px = ((m.query_u - tu).powi(2) + (m.query_v - tv).powi(2)).sqrt();
            if !kept.contains(&key(m)) {
                n_ratio += 1;
                px_ratio.push(e_px.min(999.0));
                continue;
            }
            if e_px > 5.0 {
                wrong += 1;
            }
            if !(depth.window_ok(m.query_u, m.query_v, half, &k)
                && depth_t.window_ok(m.train_u, m.train_v, half, &k))
            {
                n_depth += 1;
                continue;
            }
            let (Ok(z), Ok(zt)) = (
                depth.lookup(m.query_u, m.query_v),
                depth_t.lookup(m.train_u, m.train_v),
            ) else {
                n_depth += 1;
                continue;
            };
            let s = k.back_project(m.query_u, m.query_v, z).unwrap();
            let st = k.back_project(m.train_u, m.train_v, zt).unwrap();
            let e3 = (s - cur_from_des.apply(&st)).norm();
            px_ok.push(e_px);
            all_px.push(e_px);
            e3_ok.push(e3 * 1e3);
            if e3 > RIGID_INLIER_M {
                n_5mm += 1;
            } else if e3 > 0.001 {
                n_1mm += 1;
            } else {
                n_pass += 1;
            }
        }
        println!(
            "θ {deg:5.1}°: {} matches at ratio 1; refused by ratio {n_ratio}; of the rest {} wrong (> 5 px); depth window {n_depth}; 3D error > 5 mm (RANSAC) {n_5mm}; 1–5 mm (re-acq. gate floor) {n_1mm}; ≤ 1 mm {n_pass}",
            all.len(),
            wrong
        );
        println!(
            "    pixel error of pairs with depth (px): {}",
            quantiles(px_ok)
        );
        println!(
            "    3D error of pairs with depth (mm):    {}",
            quantiles(e3_ok)
        );
        println!(
            "    pixel error of ratio-refused matches:  {}",
            quantiles(px_ratio)
        );
    }
    println!(
        "all poses, pixel error of matched pairs with depth: {}",
        quantiles(all_px)
    );
}

fn closed_loop(name: &str) {
    let k = Intrinsics::d435i();
    let renderer = SceneRenderer::table_top().unwrap();
    let world_from_des = SceneRenderer::table_top_view().unwrap().to_rigid();
    let cfg = common::main_job_config(matcher_of(name));
    let mut depth_t: Option<DepthImage> = None;
    let mut prev: std::collections::BTreeMap<u64, (f64, f64, f64)> = Default::default();
    let (mut live_err, mut incons_err, mut other_drop_err, mut added_err) =
        (vec![], vec![], vec![], vec![]);
    let mut first_err = vec![];
    let res = run_vision(&cfg, &renderer, &world_from_des, &mut |f| {
        let dt = depth_t
            .get_or_insert_with(|| {
                DepthImage::new(f.width, f.height, f.target_depth.to_vec()).unwrap()
            })
            .clone();
        let cam_from_world = f.world_from_cam.inverse();
        let target: std::collections::BTreeMap<u64, (f64, f64)> =
            f.target.iter().map(|&(id, u, v)| (id, (u, v))).collect();
        let err = |id: u64, u: f64, v: f64| -> Option<f64> {
            let x = world_point(&k, &dt, &f.world_from_target, *target.get(&id)?)?;
            let (tu, tv) = k.project(&cam_from_world.apply(&x))?;
            Some(((u - tu).powi(2) + (v - tv).powi(2)).sqrt())
        };
        let mut now = std::collections::BTreeMap::new();
        for &(id, u, v) in &f.tracked {
            if let Some(e) = err(id, u, v) {
                now.insert(id, (u, v, e));
                live_err.push(e);
                if f.step == 0 {
                    first_err.push(e);
                }
            }
        }
        for &id in &f.added {
            if let Some(&(_, _, e)) = now.get(&id) {
                added_err.push(e);
            }
        }
        let incons: std::collections::BTreeSet<u64> =
            f.inconsistent.iter().map(|x| x.0).collect();
        let (mut n_inc, mut n_other, mut worst) = (0, 0, 0.0f64);
        for (id, (_, _, e)) in &prev {
            if !now.contains_key(id) {
                worst = worst.max(*e);
                if incons.contains(id) {
                    incons_err.push(*e);
                    n_inc += 1;
                } else {
                    other_drop_err.push(*e);
                    n_other += 1;
                }
            }
        }
        if n_inc + n_other >= 5 {
            let (_, ang) = vs3d::geometry::axis_angle(
                cam_from_world.compose(&f.world_from_target).rot(),
            );
            println!(
                "  t {:6.2} s: {} dropped ({n_inc} inconsistent, {n_other} lost/depth/outside; worst true error {worst:.2} px), {} live, {:.1}° from the goal",
                f.t,
                n_inc + n_other,
                now.len(),
                ang.to_degrees()
            );
        }
        prev = now;
        Ok(())
    })
    .unwrap();
    let s = &res.summary;
    println!(
        "--- {name}: closed loop: converged {}, final {:.3}° / {:.2} mm, min visible {}, drops {:?}, re-acquisition {:?}, held {} steps",
        s.base.converged,
        s.final_pose_error_deg,
        s.final_pose_error_m * 1e3,
        s.base.min_visible,
        s.drops,
        s.reacquisition,
        s.holding_steps
    );
    println!(
        "  true error of the first matched set (px):        {}",
        quantiles(first_err)
    );
    println!(
        "  true error of every live track, every frame (px): {}",
        quantiles(live_err)
    );
    println!(
        "  ... of inconsistent drops, the frame before (px): {}",
        quantiles(incons_err)
    );
    println!(
        "  ... of other drops (lost, depth), the frame before: {}",
        quantiles(other_drop_err)
    );
    println!(
        "  ... of features re-acquisition added (px):       {}",
        quantiles(added_err)
    );
}

fn detectors() -> Vec<String> {
    std::env::var("VS3D_DETECTORS")
        .unwrap_or_else(|_| "orb,sift".into())
        .split(',')
        .map(str::to_string)
        .collect()
}

#[test]
#[ignore = "renders and matches along the path; run with --ignored --nocapture"]
fn matching_precision_against_ground_truth() {
    for d in detectors() {
        matching_along_the_path(&d);
    }
}

#[test]
#[ignore = "a full 60 s vision run per detector; run with --ignored --nocapture"]
fn closed_loop_against_ground_truth() {
    for d in detectors() {
        closed_loop(&d);
    }
}
