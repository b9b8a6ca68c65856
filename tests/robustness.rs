//! Robustness of every reader against damaged input: property-based mutation of valid files
//! (truncation, flipped bytes, header sizes, NaN / huge / negative numbers in numeric fields)
//! must give a clean `Err` or a valid `Ok` (finite values, consistent sizes), never a panic.
//! Then the same from the outside: the real binary on damaged points files and sequences
//! never dies by a signal nor prints `panicked`.

#![cfg(feature = "vision")]

use assert_cmd::Command;
use proptest::prelude::*;
use proptest::sample::Index;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::Duration;
use vs3d::dataset::visp::{parse_camera_xml, parse_mat4, read_depth_bin};
use vs3d::dataset::{rigid_from_mat4, Sequence};
use vs3d::imageio::{read_grey, read_u16, write_grey_png, write_u16_png};

/// The CLI's points parser, compiled here (it lives in the binary crate).
#[allow(dead_code)]
#[path = "../src/cli/args.rs"]
mod args;

const REPO_SEQ: &str = "datasets/sequences/vision-178deg";
const SCENE: &str = "datasets/scenes/central_object.json";
const VISP_MBT: &str = "/usr/share/visp-images-data/ViSP-images/mbt-depth";

// ---------------------------------------------------------------------------------------------
// Mutations

/// Values put into numeric fields: non-finite, out of range, negative, huge integers, wrong
/// types.
const NUMBERS: &[&str] = &[
    "NaN",
    "1e308",
    "-1e308",
    "1e999",
    "-1",
    "0",
    "-0",
    "1e-308",
    "18446744073709551616",
    "18446744073709551615",
    "4294967296",
    "4294967295",
    "65536",
    "2147483648",
    "null",
    "\"x\"",
    "[]",
    "inf",
];

#[derive(Debug, Clone)]
enum Mutation {
    /// Keep the first part only.
    Truncate(Index),
    /// XOR bytes.
    Flip(Vec<(Index, u8)>),
    /// Replace one number of the text by one of [`NUMBERS`].
    Number(Index, Index),
    /// Remove a byte range.
    Delete(Index, usize),
    /// Duplicate a byte range in place.
    Duplicate(Index, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        1 => any::<Index>().prop_map(Mutation::Truncate),
        2 => prop::collection::vec((any::<Index>(), 1u8..=255), 1..4).prop_map(Mutation::Flip),
        4 => (any::<Index>(), any::<Index>()).prop_map(|(a, b)| Mutation::Number(a, b)),
        1 => (any::<Index>(), 1usize..40).prop_map(|(a, n)| Mutation::Delete(a, n)),
        1 => (any::<Index>(), 1usize..40).prop_map(|(a, n)| Mutation::Duplicate(a, n)),
    ]
}

