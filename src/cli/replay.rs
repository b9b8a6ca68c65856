//! `vs3d replay`: offline, open-loop replay of a recorded sequence.

use super::args::*;
use super::common::{progress, Detector, ReacquireArgs};
use anyhow::{bail, Context};
use clap::{Args, Parser};
use std::path::{Path, PathBuf};
use vs3d::control::Saturation;
use vs3d::dataset::bag::BagTopics;
use vs3d::dataset::replay::{replay, Decimator, ReplayConfig, ReplayRow, ReplaySummary};
use vs3d::dataset::{Sequence, SequenceFormat};
use vs3d::frontend::ransac::RIGID_INLIER_M;
use vs3d::frontend::tracker::TrackingConfig;
use vs3d::numfmt::Num;
use vs3d::vision::{KltParams, DEFAULT_MAX_FEATURES, DEFAULT_RATIO};

/// Replay a recorded sequence offline (open loop) into replay.csv, replay.json and a plot.
///
/// Matches the target (the manifest's, or frame K) to the first frame, tracks through every
/// frame, and writes `OUT/replay.csv` (one row per frame, columns below: error norms, the rigid fit `s ≈ R s* + p` of the tracked features to the target's,
/// the twist of the law (9), and the ground-truth errors of the fit when poses are known),
/// `OUT/replay.json` and `OUT/error_twist.png`. The sequence and the settings are checked before
/// anything in OUT is touched. The CSV is streamed to a temporary file and appears as
/// `replay.csv` only when every frame was replayed; otherwise the rows replayed are kept as
/// `replay.csv.partial`, the summary says `"complete": false` and the exit code is 3 (1 for
/// errors before the first frame, which leave OUT's files as they were). A recording marked
/// incomplete (`"complete": false` in its sequence.json: the recorded run stopped early, e.g.
/// `live servo --record` of a run that failed) replays the same way: a warning,
/// `"recording_complete": false` and `"complete": false` in replay.json, `replay.csv.partial`
/// and exit 3, even when every recorded frame was replayed.
///
/// A rosbag2 bag (MCAP storage: its directory with `metadata.yaml`, or one `.mcap` file) is
/// read like a sequence: frame K is the K-th colour/depth pair (paired by exact header stamp,
/// from 0), `t` its stamp minus the first pair's, the intrinsics those of the camera info; it
/// has no target (default: the last pair) and no poses. Topics: see `--bag-prefix`.
///
/// A TUM RGB-D sequence is read as TUM's tools read it: frame K is the K-th image of `rgb.txt`
/// (from 0) paired with a depth image of `depth.txt` as `associate.py` pairs them (nearest
/// stamps within 0.02 s, greedily, each image once; a colour image left without depth is a
/// dropped frame), `t` its stamp minus the first frame's, depth = PNG value / depth_factor,
/// ground truth from `groundtruth.txt` interpolated to the colour stamps (none outside its
/// span); no target (default: the last frame).
///
/// The front end re-acquires (matches the current image to the target again) when the tracked
/// set thins out, and holds when fewer than 3 usable features remain: that frame's row has
/// state `holding`, no error and a zero twist, and replay goes on to the next frame. A first
/// frame that does not match is held the same way. A replay in which no frame ever matched the
/// target (every row holding) is not a success: exit code 4 (its outputs are written).
///
/// Exit codes: 0 every frame replayed and tracked; 1 an error before the first frame (OUT's
/// files left as they were); 3 incomplete (a frame failed, or the recording is incomplete);
/// 4 complete but never matched.
///
/// Columns: frame,t,n_features,error_norm,e_I_norm,e_N_norm,rigid_angle_deg,rigid_axis_x,
/// rigid_axis_y,rigid_axis_z,rigid_px,rigid_py,rigid_pz,rigid_rms,vx,vy,vz,wx,wy,wz,
/// gt_rot_err_deg,gt_trans_err_m,dropped_before,state,features_added (metres, degrees for
/// angles, m/s and rad/s for the twist; empty where undefined, e.g. no ground truth, or no
/// features while holding). `dropped_before` is the number of frames missing in the recording
/// between the previous row's frame and this one (0 on the first row); `state` is `tracking`,
/// `holding` or `reacquired` (features added on this frame), `features_added` their number.
#[derive(Debug, Args)]
pub struct Replay {
    /// The sequence: a directory (vs3d `sequence.json`, ViSP `mbt-depth/castel` /
    /// `Castle-simu`, or TUM RGB-D: `rgb.txt`, `depth.txt`, optional `groundtruth.txt` and
    /// `camera.yaml` with fx, fy, cx, cy, width, height[, depth_factor (default 5000)]), or a
    /// rosbag2 bag with MCAP storage (its directory with `metadata.yaml`, or a single `.mcap`
    /// file; topics below).
    dir: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Skip the plot.
    #[arg(long)]
    no_plots: bool,
    #[command(flatten)]
    opts: ReplayOpts,
}

