//! `vs3d live capture-target` and `vs3d live servo`: a frame source (a RealSense camera, a
//! librealsense recording, ROS 2 camera topics, or a recorded vs3d/ViSP sequence), the one
//! runner, and the robot output behind its safety rules (finite, saturated, watchdog, zero
//! twist last).

use super::args::*;
use super::replay::ReplayOpts;
use anyhow::{bail, Context};
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use vs3d::control::Saturation;
use vs3d::dataset::replay::{ReplayRow, RowCsv};
use vs3d::dataset::{Sequence, SequenceWriter};
use vs3d::fov::FovGuard;
use vs3d::frontend::tracker::VisualTracker;
use vs3d::robot::watchdog::{auto_timeout, FramePeriod, WATCHDOG_AUTO_MS};
use vs3d::robot::{OutputState, SafeOutput, Watchdog};
use vs3d::runner::{first_match, run, FirstMatch, Outcome, RunConfig};
use vs3d::source::{FrameSource, SourceError};

/// Live mode: servo a camera back to a target view, streaming velocities to a robot.
///
/// Sources (`--source`): `realsense` or `realsense:SERIAL` (a RealSense camera, colour and depth
/// aligned to colour by librealsense), `playback:FILE` (a librealsense recording, every frame,
/// not real time) — both need a build with `--features realsense` —, `ros2[:PREFIX]`
/// (`realsense2_camera`'s topics through DDS; a build with `--features ros2`) and `dataset:DIR`
/// (a recorded vs3d, ViSP or TUM RGB-D sequence, or a rosbag2/MCAP bag of realsense2_camera's default
/// topics, frame by frame: a dry run of the whole live path without a camera).
#[derive(Debug, Args)]
pub struct Live {
    #[command(subcommand)]
    cmd: LiveCmd,
}

#[derive(Debug, Subcommand)]
enum LiveCmd {
    CaptureTarget(CaptureTarget),
    Servo(Box<Servo>),
    /// The `--view` window's own process (started by `live servo --view`; not for users).
    #[command(hide = true)]
    ViewWindow(ViewWindow),
}

#[derive(Debug, Args)]
struct ViewWindow {
    #[arg(long)]
    title: String,
}

impl Live {
    pub fn run(self) -> anyhow::Result<i32> {
        match self.cmd {
            LiveCmd::CaptureTarget(c) => c.run(),
            LiveCmd::Servo(c) => c.run(),
            LiveCmd::ViewWindow(c) => super::view::serve(&c.title),
        }
    }
}

/// Where frames come from: `--source` and the options of its ROS 2 form.
#[derive(Debug, Args)]
struct SourceArgs {
    /// realsense[:SERIAL] | playback:FILE | ros2[:PREFIX] (realsense2_camera's topics under
    /// PREFIX, default /camera/camera: color/image_raw, aligned_depth_to_color/image_raw,
    /// color/camera_info; colour rgb8/bgr8/mono8, depth 16UC1 mm or 32FC1 m, paired by header
    /// stamp) | dataset:DIR (a vs3d, ViSP or TUM RGB-D sequence, or a rosbag2/MCAP bag of those topics)
    #[arg(long, help_heading = "Source")]
    source: String,
    /// ROS 2 domain id for ros2[:PREFIX] and --robot ros2:TOPIC (default: $ROS_DOMAIN_ID,
    /// else 0).
    #[arg(long, help_heading = "Source")]
    ros_domain: Option<u32>,
    /// ros2: the colour image topic (relative to PREFIX unless it starts with `/`).
    #[arg(
        long,
        value_name = "TOPIC",
        default_value = "color/image_raw",
        help_heading = "Source"
    )]
    colour_topic: String,
    /// ros2: the depth image topic, registered to colour (relative to PREFIX unless it starts
    /// with `/`).
    #[arg(
        long,
        value_name = "TOPIC",
        default_value = "aligned_depth_to_color/image_raw",
        help_heading = "Source"
    )]
    depth_topic: String,
    /// ros2: the colour camera_info topic (relative to PREFIX unless it starts with `/`).
    #[arg(
        long,
        value_name = "TOPIC",
        default_value = "color/camera_info",
        help_heading = "Source"
    )]
    info_topic: String,
    /// ros2: how long to wait for camera_info, and then for each colour/depth pair (s); no
    /// frame within it stops the run (zero twist, exit 3) or, before the first frame, is an
    /// error (exit 1).
    #[arg(long, value_name = "S", default_value = "10", value_parser = parse_positive, help_heading = "Source")]
    source_timeout: f64,
    /// dataset:DIR only: play the recording again and again (frame numbers and stamps keep
    /// increasing across the wrap): a long run without a camera. Stop it with --frames N or a
    /// signal.
    #[arg(long = "loop", help_heading = "Source")]
    looped: bool,
}

impl SourceArgs {
    /// `--loop` needs a recording (checked before anything is sent).
    fn check_loop(&self) -> anyhow::Result<()> {
        if self.looped && !self.source.starts_with("dataset:") {
            bail!(
                "--loop plays a recording again and again: it needs --source dataset:DIR, not {}",
                self.source
            );
        }
        Ok(())
    }

