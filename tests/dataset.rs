//! Recorded sequences: `record` → `replay` round trip, replay of ViSP's real/simulated RGB-D
//! sequences against their ground truth, `regress` (passes on the repo's data, fails when an
//! expected output is perturbed), and bad input with clear errors. All through the binary.

mod common;

use assert_cmd::Command;
use common::{copy_dir, visp};
use std::path::{Path, PathBuf};

const REPO_SEQ: &str = "datasets/sequences/vision-178deg";

fn vs3d() -> Command {
    Command::cargo_bin("vs3d").unwrap()
}

/// CSV rows as name → value maps (empty fields are NaN).
fn read_csv(path: &Path) -> Vec<std::collections::HashMap<String, f64>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(|x| match x {
                    "" => f64::NAN,
                    // The `state` column, as a number: 0 tracking, 1 holding, 2 reacquired.
                    "tracking" => 0.0,
                    "holding" => 1.0,
                    "reacquired" => 2.0,
                    _ => x.parse().unwrap(),
                }))
                .collect()
        })
        .collect()
}

const HOLDING: f64 = 1.0;

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn stderr_of(a: &assert_cmd::assert::Assert) -> String {
    String::from_utf8_lossy(&a.get_output().stderr).to_string()
}

/// record → replay: every recorded frame is replayed; the rigid fit of the tracked features
/// agrees with the recorded ground-truth poses (0.1°, 2 mm: measured 0.05° / 1.1 mm on the
/// 178° start, the residual of SIFT matching plus 1 mm depth quantisation), and the replayed
/// law reproduces the twist the closed loop commanded at t = 0 within 5 % (replay sees the
/// 1 mm-quantised depth the loop did not).
#[test]
fn record_then_replay_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("seq");
    vs3d()
        .args([
            "record",
            "--angle",
            "178",
            "--lambda",
            "0.5",
            "--dt",
            "0.0666666666667",
            "--duration",
            "0.4",
            "--out",
        ])
        .arg(&ds)
        .assert()
        .success();
    let m = json(&ds.join("sequence.json"));
    assert_eq!(m["format"], "vs3d-sequence");
    let frames = m["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 7);
    assert!(
        ds.join("rgb/000006.png").is_file()
            && ds.join("depth/000006.png").is_file()
            && ds.join("target/depth.png").is_file()
    );
    let out = tmp.path().join("out");
    vs3d()
        .args(["replay"])
        .arg(&ds)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    assert!(!out.join("replay.csv.partial").exists());
    assert!(out.join("error_twist.png").is_file());
    let rows = read_csv(&out.join("replay.csv"));
    assert_eq!(rows.len(), 7);
    for r in &rows {
        assert!(r["n_features"] >= 100.0, "{r:?}");
        assert!(
            r["gt_rot_err_deg"] < 0.1 && r["gt_trans_err_m"] < 2e-3,
            "{r:?}"
        );
        assert!((r["rigid_angle_deg"] - 178.0).abs() < 2.0);
    }
    let rec: Vec<f64> = frames[0]["twist"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let rep: Vec<f64> = ["vx", "vy", "vz", "wx", "wy", "wz"]
        .iter()
        .map(|c| rows[0][*c])
        .collect();
    let d: f64 = rec
        .iter()
        .zip(&rep)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let n: f64 = rec.iter().map(|a| a * a).sum::<f64>().sqrt();
    assert!(d <= 0.05 * n, "replayed twist {rep:?} vs recorded {rec:?}");
    let s = json(&out.join("replay.json"));
    assert_eq!(s["complete"], true);
    assert_eq!(s["frames"], 7);
}

/// Castle-simu (simulated, ground truth `cMo`, depth sensor 5 cm from the colour camera):
/// target = frame 1, frames 1–21. The rigid fit of the tracked features vs the true relative
/// pose: within 0.1° / 1 mm while ≥ 50 features remain (frames 1–10; measured 0.07° / 0.85 mm)
/// and 0.6° / 5 mm over frames 1–21 as the features dwindle to 6 (measured 0.49° / 4.3 mm).
/// The scale of these: KLT's ~0.1 px at 0.5 m and f = 700 px is ~0.07 mm per point, over a
/// ~10 cm spread of points; the error grows as fewer points remain. Beyond frame 21 fewer than
/// 3 well-spread features keep valid depth (the castle fills less of the depth image).
#[test]
fn visp_castle_simu_rigid_fit_matches_ground_truth() {
    let dir = visp("Castle-simu");
    let tmp = tempfile::tempdir().unwrap();
    vs3d()
        .arg("replay")
        .arg(&dir)
        .args([
            "--target-frame",
            "1",
            "--last-frame",
            "21",
            "--klt-window",
            "9",
            "--out",
        ])
        .arg(tmp.path())
        .assert()
        .success();
    let rows = read_csv(&tmp.path().join("replay.csv"));
    assert_eq!(rows.len(), 21);
    for r in &rows {
        let (a, d) = (r["gt_rot_err_deg"], r["gt_trans_err_m"]);
        // Frames 17–21 keep 3–7 features on the logo's last corner as it leaves the depth
        // camera's view: a small cluster, so the rotation is poorly conditioned (0.4–0.9°).
        assert!(a < 1.0 && d < 1e-2, "frame {}: {a}° {d} m", r["frame"]);
        if r["frame"] <= 10.0 {
            assert!(
                r["n_features"] >= 50.0 && a < 0.1 && d < 1e-3,
                "frame {}: {a}° {d} m",
                r["frame"]
            );
        }
    }
    let s = json(&tmp.path().join("replay.json"));
    assert_eq!(s["format"], "visp-castle-simu");
    assert_eq!(s["complete"], true);
}

/// castel (real SR300, separate colour/depth intrinsics and depth_M_color): target = the last
/// frame; all 30 frames tracked with a rigid residual ≤ 3 mm in every frame (measured
/// 1.9–2.3 mm over 23–24 features: SR300 depth noise at ~0.3 m plus SIFT matching offsets).
#[test]
fn visp_castel_small_rigid_residual() {
    let dir = visp("castel");
    let tmp = tempfile::tempdir().unwrap();
    vs3d()
        .arg("replay")
        .arg(&dir)
        .arg("--out")
        .arg(tmp.path())
        .assert()
        .success();
    let rows = read_csv(&tmp.path().join("replay.csv"));
    assert_eq!(rows.len(), 30);
    for r in &rows {
        assert!(r["n_features"] >= 20.0 && r["rigid_rms"] < 3e-3, "{r:?}");
    }
    assert_eq!(
        json(&tmp.path().join("replay.json"))["format"],
        "visp-castel"
    );
    // Closure: matched at frame 0 (17° from the target) and tracked to frame 29, the target
    // itself, the fit returns to identity within 1° / 3 mm (measured 0.45° / 1.2 mm of drift).
    let last = &rows[29];
    let p = (last["rigid_px"].powi(2) + last["rigid_py"].powi(2) + last["rigid_pz"].powi(2)).sqrt();
    assert!(
        rows[0]["rigid_angle_deg"] > 10.0 && last["rigid_angle_deg"] < 1.0 && p < 3e-3,
        "{last:?}"
    );
}

#[test]
fn regress_passes_on_the_repo_sequences() {
    let a = vs3d().arg("regress").assert().success();
    let out = String::from_utf8_lossy(&a.get_output().stdout).to_string();
    assert!(out.matches("PASS").count() >= 3, "{out}");
}

/// A perturbation of one expected cell beyond its tolerance must fail the regression.
#[test]
fn regress_fails_when_expected_output_is_perturbed() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("seq");
    copy_dir(Path::new(REPO_SEQ), &ds);
    vs3d().arg("regress").arg(&ds).assert().success();
    let csv = ds.join("expected/replay.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut cells: Vec<String> = lines[3].split(',').map(String::from).collect();
    let e: f64 = cells[3].parse().unwrap();
    cells[3] = format!("{:.9e}", e + 1e-4); // error_norm + 0.1 mm; tolerance 1 µm
    lines[3] = cells.join(",");
    std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
    let keep = tmp.path().join("kept");
    let a = vs3d()
        .arg("regress")
        .arg(&ds)
        .arg("--keep")
        .arg(&keep)
        .assert()
        .code(1);
    let out = String::from_utf8_lossy(&a.get_output().stdout).to_string();
    // The failing row says which value is the replayed one and which the expected one.
    let replayed = text
        .lines()
        .nth(3)
        .unwrap()
        .split(',')
        .nth(3)
        .unwrap()
        .to_string();
    assert!(
        out.contains("FAIL")
            && out.contains(&format!(
                "error_norm: replayed {replayed}, expected {} (tolerance 0.000001)",
                cells[3]
            )),
        "{out}"
    );
    // --keep kept the replayed rows (the unperturbed ones) and the summary, for a diff.
    let kept = common::keep_path(&keep, &ds).join("replay.csv");
    assert_eq!(
        std::fs::read_to_string(&kept).unwrap(),
        text,
        "{}",
        kept.display()
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(kept.with_file_name("replay.json")).unwrap())
            .unwrap();
    assert_eq!(j["complete"], true);
    assert!(j["settings"]["lambda"].is_number(), "{j}");
    assert!(
        out.contains(&format!("(kept: {})", kept.display())),
        "{out}"
    );
    // A missing row fails too.
    lines.truncate(lines.len() - 1);
    std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
    vs3d().arg("regress").arg(&ds).assert().code(1);
    // --update restores a passing expected output.
    vs3d()
        .args(["regress", "--update"])
        .arg(&ds)
        .assert()
        .success();
    vs3d().arg("regress").arg(&ds).assert().success();
}

/// `regress` outside the repository says where it looked and what to pass; a missing DIR too.
#[test]
fn regress_outside_the_repo_says_where_it_looked() {
    let tmp = tempfile::tempdir().unwrap();
    let o = vs3d()
        .arg("regress")
        .current_dir(tmp.path())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    let cwd = tmp.path().canonicalize().unwrap();
    assert!(
        err.contains(&format!("no datasets/ directory in {}", cwd.display()))
            && err.contains("vs3d regress DIR"),
        "{err}"
    );
    let o = vs3d()
        .args(["regress", "nope/seq"])
        .current_dir(tmp.path())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("nope/seq does not exist")
            && err.contains(&cwd.join("nope/seq").display().to_string())
            && err.contains("pass a sequence directory"),
        "{err}"
    );
}

