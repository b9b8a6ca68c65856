#![cfg(feature = "vision")]
//! The start-up shared by `replay`, `live servo` and `simulate` (`runner::start`): a first
//! frame that does not match the target holds (zero twist) and re-acquires on the following
//! frames in `simulate` too, as it does in `replay` and `live servo`.

use assert_cmd::Command;
use std::time::Duration;

fn vs3d() -> Command {
    let mut c = Command::cargo_bin("vs3d").unwrap();
    c.timeout(Duration::from_secs(300));
    c
}

fn trajectory(dir: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let mut lines = text.lines();
    let h = lines.next().unwrap().split(',').map(String::from).collect();
    (
        h,
        lines
            .map(|l| l.split(',').map(String::from).collect())
            .collect(),
    )
}

/// FAST at 26° with D435i-like noise (seed 5): the first frame has 5 pairs on one rigid
/// motion (6 needed), the camera holds still, and frame 1 (other noise) re-acquires 6 features;
/// the run then servos to the end. Before the shared start-up, `simulate` failed here (exit 1).
#[test]
fn simulate_holds_on_a_first_frame_miss_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    let o = vs3d()
        .args([
            "simulate",
            "--axis",
            "0,0,1",
            "--angle",
            "26",
            "--detector",
            "fast",
        ])
        .args([
            "--duration",
            "1",
            "--d435i-noise",
            "--seed",
            "5",
            "--no-plots",
            "--out",
        ])
        .arg(&out)
        .assert()
        .success()
        .get_output()
        .clone();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("matching:         the first frame did not match the target (482 reference keypoints): 29 matches, 15 with valid depth, only 5 agree on one rigid motion"),
        "{text}"
    );
    assert!(
        text.contains(
            "first frame:      held (zero twist) until t = 0.033 s, where a re-acquisition matched"
        ),
        "{text}"
    );
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert!(s["initial_match_error"]
        .as_str()
        .unwrap()
        .contains("only 5 agree on one rigid motion"));
    assert_eq!(s["holding_steps"], 1);
    assert_eq!(s["completed"], true);
    // The run's start is the first tracked step (‖e(0)‖ > 0), not the held one.
    assert!(s["initial_error_norm"].as_f64().unwrap() > 0.3);
    let (h, rows) = trajectory(&out);
    let col = |n: &str| h.iter().position(|x| x == n).unwrap();
    assert_eq!(rows[0][col("state")], "holding");
    for c in ["vx", "vy", "vz", "wx", "wy", "wz"] {
        assert_eq!(rows[0][col(c)].parse::<f64>().unwrap(), 0.0);
    }
    assert_eq!(rows[1][col("state")], "reacquired");
    assert_eq!(rows[1][col("features_added")], "6");
    assert!(rows[2..].iter().all(|r| r[col("state")] != "holding"));
    // The points files are the first tracked set.
    let pts: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("target_points.json")).unwrap()).unwrap();
    assert_eq!(pts["points"].as_array().unwrap().len(), 6);
}

/// A start no frame ever matches (FAST at 178°: one pair on a rigid motion; the camera holds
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
        err.contains("error: simulate NEVER MATCHED the target: the first frame did not match (matching: 41 matches, 22 with valid depth: no rigid motion is supported by at least 3 well-spread pairs (best consensus 1)), and every step held with a zero twist (17 re-acquisition attempts, none matched)"),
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
