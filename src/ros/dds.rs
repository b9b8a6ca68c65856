//! ROS 2 through a real DDS (cargo feature `ros2`): Eclipse Cyclone DDS from Debian, its C API
//! behind the C++ side (`cpp/ros2/`), with the message types that idlc generates at build time
//! from the ROS 2 definitions in `ros2/msg` (build.rs writes the IDL). Wire names follow ROS 2's
//! mapping: ROS topic `/a/b` is DDS topic `rt/a/b`, type `geometry_msgs::msg::dds_::TwistStamped_`,
//! CDR encoding, so a ROS 2 node on the same domain sees an ordinary topic.
//!
//! The entities only: the twist sink is [`crate::robot::ros2`] (behind
//! [`crate::robot::open_sink_in_domain`]), the camera source [`crate::source::ros2`]; topic names
//! follow [`crate::ros::names`].
//!
//! Cyclone DDS takes its configuration from `CYCLONEDDS_URI`, as every ROS 2 node does; vs3d
//! never sets or overrides it. Tests and examples pin it to loopback (`ros2/loopback.xml`).

#[cxx::bridge(namespace = "vs3d")]
pub(crate) mod ffi {
    /// A `sensor_msgs/msg/Image` as received.
    struct RosImage {
        sec: i32,
        nanosec: u32,
        frame_id: String,
        height: u32,
        width: u32,
        encoding: String,
        is_bigendian: u8,
        step: u32,
        data: Vec<u8>,
    }

    /// The parts of a `sensor_msgs/msg/CameraInfo` vs3d reads.
    struct RosCameraInfo {
        sec: i32,
        nanosec: u32,
        height: u32,
        width: u32,
        distortion_model: String,
        d: Vec<f64>,
        k: [f64; 9],
    }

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

        type CameraSubscriber;
        fn new_camera_subscriber(
            domain: u32,
            colour_topic: &str,
            depth_topic: &str,
            info_topic: &str,
        ) -> Result<UniquePtr<CameraSubscriber>>;
        fn take_images(self: Pin<&mut CameraSubscriber>, which: u32) -> Result<Vec<RosImage>>;
        fn take_infos(self: Pin<&mut CameraSubscriber>) -> Result<Vec<RosCameraInfo>>;
        fn matched(self: &CameraSubscriber) -> Result<Vec<u32>>;
    }
}

pub use ffi::{RosCameraInfo, RosImage};

impl RosImage {
    /// This sample as the one `Image` message type the bag reader decodes too
    /// ([`crate::ros::cdr::Image`]), borrowing its strings and pixels: the FFI struct only
    /// carries the sample across the bridge.
    pub fn message(&self) -> crate::ros::cdr::Image<'_> {
        crate::ros::cdr::Image {
            header: crate::ros::cdr::Header {
                stamp: crate::ros::cdr::Time {
                    sec: self.sec,
                    nanosec: self.nanosec,
                },
                frame_id: &self.frame_id,
            },
            height: self.height,
            width: self.width,
            encoding: &self.encoding,
            is_bigendian: self.is_bigendian,
            step: self.step,
            data: &self.data,
        }
    }
}

// Cyclone DDS entities may be used from any thread.
unsafe impl Send for ffi::TwistPublisher {}
unsafe impl Send for ffi::CameraSubscriber {}

/// Largest ROS 2 domain id with a valid port mapping (ROS 2's documented range is 0–232).
pub const MAX_DOMAIN: u32 = 232;

/// How long the last messages may take to be acknowledged when the sink closes (s).
pub const CLOSE_ACK_TIMEOUT_S: f64 = 2.0;
