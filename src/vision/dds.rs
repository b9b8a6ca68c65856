//! ROS 2 through a real DDS (cargo feature `ros2`): Eclipse Cyclone DDS from Debian, its C API
//! behind the C++ side (`cpp/ros2/`), with the message types that idlc generates at build time
//! from the ROS 2 definitions in `ros2/msg` (build.rs writes the IDL). Wire names follow ROS 2's
//! mapping: ROS topic `/a/b` is DDS topic `rt/a/b`, type `geometry_msgs::msg::dds_::TwistStamped_`,
//! CDR encoding, so a ROS 2 node on the same domain sees an ordinary topic.
//!
//! Cyclone DDS takes its configuration from `CYCLONEDDS_URI`, as every ROS 2 node does; vs3d
//! never sets or overrides it. Tests and examples pin it to loopback (`ros2/loopback.xml`).

use crate::robot::{FrameId, SinkError, TwistMessage, TwistSink};

#[cxx::bridge(namespace = "vs3d")]
mod ffi {
    unsafe extern "C++" {
        include!("vs3d/dds.h");

        type TwistPublisher;
        fn new_twist_publisher(domain: u32, dds_topic: &str) -> Result<UniquePtr<TwistPublisher>>;
        fn publish(
            self: Pin<&mut TwistPublisher>,
            sec: i32,
            nanosec: u32,
            frame_id: &str,
            twist: &[f64],
        ) -> Result<()>;
        fn wait_for_acks(self: &TwistPublisher, timeout_s: f64) -> Result<bool>;
        fn matched(self: &TwistPublisher) -> Result<u32>;
    }
}

// Cyclone DDS entities may be used from any thread.
unsafe impl Send for ffi::TwistPublisher {}

/// Largest ROS 2 domain id with a valid port mapping (ROS 2's documented range is 0–232).
pub const MAX_DOMAIN: u32 = 232;

/// How long the last messages may take to be acknowledged when the sink closes (s).
pub const CLOSE_ACK_TIMEOUT_S: f64 = 2.0;

/// The DDS topic of a ROS 2 topic name (`/vs3d/twist` → `rt/vs3d/twist`), after ROS 2's naming
/// rules: absolute (a relative `twist` is taken as `/twist`), tokens of `[A-Za-z0-9_]` not
/// starting with a digit, separated by single `/`, no trailing `/`.
pub fn dds_topic(ros_topic: &str) -> Result<String, String> {
    let name = ros_topic.strip_prefix('/').unwrap_or(ros_topic);
    if name.is_empty() {
        return Err("an empty topic name".into());
    }
    for token in name.split('/') {
        if token.is_empty() {
            return Err(format!(
                "'{ros_topic}': empty token (no '//' and no trailing '/')"
            ));
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(format!(
                "'{ros_topic}': the token '{token}' starts with a digit"
            ));
        }
        if let Some(c) = token
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
        {
            return Err(format!(
                "'{ros_topic}': '{c}' is not allowed in a ROS 2 name (letters, digits, '_', '/')"
            ));
        }
    }
    Ok(format!("rt/{name}"))
}

/// `header.stamp` of a time in seconds: `(sec, nanosec)` with `0 ≤ nanosec < 10⁹`.
pub fn ros_time(t: f64) -> Result<(i32, u32), String> {
    if !t.is_finite() {
        return Err(format!("time stamp {t} is not finite"));
    }
    let sec = t.floor();
    if !(i32::MIN as f64..=i32::MAX as f64).contains(&sec) {
        return Err(format!(
            "time stamp {t} s does not fit builtin_interfaces/Time"
        ));
    }
    let mut ns = ((t - sec) * 1e9).round();
    let mut s = sec as i64;
    if ns >= 1e9 {
        ns -= 1e9;
        s += 1;
    }
    Ok((s as i32, ns as u32))
}

