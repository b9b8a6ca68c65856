//! `vs3d live capture-target` and `vs3d live servo`: a frame source (a RealSense camera, a
//! librealsense recording, ROS 2 camera topics, or a recorded vs3d/ViSP sequence), the one
//! runner, and the robot output behind its safety rules (finite, saturated, watchdog, zero
//! twist last).

use super::args::*;
use super::replay::ReplayOpts;
use anyhow::{bail, Context};
use clap::{Args, Subcommand};
use std::path::PathBuf;
use vs3d::dataset::SequenceWriter;
use vs3d::live::{Hooks, LiveError, OpenWindow, ServoOptions, SourceSpec, Window};
use vs3d::source::FrameSource;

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
    /// The library's source specification.
    fn spec(&self) -> SourceSpec {
        SourceSpec {
            spec: self.source.clone(),
            colour_topic: self.colour_topic.clone(),
            depth_topic: self.depth_topic.clone(),
            info_topic: self.info_topic.clone(),
            timeout_s: self.source_timeout,
            looped: self.looped,
        }
    }

    /// Open `--source SPEC`.
    fn open(&self) -> anyhow::Result<Box<dyn FrameSource>> {
        let spec = self.spec();
        spec.check_loop().map_err(lib_error)?;
        let domain = if spec.spec == "ros2" || spec.spec.starts_with("ros2:") {
            super::common::ros_domain(self.ros_domain)?
        } else {
            0
        };
        vs3d::live::open_source(&spec, domain).map_err(lib_error)
    }
}

/// A library error as the command line reports it (a stop signal keeps its exit code).
fn lib_error(e: LiveError) -> anyhow::Error {
    match e {
        LiveError::Interrupted(i) => anyhow::Error::new(i),
        e => anyhow::Error::new(e),
    }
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
/// Re-acquisition runs on a background thread when the frames come at a pace of their own (a
/// camera, ROS 2, `--realtime`); a recording read as fast as it is processed re-acquires
/// inline, frame for frame as `replay` does.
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
    /// With --fov-guard: blend phase 1 into the law with this time constant (s) instead of
    /// switching in one frame (the twist is continuous at the switch, the difference to the
    /// law decays as e^(−t/T), t measured from the frames' stamps: the decay per frame is
    /// e^(−Δt/T) with Δt the interval since the previous frame). 0 = the paper's switch.
    #[arg(long, value_name = "T", default_value = "0", value_parser = parse_non_negative, requires = "fov_guard", help_heading = "Law")]
    fov_blend: f64,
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

impl Servo {
    /// The library's options from the flags (`--hand-eye` read).
    fn options(&self, source: SourceSpec) -> anyhow::Result<ServoOptions> {
        let hand_eye = match &self.hand_eye {
            Some(p) => Some(
                vs3d::dataset::visp::read_pose(p)
                    .with_context(|| format!("--hand-eye {}", p.display()))?,
            ),
            None => None,
        };
        Ok(ServoOptions {
            source,
            target: self.target.clone(),
            robot: self.robot.clone(),
            ros_domain: super::common::ros_domain(self.src.ros_domain)?,
            frames: self.frames,
            hand_eye,
            fov_guard: self.fov_guard,
            margin: self.margin,
            fov_blend: self.fov_blend,
            max_linear: self.max_linear,
            max_angular_deg: self.max_angular,
            watchdog_ms: self.watchdog_ms,
            reacquire_timeout: self.reacquire_timeout,
            out: self.out.clone(),
            record: self.record.clone(),
            realtime: self.realtime,
        })
    }

    fn run(self) -> anyhow::Result<i32> {
        // INT, TERM, HUP and QUIT from here on stop the run with a zero twist.
        vs3d::robot::signals::install().context("cannot install the signal handlers")?;
        // Every setting is checked before the robot output opens (nothing is sent on a bad one).
        if self.opts.last_frame.is_some() {
            bail!("--last-frame is a replay setting; live servo takes the source's frames as they come: use --frames N to stop after N frames");
        }
        let source = self.src.spec();
        source.check_loop().map_err(lib_error)?;
        let opts = self.options(source)?;
        let saturation = opts.saturation().map_err(lib_error)?;
        let (tseq, mut cfg) = self.opts.prepare(&self.target)?;
        cfg.saturation = saturation;
        let headless = !std::io::IsTerminal::is_terminal(&std::io::stderr());
        let mut printed = false;
        let mut status = |line: &str| {
            printed = true;
            if headless {
                errln!("{line}");
            } else {
                err!("\r{line}");
            }
        };
        let mut warning = |w: &str| errln!("\nwarning: {w}");
        let window: Option<OpenWindow> = if self.view {
            Some(Box::new(|| {
                super::view::ViewProcess::open("vs3d live servo")
                    .map(|w| Box::new(ChildWindow(w)) as Box<dyn Window>)
                    .map_err(|e| format!("{e:#}"))
            }))
        } else {
            None
        };
        let hooks = Hooks {
            window,
            status: &mut status,
            warning: &mut warning,
        };
        let end = vs3d::live::servo(&opts, &tseq, cfg, hooks);
        if printed && !headless {
            errln!();
        }
        let end = end.map_err(lib_error)?;
        // With `--robot stdout` standard output is the command stream: the summary goes to
        // standard error there.
        let text = if self.json {
            serde_json::to_string_pretty(&end.summary)?
        } else {
            vs3d::live::summary_text(&end.summary)
        };
        // (A closed stream is reported once at exit, see `cli::out`.)
        if self.robot == "stdout" {
            errln!("{text}");
        } else {
            outln!("{text}");
        }
        if let Some(e) = end.final_zero_error {
            bail!("the final zero twist could not be sent: {e}");
        }
        Ok(end.code)
    }
}

/// The `--view` window's child process as the library's window.
struct ChildWindow(super::view::ViewProcess);

impl Window for ChildWindow {
    fn show(&mut self, bgr: &[u8], width: u32, height: u32) -> Result<bool, String> {
        self.0
            .show(bgr, width, height)
            .map(|e| e == vs3d::vision::view::ViewEvent::Quit)
            .map_err(|e| format!("{e:#}"))
    }
}
