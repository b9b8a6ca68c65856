//! Offline, open-loop replay of a sequence: match the target to the first frame, track through
//! every frame, and per frame compute the error norms (7), the rigid fit `s ≈ R s* + p` (11) of
//! the tracked features to the target's, and the twist the law (9) would command (saturated).
//! Frames are read one at a time; rows go to a caller-supplied sink (the core never prints),
//! so memory stays flat however long the sequence.

use super::source::DatasetSource;
use super::{DatasetError, Sequence};
use crate::control::Saturation;
use crate::frontend::tracker::{
    MatchReport, ReacquireStats, TrackState, TrackingConfig, VisualTracker,
};
use crate::frontend::tracks::Drops;
use crate::geometry::{axis_angle, rigid_fit, Rigid, RigidFit};
use crate::runner::{run, Outcome, RunConfig};
use crate::vision::MatcherConfig;
use serde::Serialize;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ReplayError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("{0}")]
    Setup(String),
}

#[derive(Debug, Clone)]
pub struct ReplayConfig {
    pub tracking: TrackingConfig,
    pub matcher: MatcherConfig,
    pub law: crate::control::Law,
    pub saturation: Saturation,
    /// Use frame `K` (manifest index) as the target instead of the manifest's target.
    pub target_frame: Option<u64>,
}

/// One row of `replay.csv`.
#[derive(Debug, Clone, Copy)]
pub struct ReplayRow {
    pub frame: u64,
    pub t: f64,
    pub n_features: usize,
    /// `(‖e‖, ‖e_I‖, ‖e_N‖)`; `None` while holding (no features).
    pub norms: Option<(f64, f64, f64)>,
    pub rigid: Option<RigidFit>,
    /// The law's twist, saturated `[vx, vy, vz, wx, wy, wz]` (m/s, rad/s).
    pub twist: [f64; 6],
    /// Ground truth, when the frame and the target have poses: angle (deg) of `R_fit R_trueᵀ`
    /// and `‖p_fit − p_true‖` (m), with `cur_from_des_true = world_from_cur⁻¹ ∘ world_from_des`.
    pub gt: Option<(f64, f64)>,
    /// Frames missing in the recording between the previous row's frame and this one (gaps in
    /// the frame indices; 0 on the first row).
    pub dropped_before: u64,
    /// The front end's state: tracking, holding (zero twist) or reacquired (features added).
    pub state: TrackState,
    /// Features added on this frame by re-acquisition.
    pub features_added: usize,
}

pub const CSV_HEADER: &str = "frame,t,n_features,error_norm,e_I_norm,e_N_norm,rigid_angle_deg,rigid_axis_x,rigid_axis_y,rigid_axis_z,rigid_px,rigid_py,rigid_pz,rigid_rms,vx,vy,vz,wx,wy,wz,gt_rot_err_deg,gt_trans_err_m,dropped_before,state,features_added";

impl ReplayRow {
    /// The row of one runner outcome: the rigid fit and its ground-truth error (when the frame
    /// and the target have poses), the twist as commanded, and the frames missing since the
    /// previous frame number `prev`.
    pub fn from_outcome(o: &Outcome, world_from_des: Option<&Rigid>, prev: Option<u64>) -> Self {
        let frame = o.frame;
        let fr = o.step.frame.as_ref().filter(|_| o.norms.is_some());
        let rigid = fr.and_then(|fr| rigid_fit(&fr.set.current, &fr.set.target).ok());
        let gt = match (&rigid, frame.world_from_cam, world_from_des) {
            (Some(r), Some(w_c), Some(w_d)) => {
                let truth = w_c.inverse().compose(w_d);
                let rot_err = axis_angle(&(r.cur_from_des.rot() * truth.rot().transpose()))
                    .1
                    .to_degrees();
                Some((rot_err, (r.cur_from_des.trans() - truth.trans()).norm()))
            }
            _ => None,
        };
        ReplayRow {
            frame: frame.number,
            t: frame.stamp,
            n_features: fr.map_or(0, |fr| fr.set.len()),
            norms: o.norms,
            rigid,
            twist: o.twist.to_array(),
            gt,
            dropped_before: prev.map_or(0, |p| frame.number.saturating_sub(p).saturating_sub(1)),
            state: o.step.state,
            features_added: o.step.added.len(),
        }
    }

