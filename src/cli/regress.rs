//! `vs3d regress`: replay recorded sequences and compare with their stored expected outputs.

use super::replay::{run_prepared, run_streaming, ReplayOpts};
use anyhow::{bail, Context};
use clap::Args;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use vs3d::dataset::replay::{ReplayRow, RowCsv, CSV_HEADER};

/// Replay recorded sequences and compare with their expected outputs; exit 1 on a regression.
///
/// Replays each sequence found below the given directories (default: `datasets/`, relative to
/// the current directory; a sequence is a directory with a `sequence.json` and an `expected/`,
/// or any `sequence.json` directory with `--update`; a rosbag2 bag is a directory with a
/// `metadata.yaml` and an `expected/`, or a directory holding one `.mcap` file and an
/// `expected/`, the single-file bag's outputs; a TUM RGB-D sequence is a directory with
/// `rgb.txt`, `depth.txt` and an `expected/`) and compares its rows with
/// `DIR/expected/replay.csv`, column by column, within the absolute tolerances of
/// `DIR/expected/expected.json`; also the frame count and completeness. Prints a table and
/// exits 1 on any regression. `--update` rewrites the expected outputs (keeping the stated
/// tolerances and replay arguments) and is never implied. A failing row names the column, the
/// replayed and the expected value; `--keep DIR` keeps each sequence's replayed `replay.csv` and
/// `replay.json` for a diff against `expected/`.
#[derive(Debug, Args)]
pub struct Regress {
    /// Sequence directories, or directories searched recursively for sequences
    /// (default: `datasets/`).
    dirs: Vec<PathBuf>,
    /// Rewrite the expected outputs from this replay.
    #[arg(long)]
    update: bool,
    /// Print the results as JSON.
    #[arg(long)]
    json: bool,
    /// Keep what each sequence replayed to: `DIR/<sequence path>/replay.csv` (rows as replayed,
    /// complete or not) and `replay.json` (summary and settings), to diff against the
    /// sequence's `expected/replay.csv`.
    #[arg(long, value_name = "DIR", conflicts_with = "update")]
    keep: Option<PathBuf>,
}

/// Where `vs3d regress` looks for sequences when given no directory.
pub const DEFAULT_ROOT: &str = "datasets";

/// `expected/expected.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Expected {
    /// Arguments of `vs3d replay` used (e.g. `["--target-frame", "0"]`).
    #[serde(default)]
    pub replay_args: Vec<String>,
    pub frames: usize,
    pub complete: bool,
    /// Absolute tolerance per CSV column; a column not listed uses `default_tolerance`.
    pub tolerances: BTreeMap<String, f64>,
    pub default_tolerance: f64,
    #[serde(default)]
    pub note: String,
}

impl Expected {
    /// Tolerances for a new expected file. Replay is deterministic on one build (the same
    /// images through the same ViSP/OpenCV give bit-identical rows: measured 0 deviation over
    /// repeated runs), so these only absorb printing precision and small floating-point
    /// differences between builds: 1 µm on lengths, 1e-4° on angles, 1e-6 on twists; feature
    /// counts are exact. The rotation axis is ill-conditioned at tiny angles, hence 1e-3.
    fn defaults(args: Vec<String>) -> Self {
        let mut t = BTreeMap::new();
        for (c, v) in [
            ("frame", 0.0),
            ("dropped_before", 0.0),
            ("n_features", 0.0),
            ("features_added", 0.0),
            ("t", 1e-6),
            ("rigid_angle_deg", 1e-4),
            ("rigid_axis_x", 1e-3),
            ("rigid_axis_y", 1e-3),
            ("rigid_axis_z", 1e-3),
            ("gt_rot_err_deg", 1e-4),
        ] {
            t.insert(c.to_string(), v);
        }
        Expected {
            replay_args: args,
            frames: 0,
            complete: true,
            tolerances: t,
            default_tolerance: 1e-6,
            note: "absolute tolerances per replay.csv column; see `vs3d regress --help`".into(),
        }
    }
}

