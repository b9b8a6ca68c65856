//! The TUM RGB-D format through the binary: TUM-format copies of ViSP's Castle-simu and castel
//! (written by `common::tum`) replay like their originals; detection by `replay`, `regress`
//! and `live --source dataset:`; bad input with clear errors.
//!
//! How exact the copies are, and so what "replays like the original" can mean:
//! * Colour: PNG of the grey pixels vs3d reads: identical.
//! * Castle-simu depth: the depth camera is the colour camera shifted along x (identity
//!   rotation), so registration moves depth values without changing them: the registered
//!   depth is still `n · 0.000030518` m for the file's units `n`. Written with
//!   `depth_factor = 1/0.000030518` (camera.yaml's optional key; the f64 whose inverse is that
//!   unit exactly) the copy's depth is the original's bit for bit, so replay.csv is equal cell
//!   for cell outside the ground-truth columns. The ground-truth columns differ by the
//!   round trip of ViSP's rotations through quaternions: ViSP stored them as f32 (orthonormal
//!   to ~1e-7), the copy's are orthonormal to 1e-16; tolerance [`GT_DEG_TOL`], [`GT_M_TOL`].
//!   With TUM's own factor 5000 (0.2 mm units, 6.6 × coarser than the original's 0.03 mm) the
//!   depth is requantised; that effect is measured in `castle_simu_at_tums_factor_5000`.
//! * castel depth: the SR300's depth camera is rotated against the colour camera, so the
//!   registered depth is a continuous f32 no 16-bit unit holds: any TUM copy requantises it
//!   (at 5000: ≤ 0.1 mm, the SR300's unit being 0.125 mm). So castel's copy is compared
//!   cell for cell in what depth does not enter (frame, t, features, state, drops) and within
//!   stated tolerances in the rest (`castel_tum_copy_replays_like_the_original`).

mod common;

use assert_cmd::Command;
use common::tum::{exact_factor, write_tum_copy, BASE_STAMP};
use common::visp;
use std::path::{Path, PathBuf};
use vs3d::dataset::visp::CASTLE_SIMU_DEPTH_SCALE;
use vs3d::dataset::Sequence;

/// Ground-truth columns: rotation error, degrees, and translation error, metres, tolerances of
/// the quaternion round trip of ViSP's f32 rotations (their entries move by up to 1.1e-7, i.e.
/// 6.5e-6°; measured in replay.csv: 1e-6° (one unit of the last printed digit) and 5.5e-9 m).
const GT_DEG_TOL: f64 = 1e-5;
const GT_M_TOL: f64 = 1e-7;
const GT_COLS: [&str; 2] = ["gt_rot_err_deg", "gt_trans_err_m"];

fn vs3d() -> Command {
    Command::cargo_bin("vs3d").unwrap()
}

fn stderr_of(a: &assert_cmd::assert::Assert) -> String {
    String::from_utf8_lossy(&a.get_output().stderr).to_string()
}

