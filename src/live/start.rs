//! Everything before the first command: the checks (the `--record` directory, the target view
//! against the source's camera), the outputs (`live.csv`, the recording), the robot output and
//! its watchdog, the first frame and its match (the runner's shared start-up).

use super::error::{chain, fail, Context, LiveError};
use super::options::OpenWindow;
use super::options::ServoOptions;
use super::view::LiveView;
use crate::dataset::replay::{ReplayConfig, RowCsv};
use crate::dataset::{LoadedFrame, Sequence, SequenceWriter};
use crate::fov::FovGuard;
use crate::frontend::tracker::{MatchReport, VisualTracker};
use crate::robot::watchdog::{SharedOutput, WATCHDOG_AUTO_MS};
use crate::robot::{SafeOutput, Watchdog};
use crate::runner::{FirstMatch, RunConfig, StartError};
use crate::source::{FrameSource, SourceFrame};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the frame loop writes to.
pub(super) struct Outputs {
    pub(super) out: SharedOutput,
    pub(super) dog: Watchdog,
    pub(super) csv: Option<RowCsv>,
    pub(super) recorder: Option<SequenceWriter>,
    pub(super) viewer: Option<LiveView>,
    pub(super) target: LoadedFrame,
    pub(super) matching: MatchReport,
    pub(super) first_error: Option<String>,
    pub(super) cfg: ReplayConfig,
    pub(super) t_start: Instant,
    /// When the first frame arrived.
    pub(super) first_arrived: Instant,
}

/// What the runner runs.
pub(super) struct RunParts {
    pub(super) source: Box<dyn FrameSource>,
    pub(super) tracker: VisualTracker,
    pub(super) first: SourceFrame,
    pub(super) guard: Option<FovGuard>,
    pub(super) run_cfg: RunConfig,
}

pub(super) struct Started {
    pub(super) outputs: Outputs,
    pub(super) run: RunParts,
}

/// Check, open and start everything, in an order that sends nothing on a bad setting and a
/// zero twist on every failure once the robot output is open.
pub(super) fn start(
    opts: &ServoOptions,
    tseq: &Sequence,
    mut cfg: ReplayConfig,
    window: Option<OpenWindow<'_>>,
) -> Result<Started, LiveError> {
    if let Some(r) = cfg.tracking.reacquire.as_mut() {
        r.background = opts.paced();
    }
    check_record(opts)?;
    let target = target_view(opts, tseq, &cfg)?;
    // The window opens before the robot output: no display (or a display nobody serves)
    // is an error before anything is sent.
    let window = match window {
        Some(open) => Some(open().map_err(LiveError::Failed)?),
        None => None,
    };
    // The robot output opens before the source: a camera that never delivers (no
    // camera_info, no publisher) or bad frames still end in a zero twist (SafeOutput sends
    // one when it is stopped or dropped, whatever path leaves this function).
    let sink = crate::robot::open_sink_in_domain(&opts.robot, opts.ros_domain).plain()?;
    let out = Arc::new(Mutex::new(SafeOutput::new(
        sink,
        cfg.saturation,
        opts.hand_eye,
    )));
    let mut source = super::source::open_source(&opts.source, opts.ros_domain)?;
    // A signal while the source opened (a camera can take seconds).
    crate::robot::signals::check()?;
    let k = source.info().colour;
    same_camera(&k, &tseq.colour)?;
    let mut tracker =
        VisualTracker::new(&cfg.tracking, &k, &cfg.matcher, &target.grey, &target.depth).plain()?;
    let viewer = window.map(|w| LiveView::new(w, &k));
    let csv = open_csv(opts)?;
    let recorder = open_recorder(opts, source.as_ref(), &target)?;
    let dog = Watchdog::start(
        out.clone(),
        // Automatic: the longest automatic timeout until the frame period is measured (the
        // first interval of a slow camera must not trip it).
        Duration::from_millis(opts.watchdog_ms.unwrap_or(WATCHDOG_AUTO_MS.1)),
    );
    let t_start = Instant::now();
    let reacquire = cfg.tracking.reacquire.is_some();
    // The first frame's stamp and number (the final zero of a failed match carries them).
    let mut first_at = (0.0, 0);
    let mut first_arrived = Instant::now();
    let started = crate::runner::start(
        &mut tracker,
        source.as_mut(),
        reacquire,
        &mut |f: &SourceFrame| {
            dog.feed();
            first_at = (f.stamp, f.number);
            first_arrived = Instant::now();
        },
    );
    let started = match started {
        Ok(s) => s,
        Err(e) => {
            stop(&out, first_at.0, first_at.1)?;
            return Err(start_error(opts, e));
        }
    };
    let first = started.first;
    let (matching, first_error, guard) = match started.matched {
        FirstMatch::Matched(m) => {
            let guard = if opts.fov_guard {
                let g = FovGuard::new(&k, &m.initial, &m.targets, opts.margin).plain();
                // Until two frames have come, the blend's period is the target recording's.
                let dt0 = 1.0 / tseq.fps.max(1.0);
                Some(g?.with_blend(opts.fov_blend, dt0))
            } else {
                None
            };
            (m.report, None, guard)
        }
        FirstMatch::Holding { report, error } => (report, Some(error), None),
    };
    crate::robot::signals::check()?;
    let run_cfg = RunConfig {
        law: cfg.law,
        saturation: cfg.saturation,
        hold_timeout: Some(opts.reacquire_timeout),
        reacquire,
        blend_dt_from_stamps: true,
    };
    Ok(Started {
        outputs: Outputs {
            out,
            dog,
            csv,
            recorder,
            viewer,
            target,
            matching,
            first_error,
            cfg,
            t_start,
            first_arrived,
        },
        run: RunParts {
            source,
            tracker,
            first,
            guard,
            run_cfg,
        },
    })
}

