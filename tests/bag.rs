//! `vs3d replay BAG` on rosbag2 recordings written by an independent writer: the PyPI package
//! `rosbags` (pinned in `scripts/setup --ros2`, venv `.venv-ros2`), through
//! `scripts/sequence_to_bag.py`, from the bundled sequence `datasets/sequences/vision-178deg`.
//!
//! The equality checked: a bag made from a sequence replays to the same `replay.csv` as the
//! sequence itself, every cell identical (same grey images bit for bit, same depth in metres,
//! same intrinsics, same `t`), except the two ground-truth columns: the bag carries no poses,
//! so they are empty on the bag's side. Colour as rgb8, bgr8 and mono8; depth as 16UC1 and
//! 32FC1; the bag as a directory and as a single `.mcap`. Then the errors (exit 1 before the
//! first frame, nothing written) and `vs3d regress` on bags.
//!
//! The venv is required: without it these tests fail (they do not skip).

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

const SEQUENCE: &str = "datasets/sequences/vision-178deg";
/// The gain the sequence was recorded with (its `recording.lambda`, which a bag cannot carry).
const LAMBDA: &str = "0.5";
/// The sequence's recorded detector (its `sequence.json`).
const DETECTOR: &str = "sift";
const GT_COLUMNS: &[&str] = &["gt_rot_err_deg", "gt_trans_err_m"];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn vs3d() -> assert_cmd::Command {
    let mut c = assert_cmd::Command::cargo_bin("vs3d").unwrap();
    c.timeout(Duration::from_secs(300));
    c
}

fn python() -> PathBuf {
    let py = root().join(".venv-ros2/bin/python");
    assert!(
        py.is_file(),
        "{} is missing: run scripts/setup --ros2 (it installs rosbags, numpy and pillow)",
        py.display()
    );
    py
}

/// Write a bag from the bundled sequence with `scripts/sequence_to_bag.py ARGS`.
fn write_bag(out: &Path, args: &[&str]) {
    let st = std::process::Command::new(python())
        .arg(root().join("scripts/sequence_to_bag.py"))
        .arg(root().join(SEQUENCE))
        .arg(out)
        .args(args)
        .output()
        .expect("run sequence_to_bag.py");
    assert!(
        st.status.success(),
        "sequence_to_bag.py {args:?} failed: {}",
        String::from_utf8_lossy(&st.stderr)
    );
}

