//! What vs3d takes from ROS 2 camera messages, for every reader of them: rosbag2 bags
//! ([`crate::dataset::bag`]) and the live DDS source ([`crate::source::ros2`], feature `ros2`), so that a bag and
//! the stream it was recorded from give the same frames.
//!
//! * `sensor_msgs/msg/Image`, colour: `rgb8` and `bgr8` turn grey by OpenCV's `cvtColor`, bit for
//!   bit as a colour PNG of a vs3d sequence does ([`crate::imageio::grey_from_colour`]); `mono8`
//!   is taken as is.
//! * `sensor_msgs/msg/Image`, depth registered to colour: `16UC1` (or `mono16`) in millimetres,
//!   converted as [`DepthImage::from_u16`] converts a depth PNG; `32FC1` in metres, where NaN,
//!   ±inf, 0 and negative values mean no measurement.
//! * Rows may be padded (`step` ≥ width × bytes per pixel), in either byte order
//!   (`is_bigendian`); every size is checked against the data before it is read.
//! * Both readers hand the same message type, [`Image`] (the CDR decoder's, borrowing its
//!   pixels): a bag's bytes decode into it, and a DDS sample is viewed as it
//!   ([`crate::ros::dds::RosImage::message`]).
//! * `sensor_msgs/msg/CameraInfo`: the intrinsics are `k` (`fx = k[0]`, `cx = k[2]`, `fy = k[4]`,
//!   `cy = k[5]`). vs3d does not undistort, so the images must be rectified: the distortion
//!   model `plumb_bob` (or empty, `none`) with an all-zero `d`.

use crate::camera::Intrinsics;
use crate::depth_image::DepthImage;
use crate::imageio::{grey_from_colour, ChannelOrder};
pub use crate::ros::cdr::Image;

/// Metres per unit of a `16UC1` depth image (ROS's depth convention: millimetres).
pub const DEPTH_16UC1_SCALE: f64 = 0.001;

/// Bytes per pixel of a supported colour (`depth == false`) or depth encoding.
pub fn bytes_per_pixel(depth: bool, encoding: &str) -> Option<usize> {
    match (depth, encoding) {
        (false, "mono8") => Some(1),
        (false, "rgb8" | "bgr8") => Some(3),
        (true, "16UC1" | "mono16") => Some(2),
        (true, "32FC1") => Some(4),
        _ => None,
    }
}

/// The error for an encoding [`bytes_per_pixel`] does not know.
pub fn unsupported(depth: bool, encoding: &str) -> String {
    if depth {
        format!("depth encoding '{encoding}' is not supported (vs3d reads 16UC1 or mono16 in mm, 32FC1 in m)")
    } else {
        format!("colour encoding '{encoding}' is not supported (vs3d reads rgb8, bgr8, mono8)")
    }
}

/// Check the layout of `img` (`bpp` bytes a pixel) against its step and data; returns the
/// packed row length in bytes.
pub fn check_layout(img: &Image<'_>, bpp: usize) -> Result<usize, String> {
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    if w == 0 || h == 0 {
        return Err(format!("empty image ({w}×{h})"));
    }
    let row = w.checked_mul(bpp).ok_or("image size overflows")?;
    if step < row {
        return Err(format!(
            "step {step} is shorter than a row ({w} pixels of {bpp} bytes)"
        ));
    }
    let need = step
        .checked_mul(h - 1)
        .and_then(|n| n.checked_add(row))
        .ok_or("image size overflows")?;
    if img.data.len() < need {
        return Err(format!(
            "{w}×{h} image with step {step} needs {need} bytes of data, the message has {}",
            img.data.len()
        ));
    }
    Ok(row)
}

/// The pixel rows of `img` (packed, `bpp` bytes a pixel), checked by [`check_layout`].
pub fn packed_rows(img: &Image<'_>, bpp: usize) -> Result<Vec<u8>, String> {
    let row = check_layout(img, bpp)?;
    let (h, step) = (img.height as usize, img.step as usize);
    if step == row {
        return Ok(img.data[..row * h].to_vec());
    }
    let mut out = Vec::with_capacity(row * h);
    for r in 0..h {
        out.extend_from_slice(&img.data[r * step..r * step + row]);
    }
    Ok(out)
}