/// The zero twist of a failed start.
fn stop(out: &SharedOutput, stamp: f64, frame: u64) -> Result<(), LiveError> {
    match out.lock() {
        Ok(mut o) => o.stop(stamp, frame).plain(),
        Err(_) => fail("robot output lock poisoned"),
    }
}

fn start_error(opts: &ServoOptions, e: StartError) -> LiveError {
    let spec = &opts.source.spec;
    LiveError::Failed(match e {
        StartError::NoFrames => format!("--source {spec}: no frames"),
        StartError::Source(e) => format!("--source {spec}: {}", chain(&e)),
        StartError::Frontend(e) => chain(&e),
    })
}

/// `--record DIR` must not be the source's, the target's or `--out`'s directory, and must be
/// new or empty (checked before anything is sent).
fn check_record(opts: &ServoOptions) -> Result<(), LiveError> {
    let Some(rec) = &opts.record else {
        return Ok(());
    };
    refuse_record_over(rec, "--target", &opts.target)?;
    if let Some(dir) = opts.source.spec.strip_prefix("dataset:") {
        refuse_record_over(rec, "--source", Path::new(dir))?;
    }
    if let Some(out) = &opts.out {
        if rec == out
            || (rec.exists() && std::fs::canonicalize(rec).ok() == std::fs::canonicalize(out).ok())
        {
            return fail(format!("--record and --out are the same directory ({}): a recording goes into a directory of its own; pass another --record", rec.display()));
        }
    }
    crate::dataset::writer::check_new_recording_dir(rec).plain()
}

/// `--record DIR` must not write into the sequence the run reads (`what` is its flag).
fn refuse_record_over(record: &Path, what: &str, read: &Path) -> Result<(), LiveError> {
    let canon = |p: &Path| std::fs::canonicalize(p).ok();
    if let (Some(r), Some(d)) = (canon(record), canon(read)) {
        if r == d || d.starts_with(&r) {
            return fail(format!(
                "--record {} is the directory of {what} {}: recording there would overwrite what the run reads; record into a new directory",
                record.display(),
                read.display()
            ));
        }
    }
    Ok(())
}

/// The target view: `--target-frame K`, else the recording's target.
fn target_view(
    opts: &ServoOptions,
    tseq: &Sequence,
    cfg: &ReplayConfig,
) -> Result<LoadedFrame, LiveError> {
    match cfg.target_frame {
        Some(ix) => match tseq.frame_by_index(ix) {
            Some(m) => tseq.load(m, "target").plain(),
            None => fail(format!(
                "--target-frame {ix}: no frame with that index in {}",
                opts.target.display()
            )),
        },
        None => match &tseq.target {
            Some(m) => tseq.load(m, "target").plain(),
            None => fail(format!(
                "{} has no target view: pass --target-frame K",
                opts.target.display()
            )),
        },
    }
}

/// The target must come from this source's camera (size and intrinsics within 0.1 %).
fn same_camera(
    k: &crate::camera::Intrinsics,
    kt: &crate::camera::Intrinsics,
) -> Result<(), LiveError> {
    let same = |a: f64, b: f64| (a - b).abs() <= 1e-3 * a.abs().max(1.0);
    if (k.width, k.height) != (kt.width, kt.height)
        || !(same(k.fx, kt.fx) && same(k.fy, kt.fy) && same(k.cx, kt.cx) && same(k.cy, kt.cy))
    {
        return fail(format!(
            "the target ({}×{}, f = {:.2}/{:.2}, c = {:.2}/{:.2}) was not taken by this source's camera ({}×{}, f = {:.2}/{:.2}, c = {:.2}/{:.2}): capture the target with the same camera and stream settings",
            kt.width, kt.height, kt.fx, kt.fy, kt.cx, kt.cy, k.width, k.height, k.fx, k.fy, k.cx, k.cy
        ));
    }
    Ok(())
}

/// Create `dir` (and its parents).
pub(super) fn ensure_dir(dir: &Path) -> Result<(), LiveError> {
    std::fs::create_dir_all(dir).ctx(|| format!("cannot create output directory {}", dir.display()))
}

/// `--out DIR`: `live.csv` streamed (an earlier run's `live.csv`/`live.csv.partial` removed
/// first, so that none sits beside this run's `live.json`).
fn open_csv(opts: &ServoOptions) -> Result<Option<RowCsv>, LiveError> {
    let Some(d) = &opts.out else {
        return Ok(None);
    };
    ensure_dir(d)?;
    for stale in ["live.csv", "live.csv.partial"] {
        let p = d.join(stale);
        match std::fs::remove_file(&p) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => {
                return fail(format!(
                    "cannot remove the earlier run's {}: {e}",
                    p.display()
                ))
            }
        }
    }
    let path = d.join("live.csv");
    Ok(Some(
        RowCsv::create(&path, &["latency_ms"]).ctx(|| format!("{}", path.display()))?,
    ))
}

/// `--record DIR`: the stream in the dataset format, the target view as its target.
fn open_recorder(
    opts: &ServoOptions,
    source: &dyn FrameSource,
    target: &LoadedFrame,
) -> Result<Option<SequenceWriter>, LiveError> {
    let Some(d) = &opts.record else {
        return Ok(None);
    };
    ensure_dir(d)?;
    let rec = serde_json::json!({"by": format!("vs3d live servo {}", env!("CARGO_PKG_VERSION")), "source": source.info().description});
    // The frame rate is measured from the stamps when the recording is finished.
    let mut w = SequenceWriter::create(d, source.info().colour, 30.0, Some(rec)).plain()?;
    w.write_target(
        &target.grey,
        &target.depth.data,
        target.world_from_cam.as_ref(),
    )
    .plain()?;
    Ok(Some(w))
}
