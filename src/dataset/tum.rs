//! The TUM RGB-D benchmark format (Sturm et al., IROS 2012; <https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats>).
//!
//! A sequence is a directory:
//! ```text
//! rgb.txt           `timestamp filename` per line: the colour images (8-bit RGB or grey PNG)
//! depth.txt         `timestamp filename` per line: the depth images (16-bit PNG, registered to
//!                   the colour camera; depth_m = value / depth_factor, 0 = no depth)
//! groundtruth.txt   optional: `timestamp tx ty tz qx qy qz qw`, the colour camera in the world
//!                   (`world_from_cam`: `X_world = R(q) X_cam + t`), Hamilton quaternion, w last
//! camera.yaml       the intrinsics, which TUM keeps in its documentation (below)
//! ```
//! In the three lists, lines starting with `#` are comments, blank lines are skipped, and
//! fields are separated by spaces, tabs or commas (as TUM's `associate.py` reads them).
//! Timestamps are seconds (any origin) and must increase down each file; file names are
//! relative to the directory and must stay inside it.
//!
//! `camera.yaml` (vs3d's; TUM publishes the values on its web page):
//! ```yaml
//! fx: 535.4          # focal lengths and principal point, pixels
//! fy: 539.2
//! cx: 320.1
//! cy: 247.6
//! width: 640         # the colour images' size
//! height: 480
//! depth_factor: 5000 # optional: depth units per metre (TUM's value, the default)
//! ```
//! TUM's calibrations (its web page): freiburg1 517.3 516.5 318.6 255.3, freiburg2 520.9 521.0
//! 325.1 249.7, freiburg3 535.4 539.2 320.1 247.6 (fx fy cx cy, 640×480). Lens distortion is
//! not modelled: freiburg3's images are undistorted, freiburg1/2's have a small distortion.
//!
//! **Association** (as `associate.py` with its defaults, offset 0 and max difference 0.02 s):
//! every (colour, depth) pair with `|t_rgb − t_depth| < 0.02` s is a candidate; candidates are
//! taken in increasing `|Δt|` (ties: earlier colour stamp, then earlier depth stamp), each
//! accepted if neither of its stamps is used yet; so each colour and each depth image is used at
//! most once, greedily by nearness over all pairs (not per colour frame). The frames are the
//! associated pairs in colour-stamp order. Frame `index` is the colour image's position in
//! `rgb.txt` counted from 0 (comments and blank lines not counted), so a colour image without a
//! depth image is a gap (a dropped frame in replay's `dropped_before`); `t` is the colour stamp
//! minus the first frame's.
//!
//! **Ground truth** is interpolated to each frame's colour stamp: linear in translation, slerp
//! (shortest path) in rotation, between the two bracketing ground-truth stamps (a frame at a
//! ground-truth stamp gets that pose as is). A frame outside the ground-truth span gets none.

use super::manifest::{entry_path, MAX_DEPTH_SCALE, MIN_DEPTH_SCALE};
use super::{
    frame_err, manifest_err, validate_frames, DatasetError, DepthEncoding, FrameMeta, Sequence,
    SequenceFormat,
};
use crate::camera::Intrinsics;
use crate::geometry::Rigid;
use crate::imageio::{read_grey, read_u16};
use crate::numfmt::Num;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::Deserialize;
use std::path::{Path, PathBuf};

pub const RGB_LIST: &str = "rgb.txt";
pub const DEPTH_LIST: &str = "depth.txt";
pub const GROUND_TRUTH: &str = "groundtruth.txt";
pub const CAMERA_YAML: &str = "camera.yaml";
/// TUM's depth factor: 5000 units per metre (0.2 mm per unit), for every TUM sequence.
pub const TUM_DEPTH_FACTOR: f64 = 5000.0;
/// `associate.py`'s default `--max_difference`, seconds.
pub const MAX_TIME_DIFFERENCE: f64 = 0.02;
/// Largest deviation of a ground-truth quaternion's norm from 1 that is taken for rounding
/// (TUM prints 4 decimals, so its norms are off by ~1e-4) and normalised away; beyond, the
/// line is refused as not a rotation.
pub const MAX_QUATERNION_NORM_ERROR: f64 = 0.01;

