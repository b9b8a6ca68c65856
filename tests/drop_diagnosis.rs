#![cfg(feature = "vision")]
//! Ground-truth diagnosis of the rigid-consistency drops of the paper's main vision run (issue
//! #8): 178° about z, the `simulate` defaults, in the rendered table-top scene. For every pair
//! the check drops it records the KLT pixel error against the true projection, the depth lookup
//! error against the true depth, the 3D error and the residual the check saw, and prints their
//! distribution. Slow (a full 60 s run): `cargo test --release --test drop_diagnosis --
//! --ignored --nocapture`.

mod common;

use vs3d::depth_image::DepthImage;
use vs3d::geometry::Rigid;
use vs3d::sim::vision::{run_vision, VisionConfig};
use vs3d::vision::{MatcherConfig, SceneRenderer};

/// A frame's camera pose and the `(id, u, v)` of the features the check kept.
type KeptFrame = (Rigid, Vec<(u64, f64, f64)>);

/// The main job (tests/common, `main_job_config`) with SIFT and the tracks matched once.
fn paper_config(noise: Option<u64>) -> VisionConfig {
    let mut cfg = common::main_job_config(MatcherConfig::sift());
    cfg.base.record_tracks = true;
    // The diagnosis is of the tracks matched once (the paper's scheme).
    cfg.tracking.reacquire = None;
    cfg.reacquire_timeout = 0.0;
    cfg.depth_noise_seed = noise;
    cfg
}

struct Drop {
    t: f64,
    id: u64,
    u: f64,
    v: f64,
    residual: f64,
    world_from_cam: Rigid,
    depth: DepthImage,
}

fn quantiles(mut x: Vec<f64>) -> String {
    if x.is_empty() {
        return "-".into();
    }
    x.sort_by(f64::total_cmp);
    let q = |p: f64| x[((x.len() - 1) as f64 * p).round() as usize];
    format!(
        "min {:.3}  q25 {:.3}  median {:.3}  q75 {:.3}  q90 {:.3}  max {:.3}",
        q(0.0),
        q(0.25),
        q(0.5),
        q(0.75),
        q(0.9),
        q(1.0)
    )
}

