//! The velocity output to a robot: one message per frame through a [`TwistSink`], behind a
//! [`SafeOutput`] that makes every command finite and saturated, numbers them, and guarantees
//! that the last message a sink receives is a zero twist (on a normal end, on every error
//! path, and when dropped). A [`Watchdog`] sends a zero twist when no fresh frame came within
//! its timeout.
//!
//! Sinks: `none` (dry run), `stdout` (JSON lines), `udp:HOST:PORT` (one JSON datagram per
//! frame). The message is, on one line:
//!
//! ```json
//! {"version":1,"seq":N,"stamp":SECONDS,"frame":K,"frame_id":"camera","state":"tracking",
//!  "twist":[vx,vy,vz,wx,wy,wz]}
//! ```
//!
//! in m/s and rad/s, `seq` strictly increasing from 0, `frame_id` `camera` or `ee` (with a
//! hand-eye transform, [`crate::control::twist_in_frame`]), `state` one of [`OutputState`].
//! Pure Rust over `std::net`; ROS 2 sinks plug in through the same trait.

#[cfg(feature = "ros2")]
pub mod ros2;
pub mod signals;
pub mod sinks;
pub mod watchdog;

pub use sinks::{open_sink, open_sink_in_domain, MemorySink, NullSink, StdoutSink, UdpSink};
pub use watchdog::Watchdog;

use crate::control::{Saturation, Twist};
use crate::trace::TrackState;
use serde::Serialize;
use thiserror::Error;

/// The version of the message format.
pub const MESSAGE_VERSION: u32 = 1;

#[derive(Debug, Error)]
pub enum SinkError {
    #[error("robot output {spec:?}: {msg}")]
    Spec { spec: String, msg: String },
    #[error("robot output {sink}: {source}")]
    Io {
        sink: String,
        #[source]
        source: std::io::Error,
    },
}

/// The frame the twist is expressed in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum FrameId {
    #[serde(rename = "camera")]
    Camera,
    #[serde(rename = "ee")]
    EndEffector,
}

/// Why this command was sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum OutputState {
    /// The law's twist on a tracked frame.
    Tracking,
    /// Features were re-acquired on this frame (the law's twist).
    Reacquired,
    /// Fewer than 3 usable features: zero twist while re-acquiring.
    Holding,
    /// No fresh frame within the watchdog's timeout: zero twist.
    Watchdog,
    /// The end (end of stream, error, signal, exit): zero twist, the last message.
    Stopped,
}

impl From<TrackState> for OutputState {
    fn from(s: TrackState) -> Self {
        match s {
            TrackState::Tracking => OutputState::Tracking,
            TrackState::Reacquired => OutputState::Reacquired,
            TrackState::Holding => OutputState::Holding,
        }
    }
}

/// One message to the robot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TwistMessage {
    pub version: u32,
    pub seq: u64,
    /// Time stamp of the frame the command was computed from (s; the source's clock).
    pub stamp: f64,
    /// The source's frame number.
    pub frame: u64,
    pub frame_id: FrameId,
    pub state: OutputState,
    /// `[vx, vy, vz, wx, wy, wz]` (m/s, rad/s), finite and saturated.
    pub twist: [f64; 6],
}

impl TwistMessage {
    /// The message as one line of JSON (no newline).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a message of numbers and names always serialises")
    }
    pub fn is_zero(&self) -> bool {
        self.twist.iter().all(|x| *x == 0.0)
    }
}

/// Where commands go.
pub trait TwistSink: Send {
    fn send(&mut self, msg: &TwistMessage) -> Result<(), SinkError>;
    /// A name for messages (`udp:127.0.0.1:9000`, `stdout`, ...).
    fn describe(&self) -> String;
    /// Receivers known to be listening, for outputs that can tell (a DDS topic's matched
    /// readers); `None` when the output cannot know (UDP, stdout).
    fn listeners(&self) -> Option<u32> {
        None
    }
}

/// A sink behind the safety rules: every command finite and saturated (uniform scaling, as
/// [`Saturation::apply`]), `seq` strictly increasing, the frame expressed as configured, and a
/// zero twist last — sent by [`SafeOutput::stop`], or by `Drop` if nobody called it.
pub struct SafeOutput {
    sink: Box<dyn TwistSink>,
    saturation: Saturation,
    /// `ee_from_camera`, when commands go out in the end-effector frame.
    hand_eye: Option<crate::geometry::Rigid>,
    next_seq: u64,
    last: Option<TwistMessage>,
    stopped: bool,
    /// Messages the sink accepted, and how many of them the watchdog sent.
    delivered: u64,
    watchdog_zeros: u64,
    /// Sends the sink refused.
    failed: u64,
}

impl SafeOutput {
    pub fn new(
        sink: Box<dyn TwistSink>,
        saturation: Saturation,
        hand_eye: Option<crate::geometry::Rigid>,
    ) -> Self {
        SafeOutput {
            sink,
            saturation,
            hand_eye,
            next_seq: 0,
            last: None,
            stopped: false,
            delivered: 0,
            watchdog_zeros: 0,
            failed: 0,
        }
    }