/// Byte ranges of the numbers in `text` (a digit run with sign, dot, exponent).
fn number_spans(b: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        let starts =
            b[i].is_ascii_digit() || (b[i] == b'-' && i + 1 < b.len() && b[i + 1].is_ascii_digit());
        let prev_ok = i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_');
        if starts && prev_ok {
            let s = i;
            i += 1;
            while i < b.len()
                && (b[i].is_ascii_digit()
                    || matches!(b[i], b'.' | b'e' | b'E')
                    || (matches!(b[i], b'-' | b'+') && matches!(b[i - 1], b'e' | b'E')))
            {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

fn apply(src: &[u8], m: &Mutation) -> Vec<u8> {
    let mut b = src.to_vec();
    if b.is_empty() {
        return b;
    }
    match m {
        Mutation::Truncate(i) => b.truncate(i.index(src.len())),
        Mutation::Flip(fl) => {
            for (i, x) in fl {
                let k = i.index(b.len());
                b[k] ^= x;
            }
        }
        Mutation::Number(which, val) => {
            let spans = number_spans(&b);
            if !spans.is_empty() {
                let (s, e) = spans[which.index(spans.len())];
                let v = NUMBERS[val.index(NUMBERS.len())];
                b.splice(s..e, v.bytes());
            }
        }
        Mutation::Delete(i, n) => {
            let s = i.index(b.len());
            let e = (s + n).min(b.len());
            b.drain(s..e);
        }
        Mutation::Duplicate(i, n) => {
            let s = i.index(b.len());
            let e = (s + n).min(b.len());
            let part = b[s..e].to_vec();
            b.splice(e..e, part);
        }
    }
    b
}

fn text_of(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Values put into one numeric leaf of a JSON document.
const LEAF_VALUES: &[f64] = &[
    1e308,
    -1e308,
    -1.0,
    0.0,
    1e-308,
    1e-320,
    4294967296.0,
    1.8446744073709552e19,
    0.01,
    1e6,
];

/// Set the `which`-th numeric leaf of a JSON document (in document order) to `LEAF_VALUES[val]`
/// (or, for integers that fit, a huge integer): targets single fields such as `depth_scale` or
/// one intrinsic, which byte-level mutations hit rarely.
fn set_leaf(v: &mut serde_json::Value, which: Index, val: Index) {
    fn leaves<'a>(v: &'a mut serde_json::Value, out: &mut Vec<&'a mut serde_json::Value>) {
        match v {
            serde_json::Value::Number(_) => out.push(v),
            serde_json::Value::Array(a) => a.iter_mut().for_each(|x| leaves(x, out)),
            serde_json::Value::Object(o) => o.values_mut().for_each(|x| leaves(x, out)),
            _ => {}
        }
    }
    let mut out = Vec::new();
    leaves(v, &mut out);
    if out.is_empty() {
        return;
    }
    let k = which.index(out.len());
    let x = val.index(LEAF_VALUES.len() + 1);
    *out[k] = if x == LEAF_VALUES.len() {
        serde_json::json!(u64::MAX)
    } else {
        serde_json::json!(LEAF_VALUES[x])
    };
}

/// Run `f`, turning a panic into a test failure that names the input.
fn no_panic<T>(what: &str, input: &[u8], f: impl FnOnce() -> T) -> T {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(v) => v,
        Err(e) => {
            let msg = e
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            panic!(
                "{what} panicked ({msg}) on input:\n{}",
                text_of(&input[..input.len().min(2000)])
            )
        }
    }
}

fn finite_rigid(r: &vs3d::geometry::Rigid) -> bool {
    r.rot()
        .iter()
        .chain(r.trans().iter())
        .all(|x| x.is_finite())
        && (r.rot().transpose() * r.rot() - nalgebra::Matrix3::identity())
            .abs()
            .max()
            < 1e-3
}

// ---------------------------------------------------------------------------------------------
// In-process readers

proptest! {
    #![proptest_config(ProptestConfig { cases: 1500, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn points_json_mutations(m in mutation()) {
        let base = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/paper_target_37.json")).unwrap();
        let b = apply(&base, &m);
        let text = text_of(&b);
        if let Ok(p) = no_panic("parse_points", &b, || args::parse_points(&text, "t.json")) {
            prop_assert!(!p.is_empty());
            prop_assert!(p.iter().all(|q| q.iter().all(|x| x.is_finite())));
        }
    }

    #[test]
    fn camera_xml_mutations(m in mutation()) {
        let base = std::fs::read(Path::new(VISP_MBT).join("castel/chateau.xml")).unwrap();
        let b = apply(&base, &m);
        let text = text_of(&b);
        if let Ok(k) = no_panic("parse_camera_xml", &b, || parse_camera_xml(&text, 640, 480)) {
            prop_assert!(k.validate().is_ok());
        }
    }

    #[test]
    fn pose_file_mutations(m in mutation()) {
        let base = std::fs::read(Path::new(VISP_MBT).join("castel/depth_M_color.txt")).unwrap();
        let b = apply(&base, &m);
        let text = text_of(&b);
        if let Ok(mat) = no_panic("parse_mat4", &b, || parse_mat4(&text)) {
            prop_assert!(mat.iter().flatten().all(|x| x.is_finite()));
            if let Ok(r) = no_panic("rigid_from_mat4", &b, || rigid_from_mat4(&mat)) {
                prop_assert!(finite_rigid(&r));
            }
        }
    }
}

/// A small depth `.bin`: header (h, w) and `h·w` u16.
fn depth_bin(w: u32, h: u32) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&h.to_le_bytes());
    b.extend_from_slice(&w.to_le_bytes());
    for i in 0..w * h {
        b.extend_from_slice(&((i * 37) as u16).to_le_bytes());
    }
    b
}

#[derive(Debug, Clone)]
enum BinMutation {
    Bytes(Mutation),
    /// Set the header's height or width.
    Header(bool, u32),
}

