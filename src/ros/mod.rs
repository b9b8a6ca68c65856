//! ROS 2 on the wire, apart from the ViSP bridge: names ([`names`]: one rule and one set of
//! defaults for bags and topics), the CDR decoder of bag messages ([`cdr`]), what vs3d takes
//! from an `Image`/`CameraInfo` ([`image`], vision build), and the Cyclone DDS entities
//! ([`dds`], feature `ros2`). Used by the bag reader ([`crate::dataset::bag`]), the ROS 2
//! camera source ([`crate::source::ros2`]) and the ROS 2 twist sink ([`crate::robot::ros2`]).

pub mod cdr;
#[cfg(feature = "ros2")]
pub mod dds;
#[cfg(feature = "vision")]
pub mod image;
pub mod names;

pub use names::{dds_topic, resolve, ros_time, CameraTopics, DEFAULT_PREFIX};
