//! Integration tests: run the real `vs3d` binary on real files (CLI contracts of issue #2).

/// The report's starts (`vs3d paper`), shared instead of written again.
#[path = "../src/cli/paper/scenario.rs"]
mod scenario;

use assert_cmd::Command;
use scenario::Scenario;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn vs3d() -> Command {
    Command::cargo_bin("vs3d").expect("binary built")
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn points_json(pts: &[[f64; 3]]) -> String {
    serde_json::json!({ "points": pts }).to_string()
}

fn target() -> Vec<[f64; 3]> {
    let v: Value = serde_json::from_str(include_str!("../datasets/paper_target_37.json")).unwrap();
    v["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            [
                p[0].as_f64().unwrap(),
                p[1].as_f64().unwrap(),
                p[2].as_f64().unwrap(),
            ]
        })
        .collect()
}

/// s_i = R(z, θ) s*_i + p.
fn rotate_z(t: &[[f64; 3]], deg: f64, p: [f64; 3]) -> Vec<[f64; 3]> {
    let (s, c) = deg.to_radians().sin_cos();
    t.iter()
        .map(|q| {
            [
                c * q[0] - s * q[1] + p[0],
                s * q[0] + c * q[1] + p[1],
                q[2] + p[2],
            ]
        })
        .collect()
}

fn run_json(cmd: &mut Command) -> Value {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "exit {:?}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}

fn assert_clean_failure(cmd: &mut Command, needle: &str) {
    let out = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "should fail: {needle}");
    assert!(!err.contains("panicked"), "panic: {err}");
    assert!(
        err.to_lowercase().contains(&needle.to_lowercase()),
        "stderr lacks '{needle}': {err}"
    );
    assert!(out.stdout.is_empty() || !String::from_utf8_lossy(&out.stdout).contains("NaN"));
}

#[test]
fn diagnose_json_contract_178deg() {
    let d = tempfile::tempdir().unwrap();
    let t = target();
    let tp = write(d.path(), "t.json", &points_json(&t));
    let cp = write(
        d.path(),
        "c.json",
        &points_json(&rotate_z(&t, 178.0, [0.0, 0.0, -0.12])),
    );
    let v = run_json(
        vs3d()
            .args(["diagnose", "--target"])
            .arg(&tp)
            .arg("--current")
            .arg(&cp)
            .args(["--lambda", "0.5", "--camera", "d435i", "--json"]),
    );
    assert_eq!(v["n"], 37);
    let tw: Vec<f64> = v["twist"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(tw.len(), 6);
    // ‖e‖² = ‖e_I‖² + ‖e_N‖² (orthogonal projections).
    let (e, ei, en) = (
        v["error_norm"].as_f64().unwrap(),
        v["e_I_norm"].as_f64().unwrap(),
        v["e_N_norm"].as_f64().unwrap(),
    );
    assert!((e * e - ei * ei - en * en).abs() < 1e-9);
    let rig = &v["rigid"];
    assert!((rig["rotation_angle_deg"].as_f64().unwrap() - 178.0).abs() < 1e-6);
    assert!((rig["rotation_axis"][2].as_f64().unwrap() - 1.0).abs() < 1e-6);
    assert!((rig["translation"][2].as_f64().unwrap() + 0.12).abs() < 1e-9);
    assert!(rig["rms_residual"].as_f64().unwrap() < 1e-9);
    let eq = v["equilibria"].as_array().unwrap();
    assert_eq!(eq.len(), 3);
    let ev: Vec<f64> = eq
        .iter()
        .map(|e| e["eigenvalue"].as_f64().unwrap())
        .collect();
    assert!(ev[0] >= ev[1] && ev[1] >= ev[2]);
    for e in eq {
        assert_eq!(e["axis"].as_array().unwrap().len(), 3);
        assert!(e["error_norm"].as_f64().unwrap() > 0.0);
    }
    assert_eq!(v["slow_start"]["warning"], true);
    // ω = λ sin θ r̂ about the eigen-axis nearest z (r = z is close to an eigenvector here).
    assert!(
        (tw[5] - 0.5 * 178f64.to_radians().sin()).abs() < 5e-3,
        "{tw:?}"
    );
    for key in [
        "features_in_image",
        "initial_inside",
        "target_inside",
        "guaranteed",
    ] {
        assert!(v["fov"][key].is_boolean(), "fov.{key}");
    }
    assert_eq!(v["fov"]["features_in_image"], true);
}

#[test]
fn diagnose_readable_report() {
    let d = tempfile::tempdir().unwrap();
    let t = target();
    let tp = write(d.path(), "t.json", &points_json(&t));
    let cp = write(
        d.path(),
        "c.json",
        &points_json(&rotate_z(&t, 30.0, [0.01, 0.0, 0.0])),
    );
    let out = vs3d()
        .args(["diagnose", "--target"])
        .arg(&tp)
        .arg("--current")
        .arg(&cp)
        .output()
        .unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("undesired equilibria") && s.contains("FoV"),
        "{s}"
    );
}

