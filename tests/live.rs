#![cfg(feature = "vision")]
//! `vs3d live` end to end on recorded sequences (`--source dataset:DIR`), with the robot output
//! on a real loopback UDP socket: every datagram is finite and saturated, `seq` increases, the
//! last one is a zero twist, the watchdog zeroes the robot in a gap of the stream, SIGINT stops
//! with a zero twist, and bad input is a clear error. Sockets: one receiver per test on
//! 127.0.0.1, read timeouts, bounded counts.

mod common;

use assert_cmd::Command;
use common::{receive_all, receive_one, run_with_udp_robot, twist, udp_robot};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::Duration;

fn seq(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("datasets/sequences")
        .join(name)
}

fn vs3d() -> Command {
    Command::cargo_bin("vs3d").unwrap()
}

fn capture(source: &Path, after: u64, out: &Path) {
    vs3d()
        .args(["live", "capture-target", "--source"])
        .arg(format!("dataset:{}", source.display()))
        .args(["--after-frames", &after.to_string(), "--out"])
        .arg(out)
        .timeout(Duration::from_secs(120))
        .assert()
        .success();
}

/// `vs3d live servo --source dataset:SEQ --target TARGET` (a std `Command`: add the rest).
fn servo(seq: &Path, target: &Path) -> std::process::Command {
    let mut c = std::process::Command::new(assert_cmd::cargo::cargo_bin("vs3d"));
    c.args(["live", "servo", "--source"])
        .arg(format!("dataset:{}", seq.display()))
        .arg("--target")
        .arg(target);
    c
}

#[test]
fn servo_on_a_recording_streams_safe_twists_over_udp() {
    let dir = tempfile::tempdir().unwrap();
    let s = seq("vision-178deg");
    let target = dir.path().join("target");
    capture(&s, 9, &target);
    let out = dir.path().join("out");
    let rec = dir.path().join("rec");
    let (o, msgs) = run_with_udp_robot(100, {
        let (s, target, out, rec) = (s.clone(), target.clone(), out.clone(), rec.clone());
        move |robot| {
            assert_cmd::Command::from_std(servo(&s, &target))
                .args(["--robot", robot])
                .args(["--max-linear", "0.005", "--max-angular", "0.3"])
                // Frames here take longer than 100 ms when the machine is loaded (tests run
                // in parallel); the watchdog has its own test.
                .args(["--watchdog-ms", "5000"])
                .arg("--out")
                .arg(&out)
                .arg("--record")
                .arg(&rec)
                .timeout(Duration::from_secs(300))
                .output()
                .unwrap()
        }
    });
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // 10 frames, then the final zero.
    assert_eq!(msgs.len(), 11, "{msgs:?}");
    for (i, m) in msgs.iter().enumerate() {
        assert_eq!(m["seq"].as_u64(), Some(i as u64));
        assert_eq!(m["version"], 1);
        assert_eq!(m["frame_id"], "camera");
        let t = twist(m);
        assert!(t.iter().all(|x| x.is_finite()));
        let v = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
        let w = (t[3] * t[3] + t[4] * t[4] + t[5] * t[5]).sqrt();
        assert!(
            v <= 0.005 + 1e-12 && w <= 0.3f64.to_radians() + 1e-12,
            "{m}"
        );
    }
    let last = msgs.last().unwrap();
    assert_eq!(last["state"], "stopped");
    assert!(twist(last).iter().all(|x| *x == 0.0));
    // The linear limit bites on the first frames (the law asks ~9 mm/s): saturated, not zero.
    assert!(twist(&msgs[0]).iter().any(|x| x.abs() > 1e-4));
    // live.csv: replay's columns plus latency; the rigid fit follows the true pose.
    let csv = std::fs::read_to_string(out.join("live.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.last(), Some(&"latency_ms"));
    assert!(header.contains(&"state"));
    let gt = header.iter().position(|c| *c == "gt_rot_err_deg").unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 10);
    for r in &rows {
        let a: f64 = r[gt].parse().unwrap();
        assert!(a < 0.1, "rigid fit {a}° off the true pose: {r:?}");
    }
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("live.json")).unwrap()).unwrap();
    assert_eq!(summary["complete"], true);
    assert_eq!(summary["commands_sent"], 11);
    // --record: the stream is a sequence again, and replays.
    let r = vs3d()
        .arg("replay")
        .arg(&rec)
        .arg("--out")
        .arg(dir.path().join("replayed"))
        .arg("--no-plots")
        .timeout(Duration::from_secs(300))
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
}