#[derive(Debug, Serialize)]
struct Outcome {
    sequence: String,
    frames: usize,
    /// Largest |Δ|/tolerance over all cells (0 = identical).
    worst: f64,
    worst_at: String,
    pass: bool,
    reason: Option<String>,
    /// Where `--keep` put this sequence's replay.csv.
    #[serde(skip_serializing_if = "Option::is_none")]
    kept: Option<String>,
}

/// Columns of replay.csv that hold words, compared exactly.
pub const TEXT_COLUMNS: &[&str] = &["state"];

/// Compare one replayed row with its expected record; returns the worst |Δ|/tol and its column.
///
/// A cell empty in both is equal (an undefined value, e.g. no ground truth, is an empty field on
/// both sides); a cell empty in only one, a missing cell (a short row), a cell that is not a
/// number, and a NaN or infinite value on either side are failures (`Err`), never a pass.
fn compare(
    got: &[String],
    want: &csv::StringRecord,
    header: &[&str],
    exp: &Expected,
) -> Result<(f64, String), String> {
    if got.len() != header.len() || want.len() != header.len() {
        return Err(format!(
            "row has {} fields, expected {} (header {})",
            got.len(),
            want.len(),
            header.len()
        ));
    }
    let mut worst = (0.0f64, String::new());
    for ((a, b), col) in got.iter().map(String::as_str).zip(want.iter()).zip(header) {
        let tol = exp
            .tolerances
            .get(*col)
            .copied()
            .unwrap_or(exp.default_tolerance);
        let dev = match (a.is_empty(), b.is_empty()) {
            (true, true) => 0.0,
            (true, false) => return Err(format!("{col}: empty, expected '{b}'")),
            (false, true) => return Err(format!("{col}: '{a}', expected an empty cell")),
            // Text columns (`state`) must match exactly.
            (false, false) if TEXT_COLUMNS.contains(col) => {
                if a != b {
                    return Err(format!("{col}: '{a}', expected '{b}'"));
                }
                0.0
            }
            (false, false) => {
                let x = a
                    .parse::<f64>()
                    .map_err(|_| format!("{col}: '{a}' is not a number"))?;
                let y = b
                    .parse::<f64>()
                    .map_err(|_| format!("{col}: expected value '{b}' is not a number"))?;
                if !x.is_finite() {
                    return Err(format!("{col}: replayed value '{a}' is not finite"));
                }
                if !y.is_finite() {
                    return Err(format!("{col}: expected value '{b}' is not finite"));
                }
                let d = (x - y).abs();
                if d == 0.0 {
                    0.0
                } else if tol > 0.0 {
                    d / tol
                } else {
                    f64::INFINITY
                }
            }
        };
        if dev > worst.0 || (dev.is_infinite() && worst.1.is_empty()) {
            worst = (
                dev,
                format!("{col}: replayed {a}, expected {b} (tolerance {tol})"),
            );
        }
    }
    Ok(worst)
}

/// Check the tolerances of an expected file: each names a column of replay.csv (a misspelt
/// column would silently fall back to `default_tolerance`), and each is finite and ≥ 0 (a NaN
/// or negative tolerance would let any deviation pass).
fn check_tolerances(exp: &Expected, path: &Path) -> anyhow::Result<()> {
    if let Some(col) = exp
        .tolerances
        .keys()
        .find(|c| !CSV_HEADER.split(',').any(|h| h == c.as_str()))
    {
        bail!(
            "{}: tolerances: unknown column '{col}'; the columns of replay.csv are {}",
            path.display(),
            CSV_HEADER.replace(',', ", ")
        );
    }
    for (col, t) in exp
        .tolerances
        .iter()
        .map(|(c, t)| (c.as_str(), *t))
        .chain([("default_tolerance", exp.default_tolerance)])
    {
        if !(t.is_finite() && t >= 0.0) {
            bail!(
                "{}: tolerance of {col} must be finite and ≥ 0, got {}",
                path.display(),
                vs3d::numfmt::Num(t)
            );
        }
    }
    Ok(())
}