#[test]
fn diagnose_bad_inputs() {
    let d = tempfile::tempdir().unwrap();
    let t = target();
    let tp = write(d.path(), "t.json", &points_json(&t));
    let diag = |c: &Path, extra: &[&str]| {
        let mut cmd = vs3d();
        cmd.args(["diagnose", "--target"])
            .arg(&tp)
            .arg("--current")
            .arg(c)
            .args(extra)
            .arg("--json");
        cmd
    };
    assert_clean_failure(
        &mut diag(&d.path().join("missing.json"), &[]),
        "cannot read",
    );
    let bad = write(d.path(), "bad.json", "{\"points\": [[0, 0, 1], ");
    assert_clean_failure(&mut diag(&bad, &[]), "not valid JSON");
    let nan = write(d.path(), "nan.json", "{\"points\": [[NaN, 0, 1]]}");
    assert_clean_failure(&mut diag(&nan, &[]), "JSON");
    let few = write(d.path(), "few.json", &points_json(&t[..5]));
    assert_clean_failure(&mut diag(&few, &[]), "differ in size");
    let mut neg = t.clone();
    neg[4][2] = -0.1;
    let negp = write(d.path(), "neg.json", &points_json(&neg));
    assert_clean_failure(&mut diag(&negp, &[]), "z = ");
    let ok = write(d.path(), "ok.json", &points_json(&t));
    assert_clean_failure(&mut diag(&ok, &["--lambda", "0"]), "gain");
    assert_clean_failure(&mut diag(&ok, &["--lambda=-1"]), "gain");
    let line: Vec<[f64; 3]> = (0..6).map(|i| [0.02 * i as f64, 0.0, 0.5]).collect();
    let lp = write(d.path(), "line.json", &points_json(&line));
    let mut cmd = vs3d();
    cmd.args(["diagnose", "--target"])
        .arg(&lp)
        .arg("--current")
        .arg(&lp)
        .arg("--json");
    assert_clean_failure(&mut cmd, "collinear");
    let two = write(d.path(), "two.json", &points_json(&t[..2]));
    let mut cmd = vs3d();
    cmd.args(["diagnose", "--target"])
        .arg(&two)
        .arg("--current")
        .arg(&two)
        .arg("--json");
    assert_clean_failure(&mut cmd, "at least 3");
    let shape = write(d.path(), "shape.json", "{\"pts\": []}");
    assert_clean_failure(&mut diag(&shape, &[]), "points");
}

