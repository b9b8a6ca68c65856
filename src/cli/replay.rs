//! `vs3d replay`: offline, open-loop replay of a recorded sequence.

use super::args::*;
use super::simulate_vision::Detector;
use anyhow::Context;
use clap::{Args, Parser};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use vs3d::control::Saturation;
use vs3d::dataset::replay::{replay, Decimator, ReplayConfig, ReplayRow, ReplaySummary, CSV_HEADER};
use vs3d::dataset::{Sequence, SequenceFormat};
use vs3d::pipeline::ransac::RIGID_INLIER_M;
use vs3d::sim::tracking::TrackingConfig;
use vs3d::vision::{KltParams, MatcherConfig};

/// Replay a recorded sequence offline (open loop): match the target (the manifest's, or frame
/// K) to the first frame, track through every frame, and write `OUT/replay.csv` (one row per
/// frame: error norms, the rigid fit `s ≈ R s* + p` of the tracked features to the target's,
/// the twist of the law (9), and the ground-truth errors of the fit when poses are known),
/// `OUT/replay.json` and `OUT/error_twist.png`. The CSV is streamed to `replay.csv.partial`
/// and renamed only when every frame was replayed; otherwise the summary says
/// `"complete": false` and the exit code is 3.
#[derive(Debug, Args)]
pub struct Replay {
    /// The sequence directory (vs3d `sequence.json`, or ViSP `mbt-depth/castel` / `Castle-simu`).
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
    /// Use frame K (its manifest index) as the target. Default: the manifest's target; for
    /// sequences without one (ViSP's), the last frame.
    #[arg(long)]
    pub target_frame: Option<u64>,
    /// Input format (default: detected).
    #[arg(long, value_enum)]
    pub format: Option<SequenceFormat>,
    /// Gain λ of the law (default: the recording's, else 0.2).
    #[arg(long, value_parser = parse_positive)]
    pub lambda: Option<f64>,
    /// Keypoint detector/extractor.
    #[arg(long, value_enum, default_value_t = Detector::Sift)]
    pub detector: Detector,
    /// Keypoints kept per image.
    #[arg(long, default_value = "500")]
    pub max_keypoints: u32,
    /// RANSAC inlier threshold on the matched 3D pairs (mm).
    #[arg(long, default_value_t = RIGID_INLIER_M * 1e3, value_parser = parse_positive)]
    pub ransac_mm: f64,
    /// Per-frame rigid-consistency threshold (mm); 0 disables it.
    #[arg(long, default_value = "5", value_parser = parse_non_negative)]
    pub consistency_mm: f64,
    /// KLT forward–backward gate (px); 0 disables it.
    #[arg(long, default_value = "1.0", value_parser = parse_non_negative)]
    pub fb_gate: f64,
    /// KLT window size (px).
    #[arg(long, default_value = "15")]
    pub klt_window: i32,
    /// KLT pyramid levels.
    #[arg(long, default_value = "3")]
    pub klt_levels: i32,
    /// Border (px) inside which a feature counts as lost.
    #[arg(long, default_value = "8", value_parser = parse_non_negative)]
    pub border: f64,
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
        Ok(OptsOnly::try_parse_from(argv).map_err(|e| anyhow::anyhow!("replay arguments {args:?}: {e}"))?.opts)
    }

    /// Open the sequence and build the replay configuration.
    pub fn prepare(&self, dir: &Path) -> anyhow::Result<(Sequence, ReplayConfig)> {
        let seq = Sequence::open(dir, self.format)?;
        let rec = seq.recording.as_ref();
        let recf = |key: &str| rec.and_then(|r| r.get(key)).and_then(|v| v.as_f64());
        let lambda = self.lambda.or_else(|| recf("lambda")).unwrap_or(0.2);
        let saturation = Saturation::new(recf("max_linear").unwrap_or(1.0), recf("max_angular_deg").unwrap_or(90.0).to_radians())?;
        let mut matcher = match self.detector {
            Detector::Orb => MatcherConfig::orb(),
            Detector::Fast => MatcherConfig::fast_orb(),
            Detector::Sift => MatcherConfig::sift(),
            Detector::Akaze => MatcherConfig::akaze(),
        };
        matcher.max_features = self.max_keypoints;
        let klt = KltParams { window_size: self.klt_window, pyramid_levels: self.klt_levels, ..KltParams::default() };
        klt.validate()?;
        let tracking = TrackingConfig {
            klt,
            fb_gate_px: (self.fb_gate > 0.0).then_some(self.fb_gate),
            ransac_threshold: self.ransac_mm * 1e-3,
            consistency: (self.consistency_mm > 0.0).then_some(self.consistency_mm * 1e-3),
            border_px: self.border,
        };
        let target_frame = match (self.target_frame, &seq.target) {
            (Some(k), _) => Some(k),
            (None, Some(_)) => None,
            (None, None) => seq.frames.last().map(|f| f.index),
        };
        Ok((seq, ReplayConfig { tracking, matcher, lambda, saturation, target_frame }))
    }
}