/// Replay settings shared with `regress`.
#[derive(Debug, Clone, Args)]
pub struct ReplayOpts {
    /// Use frame K (its manifest index; in a bag, colour/depth pair K counted from 0) as the
    /// target. Default: the manifest's target; for sequences without one (ViSP's, bags), the
    /// last frame.
    #[arg(long, help_heading = "Sequence")]
    pub target_frame: Option<u64>,
    /// Replay only the frames with index ≤ K (a sub-sequence; `complete` then refers to it).
    #[arg(long, help_heading = "Sequence")]
    pub last_frame: Option<u64>,
    /// Input format (default: detected).
    #[arg(long, value_enum, help_heading = "Sequence")]
    pub format: Option<SequenceFormat>,
    /// Bag topics: realsense2_camera's prefix (namespace and node). The topics read are
    /// PREFIX/color/image_raw (sensor_msgs/msg/Image: rgb8, bgr8 or mono8),
    /// PREFIX/aligned_depth_to_color/image_raw (sensor_msgs/msg/Image: 16UC1 mm or 32FC1 m) and
    /// PREFIX/color/camera_info (sensor_msgs/msg/CameraInfo, zero distortion).
    #[arg(long, default_value = vs3d::dataset::bag::DEFAULT_PREFIX, value_name = "PREFIX", help_heading = "Sequence")]
    pub bag_prefix: String,
    /// Bag colour topic, replacing PREFIX/color/image_raw (a relative name is under PREFIX, as in ROS 2).
    #[arg(
        id = "bag_colour_topic",
        long = "colour-topic",
        value_name = "TOPIC",
        help_heading = "Sequence"
    )]
    pub colour_topic: Option<String>,
    /// Bag depth topic (registered to colour), replacing PREFIX/aligned_depth_to_color/image_raw (relative: under PREFIX).
    #[arg(
        id = "bag_depth_topic",
        long = "depth-topic",
        value_name = "TOPIC",
        help_heading = "Sequence"
    )]
    pub depth_topic: Option<String>,
    /// Bag camera info topic of the colour camera, replacing PREFIX/color/camera_info (relative: under PREFIX).
    #[arg(
        id = "bag_info_topic",
        long = "info-topic",
        value_name = "TOPIC",
        help_heading = "Sequence"
    )]
    pub info_topic: Option<String>,
    /// Gain λ of the law (default: the recording's, else 0.2).
    #[arg(long, value_parser = parse_positive, help_heading = "Law")]
    pub lambda: Option<f64>,
    /// The interaction matrix: current L(s) (the paper's), desired L(s*) or mean (default: the
    /// recording's, else current).
    #[arg(long, value_enum, help_heading = "Law")]
    pub interaction: Option<InteractionArg>,
    /// ViSP's adaptive gain L0,LINF,SLOPE0 (e.g. 4,0.4,30) instead of --lambda (default: the
    /// recording's, else a constant gain).
    #[arg(long, value_name = "L0,LINF,SLOPE0", value_parser = parse_adaptive_gain, conflicts_with = "lambda", help_heading = "Law")]
    pub adaptive_gain: Option<vs3d::control::AdaptiveGain>,
    /// Keypoint detector/extractor (default: the recording's, else sift+orb).
    #[arg(long, value_enum, help_heading = "Front end")]
    pub detector: Option<Detector>,
    /// Lowe ratio of the matcher, in ]0, 1] (default: the recording's, else 0.85).
    #[arg(long, value_parser = parse_positive, help_heading = "Front end")]
    pub ratio: Option<f64>,
    /// Keypoints kept per image, 1 to 100000 (default: the recording's, else 500).
    #[arg(long, value_parser = parse_max_keypoints, help_heading = "Front end")]
    pub max_keypoints: Option<u32>,
    /// RANSAC inlier threshold on the matched 3D pairs, mm (default: the recording's, else 5).
    #[arg(long, value_parser = parse_positive, help_heading = "Front end")]
    pub ransac_mm: Option<f64>,
    /// Per-frame rigid-consistency threshold, mm; 0 disables it (default: the recording's,
    /// else 5).
    #[arg(long, value_parser = parse_non_negative, help_heading = "Front end")]
    pub consistency_mm: Option<f64>,
    /// KLT forward–backward gate, px; 0 disables it (default: the recording's, else 1).
    #[arg(long, value_parser = parse_non_negative, help_heading = "Front end")]
    pub fb_gate: Option<f64>,
    /// KLT window size, px (default: the recording's, else 15).
    #[arg(long, help_heading = "Front end")]
    pub klt_window: Option<i32>,
    /// KLT pyramid levels (default: the recording's, else 3).
    #[arg(long, help_heading = "Front end")]
    pub klt_levels: Option<i32>,
    /// Border (px) inside which a feature counts as lost (default: the recording's, else 8).
    #[arg(long, value_parser = parse_non_negative, help_heading = "Front end")]
    pub border: Option<f64>,
    #[command(flatten)]
    pub reacquire: ReacquireArgs,
    /// Re-align each KLT track against its reference window every N frames (round robin by
    /// id); 1 = every frame.
    #[arg(long, default_value = "1", value_parser = clap::value_parser!(u64).range(1..), help_heading = "Front end")]
    pub anchor_every: u64,
}