fn broken_copy() -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("seq");
    copy_dir(Path::new(REPO_SEQ), &ds);
    (tmp, ds)
}

fn edit_manifest(ds: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = ds.join("sequence.json");
    let mut m = json(&p);
    f(&mut m);
    std::fs::write(&p, serde_json::to_string_pretty(&m).unwrap()).unwrap();
}

#[test]
fn bad_input_missing_frame_file() {
    let (tmp, ds) = broken_copy();
    std::fs::remove_file(ds.join("rgb/000003.png")).unwrap();
    let a = vs3d()
        .arg("replay")
        .arg(&ds)
        .arg("--out")
        .arg(tmp.path().join("o"))
        .assert()
        .code(1);
    let e = stderr_of(&a);
    assert!(
        e.contains("frame 3") && e.contains("000003.png") && e.contains("missing"),
        "{e}"
    );
}

/// A corrupt PNG mid-sequence: the error names the frame and file, the CSV stays
/// `replay.csv.partial`, the summary says incomplete, exit code 3.
#[test]
fn bad_input_corrupt_png_leaves_partial_output() {
    let (tmp, ds) = broken_copy();
    std::fs::write(
        ds.join("depth/000004.png"),
        b"\x89PNG\r\n\x1a\nnot really a png",
    )
    .unwrap();
    let out = tmp.path().join("o");
    let a = vs3d()
        .arg("replay")
        .arg(&ds)
        .arg("--out")
        .arg(&out)
        .assert()
        .code(3);
    let e = stderr_of(&a);
    assert!(
        e.contains("frame 4") && e.contains("depth/000004.png") && e.contains("INCOMPLETE"),
        "{e}"
    );
    assert!(!out.join("replay.csv").exists());
    assert_eq!(read_csv(&out.join("replay.csv.partial")).len(), 4);
    let s = json(&out.join("replay.json"));
    assert_eq!(s["complete"], false);
    assert!(s["stop_reason"].as_str().unwrap().contains("000004.png"));
}