    /// Open `--source SPEC`.
    fn open(&self) -> anyhow::Result<Box<dyn FrameSource>> {
        self.check_loop()?;
        let spec = self.source.as_str();
        if spec == "ros2" || spec.starts_with("ros2:") {
            return open_ros2(self, super::common::ros_domain(self.ros_domain)?);
        }
        if let Some(dir) = spec.strip_prefix("dataset:") {
            let seq =
                Sequence::open(Path::new(dir), None).with_context(|| format!("--source {spec}"))?;
            let src = vs3d::dataset::source::DatasetSource::new(seq);
            return Ok(Box::new(if self.looped { src.looping() } else { src }));
        }
        if spec == "realsense" || spec.starts_with("realsense:") || spec.starts_with("playback:") {
            return open_realsense(spec);
        }
        bail!("--source {spec:?}: unknown source; use realsense[:SERIAL], playback:FILE, ros2[:PREFIX] or dataset:DIR")
    }
}

#[cfg(feature = "ros2")]
fn open_ros2(a: &SourceArgs, domain: u32) -> anyhow::Result<Box<dyn FrameSource>> {
    use vs3d::ros::{CameraTopics, DEFAULT_PREFIX};
    use vs3d::source::ros2::Ros2Source;
    let spec = a.source.as_str();
    let prefix = spec.strip_prefix("ros2:").unwrap_or(DEFAULT_PREFIX);
    let topics = CameraTopics::with(
        prefix,
        Some(&a.colour_topic),
        Some(&a.depth_topic),
        Some(&a.info_topic),
    );
    let timeout = Duration::try_from_secs_f64(a.source_timeout)
        .map_err(|e| anyhow::anyhow!("--source-timeout {}: {e}", a.source_timeout))?;
    Ok(Box::new(
        Ros2Source::open(topics, domain, timeout).with_context(|| format!("--source {spec}"))?,
    ))
}

#[cfg(not(feature = "ros2"))]
fn open_ros2(a: &SourceArgs, _domain: u32) -> anyhow::Result<Box<dyn FrameSource>> {
    let spec = &a.source;
    bail!("--source {spec}: this vs3d was built without ROS 2; run `scripts/setup --ros2`, then `cargo build --release --features ros2`")
}

#[cfg(feature = "realsense")]
fn open_realsense(spec: &str) -> anyhow::Result<Box<dyn FrameSource>> {
    Ok(Box::new(
        vs3d::source::realsense::RealsenseSource::open(spec)
            .with_context(|| format!("--source {spec}"))?,
    ))
}

#[cfg(not(feature = "realsense"))]
fn open_realsense(spec: &str) -> anyhow::Result<Box<dyn FrameSource>> {
    bail!("--source {spec}: this vs3d was built without RealSense support. Install Intel's librealsense2-dev (https://github.com/IntelRealSense/librealsense, distribution packages) and rebuild with `cargo build --release --features realsense`; to try it without a camera, `scripts/setup --realsense` installs a test harness from the pyrealsense2 wheel. A recorded sequence works without it: --source dataset:DIR")
}