#[test]
fn simulate_geometry_json_contract_and_outputs() {
    let d = tempfile::tempdir().unwrap();
    let t = target();
    let tp = write(d.path(), "t.json", &points_json(&t));
    let out = d.path().join("run");
    let v = run_json(
        vs3d()
            .args(["simulate", "--geometry", "--target"])
            .arg(&tp)
            .args(
                Scenario::fig3_pose()
                    .lambda("0.5")
                    .flag("--dt", "0.0333333")
                    .duration(40.0)
                    .args(["--json", "--out"])
                    .words(),
            )
            .arg(&out),
    );
    assert_eq!(v["converged"], true);
    let t1 = v["time_to_1pct"].as_f64().unwrap();
    assert!(t1 > 5.0 && t1 < 40.0, "{t1}");
    assert!(
        v["final_error_norm"].as_f64().unwrap() < 0.01 * v["initial_error_norm"].as_f64().unwrap()
    );
    assert_eq!(v["initial_twist"].as_array().unwrap().len(), 6);
    assert_eq!(v["min_visible"], 37);
    assert!(!v["inflection_times"].as_array().unwrap().is_empty());
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(
        header.starts_with("t,error_norm,e_I_norm,e_N_norm,vx,vy,vz,wx,wy,wz,visible"),
        "{header}"
    );
    assert!(header.contains("phase"));
    assert!(csv.lines().count() > 1000);
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["converged"], true);
    for png in ["error_twist.png", "projection_plane.png", "image_plane.png"] {
        let m = std::fs::metadata(out.join(png)).unwrap();
        assert!(m.len() > 10_000, "{png} too small");
    }
    // No partial files left behind.
    assert!(std::fs::read_dir(&out).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains("partial")));
}

#[test]
fn simulate_122deg_centroid_pivot_fast_and_ignore_fov() {
    let v = run_json(
        vs3d().args(["simulate", "--geometry"]).args(
            Scenario::pose_122()
                .lambda("0.5")
                .duration(30.0)
                .arg("--json")
                .words(),
        ),
    );
    assert_eq!(v["converged"], true);
    assert!(v["inflection_times"].as_array().unwrap().len() <= 1);
    // Eq. (11) literally about the camera centre: the object leaves the view; --ignore-fov still converges.
    let v = run_json(vs3d().args([
        "simulate",
        "--geometry",
        "--axis=0.2,-0.05,-0.98",
        "--angle",
        "122",
        "--translation=0,0,-0.12",
        "--ignore-fov",
        "--lambda",
        "0.5",
        "--duration",
        "30",
        "--json",
    ]));
    assert_eq!(v["converged"], true);
}

#[test]
fn simulate_fov_guard_keeps_features() {
    let v = run_json(vs3d().args([
        "simulate",
        "--geometry",
        "--axis",
        "0,0,1",
        "--angle",
        "60",
        "--translation=0.05,0.03,-0.02",
        "--pivot",
        "centroid",
        "--lambda",
        "0.5",
        "--duration",
        "20",
        "--fov-guard",
        "--json",
    ]));
    assert_eq!(v["min_visible"], 37);
    assert_eq!(v["converged"], true);
    assert!(v["recovery"]["gamma"].as_f64().is_some());
}

#[test]
fn simulate_bad_inputs() {
    assert_clean_failure(vs3d().args(["simulate", "--geometry", "--dt", "0"]), "dt");
    assert_clean_failure(
        vs3d().args(["simulate", "--geometry", "--lambda=-2"]),
        "gain",
    );
    assert_clean_failure(
        vs3d().args(["simulate", "--geometry", "--axis", "0,0,0"]),
        "axis",
    );
    assert_clean_failure(
        vs3d().args(["simulate", "--geometry", "--axis", "0,0"]),
        "three",
    );
    assert_clean_failure(
        vs3d().args(["simulate", "--geometry", "--target", "/nonexistent.json"]),
        "cannot read",
    );
    assert_clean_failure(
        vs3d().args(["simulate", "--geometry", "--fov-guard", "--ignore-fov"]),
        "cannot be used",
    );
}

#[test]
fn basin_json_contract() {
    let v = run_json(vs3d().args(["basin", "--trials", "200", "--seed", "3", "--json"]));
    assert_eq!(v["trials"], 200);
    assert_eq!(v["converged"], 200);
    for k in ["median", "p95", "max"] {
        assert!(v["time_to_1pct"][k].as_f64().is_some(), "{k}");
    }
    assert!(!v["worst"].as_array().unwrap().is_empty());
    assert_clean_failure(vs3d().args(["basin", "--trials", "0"]), "trials");
}