/// `vs3d replay DIR --out OUT --no-plots ARGS`, asserted to succeed; OUT/replay.csv's text.
fn replay(dir: &Path, out: &Path, args: &[&str]) -> String {
    vs3d()
        .arg("replay")
        .arg(dir)
        .arg("--out")
        .arg(out)
        .arg("--no-plots")
        .args(args)
        .assert()
        .success();
    std::fs::read_to_string(out.join("replay.csv")).unwrap()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

type Table = (Vec<String>, Vec<Vec<String>>);

fn table(csv: &str) -> Table {
    let mut l = csv.lines();
    let h = l.next().unwrap().split(',').map(String::from).collect();
    (
        h,
        l.map(|r| r.split(',').map(String::from).collect())
            .collect(),
    )
}

/// A differing cell: (frame, column, value in a, value in b).
type Cell = (String, String, String, String);

/// The cells where `a` and `b` differ, and per column the largest numeric difference. Same
/// header and row count asserted.
fn diff(a: &str, b: &str) -> (Vec<Cell>, Vec<(String, f64)>) {
    let ((ha, ra), (hb, rb)) = (table(a), table(b));
    assert_eq!(ha, hb);
    assert_eq!(ra.len(), rb.len(), "row counts");
    let mut cells = Vec::new();
    let mut worst: Vec<(String, f64)> = ha.iter().map(|c| (c.clone(), 0.0)).collect();
    for (x, y) in ra.iter().zip(&rb) {
        for (k, col) in ha.iter().enumerate() {
            if x[k] != y[k] {
                cells.push((x[0].clone(), col.clone(), x[k].clone(), y[k].clone()));
                let d = match (x[k].parse::<f64>(), y[k].parse::<f64>()) {
                    (Ok(p), Ok(q)) => (p - q).abs(),
                    _ => f64::INFINITY,
                };
                worst[k].1 = worst[k].1.max(d);
            }
        }
    }
    (cells, worst.into_iter().filter(|w| w.1 > 0.0).collect())
}

/// Castle-simu's TUM copy at its own depth unit: every frame loads identical (grey and depth
/// bit for bit, poses within the quaternion round trip), and `vs3d replay` of the copy
/// (detected, no --format) equals the original's cell for cell outside the ground-truth
/// columns, with the default target (the last frame) and with `--target-frame 1`.
#[test]
fn castle_simu_tum_copy_replays_like_the_original() {
    let src = visp("Castle-simu");
    let tmp = tempfile::tempdir().unwrap();
    let tum = tmp.path().join("tum");
    // Castle-simu numbers its frames from 1: one colour-only line first keeps the numbers.
    let c = write_tum_copy(&src, &tum, exact_factor(CASTLE_SIMU_DEPTH_SCALE), 1);
    assert_eq!((c.frames, c.inexact), (40, 0));

    let (a, b) = (
        Sequence::open(&src, None).unwrap(),
        Sequence::open(&tum, None).unwrap(),
    );
    assert_eq!(b.format, vs3d::dataset::SequenceFormat::Tum);
    assert_eq!(a.colour, b.colour);
    assert_eq!(a.depth_scale, b.depth_scale);
    assert_eq!(b.frames.len(), 40);
    let mut worst_rot = 0.0f64;
    for (fa, fb) in a.frames.iter().zip(&b.frames) {
        // Stamps are written with 6 decimals as TUM's are (and read back at ~1.3e9 s): t
        // agrees within 1 µs, and replay.csv prints it with 6 decimals.
        assert_eq!(fa.index, fb.index);
        assert!(
            (fa.t - fb.t).abs() < 1e-6,
            "frame {}: t {} vs {}",
            fa.index,
            fa.t,
            fb.t
        );
        let (la, lb) = (a.load(fa, "a").unwrap(), b.load(fb, "b").unwrap());
        assert!(la.grey == lb.grey, "frame {}: grey differs", fa.index);
        assert!(
            la.depth.data == lb.depth.data,
            "frame {}: depth differs",
            fa.index
        );
        let (pa, pb) = (fa.world_from_cam.unwrap(), fb.world_from_cam.unwrap());
        worst_rot = worst_rot.max((pa.rot() - pb.rot()).abs().max());
        assert!((pa.trans() - pb.trans()).norm() < 1e-15);
    }
    // ViSP's f32 rotations, re-orthonormalised through the quaternion.
    eprintln!("largest rotation entry difference {worst_rot:e}");
    assert!(worst_rot < 1e-6, "{worst_rot}");

    for args in [&[][..], &["--target-frame", "1"][..]] {
        let (oa, ob) = (tmp.path().join("visp"), tmp.path().join("tumout"));
        let (ca, cb) = (replay(&src, &oa, args), replay(&tum, &ob, args));
        assert_eq!(json(&ob.join("replay.json"))["format"], "tum");
        let (cells, worst) = diff(&ca, &cb);
        eprintln!(
            "{args:?}: {} cells differ; largest per column {worst:?}",
            cells.len()
        );
        for (frame, col, x, y) in &cells {
            assert!(
                GT_COLS.contains(&col.as_str()),
                "frame {frame}: {col}: ViSP {x}, TUM {y}"
            );
        }
        for (col, d) in &worst {
            let tol = if col == GT_COLS[0] {
                GT_DEG_TOL
            } else {
                GT_M_TOL
            };
            assert!(*d <= tol, "{col}: {d} > {tol}");
        }
        std::fs::remove_dir_all(&oa).unwrap();
        std::fs::remove_dir_all(&ob).unwrap();
    }
}

/// Columns depth does not enter (or only through a discrete decision: a feature kept or not):
/// equal cell for cell in the castel comparison.
const DISCRETE: [&str; 6] = [
    "frame",
    "t",
    "n_features",
    "dropped_before",
    "state",
    "features_added",
];

/// castel's TUM copy at TUM's depth factor 5000: grey identical, depth within the
/// requantisation (≤ ½ unit = 0.1 mm, plus f32 rounding); replay.csv equal cell for cell in
/// the discrete columns and within the tolerances below in the others (see the module doc:
/// castel's registered depth cannot be held exactly by any 16-bit unit).
#[test]
fn castel_tum_copy_replays_like_the_original() {
    let src = visp("castel");
    let tmp = tempfile::tempdir().unwrap();
    let tum = tmp.path().join("tum");
    let c = write_tum_copy(&src, &tum, vs3d::dataset::tum::TUM_DEPTH_FACTOR, 0);
    eprintln!(
        "castel at factor 5000: {} depth pixels requantised, largest change {:e} m",
        c.inexact, c.max_depth_err_m
    );
    assert_eq!(c.frames, 30);
    assert!(
        c.max_depth_err_m <= 0.5 / 5000.0 + 1e-7,
        "{}",
        c.max_depth_err_m
    );
    let (oa, ob) = (tmp.path().join("visp"), tmp.path().join("tumout"));
    let (ca, cb) = (replay(&src, &oa, &[]), replay(&tum, &ob, &[]));
    assert_eq!(json(&ob.join("replay.json"))["format"], "tum");
    let (cells, worst) = diff(&ca, &cb);
    eprintln!(
        "castel: {} cells differ; largest per column {worst:?}",
        cells.len()
    );
    for (frame, col, x, y) in &cells {
        assert!(
            !DISCRETE.contains(&col.as_str()),
            "frame {frame}: {col}: ViSP {x}, TUM {y}"
        );
    }
    // The continuous columns, within about twice what 0.1 mm of depth requantisation moved
    // them (measured: error norms 1.1e-4, rigid angle 0.013°, rigid p 0.08 mm, rigid RMS
    // 0.009 mm, twist 6e-5 m/s or rad/s). The rotation axis is compared as the rotation vector
    // axis·angle (the axis alone is ill-defined near the target, where the angle is ~0).
    let tol = |c: &str| match c {
        "error_norm" | "e_I_norm" | "e_N_norm" => 2.5e-4,
        "rigid_angle_deg" => 0.03,
        "rigid_px" | "rigid_py" | "rigid_pz" => 2e-4,
        "rigid_rms" => 2e-5,
        "vx" | "vy" | "vz" | "wx" | "wy" | "wz" => 1.5e-4,
        _ => 0.0,
    };
    for (col, d) in &worst {
        if !col.starts_with("rigid_axis") {
            assert!(*d <= tol(col), "{col}: {d} > {}", tol(col));
        }
    }
    let (rows_a, rows_b) = (table(&ca).1, table(&cb).1);
    let h = table(&ca).0;
    let at = |r: &[String], c: &str| {
        r[h.iter().position(|x| x == c).unwrap()]
            .parse::<f64>()
            .unwrap_or(0.0)
    };
    for (x, y) in rows_a.iter().zip(&rows_b) {
        let rv = |r: &[String]| {
            let a = at(r, "rigid_angle_deg");
            nalgebra::Vector3::new(
                at(r, "rigid_axis_x"),
                at(r, "rigid_axis_y"),
                at(r, "rigid_axis_z"),
            ) * a
        };
        let d = (rv(x) - rv(y)).norm();
        assert!(d <= 0.03, "frame {}: rotation vectors differ by {d}°", x[0]);
    }
}

/// The same Castle-simu copy at TUM's own factor 5000 (0.2 mm units instead of the original's
/// 0.03 mm): the effect of TUM's quantisation, measured (printed) and bounded.
#[test]
fn castle_simu_at_tums_factor_5000() {
    let src = visp("Castle-simu");
    let tmp = tempfile::tempdir().unwrap();
    let tum = tmp.path().join("tum");
    let c = write_tum_copy(&src, &tum, vs3d::dataset::tum::TUM_DEPTH_FACTOR, 1);
    eprintln!(
        "Castle-simu at factor 5000: {} depth pixels requantised, largest change {:e} m",
        c.inexact, c.max_depth_err_m
    );
    let (oa, ob) = (tmp.path().join("visp"), tmp.path().join("tumout"));
    let (ca, cb) = (
        // SIFT, whose quantisation effect the bounds below were measured on (the default
        // sift+orb tracks ~3× the features, so a flipped depth decision moves more of them).
        replay(&src, &oa, &["--target-frame", "1", "--detector", "sift"]),
        replay(&tum, &ob, &["--target-frame", "1", "--detector", "sift"]),
    );
    let (cells, worst) = diff(&ca, &cb);
    eprintln!(
        "Castle-simu at 5000: {} cells differ; largest per column {worst:?}",
        cells.len()
    );
    // Measured: ≤ 1 feature more or less on a frame (a depth-validity decision flips),
    // ground-truth errors moved by ≤ 0.14° and ≤ 1.7 mm (SIFT's fit on a few features of the
    // logo, with depth 6.6× coarser); bounds at about 1.5× that.
    let bound = |c: &str| match c {
        "n_features" | "features_added" => 2.0,
        "gt_rot_err_deg" => 0.25,
        "gt_trans_err_m" => 2.5e-3,
        _ => f64::INFINITY,
    };
    for (col, d) in &worst {
        assert!(*d <= bound(col), "{col}: {d} > {}", bound(col));
    }
    for (frame, col, x, y) in &cells {
        assert!(
            !["frame", "t", "state", "dropped_before"].contains(&col.as_str()),
            "frame {frame}: {col}: ViSP {x}, TUM {y}"
        );
    }
}

/// A two-frame 64×48 TUM sequence (grey gradient, flat depth at 0.5 m).
fn tiny(dir: &Path) -> PathBuf {
    use vs3d::imageio::{write_grey_png, write_u16_png};
    std::fs::create_dir_all(dir.join("rgb")).unwrap();
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    let grey: Vec<u8> = (0..64 * 48).map(|i| (i % 251) as u8).collect();
    for n in 0..2 {
        write_grey_png(&dir.join(format!("rgb/{n}.png")), &grey, 64, 48).unwrap();
        write_u16_png(
            &dir.join(format!("depth/{n}.png")),
            &[2500; 64 * 48],
            64,
            48,
        )
        .unwrap();
    }
    let s0 = BASE_STAMP;
    std::fs::write(
        dir.join("rgb.txt"),
        format!(
            "# color images\n# timestamp filename\n{s0:.6} rgb/0.png\n{:.6} rgb/1.png\n",
            s0 + 0.033
        ),
    )
    .unwrap();
    std::fs::write(
        dir.join("depth.txt"),
        format!(
            "# depth maps\n{:.6} depth/0.png\n{:.6} depth/1.png\n",
            s0 + 0.004,
            s0 + 0.037
        ),
    )
    .unwrap();
    std::fs::write(
        dir.join("camera.yaml"),
        "fx: 60\nfy: 60\ncx: 31.5\ncy: 23.5\nwidth: 64\nheight: 48\n",
    )
    .unwrap();
    dir.to_path_buf()
}

/// `vs3d replay DIR` failing with exit 1 before the first frame; its stderr.
fn replay_err(dir: &Path, extra: &[&str]) -> String {
    let out = tempfile::tempdir().unwrap();
    let a = vs3d()
        .arg("replay")
        .arg(dir)
        .arg("--out")
        .arg(out.path())
        .args(extra)
        .assert()
        .code(1);
    let e = stderr_of(&a);
    assert!(!e.contains("panicked"), "{e}");
    e
}

/// Every bad input of the format: a clear error naming the file (and the line), exit 1.
#[test]
fn bad_tum_inputs_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let fresh = |name: &str| tiny(&tmp.path().join(name));
    // It opens (frame 0 and 1 associated) before being broken.
    let ok = fresh("ok");
    let s = Sequence::open(&ok, None).unwrap();
    assert_eq!(
        s.frames.iter().map(|f| f.index).collect::<Vec<_>>(),
        vec![0, 1]
    );
    assert!(s.frames.iter().all(|f| f.world_from_cam.is_none()));
    assert_eq!(s.depth_scale, 1.0 / 5000.0);

    let d = fresh("no-camera");
    std::fs::remove_file(d.join("camera.yaml")).unwrap();
    let e = replay_err(&d, &[]);
    assert!(e.contains("camera.yaml: missing: a TUM sequence needs its intrinsics; write camera.yaml in the sequence directory with the colour camera's fx, fy, cx, cy"), "{e}");

    let d = fresh("camera-field");
    std::fs::write(
        d.join("camera.yaml"),
        "fx: 60\nfy: 60\ncx: 31.5\nwidth: 64\nheight: 48\n",
    )
    .unwrap();
    let e = replay_err(&d, &[]);
    assert!(e.contains("camera.yaml: missing field `cy`"), "{e}");

    let d = fresh("bad-line");
    let t = std::fs::read_to_string(d.join("rgb.txt")).unwrap();
    std::fs::write(d.join("rgb.txt"), t.replace(" rgb/1.png", "")).unwrap();
    let e = replay_err(&d, &[]);
    assert!(
        e.contains("rgb.txt: line 4: expected 'timestamp filename' (2 fields), found 1"),
        "{e}"
    );

    let d = fresh("bad-stamp");
    let t = std::fs::read_to_string(d.join("depth.txt")).unwrap();
    std::fs::write(
        d.join("depth.txt"),
        t.replacen("1305031102.004000", "13050311O2.004", 1),
    )
    .unwrap();
    let e = replay_err(&d, &[]);
    assert!(
        e.contains("depth.txt: line 2: timestamp '13050311O2.004' is not a number"),
        "{e}"
    );

    let d = fresh("unsorted");
    std::fs::write(d.join("rgb.txt"), "2.0 rgb/0.png\n1.0 rgb/1.png\n").unwrap();
    let e = replay_err(&d, &[]);
    assert!(
        e.contains("rgb.txt: line 2: timestamp 1.0 is not after line 1's 2"),
        "{e}"
    );

    let d = fresh("no-association");
    std::fs::write(d.join("depth.txt"), "1305031103.5 depth/0.png\n").unwrap();
    let e = replay_err(&d, &[]);
    assert!(e.contains("no colour image has a depth image within 0.02 s: rgb.txt has 2 stamps from 1305031102 to 1305031102.033 s, depth.txt 1 from 1305031103.5 to 1305031103.5 s"), "{e}");

    let d = fresh("eight-bit-depth");
    vs3d::imageio::write_grey_png(&d.join("depth/0.png"), &[9; 64 * 48], 64, 48).unwrap();
    let e = replay_err(&d, &[]);
    assert!(
        e.contains("frame 0:")
            && e.contains("depth/0.png: cannot read depth (TUM depth is a 16-bit PNG)")
            && e.contains("expected 16-bit single channel"),
        "{e}"
    );

    let d = fresh("depth-size");
    vs3d::imageio::write_u16_png(&d.join("depth/0.png"), &[9; 32 * 24], 32, 24).unwrap();
    let e = replay_err(&d, &[]);
    assert!(e.contains("depth image is 32×24, its colour image 64×48 (TUM depth is registered to the colour camera: same size)"), "{e}");

    let d = fresh("camera-size");
    std::fs::write(
        d.join("camera.yaml"),
        "fx: 600\nfy: 600\ncx: 319.5\ncy: 239.5\nwidth: 640\nheight: 480\n",
    )
    .unwrap();
    let e = replay_err(&d, &[]);
    assert!(
        e.contains("rgb/0.png: image is 64×48, camera.yaml says 640×480 (width, height)"),
        "{e}"
    );

    let d = fresh("missing-image");
    std::fs::remove_file(d.join("rgb/1.png")).unwrap();
    let e = replay_err(&d, &[]);
    assert!(e.contains("frame 1:") && e.contains("rgb/1.png"), "{e}");

    let d = fresh("outside");
    std::fs::write(d.join("rgb.txt"), "1305031102.0 ../ok/rgb/0.png\n").unwrap();
    let e = replay_err(&d, &[]);
    assert!(
        e.contains("line 1: file path '../ok/rgb/0.png' leaves the dataset directory"),
        "{e}"
    );

    let d = fresh("bad-groundtruth");
    std::fs::write(
        d.join("groundtruth.txt"),
        "# gt\n1305031102.0 0 0 0 0 0 0 1\n1305031102.1 0 0 0 0 0 1\n",
    )
    .unwrap();
    let e = replay_err(&d, &[]);
    assert!(e.contains("groundtruth.txt: line 3: expected 'timestamp tx ty tz qx qy qz qw' (8 fields), found 7"), "{e}");

    // --format tum on a directory that is not one.
    let e = replay_err(&visp("castel"), &["--format", "tum"]);
    assert!(
        e.contains("rgb.txt")
            && e.contains("a TUM sequence lists its images in rgb.txt and depth.txt"),
        "{e}"
    );
}