/// Save a target view from a source (image, registered depth, intrinsics) in the dataset
/// format: `DIR/sequence.json` with the view as its target (and as its one frame).
#[derive(Debug, Args)]
pub struct CaptureTarget {
    #[command(flatten)]
    src: SourceArgs,
    /// Skip the first N frames (auto-exposure settling on a camera, a chosen frame of a
    /// recording).
    #[arg(long, default_value = "0")]
    after_frames: u64,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

impl CaptureTarget {
    fn run(self) -> anyhow::Result<i32> {
        let mut src = self.src.open()?;
        let k = src.info().colour;
        let mut skipped = 0;
        let frame = loop {
            match src
                .next_frame()
                .with_context(|| format!("--source {}", self.src.source))?
            {
                Some(f) if skipped < self.after_frames => {
                    skipped += 1;
                    drop(f);
                }
                Some(f) => break f,
                None => bail!(
                    "--source {}: the stream ended after {skipped} frames, before a target frame (--after-frames {})",
                    self.src.source,
                    self.after_frames
                ),
            }
        };
        frame.check(&k)?;
        let valid = frame.depth.valid_fraction();
        if valid < 0.05 {
            bail!(
                "frame {}: only {:.1} % of the pixels have depth: not a usable target view (check the camera's depth stream)",
                frame.number,
                valid * 100.0
            );
        }
        ensure_dir(&self.out)?;
        let recording = serde_json::json!({
            "by": format!("vs3d live capture-target {}", env!("CARGO_PKG_VERSION")),
            "source": src.info().description, "source_frame": frame.number,
            "depth_scale_source": src.info().depth_scale,
        });
        let mut w = SequenceWriter::create(&self.out, k, 30.0, Some(recording))?;
        w.write_target(
            &frame.grey,
            &frame.depth.data,
            frame.world_from_cam.as_ref(),
        )?;
        w.push(
            frame.number,
            frame.stamp,
            &frame.grey,
            &frame.depth.data,
            frame.world_from_cam.as_ref(),
            None,
        )?;
        let m = w.finish()?;
        outln!(
            "target:           frame {} of {} ({}×{}, {:.0} % with depth) → {}",
            frame.number,
            src.info().description,
            k.width,
            k.height,
            valid * 100.0,
            m.display()
        );
        Ok(0)
    }
}

/// Servo to a target view: per frame, front end → law (9) → FoV guard → saturation → robot.
///
/// `--out DIR` writes `live.csv` (the columns of replay.csv, then `latency_ms`: frame in →
/// command out; `frame` is the source's frame number) and `live.json`. `--record DIR` saves the
/// stream in the dataset format (replay and regress it later). The robot output: `none` (dry
/// run), `stdout` (JSON lines), `udp:HOST:PORT` (one JSON datagram per frame:
/// `{"version":1,"seq":N,"stamp":S,"frame":K,"frame_id":"camera"|"ee","state":"…",
/// "twist":[vx,vy,vz,wx,wy,wz]}`, m/s and rad/s). Every command is finite and saturated; a
/// zero twist goes out while holding, when no fresh frame came within the watchdog's timeout,
/// and last of all (end of stream, error, a failed robot link, a dead `--view` display,
/// SIGINT/SIGTERM/SIGHUP/SIGQUIT, exit). Every setting is checked before the first command.
/// Exit 0 at the end of the stream, after `--frames N`, or when stopped from the `--view`
/// window; 1 on an error before the first frame (bad arguments, a source that cannot open or
/// never delivers, no display for `--view`), 3 on a stop (timeout, source failure, robot link
/// failure, the `--view` display gone), 128 + the signal's number on a signal (130 SIGINT, 143
/// SIGTERM, 129 SIGHUP, 131 SIGQUIT); `live.json` then says `complete: false` and why.
#[derive(Debug, Args)]
#[command(
    // The replay options' bag topics apply here only to a bag given as --target; the plain
    // names are this command's ROS 2 source topics.
    mut_arg("bag_colour_topic", |a| a.long("bag-colour-topic")),
    mut_arg("bag_depth_topic", |a| a.long("bag-depth-topic")),
    mut_arg("bag_info_topic", |a| a.long("bag-info-topic")),
    // replay's sequence options apply here to the target only.
    mut_args(|a| if a.get_help_heading() == Some("Sequence") {
        a.help_heading("Target recording (a bag or ViSP sequence as --target)")
    } else {
        a
    })
)]
pub struct Servo {
    #[command(flatten)]
    src: SourceArgs,
    /// The target view: a dataset directory (as written by capture-target).
    #[arg(long, help_heading = "Target and robot")]
    target: PathBuf,
    /// Robot output: none | stdout | udp:HOST:PORT | ros2:TOPIC (geometry_msgs/msg/TwistStamped
    /// through Cyclone DDS; a build with --features ros2).
    #[arg(long, default_value = "none", help_heading = "Target and robot")]
    robot: String,
    /// Stop after N frames (exit 0): a camera stream has no end of its own.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..), help_heading = "Source")]
    frames: Option<u64>,
    /// The 4×4 `ee_from_camera` transform (16 numbers, row-major, whitespace-separated): the
    /// twist then goes out in the end-effector frame.
    #[arg(long, help_heading = "Target and robot")]
    hand_eye: Option<PathBuf>,
    /// FoV guard (Section III): plan the two-phase recovery when the start violates the
    /// sufficient condition.
    #[arg(long, help_heading = "Law")]
    fov_guard: bool,
    /// FoV guard margin (px).
    #[arg(long, default_value = "0", value_parser = parse_non_negative, help_heading = "Law")]
    margin: f64,
    /// Linear speed limit (m/s), in the frame the twist is sent in.
    #[arg(long, default_value = "0.1", value_parser = parse_positive, help_heading = "Safety")]
    max_linear: f64,
    /// Angular speed limit (deg/s).
    #[arg(long, default_value = "30", value_parser = parse_positive, help_heading = "Safety")]
    max_angular: f64,
    /// No fresh frame within this many ms → a zero twist (state `watchdog`) is sent, and the
    /// next frame's command moves the robot again. Default: 3 × the measured frame period
    /// (median of the last 31), at least 100 ms and at most 1000 ms (1000 ms until two frames
    /// have arrived), so a robot on a healthy stream never sees zeros between frames. A value below the measured frame period is warned about (the robot
    /// would see tracking, zero, tracking, zero) and reported in live.json.
    #[arg(long, value_name = "MS", help_heading = "Safety", value_parser = clap::value_parser!(u64).range(1..))]
    watchdog_ms: Option<u64>,
    /// Hold (zero twist, re-acquiring) at most this many seconds, then stop.
    #[arg(long, default_value_t = vs3d::sim::DEFAULT_REACQUIRE_TIMEOUT_S, value_parser = parse_non_negative, help_heading = "Safety")]
    reacquire_timeout: f64,
    /// Write live.csv and live.json here (an earlier run's live.csv/live.csv.partial are
    /// removed first).
    #[arg(long, help_heading = "Output")]
    out: Option<PathBuf>,
    /// Print the summary as JSON (as in live.json) instead of text.
    #[arg(long, help_heading = "Output")]
    json: bool,
    /// Save the stream in the dataset format here (not the source's or the target's
    /// directory); a run that stops early is recorded with `complete: false`.
    #[arg(long, help_heading = "Output")]
    record: Option<PathBuf>,
    /// Deliver the frames of a recorded source at the pace of their time stamps (as a camera
    /// would), instead of as fast as they are processed. A loop that falls behind catches up
    /// without shortening a gap of the recording (a dropped frame stays a gap the watchdog
    /// sees).
    #[arg(long, help_heading = "Source")]
    realtime: bool,
    /// Show a window (OpenCV highgui) with the live image, the tracked features (cyan;
    /// re-acquired magenta), their targets (green squares, joined by yellow segments), the
    /// features dropped on this frame (red), the FoV wrapping ellipses of the current and
    /// target sets, and the state. `q` or Esc, or
    /// closing the window, stops the run (zero twist; exit 0). Needs a display; without
    /// `--view`, the one-line status goes to standard error.
    #[arg(long, help_heading = "Output")]
    view: bool,
    /// Front-end and law settings, as for replay (defaults from the target's recording).
    #[command(flatten)]
    opts: ReplayOpts,
    /// Read options from a TOML file: `key = value` per option, the keys the long flags
    /// without `--` (`max_linear = 0.05`, `robot = "udp:127.0.0.1:9000"`, `fov_guard = true`;
    /// `-` or `_` alike). Flags on the command line override the file; an unknown key is an
    /// error. Relative paths are relative to the current directory, as on the command line.
    #[arg(long, value_name = "FILE.toml", help_heading = "Config file")]
    #[allow(dead_code)] // read before parsing, by cli::config::expand
    config: Option<PathBuf>,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

impl Servo {
    fn run(self) -> anyhow::Result<i32> {
        // INT, TERM, HUP and QUIT from here on stop the run with a zero twist.
        vs3d::robot::signals::install().context("cannot install the signal handlers")?;
        // Every setting is checked before the robot output opens (nothing is sent on a bad one).
        if self.opts.last_frame.is_some() {
            bail!("--last-frame is a replay setting; live servo takes the source's frames as they come: use --frames N to stop after N frames");
        }
        self.src.check_loop()?;
        let hand_eye = match &self.hand_eye {
            Some(p) => Some(
                vs3d::dataset::visp::read_pose(p)
                    .with_context(|| format!("--hand-eye {}", p.display()))?,
            ),
            None => None,
        };
        let saturation = Saturation::new(self.max_linear, self.max_angular.to_radians())?;
        let (tseq, mut cfg) = self.opts.prepare(&self.target)?;
        cfg.saturation = saturation;
        if let Some(r) = cfg.tracking.reacquire.as_mut() {
            // Live: a re-acquisition (~0.1 s) must not stall the frame loop.
            r.background = true;
        }
        if let Some(rec) = &self.record {
            refuse_record_over(rec, "--target", &self.target)?;
            if let Some(dir) = self.src.source.strip_prefix("dataset:") {
                refuse_record_over(rec, "--source", Path::new(dir))?;
            }
            if let Some(out) = &self.out {
                if rec == out
                    || (rec.exists()
                        && std::fs::canonicalize(rec).ok() == std::fs::canonicalize(out).ok())
                {
                    bail!("--record and --out are the same directory ({}): a recording goes into a directory of its own; pass another --record", rec.display());
                }
            }
            // A new or empty directory, checked before anything is sent.
            vs3d::dataset::writer::check_new_recording_dir(rec)?;
        }
        let target = match cfg.target_frame {
            Some(ix) => {
                let m = tseq.frame_by_index(ix).with_context(|| {
                    format!(
                        "--target-frame {ix}: no frame with that index in {}",
                        self.target.display()
                    )
                })?;
                tseq.load(m, "target")?
            }
            None => match &tseq.target {
                Some(m) => tseq.load(m, "target")?,
                None => bail!(
                    "{} has no target view: pass --target-frame K",
                    self.target.display()
                ),
            },
        };
        // The window opens before the robot output: no display (or a display nobody serves)
        // is an error before anything is sent.
        let window = if self.view {
            Some(super::view::ViewProcess::open("vs3d live servo")?)
        } else {
            None
        };
        // The robot output opens before the source: a camera that never delivers (no
        // camera_info, no publisher) or bad frames still end in a zero twist (SafeOutput sends
        // one when it is stopped or dropped, whatever path leaves this function).
        let sink = super::common::open_robot(
            &self.robot,
            super::common::ros_domain(self.src.ros_domain)?,
        )?;
        let out = Arc::new(Mutex::new(SafeOutput::new(sink, saturation, hand_eye)));
        let mut source = self.src.open()?;
        // A signal while the source opened (a camera can take seconds).
        vs3d::robot::signals::check()?;
        let k = source.info().colour;
        let kt = tseq.colour;
        let same = |a: f64, b: f64| (a - b).abs() <= 1e-3 * a.abs().max(1.0);
        if (k.width, k.height) != (kt.width, kt.height)
            || !(same(k.fx, kt.fx) && same(k.fy, kt.fy) && same(k.cx, kt.cx) && same(k.cy, kt.cy))
        {
            bail!(
                "the target ({}×{}, f = {:.2}/{:.2}, c = {:.2}/{:.2}) was not taken by this source's camera ({}×{}, f = {:.2}/{:.2}, c = {:.2}/{:.2}): capture the target with the same camera and stream settings",
                kt.width, kt.height, kt.fx, kt.fy, kt.cx, kt.cy, k.width, k.height, k.fx, k.fy, k.cx, k.cy
            );
        }
        let mut tracker =
            VisualTracker::new(&cfg.tracking, &k, &cfg.matcher, &target.grey, &target.depth)?;
        let mut viewer = window.map(|w| LiveView::new(w, &k));
        if let Some(d) = &self.out {
            ensure_dir(d)?;
            // An earlier run's CSV must not sit beside this run's live.json.
            for stale in ["live.csv", "live.csv.partial"] {
                remove_if_file(&d.join(stale))?;
            }
        }
        let mut csv = match &self.out {
            Some(d) => {
                let f = RowCsv::create(&d.join("live.csv"), &["latency_ms"])
                    .with_context(|| format!("{}", d.join("live.csv").display()))?;
                Some(f)
            }
            None => None,
        };
        let mut recorder = match &self.record {
            Some(d) => {
                ensure_dir(d)?;
                let rec = serde_json::json!({"by": format!("vs3d live servo {}", env!("CARGO_PKG_VERSION")), "source": source.info().description});
                // The frame rate is measured from the stamps when the recording is finished.
                let mut w = SequenceWriter::create(d, k, 30.0, Some(rec))?;
                w.write_target(
                    &target.grey,
                    &target.depth.data,
                    target.world_from_cam.as_ref(),
                )?;
                Some(w)
            }
            None => None,
        };

        let dog = Watchdog::start(
            out.clone(),
            // Automatic: the longest automatic timeout until the frame period is measured (the
            // first interval of a slow camera must not trip it).
            Duration::from_millis(self.watchdog_ms.unwrap_or(WATCHDOG_AUTO_MS.1)),
        );
        let mut period = FramePeriod::default();
        let mut watchdog_warning: Option<String> = None;
        let t_start = Instant::now();
        let first = match source.next_frame() {
            Ok(Some(f)) => f,
            Ok(None) => {
                out.lock().expect("output").stop(0.0, 0)?;
                bail!("--source {}: no frames", self.src.source)
            }
            Err(e) => {
                out.lock().expect("output").stop(0.0, 0)?;
                return Err(anyhow::Error::new(e).context(format!("--source {}", self.src.source)));
            }
        };
        dog.feed();
        let first_stamp = first.stamp;
        // When the frame the runner is working on arrived (set by TimedSource; the first frame's
        // latency also includes the initial matching).
        let arrived = std::rc::Rc::new(std::cell::Cell::new(Instant::now()));
        let reacquire = cfg.tracking.reacquire.is_some();
        let (matching, first_error, mut guard) = match first_match(&mut tracker, &first, reacquire)
        {
            Ok(FirstMatch::Matched(m)) => {
                let guard = if self.fov_guard {
                    Some(FovGuard::new(&k, &m.initial, &m.targets, self.margin)?)
                } else {
                    None
                };
                (m.report, None, guard)
            }
            Ok(FirstMatch::Holding { report, error }) => (report, Some(error), None),
            Err(e) => {
                out.lock()
                    .expect("output")
                    .stop(first.stamp, first.number)?;
                return Err(e.into());
            }
        };
        vs3d::robot::signals::check()?;
        let run_cfg = RunConfig {
            law: cfg.law,
            saturation,
            hold_timeout: Some(self.reacquire_timeout),
            reacquire: cfg.tracking.reacquire.is_some(),
        };
        let world_from_des = target.world_from_cam;
        let mut latencies: Vec<f64> = Vec::new();
        let mut prev: Option<u64> = None;
        let mut sent = 0usize;
        let mut stamps: (f64, f64) = (first_stamp, first_stamp);
        let headless = !std::io::IsTerminal::is_terminal(&std::io::stderr());
        let mut last_status = Instant::now();
        let mut quit_from_view = false;
        let frames_limit = self.frames;
        let mut frames_done = false;
        let explicit_watchdog = self.watchdog_ms;
        let mut observe = |o: &Outcome| -> Result<(), String> {
            dog.feed();
            // A stop signal: nothing more goes out (the watchdog thread has sent the zero).
            if let Some(i) = vs3d::robot::signals::received() {
                return Err(format!(
                    "interrupted ({})",
                    vs3d::robot::signals::signal_name(i.signal)
                ));
            }
            // The watchdog follows the frame period (or warns when a given one is too short).
            if let Some(p) = period.arrived(arrived.get()) {
                match explicit_watchdog {
                    None => dog.set_timeout(auto_timeout(p)),
                    Some(ms) if watchdog_warning.is_none() && p > Duration::from_millis(ms) => {
                        let w = format!(
                            "frames arrive every {:.0} ms, longer than --watchdog-ms {ms}: the robot sees a zero twist between frames (tracking, zero, tracking, ...); leave --watchdog-ms unset (it follows the frame period) or raise it",
                            p.as_secs_f64() * 1e3
                        );
                        errln!("\nwarning: {w}");
                        watchdog_warning = Some(w);
                    }
                    Some(_) => {}
                }
            }
            let state: OutputState = o.step.state.into();
            let msg = out
                .lock()
                .map_err(|_| "robot output lock poisoned".to_string())?
                .command(o.frame.stamp, o.frame.number, state, &o.twist)
                .map_err(|e| {
                    format!("the robot output failed ({e}); a zero twist was tried last")
                })?;
            sent += 1;
            stamps.1 = o.frame.stamp;
            let latency = arrived.get().elapsed().as_secs_f64() * 1e3;
            latencies.push(latency);
            let row = ReplayRow::from_outcome(o, world_from_des.as_ref(), prev);
            prev = Some(o.frame.number);
            if let Some(f) = csv.as_mut() {
                f.write_row(&row, &[format!("{latency:.3}")])
                    .map_err(|e| format!("live.csv: {e}"))?;
            }
            if let Some(w) = recorder.as_mut() {
                w.push(
                    o.frame.number,
                    o.frame.stamp,
                    &o.frame.grey,
                    &o.frame.depth.data,
                    o.frame.world_from_cam.as_ref(),
                    Some(msg.twist),
                )
                .map_err(|e| format!("--record: {e}"))?;
            }
            if last_status.elapsed() > Duration::from_millis(500) || o.index == 0 {
                last_status = Instant::now();
                let line = format!(
                    "frame {:>6}  {:<10}  n = {:>3}  |e| = {}  |v| = {:.4} m/s  |w| = {:.2} deg/s  latency {:.1} ms",
                    o.frame.number,
                    state_name(state),
                    row.n_features,
                    o.norms.map_or("-".to_string(), |n| format!("{:.4} m", n.0)),
                    o.twist.v.norm(),
                    o.twist.w.norm().to_degrees(),
                    latency
                );
                if headless {
                    errln!("{line}");
                } else {
                    err!("\r{line}");
                }
            }
            if let Some(v) = viewer.as_mut() {
                let caption = format!(
                    "frame {}  {}  n = {}  |e| = {}\n|v| = {:.4} m/s  |w| = {:.2} deg/s  latency {:.1} ms",
                    o.frame.number,
                    state_name(state).to_uppercase(),
                    row.n_features,
                    o.norms.map_or("-".to_string(), |n| format!("{:.4} m", n.0)),
                    o.twist.v.norm(),
                    o.twist.w.norm().to_degrees(),
                    latency
                );
                match v.show(o, &caption) {
                    Ok(true) => {
                        quit_from_view = true;
                        return Err(QUIT_FROM_VIEW.into());
                    }
                    Ok(false) => {}
                    Err(e) => {
                        // A dead display: the robot stops now, not at the end of the run.
                        if let Ok(mut output) = out.lock() {
                            let (stamp, frame) =
                                output.last().map_or((0.0, 0), |m| (m.stamp, m.frame));
                            let _ = output.stop(stamp, frame);
                        }
                        return Err(format!("{e:#}"));
                    }
                }
            }
            if frames_limit.is_some_and(|n| sent as u64 >= n) {
                frames_done = true;
                return Err(FRAMES_DONE.into());
            }
            Ok(())
        };
        let end = {
            let mut src = TimedSource {
                inner: source.as_mut(),
                arrived: arrived.clone(),
                pace: self.realtime.then_some((Instant::now(), first_stamp)),
                last: None,
            };
            run(
                &mut src,
                &mut tracker,
                first,
                &run_cfg,
                guard.as_mut(),
                &mut observe,
            )
        };
        // The last message is a zero twist, whatever happened.
        let (last_stamp, last_frame) = out
            .lock()
            .ok()
            .and_then(|o| o.last().map(|m| (m.stamp, m.frame)))
            .unwrap_or((0.0, 0));
        let stop_result = out.lock().expect("output").stop(last_stamp, last_frame);
        let watchdog_fired = dog.fired();
        let watchdog_final_ms = dog.timeout().as_secs_f64() * 1e3;
        drop(dog);
        let (delivered, watchdog_zeros, send_failures) = out
            .lock()
            .map(|o| (o.delivered(), o.watchdog_zeros(), o.failed()))
            .unwrap_or((0, 0, 0));
        if !headless {
            errln!();
        }
        let interrupted = vs3d::robot::signals::received();
        // `--frames N` reached is a complete run, not a stop.
        let stop_reason = match interrupted {
            Some(i) => Some(format!(
                "interrupted ({})",
                vs3d::robot::signals::signal_name(i.signal)
            )),
            None => end.stop_reason.clone().filter(|_| !frames_done),
        };
        let complete = stop_reason.is_none();
        if let Some(f) = csv {
            let f = f.finish().context("live.csv")?;
            if complete {
                f.commit()?;
            } else if let Some(d) = &self.out {
                f.commit_as(&d.join("live.csv.partial"))?;
            }
        }
        let recording = match recorder {
            Some(mut w) => {
                // The source's frame rate, from the stamps (a 15 fps camera is recorded as 15).
                if let Some(fps) =
                    vs3d::dataset::fps_from_span(w.frames_written(), stamps.1 - stamps.0)
                {
                    w.set_fps(fps);
                }
                let m = match &stop_reason {
                    None => w.finish()?,
                    Some(r) => w.finish_incomplete(r)?,
                };
                Some(m.display().to_string())
            }
            None => None,
        };
        latencies.sort_by(|a, b| a.total_cmp(b));
        let summary = serde_json::json!({
            "source": self.src.source, "target": self.target.display().to_string(), "robot": self.robot,
            "frame_id": if self.hand_eye.is_some() { "ee" } else { "camera" },
            "frames": end.frames, "commands_sent": delivered, "commands_from_frames": sent,
            "watchdog_zeros": watchdog_zeros, "send_failures": send_failures,
            "complete": complete, "stop_reason": stop_reason,
            "interrupted": interrupted.map(|i| vs3d::robot::signals::signal_name(i.signal)),
            "watchdog_fired": watchdog_fired,
            "watchdog_ms": watchdog_final_ms, "watchdog_auto": self.watchdog_ms.is_none(),
            "watchdog_warning": watchdog_warning,
            "frame_period_ms": period.median().map(|p| p.as_secs_f64() * 1e3),
            "matching": matching, "initial_match_error": first_error,
            "drops": tracker.book.drops, "reacquisition": tracker.stats,
            "holding_frames": end.holding_frames, "holding_time_s": end.holding_time,
            "latency_ms": {"p50": percentile(&latencies, 0.5), "p99": percentile(&latencies, 0.99), "max": latencies.last().copied().unwrap_or(0.0)},
            "wall_time_s": t_start.elapsed().as_secs_f64(),
            "max_linear_m_s": saturation.max_linear, "max_angular_deg_s": self.max_angular,
            "lambda": cfg.law.gain.max(), "law": cfg.law,
            "recording": recording,
        });
        if let Some(d) = &self.out {
            vs3d::report::write_json(&d.join("live.json"), &summary)?;
        }
        // With `--robot stdout` standard output is the command stream: the summary goes to
        // standard error there.
        let text = if self.json {
            serde_json::to_string_pretty(&summary)?
        } else {
            summary_text(&summary)
        };
        // (A closed stream is reported once at exit, see `cli::out`.)
        if self.robot == "stdout" {
            errln!("{text}");
        } else {
            outln!("{text}");
        }
        stop_result.context("the final zero twist could not be sent")?;
        Ok(match interrupted {
            Some(i) => i.exit_code(),
            None if complete || quit_from_view => 0,
            None => 3,
        })
    }
}

/// `--record DIR` must not write into the sequence the run reads (`what` is its flag).
fn refuse_record_over(record: &Path, what: &str, read: &Path) -> anyhow::Result<()> {
    let canon = |p: &Path| std::fs::canonicalize(p).ok();
    if let (Some(r), Some(d)) = (canon(record), canon(read)) {
        if r == d || d.starts_with(&r) {
            bail!(
                "--record {} is the directory of {what} {}: recording there would overwrite what the run reads; record into a new directory",
                record.display(),
                read.display()
            );
        }
    }
    Ok(())
}

fn remove_if_file(p: &Path) -> anyhow::Result<()> {
    match std::fs::remove_file(p) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(anyhow::Error::new(e)
            .context(format!("cannot remove the earlier run's {}", p.display()))),
    }
}

