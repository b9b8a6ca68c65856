#![cfg(feature = "vision")]
//! The start-up shared by `replay`, `live servo` and `simulate` (`runner::start`): a first
//! frame that does not match the target holds (zero twist) and re-acquires on the following
//! frames in `simulate` too, as it does in `replay` and `live servo`.

mod common;

use assert_cmd::Command;
use std::time::Duration;

fn vs3d() -> Command {
    let mut c = Command::cargo_bin("vs3d").unwrap();
    c.timeout(Duration::from_secs(300));
    c
}

/// The start's error on a fully covered first image (flat grey, no depth).
const COVERED: &str = "the initial image shows nothing to match (0 keypoints detected where it has depth, 0 % of the image): no texture there, a covered lens or too dark an image; check the camera";

fn trajectory(dir: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    common::csv_table(&dir.join("trajectory.csv"))
}

/// A hand over the lens at the start (`--fault-cover 0,0.2,1`: the whole image flat grey, no
/// depth, for the first 0.2 s) at 30°: the first frame has no keypoint match, the camera holds
/// still through the 7 covered frames, and the first uncovered one (step 7) re-acquires; the run
/// then servos to the end. Before the shared start-up, `simulate` failed here (exit 1), and
/// faults did not apply to the first frame.
#[test]
fn simulate_holds_on_a_first_frame_miss_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    let o = vs3d()
        .args(["simulate", "--angle", "30", "--fault-cover", "0,0.2,1"])
        .args(["--duration", "1.5", "--no-plots", "--out"])
        .arg(&out)
        .assert()
        .success()
        .get_output()
        .clone();
    let text = String::from_utf8_lossy(&o.stdout);
    // The camera sees nothing (not: the views share too little of the scene).
    assert!(
        text.contains(&format!("matching:         the first frame did not match the target (1000 reference keypoints): {COVERED}")),
        "{text}"
    );
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["initial_match_error"], COVERED);
    assert_eq!(s["holding_steps"], 7);
    assert_eq!(s["completed"], true);
    // The run's start is the first tracked step (‖e(0)‖ > 0), not the held ones.
    assert!(s["initial_error_norm"].as_f64().unwrap() > 2.0);
    let (h, rows) = trajectory(&out);
    let col = |n: &str| h.iter().position(|x| x == n).unwrap();
    for r in &rows[..7] {
        assert_eq!(r[col("state")], "holding");
        assert_eq!(r[col("n_features")], "0");
        for c in ["vx", "vy", "vz", "wx", "wy", "wz"] {
            assert_eq!(r[col(c)].parse::<f64>().unwrap(), 0.0);
        }
    }
    assert_eq!(rows[7][col("state")], "reacquired");
    let added: usize = rows[7][col("features_added")].parse().unwrap();
    assert!(added >= 100, "{added}");
    assert!(rows[8..].iter().all(|r| r[col("state")] != "holding"));
    // Servoing after the recovery: ‖e‖ falls.
    let e = |r: &Vec<String>| r[col("error_norm")].parse::<f64>().unwrap();
    assert!(e(rows.last().unwrap()) < 0.9 * e(&rows[7]));
    // The points files are the first tracked set.
    let pts: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("target_points.json")).unwrap()).unwrap();
    assert_eq!(pts["points"].as_array().unwrap().len(), added);
}

/// A start no frame ever matches (FAST at 178°: no pair on a rigid motion; the camera holds
/// still, so every frame is the same): `simulate` holds with a zero twist, retries every
/// frame, stops after --reacquire-timeout and says so (exit 3; 4 when the run ends before the
/// timeout, as replay's "never matched"), instead of an error before the first frame.
#[test]
fn simulate_that_never_matches_holds_then_stops_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    let o = vs3d()
        .args([
            "simulate",
            "--axis",
            "0,0,1",
            "--angle",
            "178",
            "--detector",
            "fast",
        ])
        .args(["--duration", "2", "--reacquire-timeout", "0.5", "--out"])
        .arg(&out)
        .assert()
        .code(3)
        .get_output()
        .clone();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("the first frame did not match the target"),
        "{text}"
    );
    assert!(
        text.contains("NEVER MATCHED:    every step held with a zero twist (17 re-acquisition attempts, none matched)"),
        "{text}"
    );
    assert!(
        text.contains("no re-acquisition within 0.500 s (--reacquire-timeout)"),
        "{text}"
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("error: simulate NEVER MATCHED the target: the first frame did not match (matching: 25 matches, 16 with valid depth: no rigid motion is supported by at least 3 well-spread pairs (best consensus 0)), and every step held with a zero twist (17 re-acquisition attempts, none matched)"),
        "{err}"
    );
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["completed"], false);
    assert_eq!(s["holding_steps"], 17);
    assert_eq!(s["reacquisition"]["attempts"], 17);
    let (h, rows) = trajectory(&out);
    let state = h.iter().position(|x| x == "state").unwrap();
    assert_eq!(rows.len(), 17);
    assert!(rows.iter().all(|r| r[state] == "holding"));
    assert!(!out.join("target_points.json").exists());
}

