#![cfg(feature = "vision")]
//! The vision loop end to end through the binary: rendered RGB-D frames of the table-top scene,
//! SIFT matching + RANSAC, KLT tracking, the law (9), `vpSimulatorCamera`.
//!
//! Tolerances: measured here (λ = 0.5, 24 s) the final ground-truth pose error is 0.28° / 2.4 mm
//! for the 178° start and 0.24° / 1.3 mm for the 122° one, with 33 and 97 features kept. The
//! assertions allow 1° / 5 mm and ≥ 10 features: 2–4× headroom for run-to-run differences of
//! OpenCV's SIFT and KLT across builds, and still far below what a wrong loop gives (tens of
//! degrees). Convergence is the product's own criterion, ‖e‖ ≤ 1% ‖e(0)‖.

use assert_cmd::Command;
use serde_json::Value;

fn run(args: &[&str]) -> (Value, String) {
    let out = Command::cargo_bin("vs3d")
        .unwrap()
        .args(args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(out.status.success(), "exit {:?}: {stderr}", out.status);
    let stdout = String::from_utf8_lossy(&out.stdout);
    // ViSP prints a few lines of its own to stdout; the JSON object is the last thing printed.
    let i = stdout
        .find("\n{")
        .map(|i| i + 1)
        .unwrap_or_else(|| stdout.find('{').expect("JSON in stdout"));
    (
        serde_json::from_str(&stdout[i..]).expect("summary JSON"),
        stderr,
    )
}

fn check_converged(v: &Value, min_features: u64) {
    assert_eq!(v["mode"], "vision");
    assert_eq!(v["converged"], true, "{v}");
    assert_eq!(v["completed"], true);
    assert!(
        v["final_pose_error_deg"].as_f64().unwrap() < 1.0,
        "{}",
        v["final_pose_error_deg"]
    );
    assert!(
        v["final_pose_error_m"].as_f64().unwrap() < 0.005,
        "{}",
        v["final_pose_error_m"]
    );
    assert!(
        v["min_features"].as_u64().unwrap() >= min_features,
        "{}",
        v["min_features"]
    );
    assert!(v["matching"]["inliers"].as_u64().unwrap() >= 50);
    assert!(v["matching"]["rms_residual"].as_f64().unwrap() < 0.002);
    assert!(v["final_error_norm"].as_f64().unwrap().is_finite());
}

#[test]
fn paper_178deg_start_converges_in_the_vision_loop() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("run");
    let out_s = out.to_str().unwrap();
    let (v, _) = run(&[
        "simulate",
        "--angle",
        "178",
        "--axis",
        "0,0,1",
        "--translation=0,0,-0.12",
        "--lambda",
        "0.5",
        "--duration",
        "24",
        "--json",
        "--keyframes",
        "3",
        "--out",
        out_s,
    ]);
    check_converged(&v, 10);
    // The matched set sees the commanded displacement.
    assert!((v["matching"]["rotation_angle_deg"].as_f64().unwrap() - 178.0).abs() < 0.5);
    // A slow start: the flex of Fig. 3 shows up as inflections of ‖e(t)‖.
    assert!(!v["inflection_times"].as_array().unwrap().is_empty());
    for f in [
        "trajectory.csv",
        "summary.json",
        "error_twist.png",
        "projection_plane.png",
        "image_plane.png",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let frames: Vec<_> = std::fs::read_dir(out.join("frames")).unwrap().collect();
    assert_eq!(frames.len(), 3);
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(csv.lines().next().unwrap().contains("n_features"));
}

#[test]
fn paper_122deg_start_about_the_centroid_converges() {
    let (v, _) = run(&[
        "simulate",
        "--axis=0.2,-0.05,-0.98",
        "--angle",
        "122",
        "--translation=0,0,-0.12",
        "--pivot",
        "centroid",
        "--lambda",
        "0.5",
        "--duration",
        "24",
        "--json",
        "--keyframes",
        "0",
    ]);
    check_converged(&v, 10);
}

#[test]
fn vision_mode_bad_inputs_fail_cleanly() {
    let fail = |args: &[&str], needle: &str| {
        let out = Command::cargo_bin("vs3d")
            .unwrap()
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} should fail");
        assert!(!err.contains("panicked"), "{err}");
        assert!(err.to_lowercase().contains(needle), "{args:?}: {err}");
    };
    // Looking away from the scene: nothing to match.
    fail(
        &[
            "simulate",
            "--axis",
            "1,0,0",
            "--angle",
            "100",
            "--translation=0,0,0",
            "--duration",
            "1",
            "--keyframes",
            "0",
        ],
        "match",
    );
    fail(
        &["simulate", "--target", "x.json", "--duration", "1"],
        "--target",
    );
    fail(
        &["simulate", "--ignore-fov", "--duration", "1"],
        "--ignore-fov",
    );
    fail(&["simulate", "--ratio", "1.5", "--duration", "1"], "ratio");
    fail(
        &["simulate", "--klt-window", "0", "--duration", "1"],
        "window",
    );
}

