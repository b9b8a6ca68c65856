//! `--robot ros2:TOPIC` (feature `ros2`): `geometry_msgs/msg/TwistStamped` through Cyclone DDS
//! ([`crate::ros::dds`]), opened by [`super::open_sink_in_domain`].

use super::{FrameId, SinkError, TwistMessage, TwistSink};
use crate::ros::dds::{ffi, CLOSE_ACK_TIMEOUT_S, MAX_DOMAIN};
use crate::ros::{dds_topic, ros_time};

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
