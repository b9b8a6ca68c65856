//! ROS 2 through a real DDS (cargo feature `ros2`): Eclipse Cyclone DDS from Debian, its C API
//! behind the C++ side (`cpp/ros2/`), with the message types that idlc generates at build time
//! from the ROS 2 definitions in `ros2/msg` (build.rs writes the IDL). Wire names follow ROS 2's
//! mapping: ROS topic `/a/b` is DDS topic `rt/a/b`, type `geometry_msgs::msg::dds_::TwistStamped_`,
//! CDR encoding, so a ROS 2 node on the same domain sees an ordinary topic.
//!
//! Cyclone DDS takes its configuration from `CYCLONEDDS_URI`, as every ROS 2 node does; vs3d
//! never sets or overrides it. Tests and examples pin it to loopback (`ros2/loopback.xml`).

use crate::dataset::ros_image::{self, ImageRef};
use crate::robot::{FrameId, SinkError, TwistMessage, TwistSink};

#[cxx::bridge(namespace = "vs3d")]
mod ffi {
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

// Cyclone DDS entities may be used from any thread.
unsafe impl Send for ffi::TwistPublisher {}
unsafe impl Send for ffi::CameraSubscriber {}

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

// ---------------------------------------------------------------------------------------------
// Images in: `--source ros2[:PREFIX]`

/// The topics of `realsense2_camera` under a prefix (default `/camera/camera`).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraTopics {
    pub colour: String,
    pub depth: String,
    pub info: String,
}

/// The default prefix of `realsense2_camera` (namespace `camera`, node `camera`).
pub const DEFAULT_PREFIX: &str = "/camera/camera";

impl CameraTopics {
    /// `PREFIX/color/image_raw`, `PREFIX/aligned_depth_to_color/image_raw`,
    /// `PREFIX/color/camera_info`.
    pub fn under(prefix: &str) -> CameraTopics {
        CameraTopics::with(prefix, None, None, None)
    }

    /// The topics under `prefix`, each renamed when given: a name starting with `/` is
    /// absolute, any other is taken under the prefix (`color/image_rect_raw`).
    pub fn with(
        prefix: &str,
        colour: Option<&str>,
        depth: Option<&str>,
        info: Option<&str>,
    ) -> CameraTopics {
        let p = prefix.trim_end_matches('/');
        let name = |given: Option<&str>, default: &str| match given {
            Some(n) if n.starts_with('/') => n.to_string(),
            Some(n) => format!("{p}/{n}"),
            None => format!("{p}/{default}"),
        };
        CameraTopics {
            colour: name(colour, "color/image_raw"),
            depth: name(depth, "aligned_depth_to_color/image_raw"),
            info: name(info, "color/camera_info"),
        }
    }
}

/// Colour and depth images waiting for their partner, paired by exact header stamp
/// (realsense2_camera stamps an aligned depth image with its colour frame's stamp).
#[derive(Default)]
pub struct StampPairs {
    colour: std::collections::BTreeMap<(i32, u32), RosImage>,
    depth: std::collections::BTreeMap<(i32, u32), RosImage>,
    /// Images dropped unpaired (older than a pair taken, or over [`MAX_PENDING`]).
    pub unpaired: u64,
}

/// Unpaired images kept per stream (a second of a 30 fps camera).
pub const MAX_PENDING: usize = 30;

impl StampPairs {
    /// Add a colour (`depth == false`) or depth image.
    pub fn insert(&mut self, depth: bool, m: RosImage) {
        let map = if depth {
            &mut self.depth
        } else {
            &mut self.colour
        };
        if map.insert((m.sec, m.nanosec), m).is_some() {
            self.unpaired += 1;
        }
        while map.len() > MAX_PENDING {
            map.pop_first();
            self.unpaired += 1;
        }
    }

    /// The oldest colour/depth pair with one stamp; older unpaired images are dropped (they
    /// can no longer pair, or the stream would go back in time).
    pub fn pop(&mut self) -> Option<((i32, u32), RosImage, RosImage)> {
        let key = *self.colour.keys().find(|k| self.depth.contains_key(k))?;
        let before = self.colour.len() + self.depth.len();
        self.colour.retain(|k, _| *k >= key);
        self.depth.retain(|k, _| *k >= key);
        self.unpaired += (before - self.colour.len() - self.depth.len()) as u64;
        let c = self.colour.remove(&key)?;
        let d = self.depth.remove(&key)?;
        Some((key, c, d))
    }
}

/// The pixel fields of a received `Image`.
fn pixels(m: &RosImage) -> ImageRef<'_> {
    ImageRef {
        width: m.width,
        height: m.height,
        encoding: &m.encoding,
        is_bigendian: m.is_bigendian != 0,
        step: m.step,
        data: &m.data,
    }
}

/// Colour intrinsics from a `CameraInfo` ([`ros_image::intrinsics`]: rectified images only).
pub fn intrinsics_from_info(ci: &RosCameraInfo) -> Result<crate::camera::Intrinsics, String> {
    ros_image::intrinsics(ci.width, ci.height, &ci.distortion_model, &ci.d, &ci.k)
}