/// Regression: ViSP 3.5's vpImageSimulator::setCameraPosition segfaulted for a quad wholly
/// behind the camera (found with a start looking away from the scene). Render from many random
/// poses, including ones facing away: every call must return.
#[test]
fn renderer_survives_random_poses_including_looking_away() {
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};
    let r = vs3d::vision::SceneRenderer::table_top().unwrap();
    let k = vs3d::camera::Intrinsics::d435i();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for _ in 0..60 {
        let eye = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(0.05..1.5),
        );
        let at = Vector3::new(
            rng.gen_range(-2.0..2.0),
            rng.gen_range(-2.0..2.0),
            rng.gen_range(-1.0..3.0),
        );
        let Ok(world_from_cam) = vs3d::vision::look_at(&eye, &at, &Vector3::new(0.3, 1.0, 0.1))
        else {
            continue;
        };
        let f = r.render(&k, &world_from_cam.inverse()).unwrap();
        assert_eq!(f.depth.len(), 640 * 480);
        assert!(f.depth.iter().all(|z| z.is_finite() && *z >= 0.0));
    }
}

/// Section III-B in the vision loop: a small central object seen near the image corner (the
/// initial FoV ellipse crosses the border), with --fov-guard: phase 1 is a pure translation
/// (ω = 0), phase 2 starts in finite time, and the run converges without losing features to
/// the image border.
#[test]
fn fov_guard_two_phases_in_the_vision_loop() {
    let scene = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/datasets/scenes/central_object.json"
    );
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("fov");
    let (v, _) = run(&[
        "simulate",
        "--scene",
        scene,
        "--axis",
        "0,0,1",
        "--angle",
        "40",
        "--translation=0.3,0.18,-0.1",
        "--pivot",
        "centroid",
        "--lambda",
        "0.5",
        "--duration",
        "15",
        "--fov-guard",
        "--json",
        "--keyframes",
        "0",
        "--no-plots",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(v["fov"]["initial_inside"], false);
    assert_eq!(v["fov"]["target_inside"], true);
    assert!(v["recovery"]["gamma"].as_f64().is_some());
    let p2 = v["phase2_start"].as_f64().unwrap();
    assert!(p2 > 0.0 && p2 < 10.0, "{p2}");
    assert!(v["phases"]["phase1_steps"].as_u64().unwrap() > 0);
    assert_eq!(v["drops"]["outside"], 0);
    assert_eq!(v["converged"], true);
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f[12] == "1" {
            assert!(
                f[7..10].iter().all(|w| w.parse::<f64>().unwrap() == 0.0),
                "phase 1 must not rotate: {line}"
            );
        }
    }
}

#[test]
fn scene_file_errors_are_clear() {
    let d = tempfile::tempdir().unwrap();
    let bad = d.path().join("bad.json");
    std::fs::write(&bad, "{\"quads\": [}").unwrap();
    let missing_tex = d.path().join("tex.json");
    std::fs::write(&missing_tex, r#"{"quads": [{"top_left": [0,0,0], "right": [1,0,0], "down": [0,-1,0], "texture": "nope/none.png"}], "view": {"eye": [0,0,1], "target": [0,0,0], "up": [0,1,0]}}"#).unwrap();
    for (p, needle) in [
        (bad.to_str().unwrap(), "scene file"),
        (missing_tex.to_str().unwrap(), "texture"),
        ("/nonexistent/scene.json", "cannot read scene file"),
    ] {
        let out = Command::cargo_bin("vs3d")
            .unwrap()
            .args(["simulate", "--scene", p, "--duration", "1"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert!(!err.contains("panicked"), "{err}");
        assert!(err.contains(needle), "{err}");
    }
}
