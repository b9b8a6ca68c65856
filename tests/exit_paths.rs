#![cfg(feature = "vision")]
//! Every way a run that commands a robot can end leaves the robot with a zero twist, and says
//! so: SIGINT, SIGTERM, SIGHUP and SIGQUIT in `simulate --robot` (both modes) and `live servo`;
//! bad KLT settings (refused before the first command: nothing is sent); a closed standard
//! output (the command stream itself with `--robot stdout`, or the summary's); the watchdog
//! that follows a slow camera; `--record`/`--out` over what the run reads or an earlier run
//! wrote. The robot is a UDP socket on 127.0.0.1 (one per test, read timeouts, bounded counts);
//! the `--view` display cases are in tests/view.rs.

mod common;

use common::{receive_one, twist, udp_robot};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const SIGHUP: i32 = 1;
const SIGINT: i32 = 2;
const SIGQUIT: i32 = 3;
const SIGTERM: i32 = 15;

extern "C" {
    fn kill(pid: i32, sig: i32) -> i32;
}

fn bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("vs3d")
}

fn seq(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("datasets/sequences")
        .join(name)
}

/// A 6 s closed-loop recording of the 178° start (180 frames), made once per test binary: long
/// enough in `--realtime` to be interrupted mid-run.
fn long_recording() -> &'static Path {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    let (_, p) = DIR.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        let rec = d.path().join("rec6s");
        let o = Command::new(bin())
            .args(["record", "--duration", "6", "--keyframes", "0", "--out"])
            .arg(&rec)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (d, rec)
    });
    p
}

fn wait(child: &mut std::process::Child, limit: Duration) -> ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            panic!("no exit within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// What the robot saw of a run interrupted by `sig` once it was moving.
struct Interrupted {
    status: ExitStatus,
    msgs: Vec<Value>,
    stderr: String,
}

/// Start `cmd` (its robot output is `rx`), wait for a moving command, send `sig`, and collect
/// every datagram until the final one.
fn interrupt(mut cmd: Command, rx: &UdpSocket, sig: i32) -> Interrupted {
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut msgs = Vec::new();
    let t0 = Instant::now();
    loop {
        let m = receive_one(rx, Duration::from_secs(120)).expect("a command before the signal");
        let moving = twist(&m).iter().any(|x| *x != 0.0);
        msgs.push(m);
        if moving {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(120), "never moving");
    }
    assert_eq!(unsafe { kill(child.id() as i32, sig) }, 0);
    let status = wait(&mut child, Duration::from_secs(60));
    while let Some(m) = receive_one(rx, Duration::from_millis(500)) {
        msgs.push(m);
        assert!(msgs.len() < 10_000);
    }
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    Interrupted {
        status,
        msgs,
        stderr,
    }
}

fn assert_ends_with_zero(msgs: &[Value], what: &str) {
    let last = msgs.last().unwrap_or_else(|| panic!("{what}: no datagram"));
    assert_eq!(last["state"], "stopped", "{what}: last {last}");
    assert!(
        twist(last).iter().all(|x| *x == 0.0),
        "{what}: last twist {last}"
    );
    // Exactly one final message, and nothing moving after it.
    assert_eq!(
        msgs.iter().filter(|m| m["state"] == "stopped").count(),
        1,
        "{what}"
    );
    for (i, m) in msgs.iter().enumerate() {
        assert_eq!(m["seq"].as_u64(), Some(i as u64), "{what}: seq of {m}");
        assert!(twist(m).iter().all(|x| x.is_finite()));
    }
}

fn live_servo(source: &Path, robot: &str) -> Command {
    let mut c = Command::new(bin());
    c.args(["live", "servo", "--source"])
        .arg(format!("dataset:{}", source.display()))
        .arg("--target")
        .arg(source)
        .args(["--robot", robot]);
    c
}

#[test]
fn live_servo_stops_with_a_zero_twist_on_int_term_hup_and_quit() {
    let rec = long_recording();
    for (sig, name) in [
        (SIGINT, "SIGINT"),
        (SIGTERM, "SIGTERM"),
        (SIGHUP, "SIGHUP"),
        (SIGQUIT, "SIGQUIT"),
    ] {
        let (rx, spec) = udp_robot();
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let mut c = live_servo(rec, &spec);
        c.args(["--realtime", "--watchdog-ms", "5000", "--out"])
            .arg(&out);
        let r = interrupt(c, &rx, sig);
        assert_eq!(r.status.code(), Some(128 + sig), "{name}: {}", r.stderr);
        assert_ends_with_zero(&r.msgs, name);
        // Stopped early (the recording has 181 frames), and live.json says why.
        assert!(r.msgs.len() < 150, "{name}: {} messages", r.msgs.len());
        let s: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("live.json")).unwrap()).unwrap();
        assert_eq!(s["complete"], false, "{name}");
        assert_eq!(s["interrupted"], name);
        assert_eq!(s["stop_reason"], format!("interrupted ({name})"));
        assert_eq!(
            s["commands_sent"].as_u64(),
            Some(r.msgs.len() as u64),
            "{s}"
        );
        assert!(out.join("live.csv.partial").is_file());
        assert!(!out.join("live.csv").exists());
        assert!(!r.stderr.contains("panicked"), "{}", r.stderr);
    }
}