/// `--source ros2[:PREFIX]`: colour, aligned depth and camera_info from DDS topics (as
/// `realsense2_camera` publishes them), colour and depth paired by their header stamps.
pub struct Ros2Source {
    sub: cxx::UniquePtr<ffi::CameraSubscriber>,
    info: crate::source::SourceInfo,
    topics: CameraTopics,
    timeout: std::time::Duration,
    pairs: StampPairs,
    number: u64,
}

impl Ros2Source {
    /// Subscribe to `topics` and wait up to `timeout` for the first camera_info; later, each
    /// colour/depth pair may take up to `timeout` too.
    pub fn open(
        topics: CameraTopics,
        domain: u32,
        timeout: std::time::Duration,
    ) -> Result<Self, crate::source::SourceError> {
        use crate::source::SourceError;
        if domain > MAX_DOMAIN {
            return Err(SourceError::Open(format!(
                "--ros-domain {domain}: ROS 2 domains are 0–{MAX_DOMAIN}"
            )));
        }
        let dds: Vec<String> = [&topics.colour, &topics.depth, &topics.info]
            .iter()
            .map(|t| dds_topic(t).map_err(|e| SourceError::Open(format!("topic {t:?}: {e}"))))
            .collect::<Result<_, _>>()?;
        let mut sub = ffi::new_camera_subscriber(domain, &dds[0], &dds[1], &dds[2])
            .map_err(|e| SourceError::Open(e.to_string()))?;
        let start = std::time::Instant::now();
        let ci = loop {
            let infos = sub
                .pin_mut()
                .take_infos()
                .map_err(|e| SourceError::Open(e.to_string()))?;
            if let Some(ci) = infos.into_iter().last() {
                break ci;
            }
            if start.elapsed() > timeout {
                let m = sub.matched().unwrap_or_default();
                return Err(SourceError::Timeout(format!(
                    "no camera_info on {} within {:.1} s (publishers matched: colour {}, depth {}, camera_info {}): is the camera node running, on ROS domain {domain} and the same CYCLONEDDS_URI?",
                    topics.info,
                    timeout.as_secs_f64(),
                    m.first().copied().unwrap_or(0),
                    m.get(1).copied().unwrap_or(0),
                    m.get(2).copied().unwrap_or(0),
                )));
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        };
        let k = intrinsics_from_info(&ci)
            .map_err(|e| SourceError::Open(format!("{}: {e}", topics.info)))?;
        Ok(Ros2Source {
            sub,
            info: crate::source::SourceInfo {
                colour: k,
                depth_scale: 1e-3,
                description: format!("ros2:{} (domain {domain})", topics.colour),
            },
            topics,
            timeout,
            pairs: StampPairs::default(),
            number: 0,
        })
    }

    fn pull(&mut self) -> Result<(), crate::source::SourceError> {
        use crate::source::SourceError;
        for which in [0u32, 1] {
            let got = self
                .sub
                .pin_mut()
                .take_images(which)
                .map_err(|e| SourceError::Frame(e.to_string()))?;
            for m in got {
                self.pairs.insert(which == 1, m);
            }
        }
        // camera_info is read once; later ones must agree with it.
        for ci in self
            .sub
            .pin_mut()
            .take_infos()
            .map_err(|e| SourceError::Frame(e.to_string()))?
        {
            let k = intrinsics_from_info(&ci).map_err(SourceError::Frame)?;
            if k != self.info.colour {
                return Err(SourceError::Frame(format!(
                    "{}: the intrinsics changed during the run ({:?} → {:?})",
                    self.topics.info, self.info.colour, k
                )));
            }
        }
        Ok(())
    }

    /// The oldest colour/depth pair with the same stamp, converted.
    fn pair(&mut self) -> Result<Option<crate::source::SourceFrame>, crate::source::SourceError> {
        use crate::source::SourceError;
        let Some((key, c, d)) = self.pairs.pop() else {
            return Ok(None);
        };
        let k = self.info.colour;
        for (m, what) in [(&c, &self.topics.colour), (&d, &self.topics.depth)] {
            if (m.width, m.height) != (k.width, k.height) {
                return Err(SourceError::Frame(format!(
                    "{what}: {}×{} image, camera_info says {}×{} (colour and depth must be registered at the colour resolution: use aligned_depth_to_color)",
                    m.width, m.height, k.width, k.height
                )));
            }
        }
        let grey = ros_image::grey(&pixels(&c), &self.topics.colour)
            .map_err(|e| SourceError::Frame(format!("{}: {e}", self.topics.colour)))?;
        let depth = ros_image::depth(&pixels(&d))
            .map_err(|e| SourceError::Frame(format!("{}: {e}", self.topics.depth)))?;
        let frame = crate::source::SourceFrame {
            number: self.number,
            stamp: key.0 as f64 + key.1 as f64 * 1e-9,
            grey,
            depth,
            world_from_cam: None,
        };
        self.number += 1;
        Ok(Some(frame))
    }
}

impl crate::source::FrameSource for Ros2Source {
    fn info(&self) -> &crate::source::SourceInfo {
        &self.info
    }

