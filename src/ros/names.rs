//! ROS 2 names, one rule for every topic vs3d reads or writes (bags, `--source ros2`,
//! `--robot ros2:TOPIC`), and the one set of default camera topics.
//!
//! # The rule
//! ROS 2's: a name that starts with `/` is absolute and taken as it is; any other name is
//! relative and resolved against a namespace, here the camera prefix (`--bag-prefix`, the
//! `PREFIX` of `--source ros2:PREFIX`; default [`DEFAULT_PREFIX`], `realsense2_camera`'s
//! namespace `camera` and node `camera`). So `--bag-colour-topic color/image_rect_raw` and
//! `--colour-topic color/image_rect_raw` both mean `/camera/camera/color/image_rect_raw`, and
//! `/other/image` means `/other/image` in both. A robot output topic (`ros2:TOPIC`) has no
//! namespace: relative `cmd_vel` is `/cmd_vel`. On the wire ([`dds_topic`]) ROS topic `/a/b` is
//! DDS topic `rt/a/b`.

/// The default prefix of `realsense2_camera` (namespace `camera`, node `camera`).
pub const DEFAULT_PREFIX: &str = "/camera/camera";

/// ROS 2's resolution of `name` in the namespace `ns`: absolute names as they are, relative
/// ones under `ns` (one `/` between them, whatever `ns` ends with).
pub fn resolve(ns: &str, name: &str) -> String {
    if name.starts_with('/') {
        name.to_string()
    } else {
        format!("{}/{name}", ns.trim_end_matches('/'))
    }
}

/// The topics of `realsense2_camera` under a prefix (default `/camera/camera`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct CameraTopics {
    pub colour: String,
    pub depth: String,
    pub info: String,
}

/// `realsense2_camera`'s topics under [`DEFAULT_PREFIX`].
impl Default for CameraTopics {
    fn default() -> Self {
        CameraTopics::under(DEFAULT_PREFIX)
    }
}

impl CameraTopics {
    /// `PREFIX/color/image_raw`, `PREFIX/aligned_depth_to_color/image_raw`,
    /// `PREFIX/color/camera_info`.
    pub fn under(prefix: &str) -> CameraTopics {
        CameraTopics::with(prefix, None, None, None)
    }

    /// The topics under `prefix`, each renamed when given, by ROS 2's rule ([`resolve`]): a
    /// name starting with `/` is absolute, any other is relative to the prefix
    /// (`color/image_rect_raw` → `PREFIX/color/image_rect_raw`).
    pub fn with(
        prefix: &str,
        colour: Option<&str>,
        depth: Option<&str>,
        info: Option<&str>,
    ) -> CameraTopics {
        let name = |given: Option<&str>, default: &str| resolve(prefix, given.unwrap_or(default));
        CameraTopics {
            colour: name(colour, "color/image_raw"),
            depth: name(depth, "aligned_depth_to_color/image_raw"),
            info: name(info, "color/camera_info"),
        }
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn relative_names_resolve_under_the_prefix_absolute_ones_stay() {
        assert_eq!(
            resolve("/camera/camera", "color/image_rect_raw"),
            "/camera/camera/color/image_rect_raw"
        );
        assert_eq!(resolve("/cam/", "color/image_raw"), "/cam/color/image_raw");
        assert_eq!(resolve("/camera/camera", "/other/image"), "/other/image");
        // The same rule for bags and topics: both build their names through CameraTopics.
        let t = CameraTopics::with("/c", Some("d/image"), None, Some("/abs/info"));
        assert_eq!(
            (t.colour.as_str(), t.info.as_str()),
            ("/c/d/image", "/abs/info")
        );
    }
}
