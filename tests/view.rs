#![cfg(feature = "vision")]
//! `vs3d live servo --view` in a real X server (Xvfb, started here on a display it picks
//! itself): the window appears, a screenshot of the screen shows the drawn overlay (the tracked
//! features' cyan markers), `q` typed into the window stops the run with a zero twist last and
//! exit 0; without a display `--view` is a clear error. Needs Xvfb, xdotool and ImageMagick's
//! `import` (installed by scripts/setup). No network: Xvfb listens on a local socket only.

mod common;

use common::{receive_one, udp_robot};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const TITLE: &str = "vs3d live servo";

fn bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("vs3d")
}

fn need(tool: &str) {
    let found = std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).any(|d| d.join(tool).is_file()))
        .unwrap_or(false);
    assert!(
        found,
        "{tool} is not installed: run scripts/setup (it installs xvfb, xdotool, imagemagick)"
    );
}

/// An Xvfb server on a free display (`-displayfd`), killed on drop.
struct Xvfb {
    child: Child,
    display: String,
}

impl Xvfb {
    fn start() -> Xvfb {
        need("Xvfb");
        let mut child = Command::new("Xvfb")
            .args([
                "-displayfd",
                "1",
                "-screen",
                "0",
                "1280x800x24",
                "-nolisten",
                "tcp",
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("start Xvfb");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .expect("Xvfb display number");
        let n: u32 = line.trim().parse().expect("Xvfb printed a display number");
        Xvfb {
            child,
            display: format!(":{n}"),
        }
    }
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn x(display: &str, prog: &str, args: &[&str]) -> std::process::Output {
    Command::new(prog)
        .args(args)
        .env("DISPLAY", display)
        .output()
        .unwrap_or_else(|e| panic!("{prog}: {e}"))
}

/// Record a short closed-loop sequence (3 s, 91 frames) to servo on in real time.
fn recording(dir: &Path) -> PathBuf {
    let rec = dir.join("rec");
    let o = Command::new(bin())
        .args(["record", "--duration", "3", "--keyframes", "0", "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    rec
}

#[test]
fn view_window_shows_the_overlay_and_q_stops_with_a_zero_twist() {
    need("xdotool");
    need("import");
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path());
    let xvfb = Xvfb::start();
    let out = dir.path().join("out");
    let child = Command::new(bin())
        .args(["live", "servo", "--source"])
        .arg(format!("dataset:{}", rec.display()))
        .arg("--target")
        .arg(&rec)
        .args([
            "--view",
            "--realtime",
            "--robot",
            "stdout",
            "--watchdog-ms",
            "5000",
            "--out",
        ])
        .arg(&out)
        .env("DISPLAY", &xvfb.display)
        .env_remove("WAYLAND_DISPLAY")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The window, once mapped (xdotool waits for it; bounded by timeout).
    let found = x(
        &xvfb.display,
        "timeout",
        &["60", "xdotool", "search", "--sync", "--name", TITLE],
    );
    let win = String::from_utf8_lossy(&found.stdout)
        .lines()
        .next()
        .map(str::to_string)
        .unwrap_or_else(|| panic!("no window named {TITLE:?} appeared"));
    // The window opens before the robot output and the initial matching, so it may stay blank
    // for a while: photograph the whole screen until the overlay is on it (bounded).
    let shot = dir.path().join("screen.png");
    let keep = Path::new(env!("CARGO_TARGET_TMPDIR")).join("live-view-screenshot.png");
    let t_shot = Instant::now();
    let cyan = loop {
        std::thread::sleep(Duration::from_millis(300));
        let o = x(
            &xvfb.display,
            "import",
            &["-window", "root", shot.to_str().unwrap()],
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let img = image::open(&shot).expect("screenshot PNG").to_rgb8();
        // The tracked features' markers are filled cyan (RGB 0, 210, 255) in the overlay.
        let cyan = img
            .pixels()
            .filter(|p| p[0] < 40 && (190..=230).contains(&p[1]) && p[2] > 225)
            .count();
        if cyan > 500 || t_shot.elapsed() > Duration::from_secs(30) {
            break cyan;
        }
    };
    // Keep a copy for a person to look at.
    let _ = std::fs::copy(&shot, &keep);
    assert!(
        cyan > 500,
        "the screenshot ({}) shows {cyan} cyan pixels: the overlay is not on screen",
        keep.display()
    );
    // `q` in the window stops the run.
    let o = x(
        &xvfb.display,
        "xdotool",
        &["windowfocus", "--sync", &win, "key", "q"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let t0 = Instant::now();
    let mut child = child;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "vs3d did not stop after q"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut stdout = String::new();
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut stdout).unwrap();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert_eq!(status.code(), Some(0), "{stderr}");
    let msgs: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let last = msgs.last().expect("messages");
    assert_eq!(last["state"], "stopped");
    assert!(last["twist"]
        .as_array()
        .unwrap()
        .iter()
        .all(|v| v.as_f64() == Some(0.0)));
    // Stopped before the end of the 91 frames, and said why; live.csv is marked partial.
    assert!(
        msgs.len() < 92,
        "{} messages: q did not stop the run",
        msgs.len()
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("live.json")).unwrap()).unwrap();
    assert!(
        summary["stop_reason"]
            .as_str()
            .is_some_and(|r| r.contains("stopped from the view")),
        "{summary}"
    );
    assert!(out.join("live.csv.partial").is_file());
    assert!(!out.join("live.csv").exists());
}

#[test]
fn view_without_a_display_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let s = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/sequences/vision-178deg");
    let o = Command::new(bin())
        .args(["live", "servo", "--source"])
        .arg(format!("dataset:{}", s.display()))
        .arg("--target")
        .arg(&s)
        .args(["--target-frame", "9", "--view", "--out"])
        .arg(dir.path().join("out"))
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("needs a display") && err.contains("DISPLAY"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

fn is_zero(m: &serde_json::Value) -> bool {
    m["twist"]
        .as_array()
        .unwrap()
        .iter()
        .all(|v| v.as_f64() == Some(0.0))
}

/// The X server dies mid-run (the window's process goes with it): the robot's last command is
/// a zero twist, the run is a stop (exit 3) that says why, and live.json/live.csv.partial are
/// written, with no temporary files left.
#[test]
fn view_display_killed_mid_run_ends_with_a_zero_twist() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path());
    let mut xvfb = Xvfb::start();
    let (rx, spec) = udp_robot();
    let out = dir.path().join("out");
    let mut child = Command::new(bin())
        .args(["live", "servo", "--source"])
        .arg(format!("dataset:{}", rec.display()))
        .arg("--target")
        .arg(&rec)
        .args([
            "--view",
            "--realtime",
            "--robot",
            &spec,
            "--watchdog-ms",
            "5000",
            "--out",
        ])
        .arg(&out)
        .env("DISPLAY", &xvfb.display)
        .env_remove("WAYLAND_DISPLAY")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut msgs = Vec::new();
    loop {
        let m = receive_one(&rx, Duration::from_secs(60)).expect("a command");
        let moving = !is_zero(&m);
        msgs.push(m);
        if moving && msgs.len() >= 5 {
            break;
        }
    }
    // Kill the X server.
    let _ = xvfb.child.kill();
    let _ = xvfb.child.wait();
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no exit after the display died"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    while let Some(m) = receive_one(&rx, Duration::from_millis(500)) {
        msgs.push(m);
        assert!(msgs.len() < 1000);
    }
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(3), "{err}");
    let last = msgs.last().unwrap();
    assert_eq!(last["state"], "stopped", "{last}");
    assert!(is_zero(last));
    assert!(msgs.len() < 92, "{} messages: the run went on", msgs.len());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("live.json")).unwrap()).unwrap();
    assert_eq!(summary["complete"], false);
    let reason = summary["stop_reason"].as_str().unwrap();
    assert!(
        reason.contains("viewer process") && reason.contains("went away"),
        "{reason}"
    );
    assert!(out.join("live.csv.partial").is_file());
    let hidden: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(hidden.is_empty(), "temporary files left: {hidden:?}");
    assert!(!err.contains("panicked"), "{err}");
}

/// `DISPLAY` names a display nobody serves (Qt would abort the process): a clear error before
/// anything is sent, exit 1.
#[test]
fn view_on_a_display_nobody_serves_is_an_error_before_any_command() {
    let s = Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/sequences/vision-178deg");
    let display = (90..200)
        .map(|n| format!(":{n}"))
        .find(|d| !Path::new(&format!("/tmp/.X11-unix/X{}", &d[1..])).exists())
        .unwrap();
    let (rx, spec) = udp_robot();
    let o = Command::new(bin())
        .args(["live", "servo", "--source"])
        .arg(format!("dataset:{}", s.display()))
        .arg("--target")
        .arg(&s)
        .args(["--target-frame", "9", "--view", "--robot", &spec])
        .env("DISPLAY", &display)
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("cannot open a window") && err.contains(&format!("DISPLAY={display}")),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        receive_one(&rx, Duration::from_millis(300)).is_none(),
        "a command went out"
    );
}
