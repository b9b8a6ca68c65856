#![cfg(feature = "realsense")]
//! The RealSense source (`src/source/realsense.rs`) against librealsense recordings made from
//! the bundled sequence `datasets/sequences/vision-178deg` (10 frames, 640×480, 1 mm depth
//! units) by `scripts/realsense_recording.py`, run with the Python of the test harness
//! (`scripts/setup --realsense`; these tests fail, they do not skip, when it is missing).
//!
//! Reference values come from vs3d's own sequence reader (OpenCV's PNG decoder, not the
//! script's). Tolerances, and why:
//! * intrinsics: 1e-4 px — librealsense stores them as f32 (611.74 has a spacing of 6e-5);
//! * depth scale: 1e-9 — f32(0.001) is 0.001 + 4.7e-11;
//! * time stamps: 1e-6 s — stored in ms as doubles;
//! * grey: exact — the recording is lossless and Y8, or RGB8 with R = G = B, whose BT.601 luma
//!   is the grey value itself;
//! * depth after librealsense's align to colour, with identity extrinsics and equal intrinsics:
//!   values within 1e-6 m (the f32 depth scale against the sequence's exact 0.001; 1 unit is
//!   1e-3 m, so this cannot hide a wrong unit); no depth appears where the sequence has none;
//!   ≥ 95 % of the pixels with depth are reproduced at the same pixel; every other depth value
//!   is one of the sequence's 3×3 neighbours (align rounds each re-projected pixel to the
//!   nearest colour pixel, and its corners fall exactly on pixel boundaries here, so float
//!   noise moves some pixels by one, leaving a hole behind); ≤ 5 % of the pixels with depth
//!   become holes. Measured on this sequence with librealsense 2.59.1: 96.1–96.5 % exact,
//!   3.4–3.8 % holes, every moved value a neighbour's.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;
use vs3d::dataset::Sequence;
use vs3d::source::realsense::RealsenseSource;
use vs3d::source::{FrameSource, SourceError};

const SEQUENCE: &str = "datasets/sequences/vision-178deg";
const INTRINSICS_TOL_PX: f64 = 1e-4;
const DEPTH_SCALE_TOL: f64 = 1e-9;
const STAMP_TOL_S: f64 = 1e-6;
const DEPTH_TOL_M: f32 = 1e-6;
const MIN_EXACT_FRACTION: f64 = 0.95;
const MAX_HOLE_FRACTION: f64 = 0.05;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Write a recording of the sequence with the harness's Python.
fn record(dir: &Path, name: &str, args: &[&str]) -> PathBuf {
    let python = root().join(".venv-realsense/bin/python");
    assert!(
        python.is_file(),
        "the RealSense test harness is missing ({} not found): run `scripts/setup --realsense`",
        python.display()
    );
    let out = dir.join(name);
    let run = Command::new(&python)
        .arg(root().join("scripts/realsense_recording.py"))
        .arg(root().join(SEQUENCE))
        .arg(&out)
        .args(args)
        .output()
        .expect("run scripts/realsense_recording.py");
    assert!(
        run.status.success(),
        "scripts/realsense_recording.py {args:?} failed ({}):\n{}{}",
        run.status,
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    out
}

fn open_error(spec: &str) -> String {
    match RealsenseSource::open(spec) {
        Ok(_) => panic!("{spec} opened"),
        Err(SourceError::Open(msg)) => {
            eprintln!("{spec}: {msg}");
            msg
        }
        Err(other) => panic!("{spec}: not an open error: {other:?}"),
    }
}

/// Read a recording of the whole sequence back and compare every frame with the sequence,
/// pausing `pause` before each read. (With the playback left in real-time mode, checked by hand,
/// the y8 run without pauses lost frame 0.)
fn check_playback(colour_format: &str, pause: Duration) {
    let tmp = tempfile::tempdir().expect("temp dir");
    let file = record(
        tmp.path(),
        &format!("seq-{colour_format}.db3"),
        &["--colour-format", colour_format],
    );
    let seq = Sequence::open(&root().join(SEQUENCE), None).expect("open the sequence");
    let spec = format!("playback:{}", file.display());
    let mut source = RealsenseSource::open(&spec).unwrap_or_else(|e| panic!("{spec}: {e}"));

    let info = source.info().clone();
    assert_eq!(info.description, spec);
    let (k, want) = (info.colour, seq.colour);
    assert_eq!((k.width, k.height), (want.width, want.height));
    for (got, exp, name) in [
        (k.fx, want.fx, "fx"),
        (k.fy, want.fy, "fy"),
        (k.cx, want.cx, "cx"),
        (k.cy, want.cy, "cy"),
    ] {
        assert!(
            (got - exp).abs() <= INTRINSICS_TOL_PX,
            "{name}: {got} vs {exp}"
        );
    }
    assert!(
        (info.depth_scale - seq.depth_scale).abs() <= DEPTH_SCALE_TOL,
        "depth scale {} vs {}",
        info.depth_scale,
        seq.depth_scale
    );

    let (w, h) = (k.width as usize, k.height as usize);
    let mut numbers = Vec::new();
    loop {
        std::thread::sleep(pause);
        let Some(frame) = source.next_frame().expect("next frame") else {
            break;
        };
        let meta = seq
            .frame_by_index(frame.number)
            .unwrap_or_else(|| panic!("frame number {} is not in the sequence", frame.number));
        let exp = seq
            .load(meta, "reference")
            .expect("load the reference frame");
        let n = frame.number;
        assert!(
            (frame.stamp - exp.t).abs() <= STAMP_TOL_S,
            "frame {n}: stamp {} vs t {}",
            frame.stamp,
            exp.t
        );
        assert!(frame.world_from_cam.is_none());
        assert_eq!(frame.grey.len(), w * h);
        let grey_diff = frame
            .grey
            .iter()
            .zip(&exp.grey)
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(grey_diff, 0, "frame {n}: {grey_diff} grey pixels differ");

        let (got, want) = (&frame.depth.data, &exp.depth.data);
        assert_eq!((frame.depth.width, frame.depth.height), (k.width, k.height));
        let same = |a: f32, b: f32| (a - b).abs() <= DEPTH_TOL_M;
        let (mut with_depth, mut exact, mut holes) = (0usize, 0usize, 0usize);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let (z, z0) = (got[i], want[i]);
                assert!(
                    z0 != 0.0 || z == 0.0,
                    "frame {n}: depth {z} at ({x}, {y}) where the sequence has none"
                );
                if z0 == 0.0 {
                    continue;
                }
                with_depth += 1;
                if z == 0.0 {
                    holes += 1;
                } else if same(z, z0) {
                    exact += 1;
                } else {
                    let neighbour = (y.saturating_sub(1)..(y + 2).min(h))
                        .flat_map(|v| (x.saturating_sub(1)..(x + 2).min(w)).map(move |u| (u, v)))
                        .any(|(u, v)| same(z, want[v * w + u]));
                    assert!(
                        neighbour,
                        "frame {n}: depth {z} at ({x}, {y}) is no 3×3 neighbour's (own {z0})"
                    );
                }
            }
        }
        let (exact_f, hole_f) = (
            exact as f64 / with_depth as f64,
            holes as f64 / with_depth as f64,
        );
        eprintln!(
            "{colour_format} frame {n}: {:.2} % exact, {:.2} % holes, {:.2} % moved by one",
            100.0 * exact_f,
            100.0 * hole_f,
            100.0 * (1.0 - exact_f - hole_f)
        );
        assert!(exact_f >= MIN_EXACT_FRACTION, "frame {n}: {exact_f} exact");
        assert!(hole_f <= MAX_HOLE_FRACTION, "frame {n}: {hole_f} holes");
        numbers.push(n);
    }
    let want: Vec<u64> = seq.frames.iter().map(|f| f.index).collect();
    assert_eq!(numbers, want, "every frame, in order, with its own number");
    // The end stays the end.
    assert!(source.next_frame().expect("after the end").is_none());
}