/// `vs3d replay INPUT --out OUT ARGS` (with the sequence's gain), which must succeed.
fn replay(input: &Path, out: &Path, args: &[&str]) -> serde_json::Value {
    vs3d()
        .arg("replay")
        .arg(input)
        .arg("--out")
        .arg(out)
        // The sequence's recorded gain and detector, given to both sides: a bag carries no
        // vs3d settings, so it replays with the defaults (detector sift+orb) otherwise.
        .args(["--no-plots", "--lambda", LAMBDA, "--detector", DETECTOR])
        .args(args)
        .assert()
        .success();
    let text = std::fs::read_to_string(out.join("replay.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// `vs3d replay BAG --out OUT [EXTRA]` fails with exit 1 and `msg` in its standard error.
fn replay_fails(bag: &Path, out: &Path, extra: &[&str], msg: &str) {
    vs3d()
        .arg("replay")
        .arg(bag)
        .arg("--out")
        .arg(out)
        .args(extra)
        .assert()
        .code(1)
        .stderr(predicates::str::contains(msg));
}

/// Every cell equal except the ground truth, which the bag's side must leave empty.
fn assert_same_but_ground_truth(bag_csv: &Path, seq_csv: &Path) {
    let (hb, rb) = common::csv_table(bag_csv);
    let (hs, rs) = common::csv_table(seq_csv);
    assert_eq!(hb, hs);
    assert_eq!(rb.len(), rs.len(), "row counts");
    let mut gt_seen = 0;
    for (i, (b, s)) in rb.iter().zip(&rs).enumerate() {
        for ((name, x), y) in hb.iter().zip(b).zip(s) {
            if GT_COLUMNS.contains(&name.as_str()) {
                assert!(x.is_empty(), "row {i}: {name} = '{x}' from a bag");
                gt_seen += !y.is_empty() as usize;
            } else {
                assert_eq!(x, y, "row {i}, column {name}");
            }
        }
    }
    assert!(gt_seen > 0, "the sequence's replay had no ground truth");
}

#[test]
fn a_bag_replays_like_its_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let seq_out = dir.path().join("seq");
    let k = "4";
    replay(&root().join(SEQUENCE), &seq_out, &["--target-frame", k]);
    // Directory + rgb8 + 16UC1; single .mcap + bgr8 + 32FC1; directory + mono8 + 32FC1
    // (Jazzy's type store).
    for (name, colour, depth, extra) in [
        ("rgb8-16uc1", "rgb8", "16UC1", &[][..]),
        ("bgr8-32fc1.mcap", "bgr8", "32FC1", &["--single-mcap"][..]),
        ("mono8-32fc1", "mono8", "32FC1", &["--distro", "jazzy"][..]),
    ] {
        let bag = dir.path().join(name);
        let mut args = vec!["--colour", colour, "--depth", depth];
        args.extend(extra);
        write_bag(&bag, &args);
        assert_eq!(bag.is_file(), name.ends_with(".mcap"));
        let out = dir.path().join(format!("out-{name}"));
        let s = replay(&bag, &out, &["--target-frame", k]);
        assert_eq!(s["format"], "rosbag2", "{name}");
        assert_eq!(s["target"], format!("frame {k}"));
        assert_eq!(s["complete"], true);
        assert_eq!(s["frames"], 10);
        let b = &s["bag"];
        assert_eq!(b["pairs"], 10, "{name}: {b}");
        assert_eq!(
            (&b["unpaired_colour"], &b["unpaired_depth"]),
            (&0.into(), &0.into())
        );
        assert_eq!(
            (&b["colour_encoding"], &b["depth_encoding"]),
            (&colour.into(), &depth.into())
        );
        assert_eq!(b["topics"]["colour"], "/camera/camera/color/image_raw");
        assert_same_but_ground_truth(&out.join("replay.csv"), &seq_out.join("replay.csv"));
    }
    // As `ros2 bag record` writes them: chunks compressed (zstd, lz4) and the bag split over
    // two files listed by metadata.yaml.
    let split = dir.path().join("split");
    split_and_compress(&dir.path().join("bgr8-32fc1.mcap"), &split);
    let out = dir.path().join("out-split");
    let s = replay(&split, &out, &["--target-frame", k]);
    assert_eq!(s["bag"]["files"].as_array().unwrap().len(), 2, "{s}");
    assert_eq!(s["bag"]["pairs"], 10);
    assert_same_but_ground_truth(&out.join("replay.csv"), &seq_out.join("replay.csv"));
}

/// Re-write the messages of `src` (one `.mcap`) into a bag directory `dst` of two files: the
/// first 5 colour/depth/info triples zstd-compressed, the rest lz4-compressed, with small
/// chunks. The messages are copied byte for byte (rosbags' CDR), only the container changes.
fn split_and_compress(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    let bytes = std::fs::read(src).unwrap();
    let msgs: Vec<mcap::Message> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    let mut times: Vec<u64> = msgs.iter().map(|m| m.log_time).collect();
    times.sort_unstable();
    times.dedup();
    let cut = times[5];
    for (name, compression, keep) in [
        ("a.mcap", mcap::Compression::Zstd, true),
        ("b.mcap", mcap::Compression::Lz4, false),
    ] {
        let f = std::io::BufWriter::new(std::fs::File::create(dst.join(name)).unwrap());
        let mut w = mcap::WriteOptions::new()
            .compression(Some(compression))
            .chunk_size(Some(256 * 1024))
            .profile("ros2")
            .create(f)
            .unwrap();
        for m in msgs.iter().filter(|m| (m.log_time < cut) == keep) {
            w.write(m).unwrap();
        }
        w.finish().unwrap();
    }
    std::fs::write(
        dst.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  relative_file_paths:\n  - a.mcap\n  - b.mcap\n",
    )
    .unwrap();
}

#[test]
fn topics_can_be_renamed_and_unpaired_frames_are_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    write_bag(&bag, &["--prefix", "/cam", "--drop-depth", "3"]);
    // The default prefix finds nothing, and says which topics there are.
    let out = dir.path().join("out");
    let a = vs3d()
        .arg("replay")
        .arg(&bag)
        .arg("--out")
        .arg(&out)
        .assert()
        .code(1);
    let err = String::from_utf8_lossy(&a.get_output().stderr).to_string();
    assert!(
        err.contains("/camera/camera/color/image_raw") && err.contains("/cam/color/image_raw"),
        "{err}"
    );
    assert!(!out.join("replay.csv").exists());
    let s = replay(&bag, &out, &["--bag-prefix", "/cam"]);
    let b = &s["bag"];
    assert_eq!((&b["pairs"], &b["unpaired_colour"]), (&9.into(), &1.into()));
    // Without --target-frame, the last pair is the target.
    assert_eq!(s["target"], "frame 8");
    assert_eq!(s["frames"], 9);
    // One topic renamed on its own: a wrong name is an error naming it.
    replay_fails(
        &bag,
        &out,
        &["--bag-prefix", "/cam", "--info-topic", "/nope/camera_info"],
        "/nope/camera_info",
    );
}

/// Each broken bag: exit 1, the message, and no replay.csv.
#[test]
fn broken_bags_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Vec<&str>, &str)> = vec![
        (
            "unknown-encoding",
            vec!["--colour", "yuv422"],
            "encoding 'yuv422' is not supported",
        ),
        (
            "size-mismatch",
            vec!["--half-depth"],
            "depth images are 320×240, colour images 640×480",
        ),
        (
            "no-info",
            vec!["--no-info"],
            "no sensor_msgs/msg/CameraInfo message on /camera/camera/color/camera_info",
        ),
        (
            "distorted",
            vec!["--d", "0.1,0,0,0,0"],
            "vs3d needs rectified images",
        ),
        (
            "fisheye",
            vec!["--distortion", "equidistant", "--d", "0,0,0,0"],
            "distortion model 'equidistant'",
        ),
        (
            "sqlite",
            vec!["--storage", "sqlite3"],
            "vs3d reads only MCAP bags",
        ),
    ];
    for (name, args, msg) in &cases {
        let bag = dir.path().join(name);
        write_bag(&bag, args);
        let out = dir.path().join(format!("out-{name}"));
        replay_fails(&bag, &out, &[], msg);
        assert!(!out.join("replay.csv").exists(), "{name}");
    }
    let sqlite = std::fs::read_to_string(dir.path().join("sqlite/metadata.yaml")).unwrap();
    assert!(sqlite.contains("storage_identifier: sqlite3"));
    replay_fails(
        &dir.path().join("sqlite"),
        &dir.path().join("o"),
        &[],
        "ros2 bag convert",
    );
    // rosbag2's own compression (not MCAP's chunk compression, which is read).
    let meta = dir.path().join("sqlite/metadata.yaml");
    std::fs::write(
        &meta,
        sqlite
            .replace("storage_identifier: sqlite3", "storage_identifier: mcap")
            .replace("compression_format: ''", "compression_format: zstd")
            .replace("compression_mode: ''", "compression_mode: file"),
    )
    .unwrap();
    replay_fails(
        &dir.path().join("sqlite"),
        &dir.path().join("o"),
        &[],
        "rosbag2 compression (zstd per file) is not supported",
    );
    // The sqlite3 file itself, named directly.
    replay_fails(
        &dir.path().join("sqlite/sqlite.db3"),
        &dir.path().join("o"),
        &[],
        "a sqlite3 bag file",
    );

    // A truncated .mcap (no summary, a chunk cut short), a corrupt one, and not an MCAP file.
    let good = dir.path().join("good.mcap");
    write_bag(&good, &["--single-mcap"]);
    let bytes = std::fs::read(&good).unwrap();
    let mut bad: Vec<(&str, Vec<u8>)> = vec![
        ("half.mcap", bytes[..bytes.len() / 2].to_vec()),
        ("no-footer.mcap", bytes[..bytes.len() - 100].to_vec()),
        ("magic-only.mcap", bytes[..8].to_vec()),
    ];
    let mut flipped = bytes.clone();
    // Overwrite the summary section's start with garbage (the footer points into it).
    let n = flipped.len();
    for b in &mut flipped[n - 2000..n - 40] {
        *b = 0xA5;
    }
    bad.push(("garbled-summary.mcap", flipped));
    // Each its own message, naming the file (every name here ends in .mcap, so the file name
    // alone says nothing about the diagnosis): cut short or corrupt.
    let truncated = "truncated MCAP file: it does not end with MCAP's closing magic (an unfinished or cut recording?); `mcap recover` can rebuild a readable file from it";
    for (name, data) in &bad[..2] {
        // Found a bag without --format, and said so.
        let p = dir.path().join(name);
        std::fs::write(&p, data).unwrap();
        replay_fails(&p, &dir.path().join("o3"), &[], truncated);
    }
    for (name, data) in &bad {
        let p = dir.path().join(name);
        std::fs::write(&p, data).unwrap();
        let out = dir.path().join(format!("out-{name}"));
        let a = vs3d()
            .arg("replay")
            .arg(&p)
            .arg("--format")
            .arg("rosbag2")
            .arg("--out")
            .arg(&out)
            .assert()
            .code(1);
        let err = String::from_utf8_lossy(&a.get_output().stderr).to_string();
        let head = format!("error: {}: ", p.display());
        let diagnosis = err
            .trim_end()
            .strip_prefix(&head)
            .unwrap_or_else(|| panic!("{name}: not one error naming the file: {err}"));
        if *name == "garbled-summary.mcap" {
            // The rest is the mcap crate's account of the bad record.
            assert!(
                diagnosis.starts_with("corrupt MCAP file: record with opcode a5"),
                "{name}: {err}"
            );
        } else {
            assert_eq!(diagnosis, truncated, "{name}");
        }
        assert!(!err.contains("panicked"), "{name}: {err}");
        assert!(!out.join("replay.csv").exists(), "{name}");
    }
    let text = dir.path().join("notes.mcap");
    std::fs::write(&text, "not a bag").unwrap();
    replay_fails(
        &text,
        &dir.path().join("o2"),
        &["--format", "rosbag2"],
        "not an MCAP file",
    );
}