#[derive(Parser)]
struct OptsOnly {
    #[command(flatten)]
    opts: ReplayOpts,
}

impl ReplayOpts {
    /// Parse replay options from an argument list (as stored in `expected.json`).
    pub fn from_args(args: &[String]) -> anyhow::Result<Self> {
        let argv = std::iter::once("replay".to_string()).chain(args.iter().cloned());
        Ok(OptsOnly::try_parse_from(argv)
            .map_err(|e| anyhow::anyhow!("replay arguments {args:?}: {e}"))?
            .opts)
    }

    /// The bag topics: the prefix's, each replaced by its own flag when given (ROS 2's rule,
    /// [`vs3d::ros::names`]: a relative name is under the prefix, an absolute one as it is).
    pub fn bag_topics(&self) -> BagTopics {
        BagTopics::with(
            &self.bag_prefix,
            self.colour_topic.as_deref(),
            self.depth_topic.as_deref(),
            self.info_topic.as_deref(),
        )
    }

    /// Open the sequence and build the replay configuration.
    pub fn prepare(&self, dir: &Path) -> anyhow::Result<(Sequence, ReplayConfig)> {
        let mut seq = Sequence::open_with(dir, self.format, &self.bag_topics())?;
        if let Some(last) = self.last_frame {
            seq.frames.retain(|f| f.index <= last);
            if seq.frames.is_empty() {
                bail!("--last-frame {last}: no frame has an index ≤ {last}");
            }
        }
        let rec = RecordingSettings {
            settings: seq.recording.as_ref(),
            file: seq.root.join(vs3d::dataset::MANIFEST),
        };
        let lambda = match self.lambda {
            Some(l) => l,
            None => rec.number("lambda", Range::Positive)?.unwrap_or(0.2),
        };
        let interaction = match self.interaction {
            Some(i) => i,
            None => match rec.get("interaction") {
                Some(v) => {
                    let name = v.as_str().with_context(|| {
                        format!(
                            "{}: recording setting 'interaction' must be a string, got {v}",
                            rec.file.display()
                        )
                    })?;
                    <InteractionArg as clap::ValueEnum>::from_str(name, true).map_err(|e| {
                        anyhow::anyhow!(
                            "{}: recording.interaction '{name}': {e}",
                            rec.file.display()
                        )
                    })?
                }
                None => InteractionArg::Current,
            },
        };
        // An explicit --lambda replaces the recording's adaptive gain too.
        let adaptive = match (self.adaptive_gain, self.lambda) {
            (Some(g), _) => Some(g),
            (None, Some(_)) => None,
            (None, None) => match rec.get("adaptive_gain") {
                Some(v) => {
                    let a: Option<[f64; 3]> = serde_json::from_value(v.clone()).ok();
                    let a = a.with_context(|| {
                        format!(
                            "{}: recording setting 'adaptive_gain' must be [λ0, λ∞, λ'0], got {v}",
                            rec.file.display()
                        )
                    })?;
                    Some(
                        vs3d::control::AdaptiveGain::new(a[0], a[1], a[2]).map_err(|e| {
                            anyhow::anyhow!("{}: recording.adaptive_gain: {e}", rec.file.display())
                        })?,
                    )
                }
                None => None,
            },
        };
        let law = law_from(interaction, lambda, adaptive)?;
        let saturation = Saturation::new(
            rec.number("max_linear", Range::Positive)?.unwrap_or(1.0),
            rec.number("max_angular_deg", Range::Positive)?
                .unwrap_or(90.0)
                .to_radians(),
        )?;
        // Settings not given on the command line default to the recording's (so a replay of a
        // `vs3d record` sequence runs the front end the loop ran), else to `simulate`'s.
        let detector = match self.detector {
            Some(d) => d,
            None => match rec.get("detector") {
                Some(v) => {
                    let name = v.as_str().with_context(|| {
                        format!(
                            "{}: recording setting 'detector' must be a string, got {v}",
                            rec.file.display()
                        )
                    })?;
                    <Detector as clap::ValueEnum>::from_str(name, true).map_err(|e| {
                        anyhow::anyhow!("{}: recording.detector '{name}': {e}", rec.file.display())
                    })?
                }
                None => Detector::SiftOrb,
            },
        };
        let mut matcher = detector.matcher();
        matcher.ratio = match self.ratio {
            Some(r) => r,
            None => rec
                .number("ratio", Range::UnitRatio)?
                .unwrap_or(DEFAULT_RATIO),
        };
        if matcher.ratio > 1.0 {
            bail!("--ratio must be in ]0, 1], got {}", Num(matcher.ratio));
        }
        matcher.max_features = match self.max_keypoints {
            Some(m) => m,
            None => rec
                .integer::<u32>("max_keypoints", 1..=i64::from(MAX_KEYPOINTS))?
                .unwrap_or(DEFAULT_MAX_FEATURES),
        };
        let window_size = match self.klt_window {
            Some(w) => w,
            None => rec
                .integer::<i32>("klt_window", 1..=i64::from(i32::MAX))?
                .unwrap_or(15),
        };
        let pyramid_levels = match self.klt_levels {
            Some(l) => l,
            None => rec
                .integer::<i32>("klt_levels", 0..=i64::from(i32::MAX))?
                .unwrap_or(3),
        };
        let klt = KltParams {
            window_size,
            pyramid_levels,
            ..KltParams::default()
        };
        klt.validate()?;
        let fb_gate = match self.fb_gate {
            Some(g) => g,
            None => rec.number("fb_gate", Range::NonNegative)?.unwrap_or(1.0),
        };
        let ransac_mm = match self.ransac_mm {
            Some(r) => r,
            None => rec
                .number("ransac_mm", Range::Positive)?
                .unwrap_or(RIGID_INLIER_M * 1e3),
        };
        let consistency_mm = match self.consistency_mm {
            Some(c) => c,
            None => rec
                .number("consistency_mm", Range::NonNegative)?
                .unwrap_or(5.0),
        };
        let border_px = match self.border {
            Some(b) => b,
            None => rec.number("border", Range::NonNegative)?.unwrap_or(8.0),
        };
        let tracking = TrackingConfig {
            klt,
            fb_gate_px: (fb_gate > 0.0).then_some(fb_gate),
            ransac_threshold: ransac_mm * 1e-3,
            consistency: (consistency_mm > 0.0).then_some(consistency_mm * 1e-3),
            border_px,
            reacquire: self.reacquire.config()?,
            anchor_every: self.anchor_every,
        };
        let target_frame = match (self.target_frame, &seq.target) {
            (Some(k), _) => Some(k),
            (None, Some(_)) => None,
            (None, None) => seq.frames.last().map(|f| f.index),
        };
        Ok((
            seq,
            ReplayConfig {
                tracking,
                matcher,
                law,
                saturation,
                target_frame,
            },
        ))
    }
}