#[test]
fn simulate_stops_its_stream_with_a_zero_twist_on_int_term_hup_and_quit() {
    for (sig, name) in [
        (SIGINT, "SIGINT"),
        (SIGTERM, "SIGTERM"),
        (SIGHUP, "SIGHUP"),
        (SIGQUIT, "SIGQUIT"),
    ] {
        let (rx, spec) = udp_robot();
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("sim");
        let mut c = Command::new(bin());
        c.args(["simulate", "--geometry", "--robot", &spec, "--out"])
            .arg(&out);
        let r = interrupt(c, &rx, sig);
        assert_eq!(r.status.code(), Some(128 + sig), "{name}: {}", r.stderr);
        assert_ends_with_zero(&r.msgs, name);
        // 60 s at 30 Hz would be 1801 commands.
        assert!(r.msgs.len() < 300, "{name}: {} messages", r.msgs.len());
        assert!(
            r.stderr.contains(&format!("stopped by {name}")),
            "{name}: {}",
            r.stderr
        );
        // Nothing in OUT passes for a finished run.
        assert!(!out.join("summary.json").exists(), "{name}");
    }
}

#[test]
fn simulate_vision_mode_stops_with_a_zero_twist_on_sigterm() {
    let (rx, spec) = udp_robot();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sim");
    let mut c = Command::new(bin());
    c.args(["simulate", "--duration", "20", "--robot", &spec, "--out"])
        .arg(&out);
    let r = interrupt(c, &rx, SIGTERM);
    assert_eq!(r.status.code(), Some(143), "{}", r.stderr);
    assert_ends_with_zero(&r.msgs, "vision SIGTERM");
    assert!(r.msgs.len() < 300, "{} messages", r.msgs.len());
    assert!(!out.join("summary.json").exists());
    // No empty key-frame folder left behind as if the run had written one.
    assert!(
        !out.join("frames").exists()
            || std::fs::read_dir(out.join("frames"))
                .unwrap()
                .next()
                .is_some()
    );
}

/// Bad KLT settings are refused before anything is sent (they used to fail inside OpenCV on
/// frame 1, after a moving twist had gone out).
#[test]
fn bad_klt_settings_are_refused_before_the_first_command() {
    let s = seq("vision-178deg");
    for bad in [
        ["--klt-window", "1"],
        ["--klt-window", "2"],
        ["--klt-window", "100000"],
        ["--klt-levels", "2147483647"],
        ["--klt-levels=-1", "--klt-window=15"],
    ] {
        let flag = bad[0].split('=').next().unwrap();
        let (rx, spec) = udp_robot();
        let o = live_servo(&s, &spec)
            .args(["--target-frame", "9"])
            .args(bad)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{bad:?}: {err}");
        assert!(err.contains(flag), "{bad:?}: {err}");
        assert!(
            receive_one(&rx, Duration::from_millis(300)).is_none(),
            "{bad:?}: a command went out"
        );
        // simulate refuses them the same way, before its robot output opens.
        let (rx, spec) = udp_robot();
        let o = Command::new(bin())
            .args(["simulate", "--duration", "1", "--robot", &spec])
            .args(bad)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "simulate {bad:?}: {err}");
        assert!(err.contains(flag), "simulate {bad:?}: {err}");
        assert!(receive_one(&rx, Duration::from_millis(300)).is_none());
    }
}