/// Ground truth only over part of the frames: those outside its span have none (empty gt
/// columns), those inside get the interpolated pose.
#[test]
fn ground_truth_span_and_interpolation_through_open() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tiny(&tmp.path().join("seq"));
    // Frame 0 at BASE, frame 1 at BASE + 0.033; ground truth from BASE + 0.01 to BASE + 0.05:
    // frame 1 is 23/40 of the way from (0,0,0) to (0.4,0,0).
    std::fs::write(
        d.join("groundtruth.txt"),
        format!(
            "{:.4} 0 0 0 0 0 0 1\n{:.4} 0.4 0 0 0 0 0 1\n",
            BASE_STAMP + 0.01,
            BASE_STAMP + 0.05
        ),
    )
    .unwrap();
    let s = Sequence::open(&d, None).unwrap();
    assert!(s.frames[0].world_from_cam.is_none());
    let p = s.frames[1].world_from_cam.unwrap();
    assert!(
        (p.trans().x - 0.4 * 23.0 / 40.0).abs() < 1e-6,
        "{}",
        p.trans().x
    );
}

/// `regress` finds a TUM sequence (rgb.txt + depth.txt + expected/) by itself: `--update`
/// records it, a plain run passes, a perturbed expected value fails naming the column.
#[test]
fn regress_detects_a_tum_sequence() {
    let tmp = tempfile::tempdir().unwrap();
    let tum = tmp.path().join("castel-tum");
    write_tum_copy(
        &visp("castel"),
        &tum,
        vs3d::dataset::tum::TUM_DEPTH_FACTOR,
        0,
    );
    vs3d()
        .arg("regress")
        .arg(&tum)
        .arg("--update")
        .assert()
        .success();
    let exp = tum.join("expected/replay.csv");
    assert!(exp.is_file());
    // Found when searching the parent too.
    vs3d().arg("regress").arg(tmp.path()).assert().success();
    let text = std::fs::read_to_string(&exp).unwrap();
    let (h, rows) = table(&text);
    let k = h.iter().position(|c| c == "n_features").unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut r = rows[3].clone();
    r[k] = (r[k].parse::<u32>().unwrap() + 5).to_string();
    lines[4] = r.join(",");
    std::fs::write(&exp, lines.join("\n") + "\n").unwrap();
    let a = vs3d().arg("regress").arg(&tum).assert().code(1);
    let out = String::from_utf8_lossy(&a.get_output().stdout).to_string() + &stderr_of(&a);
    assert!(out.contains("n_features"), "{out}");
}