#[test]
fn rgb8_playback_reproduces_the_sequence_even_read_slowly() {
    // Slower than the recording's 15 Hz.
    check_playback("rgb8", Duration::from_millis(150));
}

#[test]
fn y8_playback_reproduces_the_sequence() {
    check_playback("y8", Duration::ZERO);
}

#[test]
fn missing_and_non_recording_files_are_refused_clearly() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let missing = tmp.path().join("nothing-here.db3");
    let msg = open_error(&format!("playback:{}", missing.display()));
    assert!(
        msg.contains("cannot read recording") && msg.contains("nothing-here.db3"),
        "{msg}"
    );

    let msg = open_error(&format!("playback:{}", tmp.path().display()));
    assert!(msg.contains("is not a file"), "{msg}");

    for name in ["notes.db3", "notes.bag", "notes.txt"] {
        let fake = tmp.path().join(name);
        std::fs::write(&fake, "this is not a recording\n").expect("write");
        let msg = open_error(&format!("playback:{}", fake.display()));
        assert!(
            msg.contains("is not a librealsense recording") && msg.contains(name),
            "{name}: {msg}"
        );
    }

    // A vs3d sequence PNG is a file, but no recording either.
    let png = root().join(SEQUENCE).join("rgb/000000.png");
    let msg = open_error(&format!("playback:{}", png.display()));
    assert!(msg.contains("is not a librealsense recording"), "{msg}");
}

#[test]
fn recordings_vs3d_cannot_use_are_refused_clearly() {
    let tmp = tempfile::tempdir().expect("temp dir");
    let distorted = record(
        tmp.path(),
        "distorted.db3",
        &["--frames", "1", "--colour-distortion", "0.1,0,0,0,0"],
    );
    let msg = open_error(&format!("playback:{}", distorted.display()));
    assert!(
        msg.contains("Inverse Brown Conrady distortion") && msg.contains("undistorted pinhole"),
        "{msg}"
    );

    let colour_only = record(
        tmp.path(),
        "colour-only.db3",
        &["--frames", "1", "--no-depth"],
    );
    let msg = open_error(&format!("playback:{}", colour_only.display()));
    assert!(
        msg.contains("has no depth stream") && msg.contains("Color RGB8 640×480 15 Hz"),
        "{msg}"
    );
}