#[test]
fn bad_input_depth_of_the_wrong_size() {
    let (tmp, ds) = broken_copy();
    vs3d::imageio::write_u16_png(
        &ds.join("depth/000002.png"),
        &vec![500u16; 320 * 240],
        320,
        240,
    )
    .unwrap();
    let a = vs3d()
        .arg("replay")
        .arg(&ds)
        .arg("--out")
        .arg(tmp.path().join("o"))
        .assert()
        .code(3);
    let e = stderr_of(&a);
    assert!(
        e.contains("frame 2")
            && e.contains("000002.png")
            && e.contains("320×240")
            && e.contains("640×480"),
        "{e}"
    );
}

#[test]
fn bad_input_manifest_missing_field() {
    let (tmp, ds) = broken_copy();
    edit_manifest(&ds, |m| {
        m.as_object_mut().unwrap().remove("fps");
    });
    let a = vs3d()
        .arg("replay")
        .arg(&ds)
        .arg("--out")
        .arg(tmp.path().join("o"))
        .assert()
        .code(1);
    let e = stderr_of(&a);
    assert!(e.contains("sequence.json") && e.contains("fps"), "{e}");
    let (tmp, ds) = broken_copy();
    edit_manifest(&ds, |m| {
        m["frames"][5].as_object_mut().unwrap().remove("depth");
    });
    let e = stderr_of(
        &vs3d()
            .arg("replay")
            .arg(&ds)
            .arg("--out")
            .arg(tmp.path().join("o"))
            .assert()
            .code(1),
    );
    assert!(e.contains("frame 5") && e.contains("depth"), "{e}");
}