/// Did the start fail because the first image showed nothing to match (no texture, a covered
/// lens, too dark; [`vs3d::frontend::BLIND_START`]) rather than matching too little?
pub(super) fn blind_start(initial_match_error: Option<&str>) -> bool {
    initial_match_error.is_some_and(|e| e.starts_with(vs3d::frontend::BLIND_START))
}

/// The range a numeric recording setting must be in.
#[derive(Debug, Clone, Copy)]
enum Range {
    /// Finite and > 0.
    Positive,
    /// Finite and ≥ 0.
    NonNegative,
    /// In ]0, 1].
    UnitRatio,
}

/// The `recording` object of a sequence's manifest: each value read is checked (type and
/// range) with an error naming the manifest and the key; an absent or `null` key is `None` (the
/// default applies).
struct RecordingSettings<'a> {
    settings: Option<&'a serde_json::Value>,
    /// The manifest the settings come from (named in the errors).
    file: PathBuf,
}

impl RecordingSettings<'_> {
    fn get(&self, key: &str) -> Option<&serde_json::Value> {
        self.settings
            .and_then(|r| r.get(key))
            .filter(|v| !v.is_null())
    }

    fn number(&self, key: &str, range: Range) -> anyhow::Result<Option<f64>> {
        let Some(v) = self.get(key) else {
            return Ok(None);
        };
        let file = self.file.display();
        let x = v.as_f64().with_context(|| {
            format!("{file}: recording setting '{key}' must be a number, got {v}")
        })?;
        let (ok, what) = match range {
            Range::Positive => (x.is_finite() && x > 0.0, "finite and > 0"),
            Range::NonNegative => (x.is_finite() && x >= 0.0, "finite and ≥ 0"),
            Range::UnitRatio => (x > 0.0 && x <= 1.0, "in ]0, 1]"),
        };
        if !ok {
            bail!(
                "{file}: recording setting '{key}' must be {what}, got {}",
                Num(x)
            );
        }
        Ok(Some(x))
    }

    /// A whole number in `range` that fits `T` (no float is truncated: 2.5 or 1e30 is an error).
    fn integer<T: TryFrom<i64> + std::fmt::Display>(
        &self,
        key: &str,
        range: std::ops::RangeInclusive<i64>,
    ) -> anyhow::Result<Option<T>> {
        let Some(v) = self.get(key) else {
            return Ok(None);
        };
        let bad = || {
            anyhow::anyhow!(
                "{}: recording setting '{key}' must be a whole number from {} to {}, got {v}",
                self.file.display(),
                range.start(),
                range.end()
            )
        };
        let i = v.as_i64().ok_or_else(bad)?;
        if !range.contains(&i) {
            return Err(bad());
        }
        T::try_from(i).map(Some).map_err(|_| bad())
    }
}