/// The summary as text, as `simulate` and `replay` print theirs.
fn summary_text(s: &serde_json::Value) -> String {
    let f = |k: &str| s[k].as_f64().unwrap_or(0.0);
    let u = |k: &str| s[k].as_u64().unwrap_or(0);
    let mut t = String::new();
    let outcome = if s["complete"].as_bool() == Some(true) {
        "complete".to_string()
    } else {
        format!(
            "stopped: {}",
            s["stop_reason"].as_str().unwrap_or("unknown")
        )
    };
    t.push_str(&format!("run:              {outcome}\n"));
    t.push_str(&format!(
        "frames:           {} from {}, {:.1} s wall time\n",
        u("frames"),
        s["source"].as_str().unwrap_or(""),
        f("wall_time_s")
    ));
    t.push_str(&format!(
        "robot:            {} ({} frame): {} commands sent ({} from frames, {} watchdog zeros, the final zero){}\n",
        s["robot"].as_str().unwrap_or(""),
        s["frame_id"].as_str().unwrap_or(""),
        u("commands_sent"),
        u("commands_from_frames"),
        u("watchdog_zeros"),
        match u("send_failures") {
            0 => String::new(),
            n => format!(", {n} sends failed"),
        }
    ));
    t.push_str(&format!(
        "limits:           {:.3} m/s, {:.1} deg/s, lambda {}\n",
        f("max_linear_m_s"),
        f("max_angular_deg_s"),
        f("lambda")
    ));
    t.push_str(&format!(
        "watchdog:         {:.0} ms{}{}\n",
        f("watchdog_ms"),
        if s["watchdog_auto"].as_bool() == Some(true) {
            match s["frame_period_ms"].as_f64() {
                Some(p) => format!(" (automatic: frame period {p:.1} ms)"),
                None => " (automatic)".into(),
            }
        } else {
            String::new()
        },
        if s["watchdog_fired"].as_bool() == Some(true) {
            ", fired"
        } else {
            ""
        }
    ));
    if let Some(w) = s["watchdog_warning"].as_str() {
        t.push_str(&format!("warning:          {w}\n"));
    }
    t.push_str(&format!(
        "holding:          {} frames, {:.2} s\n",
        u("holding_frames"),
        f("holding_time_s")
    ));
    let l = &s["latency_ms"];
    t.push_str(&format!(
        "latency:          p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms (frame in → command out)\n",
        l["p50"].as_f64().unwrap_or(0.0),
        l["p99"].as_f64().unwrap_or(0.0),
        l["max"].as_f64().unwrap_or(0.0)
    ));
    if let Some(r) = s["recording"].as_str() {
        t.push_str(&format!("recording:        {r}\n"));
    }
    t.truncate(t.trim_end().len());
    t
}