/// `basin` defaults to `simulate`'s λ = 0.2, and basin.json records every setting: its
/// `command` run again gives the same result. `--trials` is capped with a clear error, checked
/// before anything is allocated (2⁶⁴−1 used to grow memory at 75 MB/s; issue #20).
#[test]
fn basin_records_its_settings_and_caps_trials() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("b");
    let v = run_json(
        vs3d()
            .args([
                "basin",
                "--trials",
                "50",
                "--seed",
                "4",
                "--angle-min",
                "10",
            ])
            .args([
                "--angle-max",
                "120",
                "--translation-box",
                "0.05,0.02,0.01",
                "--json",
            ])
            .arg("--out")
            .arg(&out),
    );
    let file: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("basin.json")).unwrap()).unwrap();
    let s = &file["settings"];
    assert_eq!(s["lambda"], 0.2, "{s}");
    assert_eq!(s["trials"], 50);
    assert_eq!(s["seed"], 4);
    assert_eq!(s["angle_min_deg"], 10.0);
    assert_eq!(s["angle_max_deg"], 120.0);
    assert_eq!(
        s["translation_box_m"],
        serde_json::json!([0.05, 0.02, 0.01])
    );
    assert_eq!(s["pivot"], "camera");
    assert_eq!(s["respect_fov"], false);
    assert_eq!(s["dt"], 0.0333333333333);
    assert_eq!(s["duration_s"], 60.0);
    assert_eq!(&v["settings"], s, "--json prints the same settings");
    // Every sampled start lies in the recorded ranges.
    for t in v["worst"].as_array().unwrap() {
        let a = t["angle_deg"].as_f64().unwrap();
        assert!((10.0..=120.0).contains(&a), "{t}");
        let p = t["translation"].as_array().unwrap();
        for (x, h) in p.iter().zip([0.05, 0.02, 0.01]) {
            assert!(x.as_f64().unwrap().abs() <= h, "{t}");
        }
    }
    // The recorded command reproduces the run.
    let cmd = s["command"].as_str().unwrap();
    let args: Vec<&str> = cmd.split_whitespace().collect();
    assert_eq!(args[..2], ["vs3d", "basin"], "{cmd}");
    let again = run_json(vs3d().args(&args[1..]).arg("--json"));
    for k in ["trials", "converged", "time_to_1pct", "histogram", "worst"] {
        assert_eq!(again[k], v[k], "{k} differs on re-running {cmd}");
    }
    // λ = 1 is not the default any more: the times differ.
    let i = args.iter().position(|a| *a == "--lambda").unwrap();
    assert_eq!(args[i + 1], "0.2", "{cmd}");
    let mut fast_args = args[1..].to_vec();
    fast_args[i] = "1"; // args[i + 1], the value of --lambda
    let fast = run_json(vs3d().args(&fast_args).arg("--json"));
    assert_ne!(fast["time_to_1pct"], v["time_to_1pct"]);
    for n in ["1000001", "18446744073709551615"] {
        let t0 = std::time::Instant::now();
        assert_clean_failure(
            vs3d().args(["basin", "--trials", n]),
            &format!("--trials {n} is more than 1000000"),
        );
        assert!(
            t0.elapsed().as_secs() < 5,
            "--trials {n} ran before failing"
        );
    }
}