/// Replay `dir` with `opts`, streaming every row to `on_row`; returns the summary.
pub(super) fn run_streaming(
    dir: &Path,
    opts: &ReplayOpts,
    on_row: &mut dyn FnMut(&ReplayRow) -> Result<(), String>,
) -> anyhow::Result<ReplaySummary> {
    let (seq, cfg) = opts.prepare(dir)?;
    run_prepared(&seq, &cfg, on_row)
}

/// As [`run_streaming`], on an opened sequence.
pub(super) fn run_prepared(
    seq: &Sequence,
    cfg: &ReplayConfig,
    on_row: &mut dyn FnMut(&ReplayRow) -> Result<(), String>,
) -> anyhow::Result<ReplaySummary> {
    let pb = progress(seq.frames.len() as u64, "frames");
    let mut n = 0u64;
    let mut sink = |r: &ReplayRow| {
        n += 1;
        pb.set_position(n);
        on_row(r)
    };
    let res = replay(seq, cfg, &mut sink);
    pb.finish_and_clear();
    Ok(res?)
}

/// The front-end and law settings a replay used, for `replay.json`.
pub(super) fn settings(cfg: &ReplayConfig) -> serde_json::Value {
    let t = &cfg.tracking;
    serde_json::json!({
        "detector": cfg.matcher.detector, "extractor": cfg.matcher.extractor, "ratio": cfg.matcher.ratio,
        "max_keypoints": cfg.matcher.max_features, "klt_window": t.klt.window_size, "klt_levels": t.klt.pyramid_levels,
        "fb_gate_px": t.fb_gate_px, "ransac_threshold_m": t.ransac_threshold, "consistency_m": t.consistency,
        "border_px": t.border_px, "lambda": cfg.law.gain.max(), "law": cfg.law, "target_frame": cfg.target_frame,
        "max_linear": cfg.saturation.max_linear, "max_angular": cfg.saturation.max_angular,
    })
}