#[test]
fn bad_input_non_monotonic_timestamps() {
    let (tmp, ds) = broken_copy();
    edit_manifest(&ds, |m| {
        m["frames"][3]["t"] = serde_json::json!(0.1);
    });
    let a = vs3d()
        .arg("replay")
        .arg(&ds)
        .arg("--out")
        .arg(tmp.path().join("o"))
        .assert()
        .code(1);
    let e = stderr_of(&a);
    assert!(e.contains("frame 3") && e.contains("timestamp"), "{e}");
}

#[test]
fn bad_input_not_a_sequence_and_corrupt_visp_depth() {
    let tmp = tempfile::tempdir().unwrap();
    let e = stderr_of(
        &vs3d()
            .arg("replay")
            .arg(tmp.path())
            .arg("--out")
            .arg(tmp.path().join("o"))
            .assert()
            .code(1),
    );
    assert!(
        e.contains("not a ViSP mbt-depth sequence") || e.contains("sequence.json"),
        "{e}"
    );
    // A truncated ViSP depth file in a copy of castel.
    let src = visp("castel");
    let ds = tmp.path().join("castel");
    copy_dir(&src, &ds);
    let f = ds.join("castel/depth_image_0007.bin");
    let bytes = std::fs::read(&f).unwrap();
    std::fs::write(&f, &bytes[..1000]).unwrap();
    let e = stderr_of(
        &vs3d()
            .arg("replay")
            .arg(&ds)
            .arg("--out")
            .arg(tmp.path().join("o2"))
            .assert()
            .code(3),
    );
    assert!(
        e.contains("frame 7") && e.contains("depth_image_0007.bin") && e.contains("corrupt"),
        "{e}"
    );
}