/// `geometry_msgs/msg/TwistStamped` on a ROS 2 topic: the robot output `ros2:TOPIC`.
/// `header.frame_id` is the camera's or the end-effector's frame name.
pub struct Ros2TwistSink {
    publisher: cxx::UniquePtr<ffi::TwistPublisher>,
    topic: String,
    domain: u32,
    camera_frame: String,
    ee_frame: String,
}

impl Ros2TwistSink {
    pub fn open(
        ros_topic: &str,
        domain: u32,
        camera_frame: &str,
        ee_frame: &str,
    ) -> Result<Self, SinkError> {
        let spec = format!("ros2:{ros_topic}");
        let bad = |msg: String| SinkError::Spec {
            spec: spec.clone(),
            msg,
        };
        if domain > MAX_DOMAIN {
            return Err(bad(format!(
                "--ros-domain {domain}: ROS 2 domains are 0–{MAX_DOMAIN}"
            )));
        }
        let topic = dds_topic(ros_topic).map_err(&bad)?;
        for f in [camera_frame, ee_frame] {
            if f.is_empty() || f.chars().any(|c| c.is_whitespace()) {
                return Err(bad(format!("frame id '{f}' is empty or has spaces")));
            }
        }
        let publisher = ffi::new_twist_publisher(domain, &topic).map_err(|e| bad(e.to_string()))?;
        if publisher.is_null() {
            return Err(bad("the DDS publisher could not be created".into()));
        }
        Ok(Ros2TwistSink {
            publisher,
            topic: ros_topic.to_string(),
            domain,
            camera_frame: camera_frame.to_string(),
            ee_frame: ee_frame.to_string(),
        })
    }

    /// DDS readers matched right now (a ROS 2 subscriber, `ros2 topic echo`, ...).
    pub fn matched(&self) -> Result<u32, SinkError> {
        self.publisher.matched().map_err(|e| self.io(e.to_string()))
    }

    fn io(&self, msg: String) -> SinkError {
        SinkError::Io {
            sink: self.describe(),
            source: std::io::Error::other(msg),
        }
    }
}

impl TwistSink for Ros2TwistSink {
    fn send(&mut self, msg: &TwistMessage) -> Result<(), SinkError> {
        let (sec, nanosec) = ros_time(msg.stamp).map_err(|e| self.io(e))?;
        let frame = match msg.frame_id {
            FrameId::Camera => &self.camera_frame,
            FrameId::EndEffector => &self.ee_frame,
        };
        let frame = frame.clone();
        self.publisher
            .pin_mut()
            .publish(sec, nanosec, &frame, &msg.twist)
            .map_err(|e| self.io(e.to_string()))
    }

    fn describe(&self) -> String {
        format!("ros2:{} (domain {})", self.topic, self.domain)
    }

    fn listeners(&self) -> Option<u32> {
        self.matched().ok()
    }
}

impl Drop for Ros2TwistSink {
    fn drop(&mut self) {
        // Reliable delivery of the last messages (the final zero twist) before the participant
        // goes away; a reader that never acknowledges cannot hold the exit longer than this.
        let _ = self.publisher.wait_for_acks(CLOSE_ACK_TIMEOUT_S);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_names_map_to_dds_topics() {
        assert_eq!(dds_topic("/vs3d/twist").unwrap(), "rt/vs3d/twist");
        assert_eq!(dds_topic("cmd_vel").unwrap(), "rt/cmd_vel");
        for bad in [
            "", "/", "//a", "/a/", "/a//b", "/1a", "/a b", "/a-b", "/a.b",
        ] {
            assert!(dds_topic(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn stamps_split_into_sec_and_nanosec() {
        assert_eq!(ros_time(0.0).unwrap(), (0, 0));
        assert_eq!(ros_time(1.5).unwrap(), (1, 500_000_000));
        assert_eq!(ros_time(2.999_999_999_9).unwrap(), (3, 0));
        assert_eq!(ros_time(-0.25).unwrap(), (-1, 750_000_000));
        assert!(ros_time(f64::NAN).is_err());
        assert!(ros_time(1e12).is_err());
    }
}
