#![cfg(feature = "vision")]
//! The vision loop end to end through the binary: rendered RGB-D frames of the table-top scene,
//! SIFT matching + RANSAC, KLT tracking, the law (9), `vpSimulatorCamera`.
//!
//! Tolerances: measured here (λ = 0.5, 24 s) the final ground-truth pose error is 0.28° / 2.4 mm
//! for the 178° start and 0.24° / 1.3 mm for the 122° one, with 33 and 97 features kept. The
//! assertions allow 1° / 5 mm and ≥ 10 features: 2–4× headroom for run-to-run differences of
//! OpenCV's SIFT and KLT across builds, and still far below what a wrong loop gives (tens of
//! degrees). Convergence is the product's own criterion, ‖e‖ ≤ 1% ‖e(0)‖.

mod common;
/// The report's starts (`vs3d paper`), shared instead of written again.
#[path = "../src/cli/paper/scenario.rs"]
mod scenario;

use assert_cmd::Command;
use common::copy_dir;
use scenario::Scenario;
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
    let sc = Scenario::new()
        .arg("simulate")
        .args(Scenario::fig3_pose().words().iter().cloned())
        .lambda("0.5")
        .duration(24.0)
        .arg("--json")
        .flag("--keyframes", 3)
        .flag("--out", out_s);
    let (v, _) = run(&sc.strs());
    // Regression (issue #8, "the 178° run drops its tracks"): frame-to-frame KLT crept 3–4 px
    // during the rotation and the rigid-consistency check dropped ~176 of ~220 tracks; with
    // anchoring to the first frame (src/frontend/anchor.rs) ~156 remain (measured) and the
    // final pose error is ~0.04°.
    check_converged(&v, 100);
    assert!(
        v["drops"]["inconsistent"].as_u64().unwrap() < 60,
        "{}",
        v["drops"]
    );
    assert!(v["final_pose_error_deg"].as_f64().unwrap() < 0.2);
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
    let sc = Scenario::new()
        .arg("simulate")
        .args(Scenario::pose_122().words().iter().cloned())
        .lambda("0.5")
        .duration(24.0)
        .arg("--json")
        .flag("--keyframes", 0);
    let (v, _) = run(&sc.strs());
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
    // The report's Fig. 8 start (`vs3d paper`), written once in scenario.rs.
    let sc = Scenario::new()
        .arg("simulate")
        .args(
            Scenario::fig8_central(scene)
                .duration(15.0)
                .words()
                .iter()
                .cloned(),
        )
        .args(["--fov-guard", "--json", "--keyframes", "0", "--no-plots"])
        .flag("--out", out.to_str().unwrap());
    let (v, _) = run(&sc.strs());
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

fn seq_dir(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("datasets/sequences")
        .join(name)
}

fn vs3d_out(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::cargo_bin("vs3d")
        .unwrap()
        .args(args)
        .output()
        .unwrap()
}

