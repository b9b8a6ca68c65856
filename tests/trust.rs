//! Outputs a user can trust (issue #20), through the binary: file modes follow the umask,
//! printing to a closed pipe or a full disk is one clear error (no panic), and messages carry
//! no Rust `Debug` text or 300-digit numbers.

use assert_cmd::Command;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Stdio;

const REPO_SEQ: &str = "datasets/sequences/vision-178deg";
const PAPER_TARGET: &str = "datasets/paper_target_37.json";

fn bin() -> PathBuf {
    assert_cmd::cargo::cargo_bin("vs3d")
}

fn vs3d() -> Command {
    Command::cargo_bin("vs3d").unwrap()
}

fn mode(p: &Path) -> u32 {
    std::fs::metadata(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .permissions()
        .mode()
        & 0o777
}

/// Run `vs3d ARGS` under `sh -c 'umask U; exec vs3d "$@"'`.
fn run_with_umask(umask: u32, args: &[&str]) {
    let st = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!("umask {umask:03o}; exec \"$0\" \"$@\""))
        .arg(bin())
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "vs3d {args:?} under umask {umask:03o}: {st}");
}

/// Regression: every file vs3d wrote had mode 0600 (the atomic writer's temporary), whatever
/// the umask, so reports, CSVs and recorded datasets could not be shared. Now `0o666 & !umask`:
/// 0644 under umask 022, 0600 under 077 — for simulate's CSV/JSON/PNGs, replay's outputs and a
/// recorded dataset's manifest and images.
#[test]
fn output_files_honour_the_umask() {
    for umask in [0o022, 0o077] {
        let tmp = tempfile::tempdir().unwrap();
        let d = |n: &str| tmp.path().join(n);
        let s = |p: PathBuf| p.to_str().unwrap().to_string();
        run_with_umask(
            umask,
            &[
                "simulate",
                "--geometry",
                "--duration",
                "0.2",
                "--keyframes",
                "0",
                "--out",
                &s(d("sim")),
            ],
        );
        run_with_umask(umask, &["replay", REPO_SEQ, "--out", &s(d("rep"))]);
        run_with_umask(
            umask,
            &[
                "record",
                "--duration",
                "0.4",
                "--dt",
                "0.0666666666667",
                "--out",
                &s(d("rec")),
            ],
        );
        let files = [
            "sim/trajectory.csv",
            "sim/summary.json",
            "sim/error_twist.png",
            "rep/replay.csv",
            "rep/replay.json",
            "rep/error_twist.png",
            "rec/sequence.json",
            "rec/rgb/000000.png",
            "rec/depth/000000.png",
            "rec/target/rgb.png",
            "rec/target/depth.png",
        ];
        for f in files {
            assert_eq!(
                mode(&d(f)),
                0o666 & !umask,
                "{f} under umask {umask:03o}: {:o}",
                mode(&d(f))
            );
        }
    }
}

/// The subcommands that print, each with the arguments of a quick run (`OUT` is replaced by a
/// fresh output directory).
fn printing_commands() -> Vec<Vec<String>> {
    let v = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    vec![
        v(&[
            "diagnose",
            "--target",
            PAPER_TARGET,
            "--current",
            PAPER_TARGET,
        ]),
        v(&[
            "diagnose",
            "--target",
            PAPER_TARGET,
            "--current",
            PAPER_TARGET,
            "--json",
        ]),
        v(&[
            "simulate",
            "--geometry",
            "--duration",
            "0.2",
            "--keyframes",
            "0",
            "--json",
            "--out",
            "OUT",
        ]),
        v(&["replay", REPO_SEQ, "--no-plots", "--out", "OUT"]),
        v(&["replay", REPO_SEQ, "--no-plots", "--json", "--out", "OUT"]),
        v(&["regress", REPO_SEQ]),
        v(&["regress", REPO_SEQ, "--json"]),
    ]
}

fn spawn(args: &[String], out: &Path, stdout: Stdio, stderr: Stdio) -> std::process::Child {
    let args: Vec<String> = args
        .iter()
        .map(|a| {
            if a == "OUT" {
                out.display().to_string()
            } else {
                a.clone()
            }
        })
        .collect();
    std::process::Command::new(bin())
        .args(&args)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .spawn()
        .unwrap()
}