    /// The CSV fields, in [`CSV_HEADER`] order; missing values are empty fields. Numbers only, so
    /// no field ever needs quoting.
    pub fn fields(&self) -> Vec<String> {
        let mut f = vec![
            self.frame.to_string(),
            format!("{:.6}", self.t),
            self.n_features.to_string(),
        ];
        match self.norms {
            Some((a, b, c)) => f.extend([a, b, c].iter().map(|v| format!("{v:.9e}"))),
            None => f.extend(std::iter::repeat_n(String::new(), 3)),
        }
        match &self.rigid {
            Some(r) => {
                let p = r.cur_from_des.trans();
                for v in [r.angle.to_degrees(), r.axis.x, r.axis.y, r.axis.z] {
                    f.push(format!("{v:.6}"));
                }
                for v in [p.x, p.y, p.z, r.rms_residual] {
                    f.push(format!("{v:.9e}"));
                }
            }
            None => f.extend(std::iter::repeat_n(String::new(), 8)),
        }
        f.extend(self.twist.iter().map(|v| format!("{v:.9e}")));
        match self.gt {
            Some((a, d)) => {
                f.push(format!("{a:.6}"));
                f.push(format!("{d:.9e}"));
            }
            None => f.extend([String::new(), String::new()]),
        }
        f.push(self.dropped_before.to_string());
        f.push(self.state.as_str().to_string());
        f.push(self.features_added.to_string());
        f
    }

    /// As a [`crate::trace::Sample`] for the plots (phase 2, visible = n). While holding there
    /// is no error: the norms are 0 and the state says `Holding` (the plot leaves a gap and
    /// shades the span).
    pub fn sample(&self) -> crate::trace::Sample {
        let (en, ei, enn) = self.norms.unwrap_or((0.0, 0.0, 0.0));
        crate::trace::Sample {
            t: self.t,
            error_norm: en,
            e_i_norm: ei,
            e_n_norm: enn,
            twist: self.twist,
            visible: self.n_features,
            n_features: self.n_features,
            phase: 2,
            state: self.state,
            features_added: self.features_added,
        }
    }
}

/// Ground-truth agreement over the frames that have poses.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct GroundTruth {
    pub frames: usize,
    pub max_rot_err_deg: f64,
    pub mean_rot_err_deg: f64,
    pub max_trans_err_m: f64,
    pub mean_trans_err_m: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct ReplaySummary {
    pub sequence: String,
    pub format: super::SequenceFormat,
    /// "manifest" or "frame K".
    pub target: String,
    pub frames_total: usize,
    /// Rows written.
    pub frames: usize,
    /// Gaps in the frame indices (dropped frames in the recording).
    pub dropped_frames: u64,
    /// True only when every frame was replayed, and the recording itself is complete.
    pub complete: bool,
    pub stop_reason: Option<String>,
    /// False for a recording marked incomplete (its recorded run stopped early): its replay is
    /// then incomplete too, whatever the frames gave.
    pub recording_complete: bool,
    /// Why the recorded run stopped, for an incomplete recording.
    pub recording_stop_reason: Option<String>,
    pub matching: MatchReport,
    /// Why the first frame did not match (replay then held until a re-acquisition succeeded,
    /// if one did: see `first_tracked_frame`).
    pub initial_match_error: Option<String>,
    /// Frames with tracked features (not holding), and the first of them; 0 and `None` for a
    /// replay that never matched the target.
    pub tracked_frames: usize,
    pub first_tracked_frame: Option<u64>,
    pub drops: Drops,
    /// Re-acquisition attempts, successes and features added.
    pub reacquisition: ReacquireStats,
    /// Frames (and sequence time, s) spent holding: fewer than 3 usable features, zero twist.
    pub holding_frames: usize,
    pub holding_time_s: f64,
    /// Fewest features on a frame that was not holding.
    pub min_features: usize,
    pub median_features: f64,
    /// Worst and mean RMS residual of the per-frame rigid fits; `None` when no frame had one.
    pub worst_rigid_rms_m: Option<f64>,
    pub worst_rigid_rms_frame: Option<u64>,
    pub mean_rigid_rms_m: Option<f64>,
    /// Frames with a rigid fit.
    pub rigid_fits: usize,
    pub final_error_norm: f64,
    pub ground_truth: Option<GroundTruth>,
    /// λ, or λ(0) of an adaptive gain (the whole choice is in `law`).
    pub lambda: f64,
    pub law: crate::control::Law,
    /// A rosbag2 bag: topics, encodings, messages and the unpaired ones skipped.
    pub bag: Option<super::bag::BagInfo>,
}