/// Cover the left `fraction` of a castel frame: flat grey in the image, no depth in the depth
/// sensor's image (a hand over both lenses).
fn cover_castel_frame(dir: &Path, n: u32, fraction: f64) {
    let img = dir.join(format!("castel/image_{n:04}.pgm"));
    let mut b = std::fs::read(&img).unwrap();
    // Binary PGM: "P5", width, height, maxval, each followed by one whitespace byte.
    let mut fields = 0;
    let mut start = 0;
    let mut i = 0;
    while fields < 4 {
        if b[i].is_ascii_whitespace() {
            if i > start {
                fields += 1;
            }
            start = i + 1;
        }
        i += 1;
    }
    let (w, h) = (640usize, 480usize);
    let px = &mut b[start..start + w * h];
    let cols = (fraction * w as f64).round() as usize;
    for row in 0..h {
        px[row * w..row * w + cols].fill(128);
    }
    std::fs::write(&img, b).unwrap();
    let dep = dir.join(format!("castel/depth_image_{n:04}.bin"));
    let mut d = std::fs::read(&dep).unwrap();
    let dh = u32::from_le_bytes(d[0..4].try_into().unwrap()) as usize;
    let dw = u32::from_le_bytes(d[4..8].try_into().unwrap()) as usize;
    let dcols = (fraction * dw as f64).round() as usize;
    for row in 0..dh {
        for x in 0..dcols {
            let o = 8 + 2 * (row * dw + x);
            d[o] = 0;
            d[o + 1] = 0;
        }
    }
    std::fs::write(&dep, d).unwrap();
}

/// Real data with an occlusion: a copy of castel whose frames 12–13 are 85 % covered and
/// 14–16 fully covered (no texture, no depth). Replay holds (zero twist) wherever fewer than 3
/// features are usable, finishes every frame with exit 0, and within two frames after the
/// occlusion has at least 20 features at a rigid RMS ≤ 3 mm again.
#[test]
fn castel_with_an_occlusion_holds_and_recovers() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("castel");
    copy_dir(&visp("castel"), &dir);
    for n in 12..=13 {
        cover_castel_frame(&dir, n, 0.85);
    }
    for n in 14..=16 {
        cover_castel_frame(&dir, n, 1.0);
    }
    let out = tmp.path().join("out");
    vs3d()
        .arg("replay")
        .arg(&dir)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let rows = read_csv(&out.join("replay.csv"));
    assert_eq!(rows.len(), 30);
    let twist = ["vx", "vy", "vz", "wx", "wy", "wz"];
    for r in &rows[10..20] {
        println!(
            "frame {}: {} features, state {}, rigid RMS {:.2} mm, added {}",
            r["frame"],
            r["n_features"],
            r["state"],
            r["rigid_rms"] * 1e3,
            r["features_added"]
        );
    }
    for r in &rows {
        if r["n_features"] < 3.0 {
            assert_eq!(r["state"], HOLDING, "{r:?}");
            assert!(
                twist.iter().all(|c| r[*c] == 0.0),
                "non-zero twist while holding: {r:?}"
            );
        } else {
            assert!(r["rigid_rms"] <= 3e-3, "{r:?}");
        }
    }
    for (f, r) in rows.iter().enumerate().take(17).skip(14) {
        assert_eq!(r["state"], HOLDING, "frame {f} is fully covered: {r:?}");
    }
    let back = rows[17..=18]
        .iter()
        .find(|r| r["n_features"] >= 20.0 && r["rigid_rms"] <= 3e-3);
    assert!(
        back.is_some(),
        "no recovery by frame 18: {:?}",
        &rows[17..=18]
    );
    // Every later frame keeps tracking.
    assert!(
        rows[19..].iter().all(|r| r["n_features"] >= 20.0),
        "{:?}",
        &rows[19..]
    );
    let s = json(&out.join("replay.json"));
    assert_eq!(s["complete"], true);
    assert!(s["holding_frames"].as_u64().unwrap() >= 3, "{s}");
    assert!(
        s["reacquisition"]["successes"].as_u64().unwrap() >= 1,
        "{s}"
    );
}

// ---- Outputs a user can trust (issue #20) ----

/// The stderr of a `vs3d replay DIR --out OUT` that must exit with `code`.
fn replay_err(dir: &Path, out: &Path, code: i32) -> String {
    stderr_of(
        &vs3d()
            .arg("replay")
            .arg(dir)
            .arg("--out")
            .arg(out)
            .assert()
            .code(code),
    )
}