/// A record with a bad argument (here a missing scene file, only found by loading it) creates
/// no directory.
#[test]
fn bad_record_creates_no_directory() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("rec");
    let o = vs3d_out(&[
        "record".as_ref(),
        "--scene".as_ref(),
        "/nonexistent/scene.json".as_ref(),
        "--duration".as_ref(),
        "0.2".as_ref(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert!(!o.status.success());
    assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
    assert!(!out.exists(), "record created {}", out.display());
}

/// Recording settings are range-checked by key, and a replay that fails its checks leaves an
/// existing OUT/replay.csv untouched.
#[test]
fn bad_recording_settings_fail_and_leave_outputs_alone() {
    let d = tempfile::tempdir().unwrap();
    let seq = d.path().join("seq");
    copy_dir(&seq_dir("vision-178deg"), &seq);
    let manifest = seq.join("sequence.json");
    let original: Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest).unwrap()).unwrap();
    let out = d.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("replay.csv"), "previous run\n").unwrap();
    for (key, value) in [
        ("klt_window", serde_json::json!(1e30)),
        ("klt_window", serde_json::json!(-3)),
        ("klt_window", serde_json::json!(2.5)),
        ("max_keypoints", serde_json::json!(1e12)),
        ("klt_levels", serde_json::json!("3")),
        ("lambda", serde_json::json!(-0.5)),
        ("max_linear", serde_json::json!(0)),
        ("ratio", serde_json::json!(1.5)),
        ("border", serde_json::json!(-1)),
    ] {
        let mut m = original.clone();
        m["recording"][key] = value.clone();
        std::fs::write(&manifest, serde_json::to_string_pretty(&m).unwrap()).unwrap();
        let o = vs3d_out(&[
            "replay".as_ref(),
            seq.as_os_str(),
            "--out".as_ref(),
            out.as_os_str(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{key} = {value} should fail");
        assert!(!err.contains("panicked"), "{err}");
        assert!(err.contains(key), "{key} = {value}: {err}");
        assert_eq!(
            std::fs::read_to_string(out.join("replay.csv")).unwrap(),
            "previous run\n",
            "{key} = {value} touched replay.csv"
        );
        assert!(!out.join("replay.csv.partial").exists());
    }
}

/// `dropped_before` (the last replay.csv column) counts the frames missing in the recording
/// before each row; over the rows it adds up to the summary's dropped frames.
#[test]
fn replay_csv_counts_dropped_frames() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let seq = seq_dir("faults-dropped-frames-depth-holes");
    let o = vs3d_out(&[
        "replay".as_ref(),
        seq.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--no-plots".as_ref(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("replay.json")).unwrap()).unwrap();
    let csv = std::fs::read_to_string(out.join("replay.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let frame_col = header.iter().position(|c| *c == "frame").unwrap();
    let dropped_col = header.iter().position(|c| *c == "dropped_before").unwrap();
    let mut prev: Option<u64> = None;
    let mut total = 0;
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let frame: u64 = f[frame_col].parse().unwrap();
        let dropped: u64 = f[dropped_col].parse().unwrap();
        assert_eq!(dropped, prev.map(|p| frame - p - 1).unwrap_or(0), "{l}");
        total += dropped;
        prev = Some(frame);
    }
    assert!(total > 0, "the fault sequence has dropped frames");
    assert_eq!(summary["dropped_frames"].as_u64(), Some(total));
}

/// `vs3d regress ROOT` finds sequences at any depth below ROOT (only those with expected/), and
/// a NaN or an empty cell in the expected output is a failure, never a pass.
#[test]
fn regress_discovers_recursively_and_fails_on_nan_or_empty() {
    let d = tempfile::tempdir().unwrap();
    let s1 = d.path().join("group/deeper/s1");
    copy_dir(&seq_dir("vision-178deg"), &s1);
    let s2 = d.path().join("s2");
    copy_dir(&seq_dir("vision-178deg"), &s2);
    std::fs::remove_dir_all(s2.join("expected")).unwrap();
    let regress = || {
        let o = vs3d_out(&["regress".as_ref(), d.path().as_os_str(), "--json".as_ref()]);
        let stdout = String::from_utf8_lossy(&o.stdout).to_string();
        let i = stdout.find("\n[").map(|i| i + 1).unwrap_or(0);
        let v: Value = serde_json::from_str(&stdout[i..]).expect("JSON outcomes");
        (o.status.code(), v)
    };
    let (code, v) = regress();
    assert_eq!(code, Some(0), "{v}");
    let seqs = v.as_array().unwrap();
    assert_eq!(seqs.len(), 1, "{v}");
    assert!(seqs[0]["sequence"].as_str().unwrap().ends_with("s1"));
    let csv_path = s1.join("expected/replay.csv");
    let good = std::fs::read_to_string(&csv_path).unwrap();
    let poison = |col: usize, with: &str| {
        let mut out = String::new();
        for (i, l) in good.lines().enumerate() {
            let mut f: Vec<&str> = l.split(',').collect();
            if i == 3 {
                f[col] = with;
            }
            out += &f.join(",");
            out += "\n";
        }
        std::fs::write(&csv_path, out).unwrap();
    };
    // error_norm (column 3) NaN, then empty; gt_rot_err_deg (column 20) empty.
    for (col, with) in [(3, "NaN"), (3, ""), (20, ""), (20, "NaN")] {
        poison(col, with);
        let (code, v) = regress();
        assert_eq!(code, Some(1), "column {col} = '{with}' must fail: {v}");
        assert_eq!(v[0]["pass"], false);
    }
}

/// Each injected fault (issue #8's list: an occluder passing through the view, a cover over
/// the whole image, a brightness change, motion blur, depth holes) ends in a completed run or
/// a clean stop with a reason: exit 0 or 3, never a signal or `panicked`, finite twists in
/// every row, a zero twist on every holding row and last after a stop. With re-acquisition and
/// hold-and-recover, every one of them completes.
#[test]
fn injected_faults_end_in_a_completed_run_or_a_clean_stop() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &[&str]); 6] = [
        ("occluder", &["--fault-occluder", "0.5,2,0.5"]),
        ("dropped", &["--fault-drop", "10,11,12,13,14"]),
        ("cover", &["--fault-cover", "0.5,1.2,1"]),
        ("brightness", &["--fault-brightness", "0.5,1.6"]),
        ("blur", &["--fault-blur", "0.5,1.5,9"]),
        ("holes", &["--fault-holes", "10,11,12,13"]),
    ];
    let mut stopped = 0;
    for (name, flags) in cases {
        let out_dir = dir.path().join(name);
        let mut args = vec![
            "simulate",
            "--duration",
            "2.5",
            "--dt",
            "0.0666666666667",
            "--lambda",
            "0.5",
            "--keyframes",
            "0",
            "--no-plots",
            "--json",
            "--out",
        ];
        let od = out_dir.to_str().unwrap().to_string();
        args.push(&od);
        args.extend_from_slice(flags);
        let out = Command::cargo_bin("vs3d")
            .unwrap()
            .args(&args)
            .timeout(std::time::Duration::from_secs(300))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{name}: {stderr}");
        let code = out
            .status
            .code()
            .unwrap_or_else(|| panic!("{name}: killed by a signal"));
        assert!(code == 0 || code == 3, "{name}: exit {code}: {stderr}");
        let summary: Value =
            serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
                .unwrap();
        if code == 3 {
            stopped += 1;
            let reason = summary["stop_reason"].as_str().unwrap_or("");
            assert!(reason.contains("camera stopped"), "{name}: {reason}");
        } else {
            assert_eq!(summary["completed"], true, "{name}");
        }
        let csv = std::fs::read_to_string(out_dir.join("trajectory.csv")).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        let state_col = header.iter().position(|c| *c == "state").unwrap();
        let mut holding = 0;
        let rows: Vec<Vec<f64>> = csv
            .lines()
            .skip(1)
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                let twist: Vec<f64> = f[4..10].iter().map(|x| x.parse::<f64>().unwrap()).collect();
                if f[state_col] == "holding" {
                    holding += 1;
                    assert!(
                        twist.iter().all(|x| *x == 0.0),
                        "{name}: holding with a twist: {l}"
                    );
                    assert!(
                        f[1..4].iter().all(|x| x.is_empty()),
                        "{name}: no error while holding: {l}"
                    );
                }
                twist
            })
            .collect();
        assert!(rows.len() > 5, "{name}: {} rows", rows.len());
        assert!(
            rows.iter().all(|r| r.iter().all(|x| x.is_finite())),
            "{name}"
        );
        if name == "dropped" {
            // 2.5 s at 15 Hz is 38 steps; 5 of them never reach the loop, so no row.
            assert_eq!(rows.len(), 38 - 5, "{name}");
        }
        if name == "cover" {
            // 0.5–1.2 s at 15 Hz: the covered frames hold, and the run goes on after them.
            assert!(holding >= 9, "{name}: {holding} holding rows");
            assert_eq!(
                summary["reacquisition"]["successes"]
                    .as_u64()
                    .map(|s| s >= 1),
                Some(true),
                "{name}"
            );
        }
        if code == 3 {
            assert!(rows.last().unwrap().iter().all(|x| *x == 0.0), "{name}");
        }
    }
    assert_eq!(stopped, 0, "{stopped} runs stopped");
}