    pub fn frame_id(&self) -> FrameId {
        match self.hand_eye {
            Some(_) => FrameId::EndEffector,
            None => FrameId::Camera,
        }
    }

    pub fn describe(&self) -> String {
        self.sink.describe()
    }

    /// The last message sent, if any.
    pub fn last(&self) -> Option<&TwistMessage> {
        self.last.as_ref()
    }

    /// Messages the sink accepted: every command, holding and watchdog zero, and the final
    /// zero once [`SafeOutput::stop`] ran.
    pub fn delivered(&self) -> u64 {
        self.delivered
    }

    /// Of [`SafeOutput::delivered`], the zero twists the watchdog sent.
    pub fn watchdog_zeros(&self) -> u64 {
        self.watchdog_zeros
    }

    /// Sends the sink refused (a closed pipe, a network error).
    pub fn failed(&self) -> u64 {
        self.failed
    }

    /// Whether the final zero twist was sent (or at least attempted).
    pub fn is_stopped(&self) -> bool {
        self.stopped
    }

    /// Send `msg`, counting it; remembered as the last message either way.
    fn deliver(&mut self, msg: TwistMessage) -> Result<(), SinkError> {
        let r = self.sink.send(&msg);
        self.last = Some(msg);
        match &r {
            Ok(()) => {
                self.delivered += 1;
                if msg.state == OutputState::Watchdog {
                    self.watchdog_zeros += 1;
                }
            }
            Err(_) => self.failed += 1,
        }
        r
    }

    /// Send the camera-frame twist `twist` computed from frame `frame` (stamp `stamp`): turned
    /// into the end-effector frame if configured, then saturated, then sent. States other than
    /// tracking/reacquired send zero. A non-finite twist is replaced by zero (and reported as
    /// `Err` after the zero went out). Returns the message sent.
    pub fn command(
        &mut self,
        stamp: f64,
        frame: u64,
        state: OutputState,
        twist: &Twist,
    ) -> Result<TwistMessage, SinkError> {
        if self.stopped {
            return Err(SinkError::Spec {
                spec: self.sink.describe(),
                msg: "a command after the final zero twist (the output is stopped)".into(),
            });
        }
        let moving = matches!(state, OutputState::Tracking | OutputState::Reacquired);
        let finite = twist.is_finite();
        let cam = if moving && finite {
            *twist
        } else {
            Twist::zero()
        };
        let out = match &self.hand_eye {
            Some(ee_from_cam) => crate::control::twist_in_frame(ee_from_cam, &cam),
            None => cam,
        };
        // Saturated in the frame it is sent in (the robot's limits apply there); `apply` also
        // turns anything non-finite into zero.
        let arr = self.saturation.apply(&out).twist.to_array();
        let msg = self.message(stamp, frame, state, arr);
        if let Err(e) = self.deliver(msg) {
            // The link failed on a command: the robot may still be moving on an earlier one, so
            // the final zero is tried at once (it may get through a transient failure), and the
            // output is stopped.
            let _ = self.stop(stamp, frame);
            return Err(e);
        }
        if !finite {
            return Err(SinkError::Spec {
                spec: self.sink.describe(),
                msg: format!(
                    "frame {frame}: the law's twist was not finite; a zero twist was sent instead"
                ),
            });
        }
        Ok(msg)
    }

    /// Send a zero twist (holding, watchdog) without stopping.
    pub fn zero(&mut self, stamp: f64, frame: u64, state: OutputState) -> Result<(), SinkError> {
        if self.stopped {
            return Ok(());
        }
        let msg = self.message(stamp, frame, state, [0.0; 6]);
        self.deliver(msg)
    }

    /// The final zero twist (state `stopped`); later commands are refused. Idempotent.
    pub fn stop(&mut self, stamp: f64, frame: u64) -> Result<(), SinkError> {
        if self.stopped {
            return Ok(());
        }
        self.stopped = true;
        let msg = self.message(stamp, frame, OutputState::Stopped, [0.0; 6]);
        self.deliver(msg)
    }

    fn message(
        &mut self,
        stamp: f64,
        frame: u64,
        state: OutputState,
        twist: [f64; 6],
    ) -> TwistMessage {
        let seq = self.next_seq;
        self.next_seq += 1;
        TwistMessage {
            version: MESSAGE_VERSION,
            seq,
            stamp: if stamp.is_finite() { stamp } else { 0.0 },
            frame,
            frame_id: self.frame_id(),
            state,
            twist,
        }
    }
}

impl Drop for SafeOutput {
    /// Whatever happened, the robot's last command is a zero twist.
    fn drop(&mut self) {
        if !self.stopped {
            let (stamp, frame) = self.last.map_or((0.0, 0), |m| (m.stamp, m.frame));
            let _ = self.stop(stamp, frame);
        }
    }
}

#[cfg(test)]
mod tests;