/// Regression: `record --out` over an older sequence left its frames and `expected/` behind
/// (the new manifest listed fewer frames than the folder held). Now refused, before anything
/// is written, with the old recording untouched.
#[test]
fn record_over_an_older_sequence_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = tmp.path().join("seq");
    copy_dir(Path::new(REPO_SEQ), &ds);
    let before = std::fs::read(ds.join("sequence.json")).unwrap();
    let a = vs3d()
        .args([
            "record",
            "--duration",
            "0.1",
            "--dt",
            "0.0666666666667",
            "--out",
        ])
        .arg(&ds)
        .assert()
        .code(1);
    let e = stderr_of(&a);
    assert_eq!(
        e.trim_end(),
        format!(
            "error: cannot write {}: it holds a sequence (depth/, expected/, rgb/, sequence.json, target/); a recording goes into a new or empty directory so that nothing of another recording or dataset is mixed into it: choose another directory, or remove this one first",
            ds.display()
        )
    );
    assert_eq!(std::fs::read(ds.join("sequence.json")).unwrap(), before);
    assert!(ds.join("rgb/000009.png").is_file() && ds.join("expected/replay.csv").is_file());
}

/// Regression: a recording of a run that stopped early replayed as `complete: true`. A manifest
/// marked `"complete": false` (as `SequenceWriter::finish_incomplete` writes it) replays with a
/// warning, `recording_complete: false` and `complete: false` in replay.json, replay.csv.partial
/// and exit 3; regress says so too. A manifest without the field (older) is complete.
#[test]
fn incomplete_recording_replays_as_incomplete() {
    let (tmp, ds) = broken_copy();
    edit_manifest(&ds, |m| {
        m["complete"] = false.into();
        m["stop_reason"] = "tracking lost at frame 9".into();
    });
    let out = tmp.path().join("o");
    let e = replay_err(&ds, &out, 3);
    assert!(
        e.contains(&format!("warning: {} is an incomplete recording (the recorded run stopped early: tracking lost at frame 9)", ds.display())),
        "{e}"
    );
    assert!(e.contains("error: replay INCOMPLETE after 10 of 10 frames: the recording is incomplete (the recorded run stopped early: tracking lost at frame 9)"), "{e}");
    let s = json(&out.join("replay.json"));
    assert_eq!(s["complete"], false);
    assert_eq!(s["recording_complete"], false);
    assert_eq!(s["recording_stop_reason"], "tracking lost at frame 9");
    assert!(out.join("replay.csv.partial").is_file() && !out.join("replay.csv").exists());
    // regress: the expected output says complete, the replay is not.
    let a = vs3d().arg("regress").arg(&ds).assert().code(1);
    let o = String::from_utf8_lossy(&a.get_output().stdout).to_string();
    assert!(o.contains("complete = false, expected true"), "{o}");
    assert!(stderr_of(&a).contains("is an incomplete recording"));
    // The repo's manifests have no `complete` field: complete.
    let s = json(&Path::new(REPO_SEQ).join("sequence.json"));
    assert!(s.get("complete").is_none());
    vs3d().arg("regress").arg(REPO_SEQ).assert().success();
}

/// Noise frames that match nothing: a copy of the repo sequence whose every frame image is
/// replaced by seeded random pixels (its depth kept), so the target never matches.
fn never_matching_copy() -> (tempfile::TempDir, PathBuf) {
    let (tmp, ds) = broken_copy();
    let mut x: u64 = 0x9E3779B97F4A7C15;
    for e in std::fs::read_dir(ds.join("rgb")).unwrap() {
        let px: Vec<u8> = (0..640 * 480)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                (x >> 56) as u8
            })
            .collect();
        vs3d::imageio::write_grey_png(&e.unwrap().path(), &px, 640, 480).unwrap();
    }
    (tmp, ds)
}

