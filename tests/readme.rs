//! The README's examples run as written (issue #20). Every `vs3d …` command of the README's
//! ```sh blocks (`vs3d` or `target/release/vs3d` at the start of a line, `\` continuations
//! joined, `# comments` dropped) must be listed in [`EXAMPLES`], either to run or excluded with
//! the reason; the test fails when an example fails, when the README has a command the list
//! lacks (an example added or changed without the test), or when the list has one the README
//! lost. Usage synopses (with `[optional]` parts) are ```text blocks, not examples.
//!
//! The examples run in README order in one temporary directory that looks like the
//! repository's root (`datasets`, `ros2` and `scripts` linked in, `target/release/vs3d` and a
//! `vs3d` on the PATH the binary under test), through `sh -c`, exactly as written.

use std::path::{Path, PathBuf};
use std::process::Command;

/// What to do with one README command.
enum Plan {
    /// Run it; it must exit 0.
    Run,
    /// Not run here, for this reason.
    Skip(&'static str),
}
use Plan::*;

const NEEDS_ROS2: &str = "needs a --features ros2 build and the subscriber started on the line before (a DDS client from scripts/setup --ros2); tests/ros2.rs runs the same stream (simulate_streams_each_trajectory_row_as_twist_stamped)";
const NEEDS_CAMERA: &str = "needs a RealSense camera node (realsense2_camera) and a robot on ROS 2";

/// Every `vs3d` command of the README, in README order (whitespace as one space).
const EXAMPLES: &[(&str, Plan)] = &[
    ("target/release/vs3d simulate --geometry --duration 5 --robot ros2:/vs3d/twist --wait-subscriber 30", Skip(NEEDS_ROS2)),
    ("vs3d live capture-target --source ros2 --out target/", Skip(NEEDS_CAMERA)),
    ("vs3d live servo --source ros2 --target target/ --robot ros2:/servo_node/delta_twist_cmds --hand-eye ee_from_camera.txt --frames 900 --out run/", Skip(NEEDS_CAMERA)),
    ("vs3d diagnose --target datasets/paper_target_37.json --current datasets/examples/current_178deg.json --lambda 0.2 --camera d435i --json", Run),
    ("vs3d diagnose --target datasets/paper_target_37.json --current datasets/examples/current_30deg.json", Run),
    ("vs3d simulate --geometry --axis 0,0,1 --angle 178 --translation=0,0,-0.12 --lambda 0.2 --duration 60 --out out/geometry-178", Run),
    ("vs3d simulate --geometry --target datasets/paper_target_37.json --axis=0.2,-0.05,-0.98 --angle 122 --translation=0,0,-0.12 --pivot centroid --json", Run),
    ("vs3d simulate --out out/vision-178", Skip("about 1 min of CPU on 2 cores (scripts/paper runs it; tests/vision_loop.rs covers the main run); the 4-second example below runs the same path")),
    ("vs3d simulate --duration 4 --out out/vision-4s", Run),
    ("vs3d basin --trials 10000 --seed 1 --out out/basin", Run),
    ("vs3d paper --out out/paper-quick --quick", Skip("41 s or more; tests/paper.rs runs `vs3d paper --quick` end to end")),
    ("vs3d record --out out/rec-2s --duration 2", Run),
    ("vs3d replay out/rec-2s --out out/rec-2s-replay", Run),
    ("vs3d replay datasets/sequences/vision-178deg --out out/replay-178", Run),
    ("vs3d regress --keep out/regress", Run),
    ("target/release/vs3d replay out/bag --out out/bag-replay --target-frame 4 --lambda 0.5", Skip("its bag comes from the line before, the PyPI rosbags writer of scripts/setup --ros2 (.venv-ros2); tests/bag.rs runs both lines")),
    ("vs3d live capture-target --source dataset:datasets/sequences/vision-178deg --after-frames 9 --out out/target", Run),
    ("vs3d live servo --source dataset:datasets/sequences/vision-178deg --target out/target --robot stdout --out out/live", Run),
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The `vs3d` commands of the ```sh blocks of a Markdown text, in order.
fn sh_commands(md: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut in_sh = false;
    let mut pending = String::new();
    for line in md.lines() {
        let t = line.trim_start();
        if t.starts_with("```") {
            in_sh = !in_sh && t.trim_end() == "```sh";
            pending.clear();
            continue;
        }
        if !in_sh {
            continue;
        }
        // Drop a trailing `# comment` (no README command has `#` in a value).
        let code = match line.find(" #") {
            Some(i) => &line[..i],
            None if t.starts_with('#') => "",
            None => line,
        };
        let code = code.trim_end();
        if let Some(head) = code.strip_suffix('\\') {
            pending.push_str(head);
            pending.push(' ');
            continue;
        }
        pending.push_str(code);
        let cmd = pending.split_whitespace().collect::<Vec<_>>().join(" ");
        pending.clear();
        if cmd.starts_with("vs3d ") || cmd.starts_with("target/release/vs3d ") {
            out.push(cmd);
        }
    }
    out
}