/// Every sequence below `root` (`root` itself included) that has `expected/` (or, with
/// `update`, will get it): see [`sequence_in`]. The search does not descend into a sequence,
/// nor into hidden directories, nor follow symbolic links. Sorted.
fn discover(root: &Path, update: bool) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        if let Some(seq) = sequence_in(&d)? {
            if update || expected_dir(&seq).is_dir() {
                out.push(seq);
            }
            continue;
        }
        let entries =
            std::fs::read_dir(&d).with_context(|| format!("cannot list {}", d.display()))?;
        for e in entries {
            let e = e.with_context(|| format!("cannot list {}", d.display()))?;
            let hidden = e.file_name().to_string_lossy().starts_with('.');
            if !hidden && e.file_type().is_ok_and(|t| t.is_dir()) {
                stack.push(e.path());
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The sequence directory `d` is, if any: a vs3d sequence (`sequence.json`), a rosbag2 bag
/// (`metadata.yaml`) or a TUM RGB-D sequence (`rgb.txt` and `depth.txt`), with `expected/` inside; or a directory holding `expected/` and
/// exactly one `.mcap` file, whose sequence is that single-file bag (`DIR/x.mcap` with
/// `DIR/expected/`).
fn sequence_in(d: &Path) -> anyhow::Result<Option<PathBuf>> {
    if d.join(vs3d::dataset::MANIFEST).is_file()
        || d.join(vs3d::dataset::bag::METADATA).is_file()
        || vs3d::dataset::tum::is_tum(d)
    {
        return Ok(Some(d.to_path_buf()));
    }
    if !d.join("expected").is_dir() {
        return Ok(None);
    }
    let mut mcaps = Vec::new();
    for e in std::fs::read_dir(d).with_context(|| format!("cannot list {}", d.display()))? {
        let p = e
            .with_context(|| format!("cannot list {}", d.display()))?
            .path();
        if p.is_file() && p.extension().is_some_and(|x| x == "mcap") {
            mcaps.push(p);
        }
    }
    Ok(match mcaps.len() {
        1 => mcaps.pop(),
        _ => None,
    })
}

/// A recording marked incomplete replays as an incomplete run: say so (its `complete` is then
/// false, compared with the expected output's like any other).
fn warn_incomplete_recording(name: &str, s: &vs3d::dataset::replay::ReplaySummary) {
    if let Some(r) = &s.recording_stop_reason {
        errln!("warning: {name} is an incomplete recording (the recorded run stopped early: {r}); its replay is incomplete (complete: false)");
    }
}

/// Where a sequence's expected outputs are: `SEQ/expected/`, or beside a single-file bag.
fn expected_dir(seq: &Path) -> PathBuf {
    if seq.is_file() {
        seq.parent().unwrap_or(Path::new(".")).join("expected")
    } else {
        seq.join("expected")
    }
}

/// Where `--keep ROOT` puts the replay of `seq`: ROOT joined with the sequence's path (its
/// root and `.` left out, `..` spelled `_parent`), so that sequences of the same name in
/// different places do not collide.
fn keep_dir(root: &Path, seq: &Path) -> PathBuf {
    let mut d = root.to_path_buf();
    for c in seq.components() {
        match c {
            std::path::Component::Normal(n) => d.push(n),
            std::path::Component::ParentDir => d.push("_parent"),
            _ => {}
        }
    }
    d
}

fn run_one(dir: &Path, update: bool, keep: Option<&Path>) -> anyhow::Result<Outcome> {
    let exp_dir = expected_dir(dir);
    let exp_json = exp_dir.join("expected.json");
    let name = dir.display().to_string();
    let existing = read_expected(&exp_json)?;
    if update {
        return update_one(dir, &exp_dir, existing, name);
    }
    let Some(exp) = existing else {
        return Ok(Outcome {
            sequence: name,
            frames: 0,
            worst: f64::INFINITY,
            worst_at: String::new(),
            pass: false,
            reason: Some(format!(
                "no {} (create it with --update)",
                exp_json.display()
            )),
            kept: None,
        });
    };
    check_tolerances(&exp, &exp_json)?;
    compare_one(dir, &exp_dir.join("replay.csv"), &exp, keep, name)
}

/// The sequence's `expected.json`, if it has one.
fn read_expected(exp_json: &Path) -> anyhow::Result<Option<Expected>> {
    if !exp_json.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(exp_json)
        .with_context(|| format!("cannot read {}", exp_json.display()))?;
    Ok(Some(serde_json::from_str(&text).with_context(|| {
        format!("{}: invalid expected file", exp_json.display())
    })?))
}

/// `--update`: replay with the expected file's arguments (defaults for a new one) and write
/// what it gives as the expected output, complete or not (the completeness is part of what is
/// compared).
fn update_one(
    dir: &Path,
    exp_dir: &Path,
    existing: Option<Expected>,
    name: String,
) -> anyhow::Result<Outcome> {
    let exp_json = exp_dir.join("expected.json");
    let exp_csv = exp_dir.join("replay.csv");
    if let Some(e) = &existing {
        check_tolerances(e, &exp_json)?;
    }
    let mut exp = existing.unwrap_or_else(|| Expected::defaults(Vec::new()));
    let opts = ReplayOpts::from_args(&exp.replay_args)?;
    std::fs::create_dir_all(exp_dir)
        .with_context(|| format!("cannot create {}", exp_dir.display()))?;
    let mut w = RowCsv::create(&exp_csv, &[])
        .with_context(|| format!("cannot create {}", exp_csv.display()))?;
    let mut on_row = |r: &ReplayRow| w.write_row(r, &[]).map_err(|e| e.to_string());
    let s = run_streaming(dir, &opts, &mut on_row)?;
    warn_incomplete_recording(&name, &s);
    w.finish()
        .and_then(|f| f.commit())
        .with_context(|| format!("cannot write {}", exp_csv.display()))?;
    exp.frames = s.frames;
    exp.complete = s.complete;
    vs3d::report::write_json(&exp_json, &exp)?;
    Ok(Outcome {
        sequence: name,
        frames: s.frames,
        worst: 0.0,
        worst_at: "updated".into(),
        pass: true,
        reason: None,
        kept: None,
    })
}

/// The expected `replay.csv`, its header checked against this vs3d's.
fn open_expected_csv(
    exp_csv: &Path,
    header: &[&str],
) -> anyhow::Result<csv::StringRecordsIntoIter<std::fs::File>> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_path(exp_csv)
        .with_context(|| format!("cannot open {}", exp_csv.display()))?;
    let got_header = reader
        .headers()
        .with_context(|| format!("cannot read {}", exp_csv.display()))?;
    if got_header.iter().ne(header.iter().copied()) {
        bail!(
            "{}: header differs from this vs3d's replay.csv header (missing or extra columns: re-create it with --update after checking why)",
            exp_csv.display()
        );
    }
    Ok(reader.into_records())
}

/// `--keep DIR`: the directory and the writer of this sequence's `replay.csv`.
fn open_kept(keep: Option<&Path>, dir: &Path) -> anyhow::Result<Option<(PathBuf, RowCsv)>> {
    let Some(k) = keep.map(|k| keep_dir(k, dir)) else {
        return Ok(None);
    };
    std::fs::create_dir_all(&k)
        .with_context(|| format!("--keep: cannot create {}", k.display()))?;
    let p = k.join("replay.csv");
    let w = RowCsv::create(&p, &[])
        .with_context(|| format!("--keep: cannot create {}", p.display()))?;
    Ok(Some((k, w)))
}

/// Replay `dir` and compare it row by row with the expected `replay.csv`, within `exp`'s
/// tolerances; the first difference that is not a deviation (a missing or extra row, a
/// malformed record, the frame count, the completeness) is the reason of a failure.
fn compare_one(
    dir: &Path,
    exp_csv: &Path,
    exp: &Expected,
    keep: Option<&Path>,
    name: String,
) -> anyhow::Result<Outcome> {
    let opts = ReplayOpts::from_args(&exp.replay_args)?;
    let header: Vec<&str> = CSV_HEADER.split(',').collect();
    let mut records = open_expected_csv(exp_csv, &header)?;
    let mut worst = (0.0f64, String::new());
    let mut reason: Option<String> = None;
    let (seq, cfg) = opts.prepare(dir)?;
    let mut kept = open_kept(keep, dir)?;
    let mut on_row = |r: &ReplayRow| -> Result<(), String> {
        let got = r.fields();
        if let Some((k, w)) = kept.as_mut() {
            w.write_fields(&got).map_err(|e| {
                format!(
                    "--keep: cannot write {}: {e}",
                    k.join("replay.csv").display()
                )
            })?;
        }
        match records.next() {
            Some(Ok(want)) => match compare(&got, &want, &header, exp) {
                Ok((d, col)) => {
                    if d > worst.0 || (d.is_infinite() && worst.1.is_empty()) {
                        worst = (d, format!("frame {}: {col}", r.frame));
                    }
                }
                Err(e) => {
                    reason.get_or_insert(format!("frame {}: {e}", r.frame));
                }
            },
            // A malformed record (e.g. a row with a missing cell) is a failure of this sequence.
            Some(Err(e)) => {
                reason.get_or_insert(format!("frame {}: {}: {e}", r.frame, exp_csv.display()));
            }
            None => {
                reason.get_or_insert(format!("more rows than expected ({})", exp.frames));
            }
        }
        Ok(())
    };
    let s = run_prepared(&seq, &cfg, &mut on_row)?;
    warn_incomplete_recording(&name, &s);
    let kept_csv = match kept {
        Some((k, w)) => {
            let p = k.join("replay.csv");
            w.finish()
                .and_then(|f| f.commit())
                .with_context(|| format!("--keep: cannot write {}", p.display()))?;
            let mut json = serde_json::to_value(&s)?;
            json["settings"] = super::replay::settings(&cfg);
            json["replay_args"] = serde_json::json!(exp.replay_args);
            vs3d::report::write_json(&k.join("replay.json"), &json)?;
            Some(p.display().to_string())
        }
        None => None,
    };
    let extra = records.count();
    if extra > 0 {
        reason.get_or_insert(format!("{extra} expected rows were not produced"));
    }
    if s.frames != exp.frames {
        reason.get_or_insert(format!(
            "{} frames replayed, {} expected",
            s.frames, exp.frames
        ));
    }
    if s.complete != exp.complete {
        reason.get_or_insert(format!(
            "complete = {}, expected {} ({})",
            s.complete,
            exp.complete,
            s.stop_reason.clone().unwrap_or_default()
        ));
    }
    if worst.0 > 1.0 {
        reason.get_or_insert(format!("deviation beyond tolerance at {}", worst.1));
    }
    Ok(Outcome {
        sequence: name,
        frames: s.frames,
        worst: worst.0,
        worst_at: worst.1,
        pass: reason.is_none(),
        reason,
        kept: kept_csv,
    })
}

impl Regress {
    pub fn run(self) -> anyhow::Result<i32> {
        let roots = if self.dirs.is_empty() {
            let root = PathBuf::from(DEFAULT_ROOT);
            if !root.is_dir() {
                let cwd = std::env::current_dir()
                    .map(|d| d.display().to_string())
                    .unwrap_or_else(|_| "the current directory".into());
                bail!(
                    "no {DEFAULT_ROOT}/ directory in {cwd}: without arguments regress replays the sequences below ./{DEFAULT_ROOT}/ (run it from the vs3d repository), or pass them: vs3d regress DIR [DIR ...] (sequence or bag directories, or directories to search)"
                );
            }
            vec![root]
        } else {
            self.dirs.clone()
        };
        let mut dirs = Vec::new();
        for r in &roots {
            // A sequence named explicitly (a sequence or bag directory, or a bag's .mcap file)
            // is regressed even without expected/ (it then fails with a hint to create it).
            if r.is_file() && vs3d::dataset::bag::is_bag(r) {
                dirs.push(r.clone());
                continue;
            }
            if !r.is_dir() {
                let what = if r.exists() {
                    "is not a directory (nor an MCAP bag file)"
                } else {
                    "does not exist"
                };
                let abs = std::path::absolute(r).unwrap_or_else(|_| r.clone());
                bail!(
                    "{} {what} (looked for {}): pass a sequence directory (with {}), a bag (a directory with {} or a .mcap file), or a directory to search",
                    r.display(),
                    abs.display(),
                    vs3d::dataset::MANIFEST,
                    vs3d::dataset::bag::METADATA
                );
            }
            if let Some(seq) = sequence_in(r)? {
                dirs.push(seq);
                continue;
            }
            let found = discover(r, self.update)?;
            if found.is_empty() {
                bail!(
                    "no sequence (a directory with {}, {} or TUM's rgb.txt and depth.txt, and expected/; or one .mcap file and expected/) under {}",
                    vs3d::dataset::MANIFEST,
                    vs3d::dataset::bag::METADATA,
                    r.display()
                );
            }
            dirs.extend(found);
        }
        if dirs.is_empty() {
            bail!("no sequences to regress");
        }
        let mut outcomes = Vec::new();
        for d in &dirs {
            let o = match run_one(d, self.update, self.keep.as_deref()) {
                Ok(o) => o,
                Err(e) => Outcome {
                    sequence: d.display().to_string(),
                    frames: 0,
                    worst: f64::INFINITY,
                    worst_at: String::new(),
                    pass: false,
                    reason: Some(format!("{e:#}")),
                    kept: None,
                },
            };
            outcomes.push(o);
        }
        if self.json {
            outln!("{}", serde_json::to_string_pretty(&outcomes)?);
        } else {
            outln!(
                "{:<52} {:>6}  {:>12}  verdict",
                "sequence",
                "frames",
                "worst |Δ|/tol"
            );
            for o in &outcomes {
                let verdict = if self.update {
                    "UPDATED".to_string()
                } else if o.pass {
                    "PASS".to_string()
                } else {
                    format!("FAIL: {}", o.reason.as_deref().unwrap_or(""))
                };
                outln!(
                    "{:<52} {:>6}  {:>12.3}  {verdict}",
                    o.sequence,
                    o.frames,
                    o.worst
                );
                if !o.worst_at.is_empty() && !self.update && o.worst > 0.0 {
                    outln!(
                        "{:<52} {:>6}  {:>12}  (worst at {})",
                        "",
                        "",
                        "",
                        o.worst_at
                    );
                }
                if let Some(k) = &o.kept {
                    outln!("{:<52} {:>6}  {:>12}  (kept: {k})", "", "", "");
                }
            }
            if !self.update {
                let passed = outcomes.iter().filter(|o| o.pass).count();
                outln!(
                    "regress: {} passed, {} failed",
                    passed,
                    outcomes.len() - passed
                );
            }
        }
        Ok(if outcomes.iter().all(|o| o.pass) {
            0
        } else {
            1
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(cells: &[&str]) -> csv::StringRecord {
        csv::StringRecord::from(cells.to_vec())
    }
    fn got(cells: &[&str]) -> Vec<String> {
        cells.iter().map(|c| c.to_string()).collect()
    }

    #[test]
    fn nan_empty_and_missing_cells_fail() {
        let exp = Expected::defaults(Vec::new());
        let h = ["frame", "error_norm", "gt_rot_err_deg"];
        let ok = compare(&got(&["1", "0.5", ""]), &rec(&["1", "0.5", ""]), &h, &exp);
        assert_eq!(ok.unwrap().0, 0.0, "empty in both is equal");
        let near = compare(
            &got(&["1", "0.5000001", ""]),
            &rec(&["1", "0.5", ""]),
            &h,
            &exp,
        );
        assert!(near.unwrap().0 <= 1.0);
        for (g, w) in [
            (&["1", "NaN", ""][..], &["1", "0.5", ""][..]),
            (&["1", "0.5", ""], &["1", "NaN", ""]),
            (&["1", "NaN", ""], &["1", "NaN", ""]),
            (&["1", "inf", ""], &["1", "inf", ""]),
            (&["1", "", ""], &["1", "0.5", ""]),
            (&["1", "0.5", ""], &["1", "", ""]),
            (&["1", "0.5", "1.0"], &["1", "0.5", ""]),
            (&["1", "0.5", ""], &["1", "0.5"]),
            (&["1", "0.5"], &["1", "0.5", ""]),
            (&["1", "x", ""], &["1", "0.5", ""]),
        ] {
            assert!(
                compare(&got(g), &rec(w), &h, &exp).is_err(),
                "{g:?} vs {w:?} must fail"
            );
        }
    }

    /// Issue #20: a failing row said only `n_features (215 vs 217)`.
    #[test]
    fn a_deviation_names_the_replayed_and_the_expected_value() {
        let exp = Expected::defaults(Vec::new());
        let (d, at) = compare(&got(&["215"]), &rec(&["217"]), &["n_features"], &exp).unwrap();
        assert!(d.is_infinite(), "tolerance 0: any difference fails");
        assert_eq!(at, "n_features: replayed 215, expected 217 (tolerance 0)");
    }

    #[test]
    fn kept_replays_mirror_the_sequence_path() {
        let k = Path::new("/k");
        assert_eq!(
            keep_dir(k, Path::new("datasets/sequences/a")),
            Path::new("/k/datasets/sequences/a")
        );
        assert_eq!(keep_dir(k, Path::new("/tmp/x/a")), Path::new("/k/tmp/x/a"));
        assert_eq!(
            keep_dir(k, Path::new("../b/./take.mcap")),
            Path::new("/k/_parent/b/take.mcap")
        );
    }

    #[test]
    fn bad_tolerances_are_errors() {
        let mut exp = Expected::defaults(Vec::new());
        assert!(check_tolerances(&exp, Path::new("e.json")).is_ok());
        exp.tolerances.insert("t".into(), -1.0);
        assert!(check_tolerances(&exp, Path::new("e.json")).is_err());
        let mut exp = Expected::defaults(Vec::new());
        exp.default_tolerance = f64::NAN;
        assert!(check_tolerances(&exp, Path::new("e.json")).is_err());
    }

    /// Regression (issue #20): a tolerance for a column replay.csv does not have (a typo) was
    /// ignored, so the column silently used the default tolerance.
    #[test]
    fn unknown_tolerance_column_is_an_error() {
        let mut exp = Expected::defaults(Vec::new());
        exp.tolerances.insert("rigid_angel_deg".into(), 1.0);
        let e = check_tolerances(&exp, Path::new("e.json"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            format!(
                "e.json: tolerances: unknown column 'rigid_angel_deg'; the columns of replay.csv are {}",
                CSV_HEADER.replace(',', ", ")
            )
        );
        assert!(e.contains("rigid_angle_deg, rigid_axis_x"), "{e}");
        // Every default column is a real one.
        assert!(check_tolerances(&Expected::defaults(Vec::new()), Path::new("e.json")).is_ok());
    }

    #[test]
    fn discovers_sequences_recursively() {
        let d = tempfile::tempdir().unwrap();
        let mk = |rel: &str, expected: bool| {
            let p = d.path().join(rel);
            std::fs::create_dir_all(&p).unwrap();
            std::fs::write(p.join(vs3d::dataset::MANIFEST), "{}").unwrap();
            if expected {
                std::fs::create_dir_all(p.join("expected")).unwrap();
            }
            p
        };
        let a = mk("a", true);
        let c = mk("b/c", true);
        let deep = mk("b/x/y/z", true);
        let new = mk("n", false);
        // Nothing inside a sequence is another sequence; hidden folders are skipped.
        mk("a/rgb/inner", true);
        mk(".hidden/s", true);
        std::fs::create_dir_all(d.path().join("empty/dir")).unwrap();
        assert_eq!(
            discover(d.path(), false).unwrap(),
            vec![a.clone(), c.clone(), deep.clone()]
        );
        assert_eq!(
            discover(d.path(), true).unwrap(),
            vec![a.clone(), c, deep, new]
        );
        assert_eq!(discover(&a, false).unwrap(), vec![a]);
    }
}