/// A gap of 200 ms in the stream (two dropped frames at 15 Hz), delivered in real time: the
/// watchdog (100 ms) sends a zero twist in the gap, the run goes on after it.
#[test]
fn watchdog_zeroes_the_robot_in_a_gap_of_the_stream() {
    let dir = tempfile::tempdir().unwrap();
    let s = seq("faults-dropped-frames-depth-holes");
    let target = dir.path().join("target");
    capture(&s, 13, &target);
    let o = assert_cmd::Command::from_std(servo(&s, &target))
        .args([
            "--robot",
            "stdout",
            "--realtime",
            "--watchdog-ms",
            "100",
            "--json",
        ])
        .timeout(Duration::from_secs(300))
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let msgs: Vec<Value> = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // Every watchdog message is a zero twist; one came between frame 4 and frame 7 (5 and 6
    // are missing). (On a loaded machine a slow frame can trip it elsewhere too.)
    let dog: Vec<&Value> = msgs.iter().filter(|m| m["state"] == "watchdog").collect();
    assert!(!dog.is_empty(), "{msgs:?}");
    assert!(dog.iter().all(|m| twist(m).iter().all(|x| *x == 0.0)));
    let i4 = msgs
        .iter()
        .position(|m| m["frame"] == 4 && m["state"] == "tracking")
        .unwrap();
    let i7 = msgs.iter().position(|m| m["frame"] == 7).unwrap();
    assert!(
        msgs[i4 + 1..i7].iter().any(|m| m["state"] == "watchdog"),
        "no watchdog zero in the gap: {:?}",
        &msgs[i4..=i7]
    );
    assert_eq!(msgs.last().unwrap()["state"], "stopped");
    let stderr = String::from_utf8_lossy(&o.stderr);
    let summary: Value = serde_json::from_str(&stderr[stderr.find('{').unwrap()..]).unwrap();
    assert_eq!(summary["watchdog_fired"], true);
}