/// How the runner is told that `--frames N` were served (not a stop: the run is complete).
const FRAMES_DONE: &str = "--frames reached";

/// The stop reason when the user quits from the `--view` window.
const QUIT_FROM_VIEW: &str = "stopped from the view (q, Esc or window closed)";

/// The `--view` window and what it draws beside the frame: the FoV ellipses of the current and
/// target sets (with the larger wrapping radius of the two, as in the key frames) and the ids
/// that came from a re-acquisition.
struct LiveView {
    window: super::view::ViewProcess,
    k: vs3d::camera::Intrinsics,
    reacquired: Vec<u64>,
}

impl LiveView {
    fn new(window: super::view::ViewProcess, k: &vs3d::camera::Intrinsics) -> Self {
        LiveView {
            window,
            k: *k,
            reacquired: Vec::new(),
        }
    }

    /// Draw and show one frame; `true` when the user asked to quit.
    fn show(&mut self, o: &Outcome, caption: &str) -> anyhow::Result<bool> {
        use vs3d::fov::{ellipse_at, shared_radius};
        use vs3d::geometry::centroid;
        self.reacquired
            .extend(o.step.added.iter().map(|(id, _)| *id));
        let (tracked, ellipses) = match &o.step.frame {
            Some(f) => {
                let tracked: Vec<(u64, f64, f64)> = f
                    .set
                    .ids
                    .iter()
                    .zip(&f.pixels)
                    .map(|(id, (u, v))| (*id, *u, *v))
                    .collect();
                let radius = shared_radius(&f.set.current, &f.set.target);
                let ell =
                    |pts: &[nalgebra::Vector3<f64>]| ellipse_at(&self.k, centroid(pts), radius);
                (tracked, (ell(&f.set.current), ell(&f.set.target)))
            }
            None => (Vec::new(), (None, None)),
        };
        let kept: std::collections::BTreeSet<u64> = tracked.iter().map(|t| t.0).collect();
        let dropped: Vec<(f64, f64)> = o
            .step
            .before
            .iter()
            .filter(|(id, _)| !kept.contains(id))
            .map(|(_, p)| *p)
            .collect();
        let (w, h) = (o.frame.depth.width, o.frame.depth.height);
        let overlay = vs3d::report::frames::Overlay {
            grey: &o.frame.grey,
            width: w,
            height: h,
            stride: w,
            tracked: &tracked,
            target: &o.target_px,
            dropped: &dropped,
            reacquired: &self.reacquired,
            current_ellipse: ellipses.0,
            target_ellipse: ellipses.1,
            swept: &[],
            caption,
        };
        let bgr = vs3d::report::frames::render_overlay(&overlay)?;
        Ok(self.window.show(&bgr, w, h)? == vs3d::vision::view::ViewEvent::Quit)
    }
}

