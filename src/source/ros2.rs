//! `--source ros2[:PREFIX]` (feature `ros2`): colour, aligned depth and camera_info from DDS
//! topics ([`crate::ros::dds`]), named by [`crate::ros::CameraTopics`], converted by
//! [`crate::ros::image`] as a bag's are.

use crate::ros::dds::{ffi, RosCameraInfo, RosImage, MAX_DOMAIN};
use crate::ros::image as ros_image;
use crate::ros::{dds_topic, CameraTopics};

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
        let grey = ros_image::grey(&c.message(), &self.topics.colour)
            .map_err(|e| SourceError::Frame(format!("{}: {e}", self.topics.colour)))?;
        let depth = ros_image::depth(&d.message())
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
}