/// A progress bar on a terminal (hidden otherwise).
pub(super) fn progress(len: u64, unit: &str) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    let pb = indicatif::ProgressBar::new(len);
    if std::io::stderr().is_terminal() {
        let tpl = format!("{{bar:40}} {{pos}}/{{len}} {unit}  {{elapsed}} (eta {{eta}})");
        pb.set_style(indicatif::ProgressStyle::with_template(&tpl).unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()));
    } else {
        pb.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    pb
}

/// Replay `dir` with `opts`, streaming every row to `on_row`; returns the summary.
pub(super) fn run_streaming(dir: &Path, opts: &ReplayOpts, on_row: &mut dyn FnMut(&ReplayRow) -> Result<(), String>) -> anyhow::Result<ReplaySummary> {
    let (seq, cfg) = opts.prepare(dir)?;
    let pb = progress(seq.frames.len() as u64, "frames");
    let mut n = 0u64;
    let mut sink = |r: &ReplayRow| {
        n += 1;
        pb.set_position(n);
        on_row(r)
    };
    let res = replay(&seq, &cfg, &mut sink);
    pb.finish_and_clear();
    Ok(res?)
}

impl Replay {
    pub fn run(self) -> anyhow::Result<i32> {
        ensure_dir(&self.out)?;
        let csv = self.out.join("replay.csv");
        let partial = self.out.join("replay.csv.partial");
        if csv.exists() {
            std::fs::remove_file(&csv).with_context(|| format!("cannot remove the old {}", csv.display()))?;
        }
        let file = std::fs::File::create(&partial).with_context(|| format!("cannot create {}", partial.display()))?;
        let mut w = BufWriter::new(file);
        writeln!(w, "{CSV_HEADER}").with_context(|| format!("cannot write {}", partial.display()))?;
        let mut plot = Decimator::new(4000);
        let mut on_row = |r: &ReplayRow| -> Result<(), String> {
            plot.push(r.sample());
            writeln!(w, "{}", r.to_csv()).map_err(|e| format!("cannot write {}: {e}", partial.display()))
        };
        let summary = run_streaming(&self.dir, &self.opts, &mut on_row)?;
        w.flush().with_context(|| format!("cannot write {}", partial.display()))?;
        drop(w);
        let mut json = serde_json::to_value(&summary)?;
        if summary.complete {
            std::fs::rename(&partial, &csv).with_context(|| format!("cannot rename {} to {}", partial.display(), csv.display()))?;
            json["csv"] = csv.display().to_string().into();
        } else {
            json["csv"] = partial.display().to_string().into();
        }
        if !self.no_plots && !plot.kept.is_empty() {
            let title = format!("replay of {} (target: {})", self.dir.display(), summary.target);
            vs3d::report::plots::error_and_twist(&self.out.join("error_twist.png"), &plot.kept, &title)?;
        }
        vs3d::report::write_json(&self.out.join("replay.json"), &json)?;
        if self.json {
            println!("{}", serde_json::to_string_pretty(&json)?);
        } else {
            print_summary(&summary);
        }
        if !summary.complete {
            eprintln!("error: replay INCOMPLETE after {} of {} frames: {}; partial output {}", summary.frames, summary.frames_total, summary.stop_reason.as_deref().unwrap_or("?"), partial.display());
            return Ok(3);
        }
        Ok(0)
    }
}

fn print_summary(s: &ReplaySummary) {
    let m = &s.matching;
    println!("sequence:         {} ({:?}, target: {})", s.sequence, s.format, s.target);
    println!("matching:         {} reference keypoints, {} matches, {} with depth, {} RANSAC inliers (RMS {:.2} mm)", m.reference_keypoints, m.matches, m.with_depth, m.inliers, m.rms_residual * 1e3);
    println!("frames:           {} of {} replayed ({} dropped in the recording), complete: {}", s.frames, s.frames_total, s.dropped_frames, s.complete);
    println!("features:         min {}; dropped: {} lost, {} left the image, {} invalid depth, {} inconsistent", s.min_features, s.drops.lost, s.drops.outside, s.drops.depth, s.drops.inconsistent);
    println!("rigid residual:   mean {:.3} mm, worst {:.3} mm (frame {})", s.mean_rigid_rms_m * 1e3, s.worst_rigid_rms_m * 1e3, s.worst_rigid_rms_frame.map(|f| f.to_string()).unwrap_or_else(|| "-".into()));
    if let Some(g) = &s.ground_truth {
        println!("vs ground truth:  rotation max {:.3}° (mean {:.3}°), translation max {:.2} mm (mean {:.2} mm) over {} frames", g.max_rot_err_deg, g.mean_rot_err_deg, g.max_trans_err_m * 1e3, g.mean_trans_err_m * 1e3, g.frames);
    }
    if let Some(r) = &s.stop_reason {
        println!("STOPPED:          {r}");
    }
}