/// SIGINT in the middle of a real-time run: the robot's last command is a zero twist, and the
/// exit code says it was interrupted.
#[test]
fn sigint_stops_with_a_zero_twist() {
    let dir = tempfile::tempdir().unwrap();
    let s = seq("occlusion-hold-recover");
    let target = dir.path().join("target");
    capture(&s, 15, &target);
    let (rx, robot) = udp_robot();
    let mut child = servo(&s, &target)
        .args(["--robot", &robot, "--realtime"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // The first command arrives after the initial matching; then interrupt.
    let first = receive_one(&rx, Duration::from_secs(60)).expect("a first datagram");
    assert_eq!(first["seq"], 0);
    let pid = child.id() as i32;
    assert_eq!(unsafe { libc_kill(pid, 2) }, 0);
    let status = {
        let t0 = std::time::Instant::now();
        loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "no exit within 30 s of SIGINT"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    assert_eq!(status.code(), Some(130));
    let msgs = receive_all(&rx, 100);
    let last = msgs.last().expect("datagrams after the first");
    assert_eq!(last["state"], "stopped");
    assert!(twist(last).iter().all(|x| *x == 0.0));
    // Interrupted before the end: fewer than the 16 frames went out.
    assert!(msgs.len() < 16, "{} messages", msgs.len());
}

extern "C" {
    #[link_name = "kill"]
    fn libc_kill(pid: i32, sig: i32) -> i32;
}

#[test]
fn hand_eye_twists_go_out_in_the_end_effector_frame() {
    let dir = tempfile::tempdir().unwrap();
    let s = seq("vision-178deg");
    let target = dir.path().join("target");
    capture(&s, 9, &target);
    let he = dir.path().join("ee_from_camera.txt");
    std::fs::write(&he, "1 0 0 0\n0 1 0 0\n0 0 1 0.1\n0 0 0 1\n").unwrap();
    let run = |hand_eye: bool| -> Vec<Value> {
        let mut c = assert_cmd::Command::from_std(servo(&s, &target));
        c.args(["--robot", "stdout", "--watchdog-ms", "5000"]);
        if hand_eye {
            c.arg("--hand-eye").arg(&he);
        }
        let o = c.timeout(Duration::from_secs(300)).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let (cam, ee) = (run(false), run(true));
    assert!(cam.iter().all(|m| m["frame_id"] == "camera"));
    assert!(ee.iter().all(|m| m["frame_id"] == "ee"));
    assert_eq!(cam.len(), ee.len());
    // Same rotation, camera 10 cm along the end effector's z: ω_ee = ω_c,
    // v_ee = v_c + p × ω_c with p = (0, 0, 0.1) (well inside the default limits).
    for (c, e) in cam.iter().zip(&ee) {
        let (c, e) = (twist(c), twist(e));
        let pxw = [-0.1 * c[4], 0.1 * c[3], 0.0];
        for i in 0..3 {
            assert!((e[i] - (c[i] + pxw[i])).abs() < 1e-12, "{c:?} {e:?}");
            assert!((e[3 + i] - c[3 + i]).abs() < 1e-15);
        }
    }
    assert!(twist(&ee[0]).iter().any(|x| x.abs() > 1e-4));
}

/// `live servo --config FILE.toml`: the file's keys are the long flags, the command line wins,
/// an unknown key is an error naming it (exit 1, nothing run).
#[test]
fn servo_reads_a_config_file_and_flags_override_it() {
    let dir = tempfile::tempdir().unwrap();
    let s = seq("vision-178deg");
    let target = dir.path().join("target");
    capture(&s, 9, &target);
    let cfg = dir.path().join("robot.toml");
    std::fs::write(
        &cfg,
        "# a robot set-up\nrobot = \"none\"\nmax_linear = 0.05\nmax-angular = 20\nwatchdog_ms = 5000\nlambda = 0.3\nframes = 5\n",
    )
    .unwrap();
    let out = dir.path().join("run");
    let o = assert_cmd::Command::from_std(servo(&s, &target))
        .arg("--config")
        .arg(&cfg)
        .args(["--max-linear", "0.02"])
        .arg("--out")
        .arg(&out)
        .timeout(Duration::from_secs(300))
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let j: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("live.json")).unwrap()).unwrap();
    assert_eq!(j["max_linear_m_s"], 0.02, "the command line wins: {j}");
    assert_eq!(j["max_angular_deg_s"], 20.0, "{j}");
    assert_eq!(j["watchdog_ms"], 5000.0);
    assert_eq!(j["watchdog_auto"], false);
    assert_eq!(j["lambda"], 0.3);
    assert_eq!(j["frames"], 5);
    assert_eq!(j["robot"], "none");
    std::fs::write(&cfg, "max_linear = 0.05\nwatchdogms = 100\n").unwrap();
    let o = assert_cmd::Command::from_std(servo(&s, &target))
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("unknown key 'watchdogms': `vs3d live servo` has no option --watchdogms"),
        "{e}"
    );
}

#[test]
fn bad_live_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let s = seq("vision-178deg");
    let target = dir.path().join("target");
    capture(&s, 0, &target);
    let run = |args: &[&str]| {
        let o = vs3d()
            .args(args)
            .timeout(Duration::from_secs(120))
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let src = format!("dataset:{}", s.display());
    let t = target.to_str().unwrap();
    let (c, e) = run(&["live", "servo", "--source", "webcam:0", "--target", t]);
    assert!(c != Some(0) && e.contains("unknown source"), "{e}");
    let (c, e) = run(&[
        "live",
        "servo",
        "--source",
        &src,
        "--target",
        "/no/such/dir",
    ]);
    assert!(c != Some(0) && e.contains("/no/such/dir"), "{e}");
    // A target taken by another camera (castel: other intrinsics).
    let castel = "/usr/share/visp-images-data/ViSP-images/mbt-depth/castel";
    let (c, e) = run(&["live", "servo", "--source", &src, "--target", castel]);
    assert!(
        c != Some(0) && e.contains("was not taken by this source's camera"),
        "{e}"
    );
    #[cfg(not(feature = "realsense"))]
    {
        let (c, e) = run(&["live", "servo", "--source", "playback:x.db3", "--target", t]);
        assert!(c != Some(0) && e.contains("--features realsense"), "{e}");
        let (c, e) = run(&[
            "live",
            "capture-target",
            "--source",
            "realsense",
            "--out",
            t,
        ]);
        assert!(
            c != Some(0) && e.contains("without RealSense support"),
            "{e}"
        );
    }
    let (c, e) = run(&[
        "live",
        "capture-target",
        "--source",
        &src,
        "--after-frames",
        "99",
        "--out",
        t,
    ]);
    assert!(c != Some(0) && e.contains("ended after 10 frames"), "{e}");
}

/// `simulate --robot udp:…` (vision mode): the loop's commands go out paced to the wall clock,
/// one datagram per trajectory.csv row (the same twist), then the final zero.
#[test]
fn simulate_streams_its_trajectory_to_a_udp_robot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    let (o, msgs) = run_with_udp_robot(1000, {
        let out = out.clone();
        move |robot| {
            vs3d()
                .args([
                    "simulate",
                    "--duration",
                    "1",
                    "--keyframes",
                    "0",
                    "--no-plots",
                ])
                .args(["--robot", robot, "--watchdog-ms", "5000"])
                .arg("--out")
                .arg(&out)
                .timeout(Duration::from_secs(300))
                .output()
                .unwrap()
        }
    });
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let rows = common::csv_columns(&out.join("trajectory.csv"), &common::TWIST_COLUMNS);
    assert_eq!(
        msgs.len(),
        rows.len() + 1,
        "{} datagrams, {} rows",
        msgs.len(),
        rows.len()
    );
    for (i, (m, row)) in msgs.iter().zip(&rows).enumerate() {
        assert_eq!(m["seq"].as_u64(), Some(i as u64));
        for (a, b) in twist(m).iter().zip(row) {
            assert!(
                (a - b).abs() <= 1e-9 * b.abs().max(1e-6),
                "row {i}: {a} vs {b}"
            );
        }
    }
    let last = msgs.last().unwrap();
    assert_eq!(last["state"], "stopped");
    assert!(twist(last).iter().all(|x| *x == 0.0));
    // Stamped with the wall clock (seconds since 1970, not from 0), at the simulated steps:
    // 31 frames at dt = 1/30 s span one second.
    let t0 = msgs[0]["stamp"].as_f64().unwrap();
    let t1 = msgs[rows.len() - 1]["stamp"].as_f64().unwrap();
    assert!((t1 - t0 - 1.0).abs() < 1e-6, "stamps {t0} … {t1}");
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64();
    assert!(
        now - t0 > 0.0 && now - t0 < 120.0,
        "first stamp {t0}, now {now}"
    );
}