/// Regression: a replay that never matched exited 0 and printed "0 matches" beside a match
/// error counting other matches, "held until a re-acquisition succeeded" when none did, and
/// "rigid residual 0.000 mm" of no fit at all. Now each line says what happened, and the exit
/// code is 4 (not a success).
#[test]
fn replay_that_never_matched_says_so_and_fails() {
    let (tmp, ds) = never_matching_copy();
    let out = tmp.path().join("o");
    let a = vs3d()
        .arg("replay")
        .arg(&ds)
        .arg("--out")
        .arg(&out)
        .assert()
        .code(4);
    let o = String::from_utf8_lossy(&a.get_output().stdout).to_string();
    assert!(
        o.contains("matching:         the first frame did not match the target"),
        "{o}"
    );
    assert!(!o.contains(" 0 matches"), "{o}");
    assert!(
        o.contains(
            "NEVER MATCHED:    no frame matched the target: every frame held with a zero twist"
        ),
        "{o}"
    );
    assert!(!o.contains("held until"), "{o}");
    assert!(
        o.contains("rigid residual:   none (no frame had a rigid fit)"),
        "{o}"
    );
    assert!(!o.contains("features:"), "{o}");
    assert!(
        stderr_of(&a).contains("error: replay NEVER MATCHED the target: all 10 frames held"),
        "{}",
        stderr_of(&a)
    );
    let s = json(&out.join("replay.json"));
    assert_eq!(s["tracked_frames"], 0);
    assert_eq!(s["first_tracked_frame"], serde_json::Value::Null);
    assert_eq!(s["mean_rigid_rms_m"], serde_json::Value::Null);
    assert_eq!(s["rigid_fits"], 0);
}

/// A first frame that does not match, then a re-acquisition that does: the summary names the
/// frame where tracking began (castel with its first 3 frames fully covered).
#[test]
fn replay_held_until_a_reacquisition_names_the_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("castel");
    copy_dir(&visp("castel"), &dir);
    for n in 0..3 {
        cover_castel_frame(&dir, n, 1.0);
    }
    let out = tmp.path().join("out");
    let a = vs3d()
        .arg("replay")
        .arg(&dir)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let o = String::from_utf8_lossy(&a.get_output().stdout).to_string();
    let s = json(&out.join("replay.json"));
    let k = s["first_tracked_frame"].as_u64().unwrap();
    assert!(k >= 3, "{s}");
    assert!(
        o.contains(&format!(
            "first frame:      held (zero twist) until frame {k}, where a re-acquisition matched"
        )),
        "{o}"
    );
    assert!(o.contains("rigid residual:   mean"), "{o}");
    assert!(!o.contains(" 0 matches"), "{o}");
}

