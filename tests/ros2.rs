#![cfg(feature = "ros2")]
//! ROS 2 twist output through a real DDS, checked by an independent client: the PyPI
//! `cyclonedds` binding (its own Cyclone DDS build) with the ROS 2 message types declared from
//! the official definitions (`scripts/ros2_twist_echo.py`, in the venv of
//! `scripts/setup --ros2`). Every process here runs with `CYCLONEDDS_URI` set to the repo's
//! `ros2/loopback.xml` (loopback only, no multicast); the tests check that file before anything
//! starts and fail if it does not say so. Each receiver stops by itself (count, idle, timeout).

mod common;

use common::twist;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The loopback configuration, checked: every socket on 127.0.0.1 and multicast off.
fn loopback_uri() -> String {
    let p = root().join("ros2/loopback.xml");
    let xml = std::fs::read_to_string(&p).expect("ros2/loopback.xml");
    assert!(
        xml.contains(r#"<NetworkInterface address="127.0.0.1"/>"#)
            && xml.contains("<AllowMulticast>false</AllowMulticast>")
            && xml.contains(r#"<Peer address="127.0.0.1"/>"#),
        "ros2/loopback.xml no longer pins Cyclone DDS to loopback without multicast"
    );
    format!("file://{}", p.display())
}

fn vs3d() -> assert_cmd::Command {
    let mut c = assert_cmd::Command::cargo_bin("vs3d").unwrap();
    c.env("CYCLONEDDS_URI", loopback_uri())
        .env_remove("ROS_DOMAIN_ID")
        .timeout(Duration::from_secs(300));
    c
}

fn python() -> PathBuf {
    let py = root().join(".venv-ros2/bin/python");
    assert!(
        py.is_file(),
        "{} is missing: run scripts/setup --ros2 (it installs the cyclonedds Python binding)",
        py.display()
    );
    py
}

/// Start the independent receiver on `topic` (domain `domain`) and wait until its reader exists.
fn receiver(topic: &str, domain: u32, idle_s: f64) -> Child {
    let mut child = Command::new(python())
        .arg(root().join("scripts/ros2_twist_echo.py"))
        .arg(topic)
        .args(["--domain", &domain.to_string()])
        .args(["--idle", &idle_s.to_string(), "--timeout", "120"])
        .env("CYCLONEDDS_URI", loopback_uri())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the Python DDS receiver");
    let mut line = String::new();
    BufReader::new(child.stderr.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(line.contains("\"ready\""), "receiver: {line}");
    child
}

fn messages(child: Child) -> Vec<serde_json::Value> {
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn simulate_streams_each_trajectory_row_as_twist_stamped() {
    let dir = tempfile::tempdir().unwrap();
    let rx = receiver("/vs3d/test_sim_twist", 0, 3.0);
    let out = dir.path().join("sim");
    let unix = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs_f64()
    };
    let started = unix();
    let o = vs3d()
        .args([
            "simulate",
            "--geometry",
            "--duration",
            "2",
            "--no-plots",
            "--json",
        ])
        .args([
            "--robot",
            "ros2:/vs3d/test_sim_twist",
            "--wait-subscriber",
            "30",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let finished = unix();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let msgs = messages(rx);
    let traj = out.join("trajectory.csv");
    let times = common::csv_columns(&traj, &["t"]);
    let twists = common::csv_columns(&traj, &common::TWIST_COLUMNS);
    let rows: Vec<(f64, Vec<f64>)> = times.iter().map(|t| t[0]).zip(twists).collect();
    // One message per row, in order, then the final zero twist.
    assert_eq!(
        msgs.len(),
        rows.len() + 1,
        "{} messages, {} rows",
        msgs.len(),
        rows.len()
    );
    // Stamped with the wall clock (issue #20: it was the simulated time, `sec: 0` first, which
    // a ROS node may drop as stale): the first stamp is the time the stream started, the
    // others follow at the simulated steps.
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let origin = summary["robot"]["stamp_origin"].as_f64().unwrap();
    let stamp_of =
        |m: &serde_json::Value| m["sec"].as_f64().unwrap() + m["nanosec"].as_f64().unwrap() * 1e-9;
    assert!(
        origin > started && origin < finished,
        "stamp origin {origin} outside the run [{started}, {finished}]"
    );
    let (s0, t0) = (stamp_of(&msgs[0]), rows[0].0);
    assert!(
        (s0 - origin).abs() < 1e-6,
        "first stamp {s0} vs origin {origin}"
    );
    for (m, (t, tw)) in msgs.iter().zip(&rows) {
        assert_eq!(m["frame_id"], "camera");
        let stamp = stamp_of(m);
        // f64 seconds since 1970 carry ~0.24 µs; the wire's nanoseconds are exact.
        assert!(
            ((stamp - s0) - (t - t0)).abs() < 2e-6,
            "stamp {stamp} − {s0} vs t {t} − {t0}"
        );
        for (a, b) in twist(m).iter().zip(tw) {
            // trajectory.csv keeps 10 significant digits.
            assert!(
                (a - b).abs() <= 1e-9 * b.abs().max(1e-6),
                "{a} vs {b} at t = {t}"
            );
        }
    }
    let last = msgs.last().unwrap();
    assert!(twist(last).iter().all(|x| *x == 0.0), "{last}");
    assert_eq!(
        summary["robot"]["commands_sent"].as_u64(),
        Some(msgs.len() as u64)
    );
}

#[test]
fn live_servo_publishes_on_a_ros2_topic_with_a_zero_twist_last() {
    let dir = tempfile::tempdir().unwrap();
    let seq = root().join("datasets/sequences/vision-178deg");
    // Another domain, so that the tests running in parallel never see each other.
    let rx = receiver("/vs3d/test_live_twist", 7, 5.0);
    let out = dir.path().join("out");
    let o = vs3d()
        .args(["live", "servo", "--source"])
        .arg(format!("dataset:{}", seq.display()))
        .arg("--target")
        .arg(&seq)
        .args([
            "--target-frame",
            "9",
            "--robot",
            "ros2:/vs3d/test_live_twist",
        ])
        .args([
            "--ros-domain",
            "7",
            "--watchdog-ms",
            "5000",
            "--realtime",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let msgs = messages(rx);
    let stamp_of =
        |m: &serde_json::Value| m["sec"].as_f64().unwrap() + m["nanosec"].as_f64().unwrap() * 1e-9;
    // live.csv: what was sent, one row per frame (stamp `t`, the twist).
    let rows: Vec<(f64, Vec<f64>)> = common::csv_columns(&out.join("live.csv"), &["t"])
        .iter()
        .map(|t| t[0])
        .zip(common::csv_columns(
            &out.join("live.csv"),
            &common::TWIST_COLUMNS,
        ))
        .collect();
    assert_eq!(rows.len(), 10, "the recording's 10 frames");
    let (last, sent) = msgs.split_last().expect("nothing received");
    assert!(twist(last).iter().all(|x| *x == 0.0), "{last}");
    // The commands themselves arrive, not only the final zero: each one is the live.csv row
    // of its stamp, in order, with no row missing from the first received to the last frame
    // (the writer may publish a first frame before the DDS reader is matched; with --realtime
    // at 15 fps that leaves at most the first two).
    assert!(
        sent.len() >= rows.len() - 2,
        "{} of {} commands received: {msgs:?}",
        sent.len(),
        rows.len()
    );
    println!("{} of {} commands received", sent.len(), rows.len());
    let skip = rows.len() - sent.len();
    for (m, (t, tw)) in sent.iter().zip(&rows[skip..]) {
        assert_eq!(m["frame_id"], "camera");
        // live.csv keeps 6 decimals of t.
        assert!(
            (stamp_of(m) - t).abs() < 1e-6,
            "stamp {} vs t {t}",
            stamp_of(m)
        );
        let got = twist(m);
        for (a, b) in got.iter().zip(tw) {
            assert!(
                (a - b).abs() <= 1e-9 * b.abs().max(1e-6),
                "{a} vs {b} at t = {t}"
            );
        }
        assert!(
            got.iter().any(|x| *x != 0.0),
            "a zero command while tracking at t = {t}"
        );
    }
    // The final zero carries the last frame's stamp.
    assert!(
        (stamp_of(last) - rows[rows.len() - 1].0).abs() < 1e-6,
        "{last}"
    );
}

#[test]
fn bad_ros2_outputs_are_clear_errors() {
    for (args, want) in [
        (vec!["--robot", "ros2:/a//b"], "empty token"),
        (vec!["--robot", "ros2:/1abc"], "starts with a digit"),
        (
            vec!["--robot", "ros2:/vs3d/x", "--ros-domain", "300"],
            "0–232",
        ),
        (
            vec![
                "--robot",
                "ros2:/vs3d/nobody_listens",
                "--ros-domain",
                "9",
                "--wait-subscriber",
                "1",
            ],
            "no subscriber",
        ),
    ] {
        let o = vs3d()
            .args(["simulate", "--geometry", "--duration", "1", "--no-plots"])
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}

// ---- Images in: `--source ros2[:PREFIX]`, published by the independent client ----------------

/// The recorded sequence the camera publisher plays (10 frames at 15 fps, 640×480).
fn camera_sequence() -> PathBuf {
    root().join("datasets/sequences/vision-178deg")
}

/// Start `scripts/ros2_camera_pub.py` on `prefix` (domain `domain`) with extra arguments. It waits
/// (bounded) for vs3d's readers, publishes, and exits by itself.
fn camera_publisher(prefix: &str, domain: u32, extra: &[&str]) -> Child {
    Command::new(python())
        .arg(root().join("scripts/ros2_camera_pub.py"))
        .arg(camera_sequence())
        .args(["--prefix", prefix, "--domain", &domain.to_string()])
        .args(["--fps", "15", "--wait", "30"])
        .args(extra)
        .env("CYCLONEDDS_URI", loopback_uri())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the Python DDS camera publisher")
}

/// Columns of live.csv that a ROS 2 stream must reproduce exactly: all but the ground truth
/// (a camera topic carries no poses) and the latency.
fn comparable(csv: &Path) -> Vec<Vec<String>> {
    let mut r = csv::Reader::from_path(csv).unwrap();
    let head: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let keep: Vec<usize> = (0..head.len())
        .filter(|i| {
            !["gt_rot_err_deg", "gt_trans_err_m", "latency_ms"].contains(&head[*i].as_str())
        })
        .collect();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            keep.iter().map(|i| rec[*i].to_string()).collect()
        })
        .collect()
}

/// Issue #10 check (b): the independent client publishes colour, depth and camera_info from a
/// recorded sequence, and `live servo --source ros2` tracks and servos on them — row for row
/// the same as the same servo run reading the recording directly, in each colour and depth
/// encoding.
#[test]
fn live_servo_on_ros2_images_equals_the_run_on_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let seq = camera_sequence();
    let servo = |source: &str, domain: u32, out: &Path| {
        vs3d()
            .args(["live", "servo", "--source", source])
            .arg("--target")
            .arg(&seq)
            .args(["--target-frame", "9", "--frames", "10", "--robot", "stdout"])
            .args(["--ros-domain", &domain.to_string(), "--watchdog-ms", "5000"])
            .arg("--out")
            .arg(out)
            .output()
            .unwrap()
    };
    let reference = dir.path().join("recording");
    let o = servo(&format!("dataset:{}", seq.display()), 0, &reference);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let want = comparable(&reference.join("live.csv"));
    assert_eq!(want.len(), 10);
    for (domain, colour, depth) in [
        (12, "rgb8", "16UC1"),
        (13, "bgr8", "32FC1"),
        (14, "mono8", "16UC1"),
    ] {
        let prefix = format!("/vs3d_test/cam{domain}");
        let publisher = camera_publisher(
            &prefix,
            domain,
            &["--encoding", colour, "--depth-encoding", depth],
        );
        let out = dir.path().join(format!("ros2-{colour}-{depth}"));
        let o = servo(&format!("ros2:{prefix}"), domain, &out);
        let p = publisher.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            p.status.success(),
            "publisher: {}",
            String::from_utf8_lossy(&p.stderr)
        );
        assert_eq!(o.status.code(), Some(0), "{colour}/{depth}: {err}");
        assert_eq!(
            comparable(&out.join("live.csv")),
            want,
            "{colour}/{depth}: the ROS 2 run differs from the run on the recording"
        );
        // The commands went out, finite, with a zero twist last.
        let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(
            lines.len(),
            11,
            "{colour}/{depth}: 10 commands and the zero twist"
        );
        assert!(lines.iter().all(|m| twist(m).iter().all(|x| x.is_finite())));
        assert!(twist(lines.last().unwrap()).iter().all(|x| *x == 0.0));
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("live.json")).unwrap()).unwrap();
        assert_eq!(summary["complete"], true);
        assert!(summary["stop_reason"].is_null(), "{summary}");
    }
}

/// `live capture-target --source ros2` saves the frame it was given, pixel for pixel.
#[test]
fn capture_target_from_ros2_is_the_published_frame() {
    let dir = tempfile::tempdir().unwrap();
    let publisher = camera_publisher("/vs3d_test/capture", 15, &["--frames", "6"]);
    let out = dir.path().join("target");
    let o = vs3d()
        .args([
            "live",
            "capture-target",
            "--source",
            "ros2:/vs3d_test/capture",
        ])
        .args(["--ros-domain", "15", "--after-frames", "3", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let _ = publisher.wait_with_output();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("sequence.json")).unwrap()).unwrap();
    let t = m["frames"][0]["t"].as_f64().unwrap();
    let seq: serde_json::Value =
        serde_json::from_slice(&std::fs::read(camera_sequence().join("sequence.json")).unwrap())
            .unwrap();
    // `--after-frames 3`: the three first published frames are skipped, the fourth is the
    // target (the publisher waits for every reader and publishes reliably, so none is lost).
    let f = &seq["frames"][3];
    assert!(
        (f["t"].as_f64().unwrap() - t).abs() < 1e-6,
        "the target is the frame at t = {t}, not the published frame 3 ({f})"
    );
    assert_eq!(m["recording"]["source_frame"], 3, "{m}");
    for (ours, theirs) in [
        (
            out.join("target/rgb.png"),
            camera_sequence().join(f["rgb"].as_str().unwrap()),
        ),
        (
            out.join("target/depth.png"),
            camera_sequence().join(f["depth"].as_str().unwrap()),
        ),
    ] {
        let a = image::open(&ours).unwrap();
        let b = image::open(&theirs).unwrap();
        assert_eq!(
            a.as_bytes(),
            b.as_bytes(),
            "{} vs {}",
            ours.display(),
            theirs.display()
        );
    }
}

/// Bad camera streams: each a clear error (exit 1), and the robot still gets a zero twist.
#[test]
fn bad_ros2_sources_are_clear_errors_with_a_zero_twist() {
    let dir = tempfile::tempdir().unwrap();
    let seq = camera_sequence();
    for (domain, fault, want) in [
        (
            16,
            Some("encoding"),
            "colour encoding 'yuv422' is not supported",
        ),
        (17, Some("size"), "320×240 image, camera_info says 640×480"),
        (
            18,
            Some("no-info"),
            "no camera_info on /vs3d_test/bad18/color/camera_info within 3.0 s",
        ),
        (19, Some("distortion"), "vs3d needs rectified images"),
        (
            20,
            None,
            "publishers matched: colour 0, depth 0, camera_info 0",
        ),
    ] {
        let prefix = format!("/vs3d_test/bad{domain}");
        let publisher = fault.map(|f| camera_publisher(&prefix, domain, &["--fault", f]));
        let o = vs3d()
            .args(["live", "servo", "--source", &format!("ros2:{prefix}")])
            .arg("--target")
            .arg(&seq)
            .args([
                "--target-frame",
                "9",
                "--robot",
                "stdout",
                "--source-timeout",
                "3",
            ])
            .args(["--ros-domain", &domain.to_string()])
            .arg("--out")
            .arg(dir.path().join(format!("bad{domain}")))
            .output()
            .unwrap();
        if let Some(p) = publisher {
            let _ = p.wait_with_output();
        }
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{fault:?}: {err}");
        assert!(err.contains(want), "{fault:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        let stdout = String::from_utf8_lossy(&o.stdout);
        let last: serde_json::Value =
            serde_json::from_str(stdout.lines().last().expect("a zero twist on stdout")).unwrap();
        assert!(twist(&last).iter().all(|x| *x == 0.0), "{fault:?}: {last}");
        assert!(!dir.path().join(format!("bad{domain}/live.csv")).exists());
    }
}