fn state_name(s: OutputState) -> &'static str {
    match s {
        OutputState::Tracking => "tracking",
        OutputState::Reacquired => "reacquired",
        OutputState::Holding => "holding",
        OutputState::Watchdog => "watchdog",
        OutputState::Stopped => "stopped",
    }
}

/// A borrowed source, for the runner, that notes when each frame arrived (latency = frame
/// in → command out).
struct TimedSource<'a> {
    inner: &'a mut dyn FrameSource,
    arrived: std::rc::Rc<std::cell::Cell<Instant>>,
    /// `--realtime`: the wall time and stamp of the first frame.
    pace: Option<(Instant, f64)>,
    /// `--realtime`: when the previous frame was delivered, and its stamp.
    last: Option<(Instant, f64)>,
}

impl FrameSource for TimedSource<'_> {
    fn info(&self) -> &vs3d::source::SourceInfo {
        self.inner.info()
    }
    fn next_frame(&mut self) -> Result<Option<vs3d::source::SourceFrame>, SourceError> {
        let f = self.inner.next_frame();
        if let (Some((t0, s0)), Ok(Some(fr))) = (self.pace, &f) {
            // On the recording's clock from the first frame, and never sooner after the
            // previous delivery than the stamps are apart.
            let mut due = t0 + Duration::from_secs_f64((fr.stamp - s0).max(0.0));
            if let Some((w, s)) = self.last {
                due = due.max(w + Duration::from_secs_f64((fr.stamp - s).max(0.0)));
            }
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                // A stop signal cuts the wait short; the runner's next check ends the run.
                let _ = vs3d::robot::signals::sleep(wait);
            }
            self.last = Some((Instant::now(), fr.stamp));
        }
        self.arrived.set(Instant::now());
        f
    }
}