/// `vs3d regress` finds a bag directory with `expected/` inside and a directory holding one
/// `.mcap` and `expected/`. What `--update` writes for each bag is checked against an
/// independent expectation: the replay of the sequence the bags were made from (same target and
/// gain, given as the bags' `replay_args`), every cell equal but the ground truth. The pass that
/// follows is then a pass against the sequence's output, and a changed expected cell fails.
#[test]
fn regress_discovers_bags() {
    let dir = tempfile::tempdir().unwrap();
    let tree = dir.path().join("datasets");
    write_bag(&tree.join("bag-dir"), &["--colour", "mono8"]);
    std::fs::create_dir_all(tree.join("single")).unwrap();
    write_bag(&tree.join("single/take.mcap"), &["--single-mcap"]);
    let args = [
        "--target-frame",
        "4",
        "--lambda",
        LAMBDA,
        "--detector",
        DETECTOR,
    ];
    let seq_out = dir.path().join("seq");
    // (`replay` passes the sequence's gain itself.)
    replay(&root().join(SEQUENCE), &seq_out, &args[..2]);
    let expected_json = serde_json::json!({
        "replay_args": args, "frames": 0, "complete": false,
        "tolerances": {"n_features": 0.0, "frame": 0.0}, "default_tolerance": 1e-6,
    });
    for exp in ["bag-dir/expected", "single/expected"] {
        std::fs::create_dir_all(tree.join(exp)).unwrap();
        std::fs::write(
            tree.join(exp).join("expected.json"),
            expected_json.to_string(),
        )
        .unwrap();
    }
    for seq in ["bag-dir", "single/take.mcap"] {
        vs3d()
            .arg("regress")
            .arg("--update")
            .arg(tree.join(seq))
            .assert()
            .success();
    }
    for exp in ["bag-dir/expected", "single/expected"] {
        let e: serde_json::Value =
            serde_json::from_slice(&std::fs::read(tree.join(exp).join("expected.json")).unwrap())
                .unwrap();
        assert_eq!(e["replay_args"], serde_json::json!(args), "{exp}: {e}");
        assert_eq!((&e["frames"], &e["complete"]), (&10.into(), &true.into()));
        assert_same_but_ground_truth(
            &tree.join(exp).join("replay.csv"),
            &seq_out.join("replay.csv"),
        );
    }
    let a = vs3d()
        .arg("regress")
        .arg("--json")
        .arg(&tree)
        .assert()
        .success();
    let v: serde_json::Value = serde_json::from_slice(&a.get_output().stdout).unwrap();
    let seqs: Vec<&str> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["sequence"].as_str().unwrap())
        .collect();
    assert_eq!(seqs.len(), 2, "{v}");
    assert!(
        seqs[0].ends_with("bag-dir") && seqs[1].ends_with("take.mcap"),
        "{seqs:?}"
    );
    assert!(v
        .as_array()
        .unwrap()
        .iter()
        .all(|o| o["pass"] == true && o["frames"] == 10));
    // The comparison compares: one feature count off in the single-file bag's expected output
    // is a failure there (tolerance 0), naming the cell; the other bag still passes.
    let csv = tree.join("single/expected/replay.csv");
    let (header, rows) = common::csv_table(&csv);
    let col = header.iter().position(|h| h == "n_features").unwrap();
    let n: u64 = rows[3][col].parse().unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut cells: Vec<String> = lines[4].split(',').map(String::from).collect();
    cells[col] = (n + 1).to_string();
    lines[4] = cells.join(",");
    std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
    let a = vs3d()
        .arg("regress")
        .arg("--json")
        .arg(&tree)
        .assert()
        .code(1);
    let v: serde_json::Value = serde_json::from_slice(&a.get_output().stdout).unwrap();
    let r = v.as_array().unwrap();
    assert_eq!(r[0]["pass"], true, "{v}");
    assert_eq!(r[1]["pass"], false, "{v}");
    let why = format!("n_features: replayed {n}, expected {} (tolerance 0)", n + 1);
    assert!(r[1].to_string().contains(&why), "{why}: {v}");
}