/// Replay `seq` into `sink`. Errors before the first row (target, matching) are `Err`; a
/// failure afterwards (unreadable frame, tracking lost, sink error) ends the replay with
/// `complete: false` and the reason in `stop_reason`.
pub fn replay(
    seq: &Sequence,
    cfg: &ReplayConfig,
    sink: &mut dyn FnMut(&ReplayRow) -> Result<(), String>,
) -> Result<ReplaySummary, ReplayError> {
    cfg.law
        .gain
        .check()
        .map_err(|e| ReplayError::Setup(e.to_string()))?;
    let k = seq.colour;
    let (target, target_label) = match cfg.target_frame {
        Some(ix) => {
            let m = seq.frame_by_index(ix).ok_or_else(|| {
                ReplayError::Setup(format!(
                    "--target-frame {ix}: no frame with that index (frames {}..={})",
                    seq.frames[0].index,
                    seq.frames[seq.frames.len() - 1].index
                ))
            })?;
            (
                seq.load(m, &format!("target frame {ix}"))?,
                format!("frame {ix}"),
            )
        }
        None => match &seq.target {
            Some(m) => (seq.load(m, "target")?, "manifest".to_string()),
            None => {
                return Err(ReplayError::Setup(format!(
                    "{} has no target view: pass --target-frame K",
                    seq.root.display()
                )))
            }
        },
    };
    let setup = |e: crate::frontend::FrontendError| ReplayError::Setup(e.to_string());
    let mut tracker =
        VisualTracker::new(&cfg.tracking, &k, &cfg.matcher, &target.grey, &target.depth)
            .map_err(setup)?;
    let mut source = DatasetSource::new(seq);
    // A first frame that does not match is not the end: replay holds (zero twist) and
    // re-acquires on the following frames, as a servo loop would.
    let reacquire = cfg.tracking.reacquire.is_some();
    let started = crate::runner::start(&mut tracker, &mut source, reacquire, &mut |_| {}).map_err(
        |e| match e {
            crate::runner::StartError::NoFrames => {
                ReplayError::Setup(format!("{}: no frames", seq.root.display()))
            }
            e => ReplayError::Setup(e.to_string()),
        },
    )?;
    let (first, start) = (started.first, started.matched);
    let (matching, initial_match_error) = start.into_report();
    let world_from_des: Option<Rigid> = target.world_from_cam;

    let mut summary = ReplaySummary {
        sequence: seq.root.display().to_string(),
        format: seq.format,
        target: target_label,
        frames_total: seq.frames.len(),
        frames: 0,
        dropped_frames: seq
            .frames
            .windows(2)
            .map(|w| w[1].index.saturating_sub(w[0].index).saturating_sub(1))
            .sum(),
        complete: false,
        stop_reason: None,
        recording_complete: seq.incomplete.is_none(),
        recording_stop_reason: seq.incomplete.clone(),
        matching,
        initial_match_error,
        tracked_frames: 0,
        first_tracked_frame: None,
        drops: Drops::default(),
        reacquisition: ReacquireStats::default(),
        holding_frames: 0,
        holding_time_s: 0.0,
        min_features: usize::MAX,
        median_features: 0.0,
        worst_rigid_rms_m: None,
        worst_rigid_rms_frame: None,
        mean_rigid_rms_m: None,
        rigid_fits: 0,
        final_error_norm: f64::NAN,
        ground_truth: None,
        lambda: cfg.law.gain.max(),
        law: cfg.law,
        bag: seq.bag.as_ref().map(|b| b.info.clone()),
    };
    let (mut rms_sum, mut rms_n) = (0.0, 0usize);
    let mut gt = GroundTruth::default();
    let mut counts: Vec<usize> = Vec::new();
    let mut prev_number: Option<u64> = None;
    let run_cfg = RunConfig {
        law: cfg.law,
        saturation: cfg.saturation,
        // Replay holds to the end of the sequence: every frame gets a row.
        hold_timeout: None,
        reacquire: cfg.tracking.reacquire.is_some(),
        blend_dt_from_stamps: false,
    };
    let mut observe = |o: &Outcome| -> Result<(), String> {
        let row = ReplayRow::from_outcome(o, world_from_des.as_ref(), prev_number);
        prev_number = Some(o.frame.number);
        let (rigid, gt_err, frame) = (row.rigid, row.gt, o.frame);
        sink(&row)?;
        summary.frames += 1;
        if let Some((en, _, _)) = row.norms {
            summary.tracked_frames += 1;
            summary.first_tracked_frame.get_or_insert(frame.number);
            summary.min_features = summary.min_features.min(row.n_features);
            counts.push(row.n_features);
            summary.final_error_norm = en;
        }
        if let Some(r) = &rigid {
            rms_sum += r.rms_residual;
            rms_n += 1;
            if summary.worst_rigid_rms_m.is_none_or(|w| r.rms_residual > w) {
                summary.worst_rigid_rms_m = Some(r.rms_residual);
                summary.worst_rigid_rms_frame = Some(frame.number);
            }
        }
        if let Some((a, d)) = gt_err {
            gt.frames += 1;
            gt.max_rot_err_deg = gt.max_rot_err_deg.max(a);
            gt.max_trans_err_m = gt.max_trans_err_m.max(d);
            gt.mean_rot_err_deg += a;
            gt.mean_trans_err_m += d;
        }
        Ok(())
    };
    let end = run(
        &mut source,
        &mut tracker,
        first,
        &run_cfg,
        None,
        &mut observe,
    );
    if gt.frames > 0 {
        gt.mean_rot_err_deg /= gt.frames as f64;
        gt.mean_trans_err_m /= gt.frames as f64;
        summary.ground_truth = Some(gt);
    }
    summary.rigid_fits = rms_n;
    summary.mean_rigid_rms_m = (rms_n > 0).then(|| rms_sum / rms_n as f64);
    if summary.min_features == usize::MAX {
        summary.min_features = 0;
    }
    summary.drops = tracker.book.drops;
    summary.reacquisition = tracker.stats;
    summary.holding_frames = end.holding_frames;
    summary.holding_time_s = end.holding_time;
    counts.sort_unstable();
    summary.median_features = match counts.len() {
        0 => 0.0,
        n if n % 2 == 1 => counts[n / 2] as f64,
        n => 0.5 * (counts[n / 2 - 1] + counts[n / 2]) as f64,
    };
    summary.complete =
        end.stop_reason.is_none() && summary.frames == seq.frames.len() && seq.incomplete.is_none();
    summary.stop_reason = end.stop_reason.or_else(|| {
        seq.incomplete
            .as_ref()
            .map(|r| format!("the recording is incomplete (the recorded run stopped early: {r})"))
    });
    Ok(summary)
}