/// One data line of a TUM list: its 1-based line number, timestamp and the other fields.
#[derive(Debug, Clone, PartialEq)]
pub struct ListLine {
    pub line: usize,
    pub stamp: f64,
    pub fields: Vec<String>,
}

/// Parse a TUM list (`rgb.txt`, `depth.txt`, `groundtruth.txt`): comments (`#` first), blank
/// lines skipped; each other line `timestamp` and exactly `n_fields` more fields; timestamps
/// finite and strictly increasing. `what` names the fields in errors
/// (e.g. "timestamp filename"). Errors start with the line number.
pub fn parse_list(text: &str, n_fields: usize, what: &str) -> Result<Vec<ListLine>, String> {
    let mut out: Vec<ListLine> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        if raw.starts_with('#') {
            continue;
        }
        let cleaned = raw.replace([',', '\t'], " ");
        let mut parts = cleaned.split(' ').filter(|s| !s.is_empty());
        let Some(ts) = parts.next() else { continue };
        let fields: Vec<String> = parts.map(str::to_string).collect();
        if fields.len() != n_fields {
            return Err(format!(
                "line {line}: expected '{what}' ({} fields), found {}: '{}'",
                n_fields + 1,
                fields.len() + 1,
                short(raw)
            ));
        }
        let stamp = ts
            .parse::<f64>()
            .map_err(|_| format!("line {line}: timestamp '{}' is not a number", short(ts)))?;
        if !stamp.is_finite() {
            return Err(format!(
                "line {line}: timestamp '{}' is not finite",
                short(ts)
            ));
        }
        if let Some(p) = out.last() {
            if stamp <= p.stamp {
                return Err(format!(
                    "line {line}: timestamp {ts} is not after line {}'s {} (the lines must be sorted by time, each stamp once)",
                    p.line,
                    stamp_text(p.stamp)
                ));
            }
        }
        out.push(ListLine {
            line,
            stamp,
            fields,
        });
    }
    Ok(out)
}

