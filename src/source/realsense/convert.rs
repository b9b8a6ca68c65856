//! Pixel conversions of the RealSense source (formulas in the parent module's doc): colour
//! frames to 8-bit grey, Z16 to metres, and the rule on the colour stream's distortion.

use super::rs2::distortion_name;
use realsense_rust::kind::Rs2Format;
use realsense_sys as sys;

/// The colour formats vs3d turns into grey.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum ColourFormat {
    Y8,
    Rgb8,
    Bgr8,
    Rgba8,
    Bgra8,
    Yuyv,
    Uyvy,
}

impl ColourFormat {
    pub(super) fn from_rs2(format: sys::rs2_format) -> Option<Self> {
        Some(match format {
            sys::rs2_format_RS2_FORMAT_Y8 => Self::Y8,
            sys::rs2_format_RS2_FORMAT_RGB8 => Self::Rgb8,
            sys::rs2_format_RS2_FORMAT_BGR8 => Self::Bgr8,
            sys::rs2_format_RS2_FORMAT_RGBA8 => Self::Rgba8,
            sys::rs2_format_RS2_FORMAT_BGRA8 => Self::Bgra8,
            sys::rs2_format_RS2_FORMAT_YUYV => Self::Yuyv,
            sys::rs2_format_RS2_FORMAT_UYVY => Self::Uyvy,
            _ => return None,
        })
    }

    pub(super) fn rs2(self) -> sys::rs2_format {
        match self {
            Self::Y8 => sys::rs2_format_RS2_FORMAT_Y8,
            Self::Rgb8 => sys::rs2_format_RS2_FORMAT_RGB8,
            Self::Bgr8 => sys::rs2_format_RS2_FORMAT_BGR8,
            Self::Rgba8 => sys::rs2_format_RS2_FORMAT_RGBA8,
            Self::Bgra8 => sys::rs2_format_RS2_FORMAT_BGRA8,
            Self::Yuyv => sys::rs2_format_RS2_FORMAT_YUYV,
            Self::Uyvy => sys::rs2_format_RS2_FORMAT_UYVY,
        }
    }

    pub(super) fn matches(self, format: Rs2Format) -> bool {
        format as i64 == self.rs2() as i64
    }

    pub(super) fn bytes_per_pixel(self) -> usize {
        match self {
            Self::Y8 => 1,
            Self::Yuyv | Self::Uyvy => 2,
            Self::Rgb8 | Self::Bgr8 => 3,
            Self::Rgba8 | Self::Bgra8 => 4,
        }
    }
}

use crate::source::luma;

/// Rows of `width` pixels of `bpp` bytes, `stride` bytes apart, checked against the buffer.
fn rows(
    data: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    bpp: usize,
) -> Result<impl Iterator<Item = &[u8]>, String> {
    let row = width * bpp;
    let needed = if height == 0 {
        0
    } else {
        stride * (height - 1) + row
    };
    if stride < row || data.len() < needed {
        return Err(format!(
            "{width}×{height} pixels of {bpp} bytes with stride {stride} need {needed} bytes, \
             the frame has {}",
            data.len()
        ));
    }
    Ok((0..height).map(move |y| &data[y * stride..y * stride + row]))
}

/// 8-bit grey of a colour frame's pixels.
pub(super) fn grey_from(
    format: ColourFormat,
    data: &[u8],
    width: usize,
    height: usize,
    stride: usize,
) -> Result<Vec<u8>, String> {
    let mut grey = Vec::with_capacity(width * height);
    for row in rows(data, width, height, stride, format.bytes_per_pixel())? {
        match format {
            ColourFormat::Y8 => grey.extend_from_slice(row),
            ColourFormat::Rgb8 => grey.extend(row.chunks_exact(3).map(|p| luma(p[0], p[1], p[2]))),
            ColourFormat::Bgr8 => grey.extend(row.chunks_exact(3).map(|p| luma(p[2], p[1], p[0]))),
            ColourFormat::Rgba8 => grey.extend(row.chunks_exact(4).map(|p| luma(p[0], p[1], p[2]))),
            ColourFormat::Bgra8 => grey.extend(row.chunks_exact(4).map(|p| luma(p[2], p[1], p[0]))),
            ColourFormat::Yuyv => grey.extend(row.iter().step_by(2)),
            ColourFormat::Uyvy => grey.extend(row.iter().skip(1).step_by(2)),
        }
    }
    Ok(grey)
}

/// Depth in metres of Z16 pixels (native-endian u16): `d × scale`, 0 stays 0.
pub(super) fn metres_from(
    data: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    scale: f64,
) -> Result<Vec<f32>, String> {
    let mut z = Vec::with_capacity(width * height);
    for row in rows(data, width, height, stride, 2)? {
        z.extend(
            row.chunks_exact(2)
                .map(|b| match u16::from_ne_bytes([b[0], b[1]]) {
                    0 => 0.0,
                    d => (d as f64 * scale) as f32,
                }),
        );
    }
    Ok(z)
}