/// Regression: `vs3d replay … --json | true` and `> /dev/full` panicked (exit 101, a
/// backtrace hint, the message twice). Now: a closed standard output (a real pipe whose reading
/// end is closed before vs3d writes) exits quietly with 141 (128 + SIGPIPE, as a shell reports a
/// program killed by it); a full disk prints one line and exits 1.
#[test]
fn closed_pipe_and_full_disk_are_one_clean_error() {
    for args in printing_commands() {
        let tmp = tempfile::tempdir().unwrap();
        // A pipe whose reader is gone before anything is written.
        let mut c = spawn(
            &args,
            &tmp.path().join("o1"),
            Stdio::piped(),
            Stdio::piped(),
        );
        drop(c.stdout.take());
        let o = c.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(141), "{args:?} | closed: {err}");
        // Quiet: nothing but the run's own warnings (simulate's slow start).
        assert!(
            !err.contains("error:")
                && !err.contains("panicked")
                && !err.contains("standard output"),
            "{args:?} | closed: {err}"
        );
        // A full disk.
        let full = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap();
        let o = spawn(
            &args,
            &tmp.path().join("o2"),
            Stdio::from(full),
            Stdio::piped(),
        )
        .wait_with_output()
        .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?} > /dev/full: {err}");
        // The simulate run warns first (a slow start): only the last line is about stdout.
        let last: Vec<&str> = err
            .lines()
            .filter(|l| l.contains("standard output"))
            .collect();
        assert_eq!(
            last,
            ["error: cannot write to standard output: No space left on device (os error 28)"],
            "{args:?} > /dev/full: {err}"
        );
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

/// Standard error on a full disk: what vs3d prints there (simulate's slow-start warning) cannot
/// be read, so the run fails (exit 1) instead of panicking.
#[test]
fn full_stderr_is_a_failure_not_a_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let args: Vec<String> = [
        "simulate",
        "--geometry",
        "--duration",
        "0.2",
        "--keyframes",
        "0",
        "--out",
        "OUT",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let o = spawn(
        &args,
        &tmp.path().join("o"),
        Stdio::null(),
        Stdio::from(full),
    )
    .wait_with_output()
    .unwrap();
    assert_eq!(o.status.code(), Some(1));
    // Its files were written all the same.
    assert!(tmp.path().join("o/summary.json").is_file());
}

fn stderr_of(a: &assert_cmd::assert::Assert) -> String {
    String::from_utf8_lossy(&a.get_output().stderr).to_string()
}

/// No `Some(…)`/`None`, no run of 30 digits.
fn readable(msg: &str) -> bool {
    let mut run = 0;
    for c in msg.chars() {
        run = if c.is_ascii_digit() { run + 1 } else { 0 };
        if run >= 30 {
            return false;
        }
    }
    !msg.contains("Some(") && !msg.contains("None")
}

/// Regression: `simulate --fov-guard` on the built-in scene said `min margin
/// Some(-125.7621701793123) px`; now the distance in words, to 0.1 px (192.7 px with the
/// default sift+orb front end, whose matched target features spread wider than SIFT's alone).
#[test]
fn fov_margin_is_said_in_words() {
    let tmp = tempfile::tempdir().unwrap();
    let a = vs3d()
        .args([
            "simulate",
            "--fov-guard",
            "--duration",
            "0.3",
            "--keyframes",
            "0",
            "--out",
        ])
        .arg(tmp.path())
        .assert()
        .code(1);
    let e = stderr_of(&a);
    assert_eq!(
        e.trim_end(),
        "error: the target features' FoV ellipse does not lie inside the image (it reaches 192.7 px beyond the image border): no FoV guarantee is possible; choose a target view with the object farther from the image border"
    );
    assert!(readable(&e), "{e}");
}

/// Regression: numbers out of range were echoed with every digit (`-1e300` as 301 characters).
#[test]
fn huge_numbers_are_printed_in_scientific_notation() {
    let tmp = tempfile::tempdir().unwrap();
    let e = stderr_of(
        &vs3d()
            .args(["simulate", "--geometry", "--lambda=-1e300", "--out"])
            .arg(tmp.path())
            .assert()
            .code(1),
    );
    assert_eq!(
        e.trim_end(),
        "error: invalid gain λ = -1e300: the law (9) needs a finite λ > 0"
    );
    let e = stderr_of(
        &vs3d()
            .args(["replay", REPO_SEQ, "--lambda=-1e300", "--out"])
            .arg(tmp.path())
            .assert()
            .code(2),
    );
    assert!(
        e.contains("invalid value '-1e300' for '--lambda <LAMBDA>': must be > 0, got -1e300"),
        "{e}"
    );
    assert!(readable(&e), "{e}");
    let e = stderr_of(
        &vs3d()
            .args(["simulate", "--geometry", "--margin=-1e300", "--out"])
            .arg(tmp.path())
            .assert()
            .code(2),
    );
    assert!(e.contains("must be ≥ 0, got -1e300") && readable(&e), "{e}");
}
