#![cfg(feature = "vision")]
//! Each detector on the paper's main job (`vs3d simulate`, 178° about z, the rendered
//! table-top) and on ViSP's textureless `Castle-simu`, through the release binary (issue #16).
//! Figures measured when these were written are in README "Detectors".

use assert_cmd::Command;
use std::path::Path;

mod common;

fn vs3d() -> Command {
    Command::cargo_bin("vs3d").unwrap()
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

fn main_job(detector: &str, extra: &[&str]) -> serde_json::Value {
    let out = tempfile::tempdir().unwrap();
    vs3d()
        .args([
            "simulate",
            "--detector",
            detector,
            "--keyframes",
            "0",
            "--out",
        ])
        .arg(out.path())
        .args(extra)
        .assert()
        .success();
    summary(out.path())
}

/// SIFT and AKAZE hold at least 80 features at every instant of the 60 s run and end within
/// 0.5° / 2 mm of the true goal (SIFT measured 148 features, 0.023° / 0.23 mm; AKAZE 80,
/// 0.033° / 0.26 mm).
#[test]
fn sift_and_akaze_converge_on_the_main_job_with_80_features_throughout() {
    for d in ["sift", "akaze"] {
        let s = main_job(d, &[]);
        assert_eq!(s["converged"], true, "{d}: {s}");
        let min = s["min_features"].as_u64().unwrap();
        assert!(min >= 80, "{d}: min {min} features");
        let (deg, m) = (
            s["final_pose_error_deg"].as_f64().unwrap(),
            s["final_pose_error_m"].as_f64().unwrap(),
        );
        assert!(deg <= 0.5 && m <= 0.002, "{d}: final {deg}° / {m} m");
    }
}

/// ORB's matched pairs are refined onto their target windows: its first RANSAC fits to
/// 0.17 mm RMS (1.50 mm from the raw keypoints), as precise as SIFT's (0.11 mm).
#[test]
fn orb_matches_are_refined_to_sift_precision() {
    for (d, max_rms) in [("orb", 0.0003), ("sift", 0.0002)] {
        let s = main_job(d, &["--duration", "0.1"]);
        let rms = s["matching"]["rms_residual"].as_f64().unwrap();
        let n = s["matching"]["inliers"].as_u64().unwrap();
        assert!(
            rms <= max_rms && n >= 100,
            "{d}: {n} inliers at RMS {rms} m"
        );
    }
}

/// Frames of a replay within 1° and 1 cm of the ground truth with at least 10 features.
fn within(csv: &Path) -> (usize, usize) {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let cols = [
        col("n_features"),
        col("gt_rot_err_deg"),
        col("gt_trans_err_m"),
    ];
    // Frames without a fit have empty cells: not within.
    let rows: Vec<Vec<f64>> = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            cols.iter()
                .map(|c| f[*c].parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    let ok = rows
        .iter()
        .filter(|r| r[0] >= 10.0 && r[1] <= 1.0 && r[2] <= 0.01)
        .count();
    (rows.len(), ok)
}

/// `sift+orb` on the textureless castle: ORB's corners carry it where SIFT finds almost
/// nothing (SIFT alone: 16 of 40 frames within 1° / 1 cm from frame 1, 1 of 40 from the last).
#[test]
fn sift_orb_fits_castle_simu() {
    let seq = common::visp("Castle-simu");
    for (target, min_ok) in [(Some("1"), 36), (None, 15)] {
        let out = tempfile::tempdir().unwrap();
        let mut c = vs3d();
        c.arg("replay")
            .arg(&seq)
            .args(["--detector", "sift+orb", "--no-plots", "--out"]);
        c.arg(out.path());
        if let Some(t) = target {
            c.args(["--target-frame", t]);
        }
        c.assert().success();
        let (n, ok) = within(&out.path().join("replay.csv"));
        assert_eq!(n, 40, "target {target:?}: {n} frames");
        assert!(
            ok >= min_ok,
            "target {target:?}: {ok} of 40 within 1° / 1 cm"
        );
    }
}

/// The textureless scene (`datasets/scenes/textureless_blocks.json`: flat-shaded blocks, a few
/// dark windows and hatches, like ViSP's castle): ORB and sift+orb close the loop from 30°
/// about z with ground truth (measured: ORB 42 features throughout, 0.025° / 0.15 mm;
/// sift+orb 47, 0.029° / 0.16 mm), where SIFT alone falls to 5 features (0.185° / 2.3 mm).
#[test]
fn corner_detectors_close_the_loop_on_the_textureless_scene() {
    let scene =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/scenes/textureless_blocks.json");
    for d in ["orb", "sift+orb"] {
        let s = main_job(d, &["--scene", scene.to_str().unwrap(), "--angle", "30"]);
        assert_eq!(s["converged"], true, "{d}: {s}");
        let min = s["min_features"].as_u64().unwrap();
        assert!(min >= 30, "{d}: min {min} features");
        let (deg, m) = (
            s["final_pose_error_deg"].as_f64().unwrap(),
            s["final_pose_error_m"].as_f64().unwrap(),
        );
        assert!(deg <= 0.5 && m <= 0.002, "{d}: final {deg}° / {m} m");
    }
}