/// A dark first image (every grey level × 0.05: SIFT and ORB find no keypoint, though 94 % of
/// the image has depth) is a camera that sees nothing, in the start's error and in the "NEVER
/// MATCHED" hint; a textured image without a match (`--ratio 0.01`: the ratio test passes
/// none of the 1000 keypoints) keeps the hint about the views. Exit 4 both (never matched).
#[test]
fn simulate_tells_a_blind_start_from_views_that_share_too_little() {
    let dir = tempfile::tempdir().unwrap();
    let run = |flags: &[&str], name: &str| {
        let o = vs3d()
            .args([
                "simulate",
                "--angle",
                "30",
                "--duration",
                "0.2",
                "--keyframes",
                "0",
            ])
            .args(flags)
            .args(["--no-plots", "--out"])
            .arg(dir.path().join(name))
            .assert()
            .code(4)
            .get_output()
            .clone();
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    let err = run(&["--fault-brightness", "0,0.05"], "dark");
    assert!(
        err.contains("error: simulate NEVER MATCHED the target: the first frame did not match (the initial image shows nothing to match (0 keypoints detected where it has depth, 94 % of the image): no texture there, a covered lens or too dark an image; check the camera), and every step held with a zero twist (7 re-acquisition attempts, none matched); the camera saw nothing to match: check the --fault-* flags and the scene's textures"),
        "{err}"
    );
    let err = run(&["--ratio", "0.01"], "no-match");
    assert!(
        err.contains("error: simulate NEVER MATCHED the target: the first frame did not match (no keypoint matches between the target and the initial image (1000 keypoints detected in it): the views share too little of the scene; use a smaller displacement), and every step held with a zero twist (7 re-acquisition attempts, none matched); try a smaller displacement or another --detector"),
        "{err}"
    );
}

/// A recording whose every frame is covered (`record --fault-cover 0,100,1`): `live servo`
/// says why the first frame did not match (its text summary and, without re-acquisition, its
/// error), and `replay`'s "NEVER MATCHED" points at the recording's images, not at the target
/// settings. Exit codes as before: live 0 (the stream ended) and 1, replay 4.
#[test]
fn live_and_replay_say_when_the_camera_saw_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("covered");
    vs3d()
        .args([
            "record",
            "--fault-cover",
            "0,100,1",
            "--duration",
            "0.3",
            "--out",
        ])
        .arg(&rec)
        .assert()
        .success();
    let source = format!("dataset:{}", rec.display());
    let o = vs3d()
        .args(["live", "servo", "--source", &source, "--target"])
        .arg(&rec)
        .assert()
        .code(0)
        .get_output()
        .clone();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains(&format!(
            "first frame:      did not match the target (held, zero twist): {COVERED}"
        )),
        "{text}"
    );
    let o = vs3d()
        .args([
            "live",
            "servo",
            "--source",
            &source,
            "--no-reacquire",
            "--target",
        ])
        .arg(&rec)
        .assert()
        .code(1)
        .get_output()
        .clone();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(&format!("error: {COVERED}")), "{err}");
    let out = dir.path().join("replay");
    let o = vs3d()
        .arg("replay")
        .arg(&rec)
        .args(["--no-plots", "--out"])
        .arg(&out)
        .assert()
        .code(4)
        .get_output()
        .clone();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!("error: replay NEVER MATCHED the target: all 10 frames held with a zero twist (10 re-acquisition attempts); the outputs in {} describe no tracking (the first frame showed nothing to match: check the recording's images and the camera that took them)", out.display())),
        "{err}"
    );
}