/// The sample files of the README's `diagnose` example are the displacements their
/// descriptions state (exact rigid fit, the stated angle, axis and translation).
#[test]
fn diagnose_sample_files_are_the_stated_displacements() {
    for (file, angle, axis, p, slow) in [
        (
            "current_178deg.json",
            178.0,
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -0.12],
            true,
        ),
        (
            "current_30deg.json",
            30.0,
            [0.3, -0.2, 0.93],
            [0.02, -0.01, 0.05],
            false,
        ),
    ] {
        let v = run_json(vs3d().current_dir(env!("CARGO_MANIFEST_DIR")).args([
            "diagnose",
            "--target",
            "datasets/paper_target_37.json",
            "--current",
            &format!("datasets/examples/{file}"),
            "--json",
        ]));
        assert_eq!(v["n"], 37, "{file}");
        let r = &v["rigid"];
        assert!(
            (r["rotation_angle_deg"].as_f64().unwrap() - angle).abs() < 1e-3,
            "{file}: {r}"
        );
        let n: f64 = axis.iter().map(|a: &f64| a * a).sum::<f64>().sqrt();
        for i in 0..3 {
            let a = r["rotation_axis"][i].as_f64().unwrap();
            assert!((a - axis[i] / n).abs() < 1e-4, "{file}: {r}");
            let t = r["translation"][i].as_f64().unwrap();
            assert!((t - p[i]).abs() < 1e-5, "{file}: {r}");
        }
        assert!(r["rms_residual"].as_f64().unwrap() < 1e-5, "{file}: {r}");
        assert_eq!(
            v["slow_start"]["warning"], slow,
            "{file}: {}",
            v["slow_start"]
        );
    }
}

#[test]
fn help_lists_subcommands() {
    let out = vs3d().arg("--help").output().unwrap();
    assert!(out.status.success(), "vs3d --help exit {:?}", out.status);
    let s = String::from_utf8_lossy(&out.stdout);
    for c in ["diagnose", "simulate", "basin"] {
        assert!(s.contains(c));
    }
}

/// `simulate --geometry --duration 0.1` runs: the default `--keyframes 6` (more than its 4
/// frames) is a vision-mode setting, and geometry mode writes no key frames (issue #20). In
/// vision mode the same run length with 6 key frames is still refused before anything runs.
#[test]
fn short_geometry_run_is_not_refused_for_key_frames() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("g");
    let v = run_json(
        vs3d()
            .args([
                "simulate",
                "--geometry",
                "--duration",
                "0.1",
                "--no-plots",
                "--json",
            ])
            .arg("--out")
            .arg(&out),
    );
    assert_eq!(v["completed"], true, "{v}");
    assert_eq!(
        common_rows(&out.join("trajectory.csv")),
        4,
        "0.1 s at dt = 1/30 s: 3 steps, 4 rows"
    );
    let vout = d.path().join("v");
    let mut cmd = vs3d();
    cmd.args(["simulate", "--duration", "0.1"])
        .arg("--out")
        .arg(&vout);
    assert_clean_failure(&mut cmd, "--keyframes 6 is more than the 4 frames");
    assert!(!vout.exists());
}

fn common_rows(csv: &Path) -> usize {
    std::fs::read_to_string(csv)
        .unwrap()
        .lines()
        .skip(1)
        .filter(|l| !l.is_empty())
        .count()
}

/// Run lengths that would overflow or exhaust memory: a clear error up front, in both simulate
/// modes and in record (issue #7).
#[test]
fn run_length_is_checked_before_anything_runs() {
    let huge = "18446744073709551615";
    for mode in [
        &["simulate", "--geometry"][..],
        &["simulate"][..],
        &["record"][..],
    ] {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("out");
        let cases: [(&[&str], &str); 4] = [
            (&["--dt", "0"], "dt"),
            (&["--dt=-0.1"], "dt"),
            (&["--duration", "1e300"], "steps"),
            (&["--keyframes", huge], "keyframes"),
        ];
        for (extra, needle) in cases {
            if mode[1..] == ["--geometry"] && needle == "keyframes" {
                continue; // geometry mode writes no key frames: the flag is not checked there
            }
            let mut cmd = vs3d();
            cmd.args(mode).args(extra).arg("--out").arg(&out);
            assert_clean_failure(&mut cmd, needle);
            assert!(
                !out.exists(),
                "{mode:?} {extra:?} created {}",
                out.display()
            );
        }
    }
}