/// Keeps at most `2·cap` evenly strided samples of an unbounded stream (for plots): when full,
/// every other sample is dropped and the stride doubles. Memory is bounded, the time axis is
/// covered end to end.
pub struct Decimator<T> {
    cap: usize,
    stride: usize,
    seen: usize,
    pub kept: Vec<T>,
}

impl<T> Decimator<T> {
    pub fn new(cap: usize) -> Self {
        Decimator {
            cap: cap.max(1),
            stride: 1,
            seen: 0,
            kept: Vec::new(),
        }
    }
    pub fn push(&mut self, x: T) {
        if self.seen.is_multiple_of(self.stride) {
            self.kept.push(x);
            if self.kept.len() >= 2 * self.cap {
                let mut i = 0;
                self.kept.retain(|_| {
                    i += 1;
                    (i - 1) % 2 == 0
                });
                self.stride *= 2;
            }
        }
        self.seen += 1;
    }
}

/// `replay.csv` (replay, regress's `expected/` and `--keep`) and `live.csv` (the same columns,
/// then `extra` ones): one writer, over an atomic file the caller commits (complete) or commits as
/// `.partial`. Every field is a number or a state word, so no field is quoted: the bytes are the
/// csv crate's (`\n` terminator), checked in the tests.
pub struct RowCsv {
    out: std::io::BufWriter<crate::atomic::AtomicFile>,
}