/// `record` writes what the loop saw: with `--fault-holes`, the recorded depth of those steps
/// has the hole (and the other steps do not).
#[test]
fn record_writes_the_faulted_frames_the_loop_saw() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    let out = Command::cargo_bin("vs3d")
        .unwrap()
        .args([
            "record",
            "--duration",
            "0.4",
            "--dt",
            "0.0666666666667",
            "--lambda",
            "0.5",
            "--fault-holes",
            "2",
            "--out",
        ])
        .arg(&seq)
        .timeout(std::time::Duration::from_secs(300))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = vs3d::dataset::Sequence::open(&seq, None).unwrap();
    let centre_depth = |i: usize| {
        let f = s.load(&s.frames[i], "frame").unwrap();
        let (w, h) = (f.depth.width, f.depth.height);
        f.depth.data[(h / 2 * w + w / 2) as usize]
    };
    assert_eq!(centre_depth(2), 0.0, "step 2 has the hole");
    assert!(centre_depth(1) > 0.0 && centre_depth(3) > 0.0);
}

/// Hold, then give up: with the whole view covered from 0.5 s on, the camera holds still (zero
/// twist, `holding`) while re-acquisition keeps failing, and after `--reacquire-timeout` the run
/// stops with the reason (exit 3), its last command a zero twist.
#[test]
fn holding_past_the_reacquire_timeout_stops_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let out = Command::cargo_bin("vs3d")
        .unwrap()
        .args([
            "simulate",
            "--duration",
            "3",
            "--dt",
            "0.0666666666667",
            "--lambda",
            "0.5",
            "--keyframes",
            "0",
            "--no-plots",
            "--json",
            "--fault-cover",
            "0.5,10,1",
            "--reacquire-timeout",
            "0.6",
            "--out",
        ])
        .arg(&out_dir)
        .timeout(std::time::Duration::from_secs(300))
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    let reason = summary["stop_reason"].as_str().unwrap();
    assert!(
        reason.contains("no re-acquisition within 0.600 s") && reason.contains("camera stopped"),
        "{reason}"
    );
    let csv = std::fs::read_to_string(out_dir.join("trajectory.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let t_last: f64 = rows.last().unwrap()[0].parse().unwrap();
    // Held from the first covered frame (t ≈ 0.53 s) for 0.6 s.
    assert!((1.1..1.3).contains(&t_last), "stopped at {t_last} s");
    let holding: Vec<&Vec<&str>> = rows.iter().filter(|r| r[13] == "holding").collect();
    assert!(holding.len() >= 9, "{} holding rows", holding.len());
    for r in &holding {
        assert!(
            r[4..10].iter().all(|x| x.parse::<f64>().unwrap() == 0.0),
            "{r:?}"
        );
    }
    assert_eq!(rows.last().unwrap()[13], "holding");
    assert!(
        summary["holding_time_s"].as_f64().unwrap() >= 0.59,
        "{summary}"
    );
}

/// Twelve frames lost at full speed (λ = 1): the next frame is far from where the
/// constant-velocity prediction puts the tracks. KLT searches them over the finest level first
/// (`PREDICTED_KLT_LEVELS`); when most fail there, every track is searched again over all
/// levels from the prediction and the drift motion fitted again. A handful of tracks survives
/// such a gap, and they may be wrong but agree with each other: re-acquisition then needs a
/// fresh consensus of its own, not their motion (`FRESH_MIN_INLIERS`). Before that rule the gap
/// at steps 85–96 ended holding with no feature (not converged, 114° off) and the one at 95–106
/// "converged" 65.8° from the goal on three wrong tracks; 90–101 went through. Measured with
/// it: 7, 9 and 16 features at the fewest, 0.003° from the goal.
fn twelve_frames_lost_at_full_speed(first: u32) {
    let drops: Vec<String> = (first..first + 12).map(|i| i.to_string()).collect();
    let drops = drops.join(",");
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("run");
    let (v, _) = run(&[
        "simulate",
        "--detector",
        "sift",
        "--lambda",
        "1",
        "--duration",
        "20",
        "--fault-drop",
        &drops,
        "--json",
        "--no-plots",
        "--keyframes",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(v["converged"], true, "gap from step {first}: {v}");
    assert!(
        v["final_pose_error_deg"].as_f64().unwrap() < 0.5
            && v["final_pose_error_m"].as_f64().unwrap() < 0.002,
        "gap from step {first}: final pose error {}° / {} m",
        v["final_pose_error_deg"],
        v["final_pose_error_m"]
    );
    assert!(
        v["min_features"].as_u64().unwrap() >= 5,
        "gap from step {first}: {} features at the fewest",
        v["min_features"]
    );
}

#[test]
fn a_gap_of_twelve_frames_from_step_85_is_recovered_by_a_fresh_consensus() {
    twelve_frames_lost_at_full_speed(85);
}

#[test]
fn a_gap_of_twelve_frames_from_step_90_is_tracked_through() {
    twelve_frames_lost_at_full_speed(90);
}

#[test]
fn a_gap_of_twelve_frames_from_step_95_does_not_converge_on_wrong_tracks() {
    twelve_frames_lost_at_full_speed(95);
}