/// vs3d's camera model has no distortion: accept `none`, or a Brown-Conrady model whose
/// coefficients are all zero (as D400 cameras report for many units).
pub(super) fn check_distortion(k: &sys::rs2_intrinsics) -> Result<(), String> {
    let brown = matches!(
        k.model,
        sys::rs2_distortion_RS2_DISTORTION_BROWN_CONRADY
            | sys::rs2_distortion_RS2_DISTORTION_INVERSE_BROWN_CONRADY
            | sys::rs2_distortion_RS2_DISTORTION_MODIFIED_BROWN_CONRADY
    );
    if k.model == sys::rs2_distortion_RS2_DISTORTION_NONE
        || (brown && k.coeffs.iter().all(|&c| c == 0.0))
    {
        return Ok(());
    }
    Err(format!(
        "the colour stream has {} distortion with coefficients {:?}; vs3d models an \
         undistorted pinhole camera (distortion none, or Brown-Conrady with zero coefficients)",
        distortion_name(k.model),
        k.coeffs
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn luma_is_opencv_bt601() {
        // OpenCV's COLOR_RGB2GRAY on 8-bit data (same fixed point).
        assert_eq!(luma(255, 255, 255), 255);
        assert_eq!(luma(0, 0, 0), 0);
        assert_eq!(luma(255, 0, 0), 76);
        assert_eq!(luma(0, 255, 0), 150);
        assert_eq!(luma(0, 0, 255), 29);
        for g in 0..=255u8 {
            assert_eq!(luma(g, g, g), g);
        }
    }

    #[test]
    fn grey_from_every_format_with_row_padding() {
        // 2×2 pixels, rows padded to 16 bytes: (R,G,B) = (255,0,0) (0,255,0) / (0,0,255) (9,9,9).
        let px = [[255u8, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]];
        let want = vec![76, 150, 29, 9];
        let pack = |bpp: usize, f: &dyn Fn([u8; 3]) -> Vec<u8>| {
            let mut data = vec![0xEEu8; 16 * 2];
            for (i, p) in px.iter().enumerate() {
                let (x, y) = (i % 2, i / 2);
                data[y * 16 + x * bpp..y * 16 + (x + 1) * bpp].copy_from_slice(&f(*p));
            }
            data
        };
        type Packer<'a> = &'a dyn Fn([u8; 3]) -> Vec<u8>;
        let cases: [(ColourFormat, usize, Packer); 5] = [
            (ColourFormat::Rgb8, 3, &|p| p.to_vec()),
            (ColourFormat::Bgr8, 3, &|p| vec![p[2], p[1], p[0]]),
            (ColourFormat::Rgba8, 4, &|p| vec![p[0], p[1], p[2], 255]),
            (ColourFormat::Bgra8, 4, &|p| vec![p[2], p[1], p[0], 255]),
            (ColourFormat::Y8, 1, &|p| vec![luma(p[0], p[1], p[2])]),
        ];
        for (format, bpp, f) in cases {
            assert_eq!(format.bytes_per_pixel(), bpp);
            let data = pack(bpp, f);
            assert_eq!(
                grey_from(format, &data, 2, 2, 16).unwrap(),
                want,
                "{format:?}"
            );
        }
        // YUYV / UYVY: Y of each pixel.
        let yuyv = [10u8, 128, 20, 128, 0, 0, 0, 0, 30, 128, 40, 128];
        assert_eq!(
            grey_from(ColourFormat::Yuyv, &yuyv, 2, 2, 8).unwrap(),
            [10, 20, 30, 40]
        );
        let uyvy = [128u8, 10, 128, 20, 0, 0, 0, 0, 128, 30, 128, 40];
        assert_eq!(
            grey_from(ColourFormat::Uyvy, &uyvy, 2, 2, 8).unwrap(),
            [10, 20, 30, 40]
        );
        // Too short a buffer, too small a stride.
        assert!(grey_from(ColourFormat::Rgb8, &[0; 20], 2, 2, 16).is_err());
        assert!(grey_from(ColourFormat::Rgb8, &[0; 32], 2, 2, 5).is_err());
    }

    #[test]
    fn depth_scales_and_keeps_zero() {
        let raw: Vec<u8> = [0u16, 1000, 65535, 7]
            .iter()
            .flat_map(|d| d.to_ne_bytes())
            .collect();
        let z = metres_from(&raw, 2, 2, 4, 0.001).unwrap();
        assert_eq!(z, vec![0.0, 1.0, 65.535, 0.007]);
        assert!(metres_from(&raw, 2, 2, 3, 0.001).is_err());
    }

    #[test]
    fn distortion_rule() {
        let mut k: sys::rs2_intrinsics = unsafe { std::mem::zeroed() };
        k.model = sys::rs2_distortion_RS2_DISTORTION_NONE;
        k.coeffs = [0.1, 0.0, 0.0, 0.0, 0.0];
        assert!(
            check_distortion(&k).is_ok(),
            "none ignores its coefficients"
        );
        for model in [
            sys::rs2_distortion_RS2_DISTORTION_BROWN_CONRADY,
            sys::rs2_distortion_RS2_DISTORTION_INVERSE_BROWN_CONRADY,
            sys::rs2_distortion_RS2_DISTORTION_MODIFIED_BROWN_CONRADY,
        ] {
            k.model = model;
            k.coeffs = [0.0; 5];
            assert!(check_distortion(&k).is_ok());
            k.coeffs[4] = 1e-3;
            let e = check_distortion(&k).unwrap_err();
            assert!(e.contains("undistorted pinhole"), "{e}");
        }
        k.model = sys::rs2_distortion_RS2_DISTORTION_FTHETA;
        k.coeffs = [0.0; 5];
        assert!(check_distortion(&k).is_err());
    }
}