/// `--robot stdout` into a pipe that closes: a clear error once (exit 3), no panic.
#[test]
fn a_closed_command_stream_is_a_clear_stop() {
    let rec = long_recording();
    let mut child = live_servo(rec, "stdout")
        .args(["--realtime", "--watchdog-ms", "5000"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    for _ in 0..3 {
        let l = lines.next().expect("a command").unwrap();
        let _: Value = serde_json::from_str(&l).unwrap();
    }
    drop(lines);
    let status = wait(&mut child, Duration::from_secs(60));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(3), "{err}");
    assert!(
        err.contains("robot output") && err.to_lowercase().contains("broken pipe"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

/// A closed standard output (the summary's, the robot is on UDP) still ends the robot's
/// stream with a zero twist, and is an error.
#[test]
fn a_closed_stdout_still_ends_the_robot_stream_with_a_zero() {
    let s = seq("vision-178deg");
    let (rx, spec) = udp_robot();
    let mut child = live_servo(&s, &spec)
        .args(["--target-frame", "9"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let status = wait(&mut child, Duration::from_secs(120));
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    let mut msgs = Vec::new();
    while let Some(m) = receive_one(&rx, Duration::from_millis(500)) {
        msgs.push(m);
        assert!(msgs.len() < 1000);
    }
    assert_ends_with_zero(&msgs, "closed stdout");
    assert_ne!(status.code(), Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

/// An 8 fps camera (frames 125 ms apart): the default watchdog follows the frame period, so
/// the robot sees no zeros between frames; a fixed 100 ms one is warned about.
#[test]
fn the_watchdog_follows_a_slow_camera() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec8fps");
    let o = Command::new(bin())
        .args([
            "record",
            "--duration",
            "2",
            "--dt",
            "0.125",
            "--keyframes",
            "0",
            "--out",
        ])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run = |extra: &[&str]| {
        let o = live_servo(&rec, "stdout")
            .args(["--realtime", "--json"])
            .args(extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert_eq!(o.status.code(), Some(0), "{err}");
        let msgs: Vec<Value> = String::from_utf8(o.stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        let summary: Value = serde_json::from_str(&err[err.find("{\n").unwrap()..]).unwrap();
        (msgs, summary, err)
    };
    let (msgs, s, _) = run(&[]);
    assert_ends_with_zero(&msgs, "8 fps, automatic watchdog");
    let dog = msgs.iter().filter(|m| m["state"] == "watchdog").count();
    assert_eq!(dog, 0, "watchdog zeros on a healthy 8 fps stream: {s}");
    assert_eq!(s["watchdog_auto"], true);
    let p = s["frame_period_ms"].as_f64().unwrap();
    assert!((p - 125.0).abs() < 30.0, "{s}");
    assert!(s["watchdog_ms"].as_f64().unwrap() >= 300.0, "{s}");
    assert!(s["watchdog_warning"].is_null());

    let (msgs, s, err) = run(&["--watchdog-ms", "100"]);
    assert_ends_with_zero(&msgs, "8 fps, --watchdog-ms 100");
    assert!(
        err.contains("warning: frames arrive every") && err.contains("--watchdog-ms 100"),
        "{err}"
    );
    assert!(s["watchdog_warning"].is_string(), "{s}");
    let dog = msgs.iter().filter(|m| m["state"] == "watchdog").count();
    assert!(dog > 0, "{s}");
    assert_eq!(s["watchdog_zeros"].as_u64(), Some(dog as u64));
    // commands_sent counts every datagram: frames, watchdog zeros and the final zero.
    assert_eq!(s["commands_sent"].as_u64(), Some(msgs.len() as u64));
    // The recording's frame rate is the source's.
    let out = dir.path().join("rec2");
    let o = live_servo(&rec, "none")
        .arg("--record")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sequence.json")).unwrap()).unwrap();
    let fps = m["fps"].as_f64().unwrap();
    assert!((fps - 8.0).abs() < 1e-6, "fps {fps}");
}

/// `--record` into the directory the run reads is refused before anything is sent;
/// `--last-frame` (a replay setting) is refused; a reused `--out` loses the old CSV.
#[test]
fn live_outputs_refuse_what_would_mislead() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src");
    common::copy_dir(&seq("vision-178deg"), &src);
    let before = std::fs::read(src.join("sequence.json")).unwrap();
    let (rx, spec) = udp_robot();
    let o = live_servo(&src, &spec)
        .args(["--target-frame", "9", "--record"])
        .arg(&src)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--record") && err.contains("overwrite"),
        "{err}"
    );
    assert!(receive_one(&rx, Duration::from_millis(300)).is_none());
    assert_eq!(std::fs::read(src.join("sequence.json")).unwrap(), before);

    let o = live_servo(&src, "none")
        .args(["--target-frame", "9", "--last-frame", "4"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("--last-frame") && err.contains("--frames"),
        "{err}"
    );

    // A reused --out: the new run's live.csv replaces the old one, and an earlier run's
    // live.csv.partial does not stay beside it (a stopped run's case is covered above).
    let out = dir.path().join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("live.csv.partial"), "stale\n").unwrap();
    std::fs::write(out.join("live.csv"), "stale\n").unwrap();
    let o = live_servo(&src, "none")
        .args(["--target-frame", "9", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!out.join("live.csv.partial").exists());
    assert_ne!(
        std::fs::read_to_string(out.join("live.csv")).unwrap(),
        "stale\n"
    );
    // The summary's units are the flags' (deg/s for the angular limit).
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("live.json")).unwrap()).unwrap();
    assert_eq!(s["max_angular_deg_s"].as_f64(), Some(30.0));
    assert_eq!(s["max_linear_m_s"].as_f64(), Some(0.1));
}