#[test]
fn the_command_extractor_joins_continuations_and_drops_comments() {
    let md = "x\n```sh\nvs3d a \\\n    --b 1   # why\nscripts/x\n# vs3d not this\n```\n```text\nvs3d synopsis [--x]\n```\n```sh\ntarget/release/vs3d c\n```\n";
    assert_eq!(sh_commands(md), ["vs3d a --b 1", "target/release/vs3d c"]);
}

#[test]
fn readme_examples_run_as_written() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let found = sh_commands(&readme);
    let listed: Vec<&str> = EXAMPLES.iter().map(|(c, _)| *c).collect();
    for c in &found {
        assert!(
            listed.contains(&c.as_str()),
            "README.md has the example `{c}`, which tests/readme.rs does not list: add it to EXAMPLES (to run, or excluded with a reason)"
        );
    }
    for c in &listed {
        assert!(
            found.iter().any(|f| f == c),
            "tests/readme.rs lists `{c}`, which README.md no longer has (in a ```sh block): update EXAMPLES"
        );
    }
    assert_eq!(found, listed, "EXAMPLES must follow the README's order");

    // A directory that looks like the repository's root.
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for name in ["datasets", "ros2", "scripts"] {
        std::os::unix::fs::symlink(root().join(name), d.join(name)).unwrap();
    }
    let bin = assert_cmd::cargo::cargo_bin("vs3d");
    std::fs::create_dir_all(d.join("target/release")).unwrap();
    std::os::unix::fs::symlink(&bin, d.join("target/release/vs3d")).unwrap();
    let path_dir = d.join(".bin");
    std::fs::create_dir_all(&path_dir).unwrap();
    std::os::unix::fs::symlink(&bin, path_dir.join("vs3d")).unwrap();
    let path = format!(
        "{}:{}",
        path_dir.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let mut ran = 0;
    for (cmd, plan) in EXAMPLES {
        if let Skip(why) = plan {
            assert!(!why.is_empty());
            eprintln!("skipped: {cmd}\n  ({why})");
            continue;
        }
        let t0 = std::time::Instant::now();
        let o = Command::new("sh")
            .arg("-c")
            .arg(cmd)
            .current_dir(d)
            .env("PATH", &path)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            o.status.success() && !err.contains("panicked"),
            "README example failed (exit {:?}): {cmd}\nstderr: {err}",
            o.status.code()
        );
        eprintln!("ran in {:.1} s: {cmd}", t0.elapsed().as_secs_f64());
        ran += 1;
    }
    assert_eq!(ran, 12, "examples run");
    // What the examples say they write is there.
    for f in [
        "out/geometry-178/summary.json",
        "out/vision-4s/summary.json",
        "out/basin/basin.json",
        "out/rec-2s/sequence.json",
        "out/rec-2s-replay/replay.csv",
        "out/replay-178/replay.csv",
        "out/target/sequence.json",
        "out/live/live.json",
    ] {
        assert!(Path::new(&d.join(f)).is_file(), "{f} missing");
    }
}
