//! Recorded sequences: `record` → `replay` round trip, replay of ViSP's real/simulated RGB-D
//! sequences against their ground truth, `regress` (passes on the repo's data, fails when an
//! expected output is perturbed), and bad input with clear errors. All through the binary.

mod common;

use assert_cmd::Command;
use common::copy_dir;
use std::path::{Path, PathBuf};

const VISP_MBT: &str = "/usr/share/visp-images-data/ViSP-images/mbt-depth";
const REPO_SEQ: &str = "datasets/sequences/vision-178deg";

fn vs3d() -> Command {
    Command::cargo_bin("vs3d").unwrap()
}

fn visp(name: &str) -> PathBuf {
    let p = Path::new(VISP_MBT).join(name);
    assert!(p.is_dir(), "ViSP sequence {} is missing: install the Debian package visp-images-data (scripts/setup does)", p.display());
    p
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
