//! `--source SPEC` opened, and the timed view of a source that the runner reads.

use super::error::{fail, Context, LiveError};
use crate::dataset::Sequence;
use crate::source::{FrameSource, SourceError, SourceFrame, SourceInfo};
use std::cell::Cell;
use std::path::Path;
use std::rc::Rc;
use std::time::{Duration, Instant};

/// Where frames come from: `realsense[:SERIAL]`, `playback:FILE`, `ros2[:PREFIX]` (with its
/// topics and timeout) or `dataset:DIR` (optionally looped).
#[derive(Debug, Clone)]
pub struct SourceSpec {
    pub spec: String,
    /// ros2: the colour, depth and camera_info topics (relative to the prefix unless
    /// absolute).
    pub colour_topic: String,
    pub depth_topic: String,
    pub info_topic: String,
    /// ros2: how long to wait for camera_info and for each pair (s).
    pub timeout_s: f64,
    /// dataset:DIR: play the recording again and again.
    pub looped: bool,
}

impl SourceSpec {
    /// A recording read frame by frame (`dataset:DIR`).
    pub fn is_recording(&self) -> bool {
        self.spec.starts_with("dataset:")
    }

    /// `--loop` needs a recording (checked before anything is sent).
    pub fn check_loop(&self) -> Result<(), LiveError> {
        if self.looped && !self.is_recording() {
            return fail(format!(
                "--loop plays a recording again and again: it needs --source dataset:DIR, not {}",
                self.spec
            ));
        }
        Ok(())
    }
}

/// Open the source `s` (`ros_domain`: the ROS 2 domain of `ros2:`).
pub fn open_source(s: &SourceSpec, ros_domain: u32) -> Result<Box<dyn FrameSource>, LiveError> {
    s.check_loop()?;
    let spec = s.spec.as_str();
    if spec == "ros2" || spec.starts_with("ros2:") {
        return open_ros2(s, ros_domain);
    }
    if let Some(dir) = spec.strip_prefix("dataset:") {
        let seq = Sequence::open(Path::new(dir), None).ctx(|| format!("--source {spec}"))?;
        let src = crate::dataset::source::DatasetSource::new(seq);
        return Ok(Box::new(if s.looped { src.looping() } else { src }));
    }
    if spec == "realsense" || spec.starts_with("realsense:") || spec.starts_with("playback:") {
        return open_realsense(spec);
    }
    fail(format!("--source {spec:?}: unknown source; use realsense[:SERIAL], playback:FILE, ros2[:PREFIX] or dataset:DIR"))
}

#[cfg(feature = "ros2")]
fn open_ros2(s: &SourceSpec, domain: u32) -> Result<Box<dyn FrameSource>, LiveError> {
    use crate::ros::{CameraTopics, DEFAULT_PREFIX};
    use crate::source::ros2::Ros2Source;
    let spec = s.spec.as_str();
    let prefix = spec.strip_prefix("ros2:").unwrap_or(DEFAULT_PREFIX);
    let topics = CameraTopics::with(
        prefix,
        Some(&s.colour_topic),
        Some(&s.depth_topic),
        Some(&s.info_topic),
    );
    let timeout = Duration::try_from_secs_f64(s.timeout_s)
        .map_err(|e| LiveError::Failed(format!("--source-timeout {}: {e}", s.timeout_s)))?;
    Ok(Box::new(
        Ros2Source::open(topics, domain, timeout).ctx(|| format!("--source {spec}"))?,
    ))
}

#[cfg(not(feature = "ros2"))]
fn open_ros2(s: &SourceSpec, _domain: u32) -> Result<Box<dyn FrameSource>, LiveError> {
    let spec = &s.spec;
    fail(format!("--source {spec}: this vs3d was built without ROS 2; run `scripts/setup --ros2`, then `cargo build --release --features ros2`"))
}

#[cfg(feature = "realsense")]
fn open_realsense(spec: &str) -> Result<Box<dyn FrameSource>, LiveError> {
    Ok(Box::new(
        crate::source::realsense::RealsenseSource::open(spec).ctx(|| format!("--source {spec}"))?,
    ))
}

#[cfg(not(feature = "realsense"))]
fn open_realsense(spec: &str) -> Result<Box<dyn FrameSource>, LiveError> {
    fail(format!("--source {spec}: this vs3d was built without RealSense support. Install Intel's librealsense2-dev (https://github.com/IntelRealSense/librealsense, distribution packages) and rebuild with `cargo build --release --features realsense`; to try it without a camera, `scripts/setup --realsense` installs a test harness from the pyrealsense2 wheel. A recorded sequence works without it: --source dataset:DIR"))
}

/// A borrowed source, for the runner, that notes when each frame arrived (latency = frame
/// in → command out) and, with `--realtime`, delivers a recording at the pace of its stamps.
pub(super) struct TimedSource<'a> {
    pub(super) inner: &'a mut dyn FrameSource,
    pub(super) arrived: Rc<Cell<Instant>>,
    /// `--realtime`: the wall time and stamp of the first frame.
    pub(super) pace: Option<(Instant, f64)>,
    /// `--realtime`: when the previous frame was delivered, and its stamp.
    pub(super) last: Option<(Instant, f64)>,
}

impl FrameSource for TimedSource<'_> {
    fn info(&self) -> &SourceInfo {
        self.inner.info()
    }
    fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError> {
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
                let _ = crate::robot::signals::sleep(wait);
            }
            self.last = Some((Instant::now(), fr.stamp));
        }
        self.arrived.set(Instant::now());
        f
    }
}