    /// Blocks until a colour/depth pair arrives; none within the timeout is
    /// [`SourceError::Timeout`](crate::source::SourceError::Timeout) (a topic has no end).
    fn next_frame(
        &mut self,
    ) -> Result<Option<crate::source::SourceFrame>, crate::source::SourceError> {
        let start = std::time::Instant::now();
        loop {
            self.pull()?;
            if let Some(f) = self.pair()? {
                return Ok(Some(f));
            }
            if start.elapsed() > self.timeout {
                return Err(crate::source::SourceError::Timeout(format!(
                    "no colour/depth pair on {} and {} within {:.1} s",
                    self.topics.colour,
                    self.topics.depth,
                    self.timeout.as_secs_f64()
                )));
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(enc: &str, w: u32, h: u32, step: u32, data: Vec<u8>) -> RosImage {
        RosImage {
            sec: 1,
            nanosec: 2,
            frame_id: "camera_color_optical_frame".into(),
            height: h,
            width: w,
            encoding: enc.into(),
            is_bigendian: 0,
            step,
            data,
        }
    }

    #[test]
    fn camera_info_gives_intrinsics_without_distortion_only() {
        let mut ci = RosCameraInfo {
            sec: 0,
            nanosec: 0,
            height: 480,
            width: 640,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [611.74, 0.0, 314.7, 0.0, 611.76, 246.49, 0.0, 0.0, 1.0],
        };
        let k = intrinsics_from_info(&ci).unwrap();
        assert_eq!(
            (k.fx, k.fy, k.cx, k.cy, k.width),
            (611.74, 611.76, 314.7, 246.49, 640)
        );
        ci.d[0] = 0.1;
        assert!(intrinsics_from_info(&ci)
            .unwrap_err()
            .contains("distortion"));
        ci.d = vec![];
        ci.k[0] = 0.0;
        assert!(intrinsics_from_info(&ci).is_err());
    }

    #[test]
    fn realsense_topics_under_a_prefix() {
        let t = CameraTopics::under(DEFAULT_PREFIX);
        assert_eq!(t.colour, "/camera/camera/color/image_raw");
        assert_eq!(t.depth, "/camera/camera/aligned_depth_to_color/image_raw");
        assert_eq!(t.info, "/camera/camera/color/camera_info");
        assert_eq!(CameraTopics::under("/cam/").info, "/cam/color/camera_info");
        let r = CameraTopics::with("/cam", Some("color/image_rect_raw"), Some("/d/image"), None);
        assert_eq!(r.colour, "/cam/color/image_rect_raw");
        assert_eq!(r.depth, "/d/image");
        assert_eq!(r.info, "/cam/color/camera_info");
    }

    fn stamped(sec: i32, nanosec: u32) -> RosImage {
        RosImage {
            sec,
            nanosec,
            ..image("mono8", 1, 1, 1, vec![0])
        }
    }

    /// The first version removed the colour image of the pair it had just found, so no pair
    /// ever came out and the source timed out.
    #[test]
    fn pairs_come_out_whichever_stream_arrives_first() {
        let mut p = StampPairs::default();
        p.insert(false, stamped(0, 5));
        assert!(p.pop().is_none());
        p.insert(true, stamped(0, 5));
        let (key, c, d) = p.pop().expect("a pair");
        assert_eq!((key, c.nanosec, d.nanosec), ((0, 5), 5, 5));
        p.insert(true, stamped(1, 0));
        p.insert(false, stamped(1, 0));
        assert_eq!(p.pop().map(|x| x.0), Some((1, 0)));
        assert!(p.pop().is_none());
        assert_eq!(p.unpaired, 0);
    }

    #[test]
    fn older_unpaired_images_are_dropped_and_counted() {
        let mut p = StampPairs::default();
        p.insert(false, stamped(0, 1)); // its depth never comes
        p.insert(true, stamped(0, 2)); // its colour never comes
        p.insert(false, stamped(0, 3));
        p.insert(true, stamped(0, 3));
        assert_eq!(p.pop().map(|x| x.0), Some((0, 3)));
        assert_eq!(p.unpaired, 2);
        // A colour image whose depth arrives after a newer pair was taken is stale.
        p.insert(false, stamped(0, 4));
        p.insert(false, stamped(0, 5));
        p.insert(true, stamped(0, 5));
        assert_eq!(p.pop().map(|x| x.0), Some((0, 5)));
        p.insert(true, stamped(0, 4));
        assert!(p.pop().is_none());
        for i in 0..(MAX_PENDING as u32 + 5) {
            p.insert(false, stamped(9, i));
        }
        assert_eq!(p.unpaired, 3 + 5);
    }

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