/// A timestamp for a message: up to 6 decimals (TUM's precision), no trailing zeros, never
/// in scientific notation (TUM's stamps are Unix times, ~1.3e9 s).
pub fn stamp_text(t: f64) -> String {
    let s = format!("{t:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

/// At most 60 characters of `s` for a message.
fn short(s: &str) -> String {
    let t: String = s.chars().take(60).collect();
    if t.len() < s.len() {
        format!("{t}…")
    } else {
        t
    }
}

/// Associate two sorted stamp lists as `associate.py` does (see the module doc): pairs
/// `(i, j)` with `|a_i − b_j| < max_dt`, greedy by increasing `|Δt|` over all pairs, each index
/// used once; returned sorted by `i`. Both inputs must be sorted increasing (as
/// [`parse_list`] returns them); candidates are found with a sliding window, so the cost is
/// the number of candidate pairs, not `|a|·|b|`.
pub fn associate(a: &[f64], b: &[f64], max_dt: f64) -> Vec<(usize, usize)> {
    let mut cand: Vec<(f64, usize, usize)> = Vec::new();
    let mut lo = 0;
    for (i, &ta) in a.iter().enumerate() {
        while lo < b.len() && b[lo] <= ta - max_dt {
            lo += 1;
        }
        let mut j = lo;
        while j < b.len() && b[j] < ta + max_dt {
            let d = (ta - b[j]).abs();
            if d < max_dt {
                cand.push((d, i, j));
            }
            j += 1;
        }
    }
    // associate.py sorts (diff, a, b) tuples: ties by the first stamp, then the second; the
    // indices order as the stamps do.
    cand.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let (mut used_a, mut used_b) = (vec![false; a.len()], vec![false; b.len()]);
    let mut out = Vec::new();
    for (_, i, j) in cand {
        if !used_a[i] && !used_b[j] {
            used_a[i] = true;
            used_b[j] = true;
            out.push((i, j));
        }
    }
    out.sort_unstable();
    out
}

/// Ground-truth poses (`world_from_cam`) at increasing stamps.
#[derive(Debug, Clone)]
pub struct GroundTruth {
    stamps: Vec<f64>,
    rot: Vec<UnitQuaternion<f64>>,
    trans: Vec<Vector3<f64>>,
}

impl GroundTruth {
    /// Parse `groundtruth.txt` (`timestamp tx ty tz qx qy qz qw`). Quaternions must have a
    /// norm within [`MAX_QUATERNION_NORM_ERROR`] of 1; they are normalised.
    pub fn parse(text: &str) -> Result<GroundTruth, String> {
        let lines = parse_list(text, 7, "timestamp tx ty tz qx qy qz qw")?;
        let mut gt = GroundTruth {
            stamps: Vec::with_capacity(lines.len()),
            rot: Vec::with_capacity(lines.len()),
            trans: Vec::with_capacity(lines.len()),
        };
        const NAMES: [&str; 7] = ["tx", "ty", "tz", "qx", "qy", "qz", "qw"];
        for l in &lines {
            let mut v = [0.0; 7];
            for (k, s) in l.fields.iter().enumerate() {
                let x = s.parse::<f64>().map_err(|_| {
                    format!(
                        "line {}: {} '{}' is not a number",
                        l.line,
                        NAMES[k],
                        short(s)
                    )
                })?;
                if !x.is_finite() {
                    return Err(format!(
                        "line {}: {} '{}' is not finite",
                        l.line,
                        NAMES[k],
                        short(s)
                    ));
                }
                v[k] = x;
            }
            let q = Quaternion::new(v[6], v[3], v[4], v[5]);
            let n = q.norm();
            // NaN cannot reach here (finite entries), but a NaN norm would be refused too.
            if (n - 1.0).abs() > MAX_QUATERNION_NORM_ERROR || n.is_nan() {
                return Err(format!(
                    "line {}: quaternion (qx qy qz qw) = ({} {} {} {}) has norm {}, not 1 (a rotation's quaternion is a unit one; the order is qx qy qz qw, w last)",
                    l.line,
                    Num(v[3]),
                    Num(v[4]),
                    Num(v[5]),
                    Num(v[6]),
                    Num(n)
                ));
            }
            gt.stamps.push(l.stamp);
            gt.rot.push(UnitQuaternion::new_normalize(q));
            gt.trans.push(Vector3::new(v[0], v[1], v[2]));
        }
        Ok(gt)
    }

    pub fn len(&self) -> usize {
        self.stamps.len()
    }

    pub fn is_empty(&self) -> bool {
        self.stamps.is_empty()
    }

    /// The pose at stamp `t`: interpolated between the bracketing stamps (linear translation,
    /// shortest-path slerp rotation), the recorded pose at a recorded stamp, `None` outside
    /// the span.
    pub fn at(&self, t: f64) -> Option<Rigid> {
        let (first, last) = (*self.stamps.first()?, *self.stamps.last()?);
        if !(t >= first && t <= last) {
            return None;
        }
        // First stamp ≥ t.
        let k = self.stamps.partition_point(|&s| s < t);
        let pose = |q: &UnitQuaternion<f64>, p: Vector3<f64>| {
            Rigid::new(q.to_rotation_matrix().into_inner(), p)
        };
        if self.stamps[k] == t {
            return Some(pose(&self.rot[k], self.trans[k]));
        }
        // k ≥ 1 here: t > first.
        let (t0, t1) = (self.stamps[k - 1], self.stamps[k]);
        let s = (t - t0) / (t1 - t0);
        let p = self.trans[k - 1] + (self.trans[k] - self.trans[k - 1]) * s;
        Some(pose(&slerp(&self.rot[k - 1], &self.rot[k], s), p))
    }
}

/// Shortest-path slerp of unit quaternions, `s ∈ [0, 1]`; normalised linear interpolation
/// where they are nearly equal (sin θ → 0). Never panics (q and −q are the same rotation: the
/// sign is flipped to take the short way).
pub fn slerp(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, s: f64) -> UnitQuaternion<f64> {
    let (qa, mut qb) = (a.into_inner(), b.into_inner());
    let mut d = qa.dot(&qb);
    if d < 0.0 {
        qb = -qb;
        d = -d;
    }
    let q = if d > 0.9995 {
        qa + (qb - qa) * s
    } else {
        let th = d.min(1.0).acos();
        let st = th.sin();
        qa * (((1.0 - s) * th).sin() / st) + qb * ((s * th).sin() / st)
    };
    UnitQuaternion::new_normalize(q)
}

/// `camera.yaml`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraYaml {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
    #[serde(default)]
    pub depth_factor: Option<f64>,
}

const CAMERA_HELP: &str = "write camera.yaml in the sequence directory with the colour camera's fx, fy, cx, cy (pixels), width and height (and optionally depth_factor, default 5000); TUM's calibrations are on its web page, e.g. freiburg3: fx: 535.4, fy: 539.2, cx: 320.1, cy: 247.6, width: 640, height: 480 (freiburg1: 517.3 516.5 318.6 255.3, freiburg2: 520.9 521.0 325.1 249.7)";

/// Parse `camera.yaml` into the intrinsics and the depth factor (units per metre).
pub fn parse_camera_yaml(text: &str) -> Result<(Intrinsics, f64), String> {
    let c: CameraYaml = serde_norway::from_str(text).map_err(|e| {
        format!("{e}; expected fx, fy, cx, cy, width, height (and optionally depth_factor)")
    })?;
    let k =
        Intrinsics::new(c.fx, c.fy, c.cx, c.cy, c.width, c.height).map_err(|e| e.to_string())?;
    let f = c.depth_factor.unwrap_or(TUM_DEPTH_FACTOR);
    let ok = f.is_finite() && f > 0.0 && (MIN_DEPTH_SCALE..=MAX_DEPTH_SCALE).contains(&(1.0 / f));
    if !ok {
        return Err(format!(
            "depth_factor must be in [{}, {}] units per metre, got {}",
            Num(1.0 / MAX_DEPTH_SCALE),
            Num(1.0 / MIN_DEPTH_SCALE),
            Num(f)
        ));
    }
    Ok((k, f))
}

fn read_text(path: &Path, why: &str) -> Result<String, DatasetError> {
    crate::inputs::check(path, crate::inputs::Expect::File)
        .map_err(|e| manifest_err(path, format!("{e} ({why})")))?;
    std::fs::read_to_string(path).map_err(|e| manifest_err(path, format!("cannot read: {e}")))
}

/// A list's lines as (stamp, path inside `dir`).
fn read_image_list(dir: &Path, name: &str) -> Result<Vec<(f64, PathBuf)>, DatasetError> {
    let path = dir.join(name);
    let text = read_text(
        &path,
        "a TUM sequence lists its images in rgb.txt and depth.txt",
    )?;
    let lines = parse_list(&text, 1, "timestamp filename").map_err(|e| manifest_err(&path, e))?;
    if lines.is_empty() {
        return Err(manifest_err(
            &path,
            "lists no images (only comments or blank lines)",
        ));
    }
    lines
        .iter()
        .map(|l| {
            let what = format!("line {}", l.line);
            Ok((
                l.stamp,
                entry_path(dir, &path, &what, "file", &l.fields[0])?,
            ))
        })
        .collect()
}

/// Open a TUM RGB-D sequence (see the module doc).
pub fn open_tum(dir: &Path) -> Result<Sequence, DatasetError> {
    let rgb = read_image_list(dir, RGB_LIST)?;
    let depth = read_image_list(dir, DEPTH_LIST)?;
    let cam_path = dir.join(CAMERA_YAML);
    if std::fs::symlink_metadata(&cam_path).is_err() {
        return Err(manifest_err(
            &cam_path,
            format!("missing: a TUM sequence needs its intrinsics; {CAMERA_HELP}"),
        ));
    }
    let text = read_text(&cam_path, "the intrinsics of a TUM sequence")?;
    let (colour, depth_factor) =
        parse_camera_yaml(&text).map_err(|e| manifest_err(&cam_path, e))?;
    let gt_path = dir.join(GROUND_TRUTH);
    let gt = if gt_path.exists() {
        let text = read_text(&gt_path, "the ground truth")?;
        Some(GroundTruth::parse(&text).map_err(|e| manifest_err(&gt_path, e))?)
    } else {
        None
    };
    let ta: Vec<f64> = rgb.iter().map(|x| x.0).collect();
    let tb: Vec<f64> = depth.iter().map(|x| x.0).collect();
    let pairs = associate(&ta, &tb, MAX_TIME_DIFFERENCE);
    let Some(&(i0, _)) = pairs.first() else {
        return Err(manifest_err(
            dir,
            format!(
                "no colour image has a depth image within {MAX_TIME_DIFFERENCE} s: {RGB_LIST} has {} stamps from {} to {} s, {DEPTH_LIST} {} from {} to {} s",
                ta.len(),
                stamp_text(ta[0]),
                stamp_text(ta[ta.len() - 1]),
                tb.len(),
                stamp_text(tb[0]),
                stamp_text(tb[tb.len() - 1])
            ),
        ));
    };
    let t0 = ta[i0];
    let frames: Vec<FrameMeta> = pairs
        .iter()
        .map(|&(i, j)| FrameMeta {
            index: i as u64,
            t: ta[i] - t0,
            rgb: rgb[i].1.clone(),
            depth: depth[j].1.clone(),
            world_from_cam: gt.as_ref().and_then(|g| g.at(ta[i])),
            twist: None,
        })
        .collect();
    validate_frames(dir, &frames)?;
    check_first_frame(&frames[0], &colour)?;
    let span = frames.last().map_or(0.0, |f| f.t);
    Ok(Sequence {
        root: dir.to_path_buf(),
        format: SequenceFormat::Tum,
        colour,
        depth_sensor: None,
        depth_scale: 1.0 / depth_factor,
        depth_encoding: DepthEncoding::Png,
        fps: crate::dataset::fps_from_span(frames.len(), span).unwrap_or(0.0),
        target: None,
        frames,
        recording: None,
        bag: None,
        incomplete: None,
    })
}

/// The first frame's images against `camera.yaml`, so that a wrong size or a depth image that
/// is not 16-bit is reported on opening (every frame is checked again when it is read).
fn check_first_frame(f: &FrameMeta, k: &Intrinsics) -> Result<(), DatasetError> {
    let what = format!("frame {}", f.index);
    let (_, w, h) = read_grey(&f.rgb)
        .map_err(|e| frame_err(&what, &f.rgb, format!("cannot read image: {e}")))?;
    if (w, h) != (k.width, k.height) {
        return Err(frame_err(
            &what,
            &f.rgb,
            format!(
                "image is {w}×{h}, camera.yaml says {}×{} (width, height)",
                k.width, k.height
            ),
        ));
    }
    let (_, dw, dh) = read_u16(&f.depth).map_err(|e| {
        frame_err(
            &what,
            &f.depth,
            format!("cannot read depth (TUM depth is a 16-bit PNG): {e}"),
        )
    })?;
    if (dw, dh) != (w, h) {
        return Err(frame_err(
            &what,
            &f.depth,
            format!("depth image is {dw}×{dh}, its colour image {w}×{h} (TUM depth is registered to the colour camera: same size)"),
        ));
    }
    Ok(())
}

/// Is `dir` a TUM sequence (`rgb.txt` and `depth.txt`)?
pub fn is_tum(dir: &Path) -> bool {
    dir.join(RGB_LIST).is_file() && dir.join(DEPTH_LIST).is_file()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn list_comments_separators_and_errors() {
        let t = "# color images\n# timestamp filename\n1305031102.175304 rgb/a.png\n\n  \n1305031102.211214,rgb/b.png\n1305031102.243211\trgb/c.png\n";
        let l = parse_list(t, 1, "timestamp filename").unwrap();
        assert_eq!(l.len(), 3);
        assert_eq!((l[0].line, l[0].stamp), (3, 1305031102.175304));
        assert_eq!(l[1].fields, vec!["rgb/b.png"]);
        assert_eq!(l[2].line, 7);
        let e = parse_list("1.0 a.png\n2.0\n", 1, "timestamp filename").unwrap_err();
        assert_eq!(
            e,
            "line 2: expected 'timestamp filename' (2 fields), found 1: '2.0'"
        );
        let e = parse_list("1.0 a.png b\n", 1, "timestamp filename").unwrap_err();
        assert!(
            e.starts_with("line 1: expected 'timestamp filename' (2 fields), found 3"),
            "{e}"
        );
        let e = parse_list("x1.0 a.png\n", 1, "t f").unwrap_err();
        assert_eq!(e, "line 1: timestamp 'x1.0' is not a number");
        let e = parse_list("inf a.png\n", 1, "t f").unwrap_err();
        assert_eq!(e, "line 1: timestamp 'inf' is not finite");
        let e = parse_list("2.0 a.png\n# c\n2.0 b.png\n", 1, "t f").unwrap_err();
        assert_eq!(e, "line 3: timestamp 2.0 is not after line 1's 2 (the lines must be sorted by time, each stamp once)");
        let e = parse_list("2.0 a.png\n1.5 b.png\n", 1, "t f").unwrap_err();
        assert!(
            e.starts_with("line 2: timestamp 1.5 is not after line 1's 2"),
            "{e}"
        );
    }

    /// associate.py, written out for the comparison: all pairs within max_dt, sorted by
    /// (diff, a, b), taken greedily.
    fn associate_py(a: &[f64], b: &[f64], max_dt: f64) -> Vec<(usize, usize)> {
        let mut pm = Vec::new();
        for (i, x) in a.iter().enumerate() {
            for (j, y) in b.iter().enumerate() {
                if (x - y).abs() < max_dt {
                    pm.push(((x - y).abs(), *x, *y, i, j));
                }
            }
        }
        pm.sort_by(|p, q| {
            p.0.total_cmp(&q.0)
                .then(p.1.total_cmp(&q.1))
                .then(p.2.total_cmp(&q.2))
        });
        let (mut ua, mut ub) = (vec![false; a.len()], vec![false; b.len()]);
        let mut m = Vec::new();
        for (_, _, _, i, j) in pm {
            if !ua[i] && !ub[j] {
                ua[i] = true;
                ub[j] = true;
                m.push((i, j));
            }
        }
        m.sort();
        m
    }

    #[test]
    fn association_is_greedy_over_all_pairs() {
        // Colour 1.000 is nearest to depth 1.010 (0.010), but depth 1.010 is nearer to colour
        // 1.012 (0.002): the global greedy gives 1.010 to 1.012 and 1.000 gets 0.985 (0.015).
        let a = [1.000, 1.012];
        let b = [0.985, 1.010];
        assert_eq!(associate(&a, &b, 0.02), vec![(0, 0), (1, 1)]);
        // Per-colour-frame nearest would have given (0, 1) and left 1.012 without depth.
        let a = [1.000, 1.012];
        let b = [1.010];
        assert_eq!(associate(&a, &b, 0.02), vec![(1, 0)]);
        // Strictly less than max_dt, as associate.py.
        assert_eq!(associate(&[1.0], &[1.5], 0.5), vec![]);
        assert_eq!(associate(&[1.0], &[1.25], 0.5), vec![(0, 0)]);
        assert_eq!(associate(&[], &[1.0], 0.02), vec![]);
    }

    proptest::proptest! {
        /// The sliding-window association equals associate.py's all-pairs one.
        #[test]
        fn association_equals_associate_py(
            mut a in proptest::collection::vec(0u32..400, 0..40),
            mut b in proptest::collection::vec(0u32..400, 0..40),
        ) {
            a.sort_unstable(); a.dedup();
            b.sort_unstable(); b.dedup();
            // Stamps on a 5 ms grid (ties in |Δt| happen), 0.02 s window.
            let a: Vec<f64> = a.iter().map(|&x| 100.0 + x as f64 * 0.005).collect();
            let b: Vec<f64> = b.iter().map(|&x| 100.0 + x as f64 * 0.005 + 0.0007).collect();
            proptest::prop_assert_eq!(associate(&a, &b, 0.02), associate_py(&a, &b, 0.02));
        }

        /// Whatever bytes an index file holds, parsing returns lines or an error, never panics.
        #[test]
        fn mutated_lists_never_panic(
            base in proptest::sample::select(vec![
                "# rgb\n1.0 rgb/1.png\n1.033 rgb/2.png\n",
                "1 0 0 0 0 0 0 1\n2,0.1,0,0,0,0,0.7071,0.7071\n",
                "fx: 500\nfy: 500\ncx: 320\ncy: 240\nwidth: 640\nheight: 480\n",
            ]),
            edits in proptest::collection::vec((0usize..200, proptest::prelude::any::<u8>()), 0..8),
        ) {
            let mut bytes = base.as_bytes().to_vec();
            for (pos, byte) in edits {
                let p = pos % (bytes.len() + 1);
                match byte % 3 {
                    0 if p < bytes.len() => { bytes[p] = byte; }
                    1 => bytes.insert(p, byte),
                    _ if p < bytes.len() => { bytes.remove(p); }
                    _ => {}
                }
            }
            let text = String::from_utf8_lossy(&bytes);
            let _ = parse_list(&text, 1, "timestamp filename");
            if let Ok(gt) = GroundTruth::parse(&text) {
                for t in [0.0, 1.0, 1.5, 2.0, f64::NAN] {
                    if let Some(p) = gt.at(t) {
                        proptest::prop_assert!(p.rot().iter().all(|x| x.is_finite()));
                        proptest::prop_assert!(p.trans().iter().all(|x| x.is_finite()));
                    }
                }
            }
            let _ = parse_camera_yaml(&text);
        }
    }

    /// A two-frame 8×6 TUM directory: its index files, as (name, text).
    fn tiny_dir(dir: &Path) -> [(&'static str, String); 4] {
        for d in ["rgb", "depth"] {
            std::fs::create_dir_all(dir.join(d)).unwrap();
        }
        for n in 0..2 {
            crate::imageio::write_grey_png(&dir.join(format!("rgb/{n}.png")), &[7; 48], 8, 6)
                .unwrap();
            crate::imageio::write_u16_png(&dir.join(format!("depth/{n}.png")), &[2500; 48], 8, 6)
                .unwrap();
        }
        [
            (
                RGB_LIST,
                "# rgb\n1305031102.000000 rgb/0.png\n1305031102.033333 rgb/1.png\n".into(),
            ),
            (
                DEPTH_LIST,
                "# depth\n1305031102.004000,depth/0.png\n1305031102.038000\tdepth/1.png\n".into(),
            ),
            (
                GROUND_TRUTH,
                "# gt\n1305031101.9 0 0 0 0 0 0 1\n1305031102.1 0.1 0 0 0 0 0.7071 0.7071\n".into(),
            ),
            (
                CAMERA_YAML,
                "fx: 6\nfy: 6\ncx: 3.5\ncy: 2.5\nwidth: 8\nheight: 6\n".into(),
            ),
        ]
    }

    #[test]
    fn tiny_directory_opens() {
        let d = tempfile::tempdir().unwrap();
        for (name, text) in tiny_dir(d.path()) {
            std::fs::write(d.path().join(name), text).unwrap();
        }
        let s = open_tum(d.path()).unwrap();
        assert_eq!(s.frames.len(), 2);
        assert_eq!(
            (s.frames[1].index, s.frames[1].t),
            (1, 1305031102.033333 - 1305031102.0)
        );
        assert!(s.frames.iter().all(|f| f.world_from_cam.is_some()));
        let f = s.load(&s.frames[1], "frame 1").unwrap();
        assert_eq!(f.depth.data[0], (2500.0f64 / 5000.0) as f32);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// One of the four index files mutated (bytes replaced, inserted, deleted) in a real
        /// directory: opening (and reading its frames) is Ok or an error, never a panic.
        #[test]
        fn mutated_index_files_never_panic(
            which in 0usize..4,
            edits in proptest::collection::vec((0usize..120, proptest::prelude::any::<u8>()), 1..6),
        ) {
            let d = tempfile::tempdir().unwrap();
            let files = tiny_dir(d.path());
            for (k, (name, text)) in files.iter().enumerate() {
                let mut bytes = text.as_bytes().to_vec();
                if k == which {
                    for &(pos, byte) in &edits {
                        let p = pos % (bytes.len() + 1);
                        match byte % 3 {
                            0 if p < bytes.len() => bytes[p] = byte,
                            1 => bytes.insert(p, byte),
                            _ if p < bytes.len() => { bytes.remove(p); }
                            _ => {}
                        }
                    }
                }
                std::fs::write(d.path().join(name), bytes).unwrap();
            }
            if let Ok(s) = open_tum(d.path()) {
                for f in &s.frames {
                    let _ = s.load(f, "frame");
                }
            }
        }
    }

    #[test]
    fn ground_truth_parse_and_errors() {
        let gt =
            GroundTruth::parse("# ground truth\n1.0 0 0 0 0 0 0 1\n2.0 1 2 3 0 0 0.7071 0.7071\n")
                .unwrap();
        assert_eq!(gt.len(), 2);
        let e = GroundTruth::parse("1.0 0 0 0 0 0 0\n").unwrap_err();
        assert!(
            e.starts_with("line 1: expected 'timestamp tx ty tz qx qy qz qw' (8 fields), found 7"),
            "{e}"
        );
        let e = GroundTruth::parse("1.0 0 0 x 0 0 0 1\n").unwrap_err();
        assert_eq!(e, "line 1: tz 'x' is not a number");
        let e = GroundTruth::parse("1.0 0 0 0 0 0 0 NaN\n").unwrap_err();
        assert_eq!(e, "line 1: qw 'NaN' is not finite");
        let e = GroundTruth::parse("1.0 0 0 0 0 0 0 0\n").unwrap_err();
        assert!(
            e.starts_with("line 1: quaternion (qx qy qz qw) = (0 0 0 0) has norm 0, not 1"),
            "{e}"
        );
        let e = GroundTruth::parse("1.0 0 0 0 0 0 0 2\n").unwrap_err();
        assert!(e.contains("has norm 2"), "{e}");
    }

    #[test]
    fn ground_truth_interpolation() {
        // 90° about z from t = 1 to t = 3, translation (0,0,0) → (2,4,6).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let gt = GroundTruth::parse(&format!("1 0 0 0 0 0 0 1\n3 2 4 6 0 0 {h} {h}\n")).unwrap();
        assert!(gt.at(0.999).is_none() && gt.at(3.001).is_none() && gt.at(f64::NAN).is_none());
        let at1 = gt.at(1.0).unwrap();
        assert_eq!(*at1.rot(), nalgebra::Matrix3::identity());
        let m = gt.at(2.0).unwrap();
        assert!((m.trans() - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-15);
        let (axis, angle) = crate::geometry::axis_angle(m.rot());
        assert!(
            (angle - std::f64::consts::FRAC_PI_4).abs() < 1e-12,
            "{angle}"
        );
        assert!((axis - Vector3::z()).norm() < 1e-12);
        // A quarter of the way: 22.5°.
        let (_, angle) = crate::geometry::axis_angle(gt.at(1.5).unwrap().rot());
        assert!(
            (angle - std::f64::consts::PI / 8.0).abs() < 1e-12,
            "{angle}"
        );
        // q and −q: the short way (45° at the midpoint, not 135°).
        let gt = GroundTruth::parse(&format!("1 0 0 0 0 0 0 1\n3 0 0 0 0 0 -{h} -{h}\n")).unwrap();
        let (_, angle) = crate::geometry::axis_angle(gt.at(2.0).unwrap().rot());
        assert!(
            (angle - std::f64::consts::FRAC_PI_4).abs() < 1e-12,
            "{angle}"
        );
        // Equal quaternions (sin θ = 0): no NaN.
        let gt = GroundTruth::parse("1 0 0 0 0 0 0 1\n3 0 0 0 0 0 0 1\n").unwrap();
        assert_eq!(*gt.at(2.0).unwrap().rot(), nalgebra::Matrix3::identity());
    }

    #[test]
    fn camera_yaml() {
        let y = "fx: 535.4\nfy: 539.2\ncx: 320.1\ncy: 247.6\nwidth: 640\nheight: 480\n";
        let (k, f) = parse_camera_yaml(y).unwrap();
        assert_eq!(
            (k.fx, k.fy, k.cx, k.cy, k.width, k.height),
            (535.4, 539.2, 320.1, 247.6, 640, 480)
        );
        assert_eq!(f, 5000.0);
        let (_, f) = parse_camera_yaml(&format!("{y}depth_factor: 1000\n")).unwrap();
        assert_eq!(f, 1000.0);
        let e = parse_camera_yaml(&y.replace("cy: 247.6\n", "")).unwrap_err();
        assert!(e.contains("missing field `cy`"), "{e}");
        let e = parse_camera_yaml(&format!("{y}fz: 3\n")).unwrap_err();
        assert!(e.contains("unknown field `fz`"), "{e}");
        let e = parse_camera_yaml(&y.replace("535.4", "-535.4")).unwrap_err();
        assert!(e.contains("invalid camera intrinsics"), "{e}");
        let e = parse_camera_yaml(&format!("{y}depth_factor: 0\n")).unwrap_err();
        assert!(e.starts_with("depth_factor must be in"), "{e}");
        assert!(parse_camera_yaml("").is_err());
    }
}
