#![cfg(feature = "ros2")]
//! ROS 2 twist output through a real DDS, checked by an independent client: the PyPI
//! `cyclonedds` binding (its own Cyclone DDS build) with the ROS 2 message types declared from
//! the official definitions (`scripts/ros2_twist_echo.py`, in the venv of
//! `scripts/setup --ros2`). Every process here runs with `CYCLONEDDS_URI` set to the repo's
//! `ros2/loopback.xml` (loopback only, no multicast); the tests check that file before anything
//! starts and fail if it does not say so. Each receiver stops by itself (count, idle, timeout).

mod common;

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

fn twist(m: &serde_json::Value) -> Vec<f64> {
    m["twist"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn simulate_streams_each_trajectory_row_as_twist_stamped() {
    let dir = tempfile::tempdir().unwrap();
    let rx = receiver("/vs3d/test_sim_twist", 0, 3.0);
    let out = dir.path().join("sim");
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
    for (m, (t, tw)) in msgs.iter().zip(&rows) {
        assert_eq!(m["frame_id"], "camera");
        let stamp = m["sec"].as_f64().unwrap() + m["nanosec"].as_f64().unwrap() * 1e-9;
        assert!((stamp - t).abs() < 1e-6, "stamp {stamp} vs t {t}");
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
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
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
    assert!(!msgs.is_empty(), "nothing received");
    for m in &msgs {
        assert!(twist(m).iter().all(|x| x.is_finite()));
    }
    let last = msgs.last().unwrap();
    assert!(twist(last).iter().all(|x| *x == 0.0), "{last}");
    // What was received is what live.csv says was sent (the first frames may go out before
    // the DDS reader is matched: compare the tail, row by row).
    let csv = common::csv_columns(&out.join("live.csv"), &common::TWIST_COLUMNS);
    let sent = &msgs[..msgs.len() - 1];
    assert!(sent.len() <= csv.len());
    for (m, row) in sent.iter().rev().zip(csv.iter().rev()) {
        for (a, b) in twist(m).iter().zip(row) {
            assert!((a - b).abs() <= 1e-9 * b.abs().max(1e-6), "{a} vs {b}");
        }
    }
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
