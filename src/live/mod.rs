//! Live mode's driver: a frame source (a RealSense camera, a librealsense recording, ROS 2
//! camera topics, or a recorded sequence), the one runner, and the robot output behind its
//! safety rules (finite, saturated, watchdog, zero twist last), with `live.csv`/`live.json`
//! and the `--record` recording. `vs3d live servo` parses its flags into [`ServoOptions`] and
//! calls [`servo`]; the Python package can call the same function.
//!
//! - `source`: `--source SPEC` opened ([`open_source`]), and the timed view of a source the
//!   runner reads (arrival times for the latency, `--realtime` pacing);
//! - `start`: the checks and start-up before the first command (record directories, the
//!   target view against the source's camera, the outputs, the robot output and its watchdog,
//!   the first frame and its match);
//! - `driver`: what happens to each frame (watchdog period, the command, the CSV row, the
//!   recording, the status line, the `--view` window, `--frames N`);
//! - `summary`: the end of a run (the final zero, the files committed, `live.json`, the text
//!   summary, the exit code);
//! - `view`: the `--view` overlay, drawn for a [`Window`] the caller opens.
//!
//! Nothing here prints: the status line and warnings go to [`Hooks`].

mod driver;
mod source;
mod start;
mod summary;
mod view;

pub use source::{open_source, SourceSpec};
pub use summary::summary_text;
pub use view::Window;

use crate::control::Saturation;
use crate::dataset::replay::ReplayConfig;
use crate::dataset::Sequence;
use crate::geometry::Rigid;
use crate::robot::signals::Interrupted;
use std::path::PathBuf;
use thiserror::Error;

/// Why a live run could not start or finish.
#[derive(Debug, Error)]
pub enum LiveError {
    /// A setting, input or output failed; the message says which and what to do.
    #[error("{0}")]
    Failed(String),
    /// A stop signal arrived before the loop (the exit code is 128 + its number).
    #[error(transparent)]
    Interrupted(#[from] Interrupted),
}

/// `e` and its sources, joined by `: ` (as the command line prints an error chain).
pub(crate) fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        s.push_str(": ");
        s.push_str(&c.to_string());
        src = c.source();
    }
    s
}

/// Errors with what failed in front (`what: error: its sources`).
pub(crate) trait Context<T> {
    /// `what: the error`.
    fn ctx(self, what: impl FnOnce() -> String) -> Result<T, LiveError>;
    /// The error as it is.
    fn plain(self) -> Result<T, LiveError>;
}

impl<T, E: std::error::Error> Context<T> for Result<T, E> {
    fn ctx(self, what: impl FnOnce() -> String) -> Result<T, LiveError> {
        self.map_err(|e| LiveError::Failed(format!("{}: {}", what(), chain(&e))))
    }
    fn plain(self) -> Result<T, LiveError> {
        self.map_err(|e| LiveError::Failed(chain(&e)))
    }
}

fn fail<T>(msg: impl Into<String>) -> Result<T, LiveError> {
    Err(LiveError::Failed(msg.into()))
}

/// What `vs3d live servo` runs: everything but the front-end and law settings, which come as
/// a [`ReplayConfig`] (with the target's recording as defaults).
#[derive(Debug, Clone)]
pub struct ServoOptions {
    pub source: SourceSpec,
    /// The target view's directory (for messages and `live.json`).
    pub target: PathBuf,
    /// none | stdout | udp:HOST:PORT | ros2:TOPIC.
    pub robot: String,
    /// The ROS 2 domain of `ros2:` sources and robot outputs.
    pub ros_domain: u32,
    /// Stop after this many frames (exit 0).
    pub frames: Option<u64>,
    /// `ee_from_camera`: the twist goes out in the end-effector frame.
    pub hand_eye: Option<Rigid>,
    pub fov_guard: bool,
    /// FoV guard margin (px).
    pub margin: f64,
    /// Blend the FoV guard's phase 1 into the law with this time constant (s), the decay per
    /// frame from the measured frame interval; 0 = the paper's switch.
    pub fov_blend: f64,
    /// Speed limits (m/s, deg/s).
    pub max_linear: f64,
    pub max_angular_deg: f64,
    /// A fixed watchdog timeout (ms); `None` follows the frame period.
    pub watchdog_ms: Option<u64>,
    /// Hold (zero twist, re-acquiring) at most this long (s), then stop.
    pub reacquire_timeout: f64,
    /// `live.csv` and `live.json` go here.
    pub out: Option<PathBuf>,
    /// Record the stream in the dataset format here.
    pub record: Option<PathBuf>,
    /// Deliver a recording's frames at the pace of their stamps.
    pub realtime: bool,
}

impl ServoOptions {
    /// The saturation of the command (checked).
    pub fn saturation(&self) -> Result<Saturation, LiveError> {
        Saturation::new(self.max_linear, self.max_angular_deg.to_radians()).plain()
    }

    /// Whether the frames come at a pace of their own (a camera, ROS 2 topics, `--realtime`):
    /// re-acquisition then runs on the background worker, so that its ~0.1 s never stalls
    /// the frame loop. A recording read as fast as it is processed has no pace to keep: it
    /// re-acquires inline, frame for frame as `replay` does (the same rows, whatever the
    /// machine's load).
    pub fn paced(&self) -> bool {
        self.realtime || !self.source.is_recording()
    }
}

/// What the caller sees of a run while it goes.
pub struct Hooks<'a> {
    /// Opens the `--view` window (called before the robot output opens: no display is an
    /// error before anything is sent).
    pub window: Option<Box<dyn FnOnce() -> Result<Box<dyn Window>, String> + 'a>>,
    /// The one-line status: on the first frame, then at most every 0.5 s.
    pub status: &'a mut dyn FnMut(&str),
    /// A warning during the run (a `--watchdog-ms` shorter than the frame period).
    pub warning: &'a mut dyn FnMut(&str),
}

/// How a run ended.
#[derive(Debug)]
pub struct ServoEnd {
    /// The summary, as written to `live.json`.
    pub summary: serde_json::Value,
    /// The exit code: 0 complete (end of stream, `--frames N`, quit from the view), 3 a stop,
    /// 128 + the signal's number on a signal.
    pub code: i32,
    /// The final zero twist could not be sent (why); the run is then an error, after the
    /// summary.
    pub final_zero_error: Option<String>,
}

/// Servo to the target view `target_seq` with the settings `cfg` (front end, law, target
/// frame) and `opts`. Every setting is checked before the robot output opens; the robot
/// output opens before the source (a source that never delivers still ends in a zero twist);
/// the last command is a zero twist, whatever happens.
pub fn servo(
    opts: &ServoOptions,
    target_seq: &Sequence,
    cfg: ReplayConfig,
    hooks: Hooks,
) -> Result<ServoEnd, LiveError> {
    let started = start::start(opts, target_seq, cfg, hooks.window)?;
    let mut lp = driver::FrameLoop::new(opts, started.outputs, hooks.status, hooks.warning);
    let end = driver::run(opts, &mut lp, started.run)?;
    summary::finish(opts, lp, end)
}