fn bin_mutation() -> impl Strategy<Value = BinMutation> {
    prop_oneof![
        2 => mutation().prop_map(BinMutation::Bytes),
        1 => (any::<bool>(), prop_oneof![Just(0u32), Just(1), Just(u32::MAX), Just(1 << 14), Just((1 << 14) + 1), Just(1 << 16), any::<u32>()])
            .prop_map(|(h, v)| BinMutation::Header(h, v)),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 800, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn depth_bin_mutations(m in bin_mutation()) {
        let dir = tempfile::tempdir().unwrap();
        let base = depth_bin(20, 15);
        let b = match &m {
            BinMutation::Bytes(m) => apply(&base, m),
            BinMutation::Header(h, v) => {
                let mut b = base.clone();
                let o = if *h { 0 } else { 4 };
                b[o..o + 4].copy_from_slice(&v.to_le_bytes());
                b
            }
        };
        let p = dir.path().join("d.bin");
        std::fs::write(&p, &b).unwrap();
        if let Ok((data, w, h)) = no_panic("read_depth_bin", &b, || read_depth_bin(&p)) {
            prop_assert_eq!(data.len(), w as usize * h as usize);
            prop_assert!(w > 0 && h > 0);
        }
    }
}

/// A binary PGM (P5) of `w × h`.
fn pgm(w: u32, h: u32) -> Vec<u8> {
    let mut b = format!("P5\n{w} {h}\n255\n").into_bytes();
    b.extend((0..w * h).map(|i| (i * 7) as u8));
    b
}

#[derive(Debug, Clone)]
enum ImageKind {
    GreyPng,
    DepthPng,
    Pgm,
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1200, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn image_mutations(
        kind in prop_oneof![Just(ImageKind::GreyPng), Just(ImageKind::DepthPng), Just(ImageKind::Pgm)],
        m in mutation(),
    ) {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (24u32, 18u32);
        let p = dir.path().join("img");
        let base = match kind {
            ImageKind::GreyPng => {
                write_grey_png(&p, &(0..w * h).map(|i| (i * 5) as u8).collect::<Vec<_>>(), w, h).unwrap();
                std::fs::read(&p).unwrap()
            }
            ImageKind::DepthPng => {
                write_u16_png(&p, &(0..w * h).map(|i| (i * 977) as u16).collect::<Vec<_>>(), w, h).unwrap();
                std::fs::read(&p).unwrap()
            }
            // PGM headers are text: Number mutations change the sizes and the maximum value.
            ImageKind::Pgm => pgm(w, h),
        };
        let b = apply(&base, &m);
        std::fs::write(&p, &b).unwrap();
        if let Ok((data, iw, ih)) = no_panic("read_grey", &b, || read_grey(&p)) {
            prop_assert_eq!(data.len(), iw as usize * ih as usize);
        }
        if let Ok((data, iw, ih)) = no_panic("read_u16", &b, || read_u16(&p)) {
            prop_assert_eq!(data.len(), iw as usize * ih as usize);
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn scene_file_mutations(m in mutation()) {
        let dir = tempfile::tempdir().unwrap();
        let base = std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join(SCENE)).unwrap();
        let b = apply(&base, &m);
        let p = dir.path().join("scene.json");
        std::fs::write(&p, &b).unwrap();
        if let Ok((r, view)) = no_panic("load_scene", &b, || vs3d::sim::scene_file::load_scene(&p)) {
            prop_assert!(!r.quads().is_empty());
            prop_assert!(finite_rigid(&view));
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Sequences

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// A copy of the repository's sequence with its first `n` frames only (and optionally a
/// separate depth sensor, identical to the colour camera 2.5 cm away, so that registration and
/// the depth sensor's fields are exercised too).
fn small_sequence(dir: &Path, n: usize, depth_sensor: bool) -> serde_json::Value {
    let src = repo(REPO_SEQ);
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(src.join("sequence.json")).unwrap()).unwrap();
    let frames: Vec<serde_json::Value> = m["frames"].as_array().unwrap()[..n].to_vec();
    for f in frames.iter().chain(std::iter::once(&m["target"])) {
        for k in ["rgb", "depth"] {
            let rel = f[k].as_str().unwrap();
            let to = dir.join(rel);
            std::fs::create_dir_all(to.parent().unwrap()).unwrap();
            std::fs::copy(src.join(rel), to).unwrap();
        }
    }
    m["frames"] = serde_json::Value::Array(frames);
    if depth_sensor {
        m["depth"] = serde_json::json!({
            "intrinsics": m["colour"].clone(),
            "depth_from_colour": [[1.0, 0.0, 0.0, -0.025], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
        });
    }
    m.as_object_mut().unwrap().remove("recording");
    std::fs::write(
        dir.join("sequence.json"),
        serde_json::to_string_pretty(&m).unwrap(),
    )
    .unwrap();
    m
}

/// Open and, when it opens, load the target and first frame, checking what comes back.
fn open_and_load(dir: &Path, text: &[u8]) -> Result<(), TestCaseError> {
    let seq = no_panic("Sequence::open", text, || Sequence::open(dir, None));
    let Ok(seq) = seq else { return Ok(()) };
    prop_assert!(!seq.frames.is_empty());
    prop_assert!(seq.fps.is_finite() && seq.fps > 0.0);
    prop_assert!(seq.depth_scale.is_finite() && seq.depth_scale > 0.0);
    prop_assert!(seq.colour.validate().is_ok());
    for w in seq.frames.windows(2) {
        prop_assert!(w[1].index > w[0].index && w[1].t > w[0].t);
    }
    for f in &seq.frames {
        prop_assert!(f.t.is_finite());
        prop_assert!(f.rgb.starts_with(dir) && f.depth.starts_with(dir));
        if let Some(r) = &f.world_from_cam {
            prop_assert!(finite_rigid(r));
        }
        if let Some(t) = &f.twist {
            prop_assert!(t.iter().all(|x| x.is_finite()));
        }
    }
    if let Some((kd, t)) = &seq.depth_sensor {
        prop_assert!(kd.validate().is_ok() && finite_rigid(t));
    }
    let target = seq.target.clone().unwrap();
    for (meta, what) in [(&target, "target"), (&seq.frames[0], "frame 0")] {
        let loaded = no_panic("Sequence::load", text, || seq.load(meta, what));
        if let Ok(fr) = loaded {
            let n = seq.colour.width as usize * seq.colour.height as usize;
            prop_assert_eq!(fr.grey.len(), n);
            prop_assert_eq!(fr.depth.data.len(), n);
            prop_assert!(
                fr.depth.data.iter().all(|z| z.is_finite() && *z >= 0.0),
                "non-finite or negative depth"
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn sequence_json_leaf_mutations(depth_sensor in any::<bool>(), which in any::<Index>(), val in any::<Index>()) {
        let dir = tempfile::tempdir().unwrap();
        let mut m = small_sequence(dir.path(), 2, depth_sensor);
        set_leaf(&mut m, which, val);
        let text = m.to_string();
        std::fs::write(dir.path().join("sequence.json"), &text).unwrap();
        open_and_load(dir.path(), text.as_bytes())?;
    }

    #[test]
    fn scene_file_leaf_mutations(which in any::<Index>(), val in any::<Index>()) {
        let dir = tempfile::tempdir().unwrap();
        let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(repo(SCENE)).unwrap()).unwrap();
        set_leaf(&mut v, which, val);
        let text = v.to_string();
        let p = dir.path().join("scene.json");
        std::fs::write(&p, &text).unwrap();
        if let Ok((r, view)) = no_panic("load_scene", text.as_bytes(), || vs3d::sim::scene_file::load_scene(&p)) {
            prop_assert!(!r.quads().is_empty());
            prop_assert!(finite_rigid(&view));
        }
    }

    #[test]
    fn sequence_json_mutations(depth_sensor in any::<bool>(), m in mutation()) {
        let dir = tempfile::tempdir().unwrap();
        small_sequence(dir.path(), 2, depth_sensor);
        let mp = dir.path().join("sequence.json");
        let b = apply(&std::fs::read(&mp).unwrap(), &m);
        std::fs::write(&mp, &b).unwrap();
        open_and_load(dir.path(), &b)?;
    }
}

// ---------------------------------------------------------------------------------------------
// The binary

fn assert_clean(out: &std::process::Output, what: &str) {
    use std::os::unix::process::ExitStatusExt;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.signal().is_none(),
        "{what}: killed by signal {:?}\n{stderr}",
        out.status.signal()
    );
    assert!(!stderr.contains("panicked"), "{what}: panicked\n{stderr}");
    let code = out.status.code().unwrap();
    if code != 0 {
        assert!(
            stderr.contains("error") && stderr.trim().len() > 10,
            "{what}: exit {code} without a clear message:\n{stderr}"
        );
    }
}

/// Deterministic mutations for the binary runs (a fixed seed: the same runs every time).
fn mutations(seed: u64, n: usize) -> Vec<Mutation> {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
    let mut seed_bytes = [0u8; 32];
    seed_bytes[..8].copy_from_slice(&seed.to_le_bytes());
    let mut runner = TestRunner::new_with_rng(
        Config::default(),
        TestRng::from_seed(RngAlgorithm::ChaCha, &seed_bytes),
    );
    let s = mutation();
    (0..n)
        .map(|_| s.new_tree(&mut runner).unwrap().current())
        .collect()
}

#[test]
fn diagnose_binary_on_damaged_points_files() {
    let d = tempfile::tempdir().unwrap();
    let base = std::fs::read(repo("datasets/paper_target_37.json")).unwrap();
    let good = d.path().join("good.json");
    std::fs::write(&good, &base).unwrap();
    for (i, m) in mutations(7, 12).iter().enumerate() {
        let p = d.path().join(format!("m{i}.json"));
        std::fs::write(&p, apply(&base, m)).unwrap();
        let out = Command::cargo_bin("vs3d")
            .unwrap()
            .args(["diagnose", "--target"])
            .arg(&good)
            .arg("--current")
            .arg(&p)
            .timeout(Duration::from_secs(30))
            .output()
            .unwrap();
        assert_clean(&out, &format!("diagnose on {m:?}"));
    }
}

#[derive(Debug, Clone, Copy)]
enum Damage {
    Manifest,
    FramePng,
    TargetDepthPng,
}

#[test]
fn replay_binary_on_damaged_sequences() {
    let d = tempfile::tempdir().unwrap();
    let plan: Vec<(Damage, Mutation)> = mutations(11, 24)
        .into_iter()
        .enumerate()
        .map(|(i, m)| {
            let dmg = match i % 3 {
                0 | 1 => Damage::Manifest,
                _ if i % 2 == 0 => Damage::FramePng,
                _ => Damage::TargetDepthPng,
            };
            (dmg, m)
        })
        .collect();
    for (i, (dmg, m)) in plan.iter().enumerate() {
        let seq = d.path().join(format!("seq{i}"));
        std::fs::create_dir_all(&seq).unwrap();
        small_sequence(&seq, 3, i % 4 == 0);
        let file = match dmg {
            Damage::Manifest => seq.join("sequence.json"),
            Damage::FramePng => seq.join("rgb/000001.png"),
            Damage::TargetDepthPng => seq.join("target/depth.png"),
        };
        let b = apply(&std::fs::read(&file).unwrap(), m);
        std::fs::write(&file, &b).unwrap();
        let out = Command::cargo_bin("vs3d")
            .unwrap()
            .arg("replay")
            .arg(&seq)
            .arg("--out")
            .arg(d.path().join(format!("out{i}")))
            .arg("--no-plots")
            .timeout(Duration::from_secs(60))
            .output()
            .unwrap();
        assert_clean(&out, &format!("replay, {dmg:?} {m:?}"));
        let _ = std::fs::remove_dir_all(&seq);
    }
}

// ---------------------------------------------------------------------------------------------
// Regression tests of the bugs found, one each.

/// Rewrite the small sequence's manifest with `edit`, then open and load it.
fn edited_sequence(
    depth_sensor: bool,
    edit: impl FnOnce(&mut serde_json::Value),
) -> Result<(), String> {
    let dir = tempfile::tempdir().unwrap();
    let mut m = small_sequence(dir.path(), 2, depth_sensor);
    edit(&mut m);
    std::fs::write(dir.path().join("sequence.json"), m.to_string()).unwrap();
    let seq = Sequence::open(dir.path(), None).map_err(|e| e.to_string())?;
    let fr = seq
        .load(&seq.frames[0], "frame 0")
        .map_err(|e| e.to_string())?;
    assert!(
        fr.depth.data.iter().all(|z| z.is_finite() && *z >= 0.0),
        "non-finite depth"
    );
    Ok(())
}

#[test]
fn huge_depth_scale_gave_infinite_depths() {
    let e = edited_sequence(false, |m| m["depth_scale"] = serde_json::json!(1e308)).unwrap_err();
    assert!(e.contains("depth_scale"), "{e}");
    let e = edited_sequence(false, |m| m["depth_scale"] = serde_json::json!(1e-320)).unwrap_err();
    assert!(e.contains("depth_scale"), "{e}");
}

#[test]
fn tiny_depth_focal_length_made_registration_hang() {
    let t = std::time::Instant::now();
    let r = edited_sequence(true, |m| {
        m["depth"]["intrinsics"]["fx"] = serde_json::json!(0.01)
    });
    assert!(
        t.elapsed() < Duration::from_secs(10),
        "registration took {:?}",
        t.elapsed()
    );
    if let Err(e) = r {
        assert!(e.contains("fx") || e.contains("focal"), "{e}");
    }
}

#[test]
fn huge_scene_up_vector_gave_a_degenerate_view() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo(SCENE))
        .unwrap()
        .replace("\"up\": [0.0, 1.0, 0.0]", "\"up\": [0.0, 1e308, 0.0]");
    let p = dir.path().join("scene.json");
    std::fs::write(&p, text).unwrap();
    match vs3d::sim::scene_file::load_scene(&p) {
        Ok((_, view)) => assert!(finite_rigid(&view), "degenerate view {view:?}"),
        Err(e) => assert!(e.to_string().contains("view"), "{e}"),
    }
}

/// `--max-keypoints` (simulate, record, replay, live servo) and a recording's `max_keypoints`
/// were unbounded: 0 ran uncapped (2821 keypoints on the main job's target), and a cap above
/// 536870911 overflowed the C++ `int` of ORB's ×4 oversampling. Each is now a range error
/// before anything runs: exit 2 for a flag, exit 1 naming the manifest for a recording.
#[test]
fn out_of_range_max_keypoints_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let seq = repo(REPO_SEQ).display().to_string();
    let source = format!("dataset:{seq}");
    let words = |w: &[&str]| w.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let replay = |target: &str| words(&["replay", target]);
    let live = |target: &str| words(&["live", "servo", "--source", &source, "--target", target]);
    // `cmd`, then `more`, then --out.
    let run = |cmd: &[String], more: &[&str]| {
        let o = Command::cargo_bin("vs3d")
            .unwrap()
            .args(cmd)
            .args(more)
            .arg("--out")
            .arg(&out)
            .timeout(Duration::from_secs(120))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        (o.status.code(), err)
    };
    let flag_cmds = [
        words(&["simulate", "--duration", "0.1", "--keyframes", "0"]),
        words(&["record", "--duration", "0.1"]),
        replay(&seq),
        live(&seq),
    ];
    for value in ["0", "100001", "600000000", "4294967295", "99999999999"] {
        for cmd in &flag_cmds {
            let (code, err) = run(cmd, &["--max-keypoints", value]);
            let what = format!("{cmd:?} --max-keypoints {value}");
            assert_eq!(code, Some(2), "{what}: {err}");
            assert!(
                err.contains(&format!(
                    "error: invalid value '{value}' for '--max-keypoints <MAX_KEYPOINTS>': must \
                     be a whole number from 1 to 100000 (keypoints kept per image)"
                )),
                "{what}: {err}"
            );
            assert!(!out.exists(), "{what} created {}", out.display());
        }
    }
    // The bound itself is accepted.
    let (code, err) = run(
        &replay(&seq),
        &[
            "--max-keypoints",
            "100000",
            "--last-frame",
            "1",
            "--no-plots",
        ],
    );
    assert_eq!(code, Some(0), "{err}");
    std::fs::remove_dir_all(&out).unwrap();
    // A recording's value: replay and live servo (the target recording's settings).
    let bad = d.path().join("seq");
    std::fs::create_dir_all(&bad).unwrap();
    let mut m = small_sequence(&bad, 2, false);
    let manifest = bad.join("sequence.json");
    let bad = bad.display().to_string();
    for value in [
        serde_json::json!(0),
        serde_json::json!(100001),
        serde_json::json!(4294967295u64),
    ] {
        m["recording"] = serde_json::json!({ "max_keypoints": value });
        std::fs::write(&manifest, m.to_string()).unwrap();
        for cmd in [replay(&bad), live(&bad)] {
            let (code, err) = run(&cmd, &[]);
            let what = format!("{cmd:?} with recording.max_keypoints = {value}");
            assert_eq!(code, Some(1), "{what}: {err}");
            assert!(
                err.contains(&format!(
                    "error: {}: recording setting 'max_keypoints' must be a whole number from 1 \
                     to 100000, got {value}",
                    manifest.display()
                )),
                "{what}: {err}"
            );
            assert!(!out.exists(), "{what} created {}", out.display());
        }
    }
}