impl RowCsv {
    /// Create `path` (a temporary until [`RowCsv::finish`] and a commit) and write the header:
    /// [`CSV_HEADER`], then the `extra` columns.
    pub fn create(path: &std::path::Path, extra: &[&str]) -> std::io::Result<Self> {
        let mut w = RowCsv {
            out: std::io::BufWriter::new(crate::atomic::AtomicFile::create(path)?),
        };
        let header: Vec<&str> = CSV_HEADER.split(',').chain(extra.iter().copied()).collect();
        w.write_fields(&header)?;
        Ok(w)
    }

    /// One row: `row`'s fields, then `extra`.
    pub fn write_row(&mut self, row: &ReplayRow, extra: &[String]) -> std::io::Result<()> {
        let mut f = row.fields();
        f.extend_from_slice(extra);
        self.write_fields(&f)
    }

    /// One line of fields as they are (a row already split, e.g. regress's).
    pub fn write_fields<S: AsRef<str>>(&mut self, fields: &[S]) -> std::io::Result<()> {
        use std::io::Write;
        for (i, f) in fields.iter().enumerate() {
            if i > 0 {
                self.out.write_all(b",")?;
            }
            self.out.write_all(f.as_ref().as_bytes())?;
        }
        self.out.write_all(b"\n")
    }

    /// Flush, and hand back the atomic file to commit.
    pub fn finish(self) -> std::io::Result<crate::atomic::AtomicFile> {
        self.out.into_inner().map_err(|e| e.into_error())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn decimator_is_bounded_and_even() {
        let mut d = Decimator::new(10);
        for i in 0..10_000 {
            d.push(i);
        }
        assert!(d.kept.len() < 20);
        assert_eq!(d.kept[0], 0);
        let step = d.kept[1] - d.kept[0];
        assert!(d.kept.windows(2).all(|w| w[1] - w[0] == step));
    }

    #[test]
    fn row_csv_writes_what_the_csv_crate_writes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rows.csv");
        let row = ReplayRow {
            frame: 3,
            t: 0.1,
            n_features: 12,
            norms: None,
            rigid: None,
            twist: [0.0, -1e-3, 2.5, 0.0, 0.0, 1.0],
            gt: Some((0.5, 1e-4)),
            dropped_before: 1,
            state: TrackState::Holding,
            features_added: 0,
        };
        let mut w = RowCsv::create(&path, &["latency_ms"]).unwrap();
        w.write_row(&row, &["1.250".to_string()]).unwrap();
        w.finish().unwrap().commit().unwrap();
        let mut want = csv::WriterBuilder::new()
            .terminator(csv::Terminator::Any(b'\n'))
            .from_writer(Vec::new());
        want.write_record(CSV_HEADER.split(',').chain(["latency_ms"]))
            .unwrap();
        let mut f = row.fields();
        f.push("1.250".into());
        want.write_record(&f).unwrap();
        let want = String::from_utf8(want.into_inner().unwrap()).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), want);
        let line = want.lines().nth(1).unwrap();
        assert!(line.starts_with("3,0.100000,12,,,,") && line.ends_with(",1,holding,0,1.250"));
    }
}
