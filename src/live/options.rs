//! What a live run is told ([`ServoOptions`], [`Hooks`]) and what it returns ([`ServoEnd`]).

use super::error::{Context, LiveError};
use super::source::SourceSpec;
use super::view::Window;
use crate::control::Saturation;
use crate::geometry::Rigid;
use std::path::PathBuf;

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

/// Opens the `--view` window (an error says why it could not).
pub type OpenWindow<'a> = Box<dyn FnOnce() -> Result<Box<dyn Window>, String> + 'a>;

/// What the caller sees of a run while it goes.
pub struct Hooks<'a> {
    /// Opens the `--view` window (called before the robot output opens: no display is an
    /// error before anything is sent).
    pub window: Option<OpenWindow<'a>>,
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