/// The 8-bit grey image of a colour `Image` (`label` names it in errors).
pub fn grey(img: &Image<'_>, label: &str) -> Result<Vec<u8>, String> {
    let bpp =
        bytes_per_pixel(false, img.encoding).ok_or_else(|| unsupported(false, img.encoding))?;
    let rows = packed_rows(img, bpp)?;
    let order = match img.encoding {
        "mono8" => return Ok(rows),
        "rgb8" => ChannelOrder::Rgb,
        _ => ChannelOrder::Bgr,
    };
    grey_from_colour(&rows, img.width, img.height, order, label).map_err(|e| e.to_string())
}

/// The depth (metres, 0 = none) of a depth `Image`.
pub fn depth(img: &Image<'_>) -> Result<DepthImage, String> {
    let bpp = bytes_per_pixel(true, img.encoding).ok_or_else(|| unsupported(true, img.encoding))?;
    let rows = packed_rows(img, bpp)?;
    let big = img.is_bigendian != 0;
    let (w, h) = (img.width, img.height);
    if bpp == 2 {
        let raw: Vec<u16> = rows
            .chunks_exact(2)
            .map(|b| {
                let b = [b[0], b[1]];
                if big {
                    u16::from_be_bytes(b)
                } else {
                    u16::from_le_bytes(b)
                }
            })
            .collect();
        DepthImage::from_u16(w, h, &raw, DEPTH_16UC1_SCALE)
    } else {
        let z: Vec<f32> = rows
            .chunks_exact(4)
            .map(|b| {
                let b = [b[0], b[1], b[2], b[3]];
                let z = if big {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                };
                if z.is_finite() && z > 0.0 {
                    z
                } else {
                    0.0
                }
            })
            .collect();
        DepthImage::new(w, h, z)
    }
    .map_err(|e| e.to_string())
}

