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

/// The must-show of issue #16 on the main job (60 s, 178°): converged, at least 80 features at
/// every instant, and within 0.5° / 2 mm of the true goal at the end.
fn converges_with_80_features_throughout(detector: &str, extra: &[&str]) {
    let s = main_job(detector, extra);
    let d = format!("{detector} {extra:?}");
    assert_eq!(s["converged"], true, "{d}: {s}");
    let min = s["min_features"].as_u64().unwrap();
    assert!(min >= 80, "{d}: min {min} features");
    let (deg, m) = (
        s["final_pose_error_deg"].as_f64().unwrap(),
        s["final_pose_error_m"].as_f64().unwrap(),
    );
    assert!(deg <= 0.5 && m <= 0.002, "{d}: final {deg}° / {m} m");
}

/// Measured: 167 features at least, 0.023° / 0.22 mm.
#[test]
fn sift_converges_on_the_main_job_with_80_features_throughout() {
    converges_with_80_features_throughout("sift", &[]);
}

/// Measured: 80 features at least, 0.033° / 0.26 mm.
#[test]
fn akaze_converges_on_the_main_job_with_80_features_throughout() {
    converges_with_80_features_throughout("akaze", &[]);
}

/// ORB's keypoints spread over a grid, its first set completed by guided candidates and
/// its re-acquisitions guided by the tracked set's motion (measured: 101 features at least,
/// 0.053° / 0.49 mm; before: stopped at 19.8 s, 161° off).
#[test]
fn orb_converges_on_the_main_job_with_80_features_throughout() {
    converges_with_80_features_throughout("orb", &[]);
}

#[test]
fn orb_converges_on_the_main_job_with_d435i_noise() {
    converges_with_80_features_throughout("orb", &["--d435i-noise"]);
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

/// The default detector (`sift+orb`) on the textureless castle: from frame 1 all 40 frames
/// and at least 36 within 1° / 1 cm (measured 40); from the last frame exit 0 and at least 15
/// (measured 18). SIFT alone: 16 and 1.
#[test]
fn default_detector_fits_castle_simu() {
    let seq = common::visp("Castle-simu");
    for (target, min_ok) in [(Some("1"), 36), (None, 15)] {
        let out = tempfile::tempdir().unwrap();
        let mut c = vs3d();
        c.arg("replay").arg(&seq).args(["--no-plots", "--out"]);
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

fn median(mut x: Vec<f64>) -> f64 {
    x.sort_by(f64::total_cmp);
    let n = x.len();
    if n % 2 == 1 {
        x[n / 2]
    } else {
        (x[n / 2 - 1] + x[n / 2]) / 2.0
    }
}

/// The default detector on ViSP's textured castel, default flags: median at least 60 features
/// and median rigid RMS at most 3 mm (measured: 181.5 features, 1.16 mm).
#[test]
fn default_detector_on_castel() {
    let seq = common::visp("castel");
    let out = tempfile::tempdir().unwrap();
    vs3d()
        .arg("replay")
        .arg(&seq)
        .args(["--no-plots", "--out"])
        .arg(out.path())
        .assert()
        .success();
    let text = std::fs::read_to_string(out.path().join("replay.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (nf, rms) = (col("n_features"), col("rigid_rms"));
    let (mut feats, mut rmss) = (vec![], vec![]);
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        feats.push(f[nf].parse::<f64>().unwrap());
        if let Ok(r) = f[rms].parse::<f64>() {
            rmss.push(r);
        }
    }
    assert!(!rmss.is_empty(), "no frame of castel has a rigid fit");
    let (mf, mr) = (median(feats), median(rmss));
    assert!(
        mf >= 60.0 && mr <= 0.003,
        "castel: median {mf} features, median rigid RMS {mr} m"
    );
}

/// The textureless scene (`datasets/scenes/textureless_blocks.json`: flat-shaded blocks, a few
/// dark windows and hatches, like ViSP's castle): ORB and sift+orb close the loop from 30°
/// about z with ground truth (measured: ORB 48 features throughout, 0.024° / 0.13 mm;
/// sift+orb 53, 0.029° / 0.15 mm), where SIFT alone falls to 5 features (0.185° / 2.3 mm).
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
