#![cfg(feature = "vision")]
//! `vs3d live servo --source dataset:DIR --loop`: a recording played again and again, so a long
//! run (scripts/soak) needs no camera. Bounded: `--frames N` ends each run.

mod common;

use common::{receive_all, receive_one, twist, udp_robot};
use std::path::Path;
use std::time::Duration;

const SEQ: &str = "datasets/sequences/vision-178deg";

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn vs3d() -> assert_cmd::Command {
    let mut c = assert_cmd::Command::cargo_bin("vs3d").unwrap();
    c.timeout(Duration::from_secs(300));
    c
}

/// 25 frames of a 10-frame recording (two wraps, 9 → 10 and 19 → 20): frame numbers and stamps
/// strictly increase across each wrap, one frame number and one period (1/15 s) apart, in the
/// commands the robot receives and in live.csv; each lap tracks the recording's frames.
#[test]
fn a_looped_recording_streams_increasing_frames_and_stamps_across_the_wrap() {
    let dir = tempfile::tempdir().unwrap();
    let seq = root().join(SEQ);
    let (rx, robot) = udp_robot();
    let out = dir.path().join("out");
    let o = vs3d()
        .args(["live", "servo", "--loop", "--source"])
        .arg(format!("dataset:{}", seq.display()))
        .arg("--target")
        .arg(&seq)
        .args([
            "--target-frame",
            "9",
            "--frames",
            "25",
            "--watchdog-ms",
            "5000",
        ])
        .args(["--robot", &robot, "--json", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let msgs = receive_all(&rx, 100);
    assert_eq!(msgs.len(), 26, "25 commands and the final zero: {msgs:?}");
    let (cmds, last) = msgs.split_at(25);
    assert_eq!(last[0]["state"], "stopped");
    assert!(twist(&last[0]).iter().all(|x| *x == 0.0));
    for (i, m) in cmds.iter().enumerate() {
        assert_eq!(m["frame"], i as u64, "{m}");
        let stamp = m["stamp"].as_f64().unwrap();
        assert!(
            (stamp - i as f64 / 15.0).abs() < 1e-6,
            "frame {i}: stamp {stamp}"
        );
        assert_eq!(m["state"], "tracking", "{m}");
        let tw = twist(m);
        assert!(
            tw.iter().all(|x| x.is_finite()) && tw.iter().any(|x| *x != 0.0),
            "{m}"
        );
    }
    for w in cmds.windows(2) {
        assert!(
            w[1]["stamp"].as_f64().unwrap() > w[0]["stamp"].as_f64().unwrap(),
            "{} then {}",
            w[0],
            w[1]
        );
    }
    let rows = common::csv_columns(&out.join("live.csv"), &["frame", "t", "e_I_norm"]);
    assert_eq!(rows.len(), 25);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[0], i as f64);
        assert!((r[1] - i as f64 / 15.0).abs() < 1e-6, "row {i}: t {}", r[1]);
    }
    // Each lap goes from far (frame 0, 10, 20) to the target (frame 9, 19): the error falls
    // within a lap and jumps back up at the wrap.
    for lap in 0..2 {
        let (start, end) = (rows[lap * 10][2], rows[lap * 10 + 9][2]);
        assert!(start > 0.3 && end < 1e-3, "lap {lap}: |e| {start} → {end}");
        assert!(
            rows[lap * 10 + 10][2] > 0.3,
            "lap {lap}: no jump at the wrap"
        );
    }
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(s["complete"], true, "{s}");
    assert_eq!(s["frames"], 25, "{s}");
    assert_eq!(s["commands_sent"], 26, "{s}");
    assert!(s["source"].as_str().unwrap().starts_with("dataset:"));
}

/// `--loop` is for a recording: with another source it is an error before any command.
#[test]
fn loop_needs_a_dataset_source() {
    let seq = root().join(SEQ);
    let (rx, robot) = udp_robot();
    let o = vs3d()
        .args(["live", "servo", "--loop", "--source", "playback:x.bag"])
        .arg("--target")
        .arg(&seq)
        .args(["--target-frame", "9"])
        .args(["--robot", &robot])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(
            "--loop plays a recording again and again: it needs --source dataset:DIR, not playback:x.bag"
        ),
        "{err}"
    );
    // Checked before the robot output opens: nothing at all is sent.
    assert!(
        receive_one(&rx, Duration::from_millis(300)).is_none(),
        "a datagram was sent"
    );
}