/// The intrinsics of a `CameraInfo` (its `width`, `height`, `distortion_model`, `d`, `k`), which
/// must describe rectified images.
pub fn intrinsics(
    width: u32,
    height: u32,
    distortion_model: &str,
    d: &[f64],
    k: &[f64; 9],
) -> Result<Intrinsics, String> {
    let rectified =
        matches!(distortion_model, "plumb_bob" | "" | "none") && d.iter().all(|&x| x == 0.0);
    if !rectified {
        return Err(format!(
            "distortion model '{distortion_model}' with d = {d:?}: vs3d needs rectified images \
             (zero distortion: realsense2_camera's colour stream, its image_rect_raw topics, or \
             plumb_bob with d all zero)"
        ));
    }
    Intrinsics::new(k[0], k[4], k[2], k[5], width, height)
        .map_err(|e| format!("camera info k = {k:?}, {width}×{height}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image<'a>(enc: &'a str, w: u32, h: u32, step: u32, data: &'a [u8]) -> Image<'a> {
        Image {
            header: crate::ros::cdr::Header {
                stamp: crate::ros::cdr::Time { sec: 0, nanosec: 0 },
                frame_id: "camera",
            },
            width: w,
            height: h,
            encoding: enc,
            is_bigendian: 0,
            step,
            data,
        }
    }

    #[test]
    fn rows_honour_the_step_and_check_the_data() {
        // 2×2 pixels of 1 byte with a step of 3 (one byte of padding a row).
        let d = [1, 2, 0, 3, 4];
        assert_eq!(
            packed_rows(&image("mono8", 2, 2, 3, &d), 1).unwrap(),
            vec![1, 2, 3, 4]
        );
        assert!(packed_rows(&image("mono8", 2, 2, 3, &d[..4]), 1).is_err());
        assert!(packed_rows(&image("mono8", 2, 2, 1, &d), 1).is_err());
        assert!(packed_rows(&image("mono8", 0, 2, 3, &d), 1).is_err());
        // Sizes whose product overflows are errors, not allocations.
        assert!(packed_rows(&image("mono8", u32::MAX, u32::MAX, u32::MAX, &d), 4).is_err());
    }

    #[test]
    fn colour_encodings_turn_grey() {
        // One pure red and one pure blue pixel in rgb8 (with row padding) and bgr8: BT.601 luma
        // in OpenCV's fixed point, (9798·255 + 2¹⁴) >> 15 = 76 and (3735·255 + 2¹⁴) >> 15 = 29.
        let rgb = [255, 0, 0, 0, 0, 255, 9, 9];
        assert_eq!(
            grey(&image("rgb8", 2, 1, 8, &rgb), "t").unwrap(),
            vec![76, 29]
        );
        let bgr = [0, 0, 255, 255, 0, 0];
        assert_eq!(
            grey(&image("bgr8", 2, 1, 6, &bgr), "t").unwrap(),
            vec![76, 29]
        );
        let mono = [1, 2, 0, 3, 4, 0];
        assert_eq!(
            grey(&image("mono8", 2, 2, 3, &mono), "t").unwrap(),
            vec![1, 2, 3, 4]
        );
        let e = grey(&image("yuv422", 2, 1, 4, &[0; 4]), "t").unwrap_err();
        assert!(e.contains("'yuv422' is not supported"), "{e}");
        assert!(grey(&image("rgb8", 2, 2, 6, &[0; 7]), "t")
            .unwrap_err()
            .contains("needs 12 bytes"));
    }

    #[test]
    fn depth_encodings_turn_metres() {
        let mm = [0xe8, 0x03, 0, 0]; // 1000 mm, 0
        assert_eq!(
            depth(&image("16UC1", 2, 1, 4, &mm)).unwrap().data,
            vec![1.0, 0.0]
        );
        let mut be = image("16UC1", 1, 1, 2, &[0x03, 0xe8]);
        be.is_bigendian = 1;
        assert_eq!(depth(&be).unwrap().data, vec![1.0]);
        let mut f = 0.75f32.to_le_bytes().to_vec();
        for bad in [f32::NAN, f32::INFINITY, -1.0, 0.0] {
            f.extend(bad.to_le_bytes());
        }
        assert_eq!(
            depth(&image("32FC1", 5, 1, 20, &f)).unwrap().data,
            vec![0.75, 0.0, 0.0, 0.0, 0.0]
        );
        // Each unit as DepthImage::from_u16 converts it (f64 product, rounded once to f32).
        let raw = 1234u16.to_le_bytes();
        assert_eq!(
            depth(&image("mono16", 1, 1, 2, &raw)).unwrap().data,
            DepthImage::from_u16(1, 1, &[1234], 0.001).unwrap().data
        );
        assert!(depth(&image("rgb8", 1, 1, 3, &[0; 3]))
            .unwrap_err()
            .contains("depth encoding"));
    }

    #[test]
    fn only_rectified_camera_infos_are_accepted() {
        let k = [600.0, 0.0, 320.0, 0.0, 601.0, 240.0, 0.0, 0.0, 1.0];
        let i = intrinsics(640, 480, "plumb_bob", &[0.0; 5], &k).unwrap();
        assert_eq!(
            (i.fx, i.fy, i.cx, i.cy, i.width),
            (600.0, 601.0, 320.0, 240.0, 640)
        );
        assert!(intrinsics(640, 480, "", &[], &k).is_ok());
        let e = intrinsics(640, 480, "plumb_bob", &[0.1, 0.0, 0.0, 0.0, 0.0], &k).unwrap_err();
        assert!(e.contains("rectified"), "{e}");
        let e = intrinsics(640, 480, "rational_polynomial", &[0.0; 8], &k).unwrap_err();
        assert!(e.contains("rational_polynomial"), "{e}");
        let mut k0 = k;
        k0[0] = 0.0;
        assert!(intrinsics(640, 480, "plumb_bob", &[0.0; 5], &k0).is_err());
    }
}