/// `live` takes a TUM sequence as `--source dataset:DIR`: a target captured from it, then the
/// loop over it, to its end.
#[test]
fn live_reads_a_tum_sequence_as_a_dataset_source() {
    let tmp = tempfile::tempdir().unwrap();
    let tum = tmp.path().join("castel-tum");
    write_tum_copy(
        &visp("castel"),
        &tum,
        vs3d::dataset::tum::TUM_DEPTH_FACTOR,
        0,
    );
    let src = format!("dataset:{}", tum.display());
    let target = tmp.path().join("target");
    vs3d()
        .args([
            "live",
            "capture-target",
            "--source",
            &src,
            "--after-frames",
            "29",
            "--out",
        ])
        .arg(&target)
        .timeout(std::time::Duration::from_secs(120))
        .assert()
        .success();
    let out = tmp.path().join("out");
    let a = vs3d()
        .args([
            "live",
            "servo",
            "--source",
            &src,
            "--robot",
            "stdout",
            "--watchdog-ms",
            "5000",
            "--target",
        ])
        .arg(&target)
        .arg("--out")
        .arg(&out)
        .timeout(std::time::Duration::from_secs(300))
        .assert();
    let o = a.get_output();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let commands = String::from_utf8_lossy(&o.stdout).lines().count();
    assert!(commands >= 29, "{commands} commands");
}