fn diagnose(noise: Option<u64>) {
    let cfg = paper_config(noise);
    let k = cfg.base.camera;
    let renderer = SceneRenderer::table_top().unwrap();
    let world_from_des = SceneRenderer::table_top_view().unwrap().to_rigid();
    let mut world_from_init = None;
    let mut drops: Vec<Drop> = Vec::new();
    // Per frame with drops: KLT error of the features the check kept (for comparison), filled
    // after the run (needs the initial points).
    let mut kept_frames: Vec<KeptFrame> = Vec::new();
    let res = run_vision(&cfg, &renderer, &world_from_des, &mut |f| {
        if f.step == 0 {
            world_from_init = Some(f.world_from_cam);
        }
        if !f.inconsistent.is_empty() {
            let depth = DepthImage::new(f.width, f.height, f.depth.to_vec()).unwrap();
            for &(id, u, v, residual) in &f.inconsistent {
                drops.push(Drop {
                    t: f.t,
                    id,
                    u,
                    v,
                    residual,
                    world_from_cam: f.world_from_cam,
                    depth: depth.clone(),
                });
            }
            kept_frames.push((f.world_from_cam, f.tracked.clone()));
        }
        Ok(())
    })
    .unwrap();
    let world_from_init = world_from_init.unwrap();
    let tgt = &res.target_points;
    let init = &res.initial_points;
    let (mut px_drift, mut px_match, mut dz, mut dz_true_px, mut e3, mut resid) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let mut wrongly = 0;
    let mut by_time = std::collections::BTreeMap::<i64, usize>::new();
    for d in &drops {
        let cam_from_world = d.world_from_cam.inverse();
        let cur_from_des = cam_from_world.compose(&world_from_des);
        let i = d.id as usize;
        // The physical point KLT was started on (the match in the first image) and s*_i moved
        // by the true motion.
        let p_trk = cam_from_world.apply(&world_from_init.apply(&init[i]));
        let p_des = cur_from_des.apply(&tgt[i]);
        let (tu, tv) = k.project(&p_trk).unwrap();
        let (su, sv) = k.project(&p_des).unwrap();
        let e_px = ((d.u - tu).powi(2) + (d.v - tv).powi(2)).sqrt();
        px_drift.push(e_px);
        px_match.push(((d.u - su).powi(2) + (d.v - sv).powi(2)).sqrt());
        let z = d.depth.lookup(d.u, d.v).ok();
        let zt = d.depth.lookup(tu, tv).ok();
        if let Some(z) = z {
            dz.push((z - p_trk.z).abs() * 1e3);
            let s = k.back_project(d.u, d.v, z).unwrap();
            let e = (s - p_trk).norm() * 1e3;
            e3.push(e);
            if e_px < 0.5 && e < 2.0 {
                wrongly += 1;
            }
        }
        if let Some(zt) = zt {
            dz_true_px.push((zt - p_trk.z).abs() * 1e3);
        }
        resid.push(d.residual * 1e3);
        *by_time.entry((d.t / 3.0).floor() as i64 * 3).or_default() += 1;
    }
    let mut kept_px = vec![];
    for (w, tracked) in &kept_frames {
        let cfw = w.inverse();
        for &(id, u, v) in tracked {
            let p = cfw.apply(&world_from_init.apply(&init[id as usize]));
            if let Some((tu, tv)) = k.project(&p) {
                kept_px.push(((u - tu).powi(2) + (v - tv).powi(2)).sqrt());
            }
        }
    }
    println!(
        "=== noise {:?}: {} inconsistent drops (summary {:?}), final pose error {:.3}° / {:.2} mm",
        noise,
        drops.len(),
        res.summary.drops,
        res.summary.final_pose_error_deg,
        res.summary.final_pose_error_m * 1e3
    );
    println!("drops per 3 s bin (t0 → n): {by_time:?}");
    println!(
        "KLT error vs true projection of the tracked point (px): {}",
        quantiles(px_drift.clone())
    );
    println!(
        "  ... vs projection of R s*_i + p (incl. matching error) (px): {}",
        quantiles(px_match)
    );
    println!(
        "  ... of the features kept in the same frames (px): {}",
        quantiles(kept_px)
    );
    println!("|depth at KLT pixel − true z| (mm): {}", quantiles(dz));
    println!(
        "|depth at true pixel − true z| (mm): {}",
        quantiles(dz_true_px)
    );
    println!(
        "3D error of s_i vs the true point (mm): {}",
        quantiles(e3.clone())
    );
    println!(
        "residual the check saw (mm, threshold {:.1}): {}",
        5.0,
        quantiles(resid)
    );
    let n = drops.len();
    let cnt = |v: &[f64], lim: f64| v.iter().filter(|x| **x < lim).count();
    println!(
        "pixel error < 0.5 px: {}/{n}, < 1 px: {}/{n}, < 2 px: {}/{n}; 3D error < 2 mm: {}/{n}, < 5 mm: {}/{n}; wrongly dropped (px < 0.5 and 3D < 2 mm): {wrongly}/{n}",
        cnt(&px_drift, 0.5),
        cnt(&px_drift, 1.0),
        cnt(&px_drift, 2.0),
        cnt(&e3, 2.0),
        cnt(&e3, 5.0),
    );
}

#[test]
#[ignore = "a full 60 s vision run; run with --ignored --nocapture"]
fn inconsistent_drops_against_ground_truth() {
    diagnose(None);
}

#[test]
#[ignore = "a full 60 s vision run with D435i noise; run with --ignored --nocapture"]
fn inconsistent_drops_against_ground_truth_with_noise() {
    diagnose(Some(0));
}