impl Replay {
    pub fn run(self) -> anyhow::Result<i32> {
        // Open the sequence and check every setting before touching anything in --out.
        let (seq, cfg) = self.opts.prepare(&self.dir)?;
        // The target is the last frame because the sequence has none (ViSP's, bags): say so
        // (deleting that frame moves the target).
        let default_target = self.opts.target_frame.is_none() && seq.target.is_none();
        if let Some(r) = &seq.incomplete {
            errln!("warning: {} is an incomplete recording (the recorded run stopped early: {r}); its replay is incomplete too (complete: false, replay.csv.partial, exit 3)", self.dir.display());
        }
        ensure_dir(&self.out)?;
        let csv = self.out.join("replay.csv");
        let partial = self.out.join("replay.csv.partial");
        let mut w = vs3d::dataset::replay::RowCsv::create(&csv, &[])
            .with_context(|| format!("cannot create {}", csv.display()))?;
        let mut plot = Decimator::new(4000);
        let mut on_row = |r: &ReplayRow| -> Result<(), String> {
            plot.push(r.sample());
            w.write_row(r, &[])
                .map_err(|e| format!("cannot write {}: {e}", csv.display()))
        };
        // An error before the first row drops the temporary: an existing replay.csv stays.
        let summary = run_prepared(&seq, &cfg, &mut on_row)?;
        let file = w
            .finish()
            .with_context(|| format!("cannot write {}", csv.display()))?;
        let mut json = serde_json::to_value(&summary)?;
        json["settings"] = settings(&cfg);
        json["target_is_default_last_frame"] = default_target.into();
        // Complete: replay.csv (and no stale partial). Incomplete: the rows replayed go to
        // replay.csv.partial and an older replay.csv is removed, so replay.csv is never from
        // another run than replay.json.
        let (keep, stale) = if summary.complete {
            file.commit()
        } else {
            file.commit_as(&partial)
        }
        .map(|()| {
            if summary.complete {
                (&csv, &partial)
            } else {
                (&partial, &csv)
            }
        })
        .with_context(|| format!("cannot write {}", csv.display()))?;
        match std::fs::remove_file(stale) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => bail!("cannot remove the old {}: {e}", stale.display()),
        }
        json["csv"] = keep.display().to_string().into();
        if !self.no_plots && !plot.kept.is_empty() {
            let title = format!(
                "replay of {} (target: {})",
                self.dir.display(),
                summary.target
            );
            vs3d::report::plots::error_and_twist(
                &self.out.join("error_twist.png"),
                &plot.kept,
                &title,
            )?;
        }
        vs3d::report::write_json(&self.out.join("replay.json"), &json)?;
        if self.json {
            outln!("{}", serde_json::to_string_pretty(&json)?);
        } else {
            for line in summary_lines(&summary, default_target) {
                outln!("{line}");
            }
        }
        if !summary.complete {
            errln!(
                "error: replay INCOMPLETE after {} of {} frames: {}; partial output {}",
                summary.frames,
                summary.frames_total,
                summary.stop_reason.as_deref().unwrap_or("?"),
                partial.display()
            );
            return Ok(3);
        }
        if summary.first_tracked_frame.is_none() {
            let hint = if blind_start(summary.initial_match_error.as_deref()) {
                "the first frame showed nothing to match: check the recording's images and the camera that took them"
            } else {
                "check --target-frame, the target view and the detector settings"
            };
            errln!(
                "error: replay NEVER MATCHED the target: all {} frames held with a zero twist ({} re-acquisition attempts); the outputs in {} describe no tracking ({hint})",
                summary.frames,
                summary.reacquisition.attempts,
                self.out.display()
            );
            return Ok(4);
        }
        Ok(0)
    }
}