#[test]
fn bad_specs_and_absent_cameras_are_refused_clearly() {
    for spec in ["", "camera", "realsense:", "playback:"] {
        let msg = open_error(spec);
        assert!(
            msg.contains("expected realsense, realsense:SERIAL"),
            "{spec}: {msg}"
        );
    }
    // No camera has this serial (there is none on CI machines at all).
    let msg = open_error("realsense:000000000000");
    assert!(
        msg.contains("no RealSense camera with serial number 000000000000"),
        "{msg}"
    );
}

/// `vs3d live` end to end through librealsense playback: capture a target from a recording of
/// the 178° sequence, then servo on the same recording with the UDP sink on loopback. Every
/// datagram finite and saturated, `seq` increasing, the last a zero twist; the end of the
/// recording is a normal end (exit 0); the rigid fit of every frame follows the sequence's
/// ground truth (within 0.1° and 2 mm) and ends at the identity on the target view.
#[test]
fn live_capture_target_and_servo_on_a_playback() {
    let dir = tempfile::tempdir().unwrap();
    let rec = record(dir.path(), "seq.db3", &[]);
    let spec = format!("playback:{}", rec.display());
    let target = dir.path().join("target");
    let bin = assert_cmd::cargo::cargo_bin("vs3d");
    let cap = Command::new(&bin)
        .args([
            "live",
            "capture-target",
            "--source",
            &spec,
            "--after-frames",
            "9",
            "--out",
        ])
        .arg(&target)
        .output()
        .unwrap();
    assert!(
        cap.status.success(),
        "{}",
        String::from_utf8_lossy(&cap.stderr)
    );
    let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = rx.local_addr().unwrap().port();
    let out = dir.path().join("out");
    let child = std::thread::spawn({
        let (bin, spec, target, out) = (bin.clone(), spec.clone(), target.clone(), out.clone());
        move || {
            Command::new(&bin)
                .args(["live", "servo", "--source", &spec, "--target"])
                .arg(&target)
                .args([
                    "--robot",
                    &format!("udp:127.0.0.1:{port}"),
                    "--watchdog-ms",
                    "5000",
                ])
                .args(["--max-linear", "0.005", "--out"])
                .arg(&out)
                .output()
                .unwrap()
        }
    });
    let msgs = common::receive_all(&rx, 100);
    let o = child.join().unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(msgs.len(), 11, "10 frames and the final zero: {msgs:?}");
    for (i, m) in msgs.iter().enumerate() {
        assert_eq!(m["seq"].as_u64(), Some(i as u64));
        let t: Vec<f64> = m["twist"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert!(t.iter().all(|x| x.is_finite()));
        assert!((t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt() <= 0.005 + 1e-12);
    }
    let last = msgs.last().unwrap();
    assert_eq!(last["state"], "stopped");
    assert!(last["twist"]
        .as_array()
        .unwrap()
        .iter()
        .all(|x| x.as_f64() == Some(0.0)));
    // live.csv: on the last frame (the target view itself) the fit is the identity.
    let csv = std::fs::read_to_string(out.join("live.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |c: &str| header.iter().position(|h| *h == c).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(rows.len(), 10);
    let lastrow = rows.last().unwrap();
    let angle: f64 = lastrow[col("rigid_angle_deg")].parse().unwrap();
    let n: usize = lastrow[col("n_features")].parse().unwrap();
    assert!(angle < 0.05 && n >= 100, "{lastrow:?}");
    // Frame numbers are librealsense's; the recording carries the sequence's indices, so each
    // row's rigid fit can be held against the sequence's ground truth: cur_from_des =
    // world_from_cur⁻¹ ∘ world_from_target (the target is frame 9).
    let f0: u64 = rows[0][col("frame")].parse().unwrap();
    let f9: u64 = lastrow[col("frame")].parse().unwrap();
    assert_eq!((f0, f9), (0, 9));
    let seq = Sequence::open(&root().join(SEQUENCE), None).unwrap();
    let pose = |n: u64| seq.frame_by_index(n).unwrap().world_from_cam.unwrap();
    let w_d = pose(9);
    for r in &rows {
        let n: u64 = r[col("frame")].parse().unwrap();
        let truth = pose(n).inverse().compose(&w_d);
        let f = |c: &str| -> f64 { r[col(c)].parse().unwrap() };
        let axis = nalgebra::Vector3::new(f("rigid_axis_x"), f("rigid_axis_y"), f("rigid_axis_z"));
        let rot =
            vs3d::geometry::rotation_from_axis_angle(&axis, f("rigid_angle_deg").to_radians())
                .unwrap_or_else(|_| nalgebra::Matrix3::identity());
        let rot_err = vs3d::geometry::axis_angle(&(rot * truth.rot().transpose()))
            .1
            .to_degrees();
        let p = nalgebra::Vector3::new(f("rigid_px"), f("rigid_py"), f("rigid_pz"));
        let p_err = (p - truth.trans()).norm();
        assert!(
            rot_err < 0.1 && p_err < 2e-3,
            "frame {n}: {rot_err}° {p_err} m off the ground truth"
        );
    }
}