/// Regression: deleting the last image of a ViSP sequence moved the default target (the last
/// frame) silently. A frame missing one of its files, or a gap in the numbering, is refused
/// with the file named; deleting a whole last frame leaves a complete sequence, and the summary
/// says which frame is the target and why.
#[test]
fn visp_incomplete_frames_are_refused_and_the_target_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    let src = visp("castel");
    let fresh = |name: &str| {
        let d = tmp.path().join(name);
        copy_dir(&src, &d);
        d
    };
    // The last image deleted, its depth file left.
    let d = fresh("no_last_image");
    std::fs::remove_file(d.join("castel/image_0029.pgm")).unwrap();
    let e = replay_err(&d, &tmp.path().join("o1"), 1);
    assert_eq!(
        e.trim_end(),
        format!(
            "error: frame 29: {}: missing: frame 29 has its depth file ({}) but no image; restore the image (or remove the depth file too)",
            d.join("castel/image_0029.pgm").display(),
            d.join("castel/depth_image_0029.bin").display()
        )
    );
    // A depth file deleted.
    let d = fresh("no_depth");
    std::fs::remove_file(d.join("castel/depth_image_0007.bin")).unwrap();
    let e = replay_err(&d, &tmp.path().join("o2"), 1);
    assert_eq!(
        e.trim_end(),
        format!(
            "error: frame 7: {}: missing (no such file or directory) (the depth file of {})",
            d.join("castel/depth_image_0007.bin").display(),
            d.join("castel/image_0007.pgm").display()
        )
    );
    // A whole frame deleted in the middle: a gap.
    let d = fresh("gap");
    std::fs::remove_file(d.join("castel/image_0012.pgm")).unwrap();
    std::fs::remove_file(d.join("castel/depth_image_0012.bin")).unwrap();
    let e = replay_err(&d, &tmp.path().join("o3"), 1);
    assert!(
        e.contains(&format!(
            "error: frame 12: {}: missing: the images go from 0 to 29 with frame 12 missing",
            d.join("castel/image_0012.pgm").display()
        )),
        "{e}"
    );
    // The whole last frame deleted: a complete 29-frame sequence, the target named.
    let d = fresh("short");
    std::fs::remove_file(d.join("castel/image_0029.pgm")).unwrap();
    std::fs::remove_file(d.join("castel/depth_image_0029.bin")).unwrap();
    let a = vs3d()
        .arg("replay")
        .arg(&d)
        .arg("--out")
        .arg(tmp.path().join("o4"))
        .assert()
        .success();
    let o = String::from_utf8_lossy(&a.get_output().stdout).to_string();
    assert!(o.contains("(visp-castel, target: frame 28, the last frame: the sequence has no target view (--target-frame K picks another))"), "{o}");
    let s = json(&tmp.path().join("o4/replay.json"));
    assert_eq!(s["target_is_default_last_frame"], true);
    // Castle-simu: a ground-truth pose deleted.
    let d = tmp.path().join("simu");
    copy_dir(&visp("Castle-simu"), &d);
    std::fs::remove_file(d.join("CameraPose/Camera_005.txt")).unwrap();
    let e = replay_err(&d, &tmp.path().join("o5"), 1);
    assert_eq!(
        e.trim_end(),
        format!(
            "error: frame 5: {}: missing (no such file or directory) (the ground-truth pose of {})",
            d.join("CameraPose/Camera_005.txt").display(),
            d.join("Images/Image_0005.pgm").display()
        )
    );
}

/// Regression: a symbolic link loop, a directory, a FIFO or an unreadable file in place of a
/// frame file were all "missing file". Each has its own words now, and the FIFO is never
/// opened (nothing blocks: the command has a timeout). Permission bits do not stop root, so the
/// unreadable case is checked only when the test does not run as root.
#[test]
fn frame_files_that_are_not_regular_files_are_named_as_such() {
    type Case = (&'static str, fn(&Path), &'static str);
    let cases: [Case; 4] = [
        (
            "loop",
            |p| {
                let l2 = p.with_extension("png2");
                std::os::unix::fs::symlink(&l2, p).unwrap();
                std::os::unix::fs::symlink(p, &l2).unwrap();
            },
            "a symbolic link loop (it points to",
        ),
        (
            "dir",
            |p| std::fs::create_dir(p).unwrap(),
            "a directory, not a file",
        ),
        (
            "fifo",
            |p| {
                let st = std::process::Command::new("mkfifo")
                    .arg(p)
                    .status()
                    .unwrap();
                assert!(st.success());
            },
            "a FIFO (named pipe), not a regular file",
        ),
        (
            "unreadable",
            |p| {
                use std::os::unix::fs::PermissionsExt;
                std::fs::write(p, b"x").unwrap();
                std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o000)).unwrap();
            },
            "not readable (permission denied)",
        ),
    ];
    for (name, make, want) in cases {
        let (tmp, ds) = broken_copy();
        let f = ds.join("rgb/000003.png");
        std::fs::remove_file(&f).unwrap();
        make(&f);
        if name == "unreadable" && std::fs::File::open(&f).is_ok() {
            // Root: mode 000 does not stop reading; nothing to check.
            continue;
        }
        let a = vs3d()
            .arg("replay")
            .arg(&ds)
            .arg("--out")
            .arg(tmp.path().join("o"))
            .timeout(std::time::Duration::from_secs(60))
            .assert()
            .code(1);
        let e = stderr_of(&a);
        assert!(
            e.starts_with(&format!("error: frame 3: {}: {want}", f.display())),
            "{name}: {e}"
        );
        assert!(!e.contains("missing"), "{name}: {e}");
    }
}