/// The text summary, one line per item; every line says only what happened (no "0 matches"
/// beside the match error that says how many there were, no residual of fits that never were).
/// `default_target`: the target is the last frame because the sequence has none.
fn summary_lines(s: &ReplaySummary, default_target: bool) -> Vec<String> {
    let mut l = Vec::new();
    let m = &s.matching;
    let format = serde_json::to_value(s.format)
        .ok()
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_default();
    let target = if default_target {
        format!(
            "{}, the last frame: the sequence has no target view (--target-frame K picks another)",
            s.target
        )
    } else {
        s.target.clone()
    };
    l.push(format!(
        "sequence:         {} ({format}, target: {target})",
        s.sequence
    ));
    match &s.initial_match_error {
        None => l.push(format!("matching:         {} reference keypoints, {} matches, {} with depth, {} RANSAC inliers (RMS {:.2} mm)", m.reference_keypoints, m.matches, m.with_depth, m.inliers, m.rms_residual * 1e3)),
        Some(e) => l.push(format!("matching:         the first frame did not match the target ({} reference keypoints): {}", m.reference_keypoints, e.strip_prefix("matching: ").unwrap_or(e))),
    }
    l.push(format!(
        "frames:           {} of {} replayed ({} dropped in the recording), complete: {}",
        s.frames, s.frames_total, s.dropped_frames, s.complete
    ));
    if let Some(r) = &s.recording_stop_reason {
        l.push(format!(
            "recording:        INCOMPLETE: the recorded run stopped early ({r})"
        ));
    }
    let r = &s.reacquisition;
    match (&s.initial_match_error, s.first_tracked_frame) {
        (_, None) => l.push(format!(
            "NEVER MATCHED:    no frame matched the target: every frame held with a zero twist ({} re-acquisition attempts, none succeeded)",
            r.attempts
        )),
        (Some(_), Some(k)) => l.push(format!(
            "first frame:      held (zero twist) until frame {k}, where a re-acquisition matched"
        )),
        (None, Some(_)) => {}
    }
    if s.tracked_frames > 0 {
        l.push(format!("features:         min {}, median {} over {} tracked frames; dropped: {} lost, {} left the image, {} invalid depth, {} inconsistent", s.min_features, s.median_features, s.tracked_frames, s.drops.lost, s.drops.outside, s.drops.depth, s.drops.inconsistent));
    }
    l.push(format!(
        "re-acquisition:   {} attempts, {} of them added features ({} added in all); held on {} frames ({:.2} s, zero twist)",
        r.attempts, r.successes, r.added, s.holding_frames, s.holding_time_s
    ));
    match (s.mean_rigid_rms_m, s.worst_rigid_rms_m) {
        (Some(mean), Some(worst)) => l.push(format!(
            "rigid residual:   mean {:.3} mm, worst {:.3} mm (frame {}) over {} fits",
            mean * 1e3,
            worst * 1e3,
            s.worst_rigid_rms_frame
                .map(|f| f.to_string())
                .unwrap_or_else(|| "-".into()),
            s.rigid_fits
        )),
        _ => l.push("rigid residual:   none (no frame had a rigid fit)".into()),
    }
    if let Some(g) = &s.ground_truth {
        l.push(format!("vs ground truth:  rotation max {:.3}° (mean {:.3}°), translation max {:.2} mm (mean {:.2} mm) over {} frames", g.max_rot_err_deg, g.mean_rot_err_deg, g.max_trans_err_m * 1e3, g.mean_trans_err_m * 1e3, g.frames));
    }
    if let Some(b) = &s.bag {
        l.push(format!(
            "bag:              {} colour ({}) and {} depth ({}) messages, {} pairs; skipped unpaired: {} colour, {} depth",
            b.colour_messages, b.colour_encoding, b.depth_messages, b.depth_encoding, b.pairs, b.unpaired_colour, b.unpaired_depth
        ));
    }
    if let Some(r) = &s.stop_reason {
        l.push(format!("STOPPED:          {r}"));
    }
    l
}
