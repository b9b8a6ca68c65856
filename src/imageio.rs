//! Image file I/O for every part of vs3d that reads or writes pictures: 8-bit grey (and colour,
//! converted to grey) and 16-bit single-channel (depth) PNG and PGM/PPM files.
//!
//! The work is done by OpenCV's `imgcodecs` (`imdecode`/`imencode`, through the `opencv` crate
//! over Debian's OpenCV 4.6), the same library the vision front end already links; this module
//! is the one place that choice is made. Files are decoded from bytes read here, so a missing
//! file, an empty file and a corrupt file each get their own error; files are written through
//! the one atomic writer ([`crate::atomic`]).

use opencv::core::{self, Mat, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use std::path::Path;
use thiserror::Error;

/// Errors of image file I/O.
#[derive(Debug, Error)]
pub enum ImageError {
    /// The file system: missing file, unwritable folder.
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    /// The bytes: corrupt, unsupported or of the wrong pixel format.
    #[error("{path}: {msg}")]
    Format { path: String, msg: String },
}

fn format_err(label: &str, msg: impl Into<String>) -> ImageError {
    ImageError::Format {
        path: label.to_string(),
        msg: msg.into(),
    }
}

/// `map_err` adapter for OpenCV errors.
fn cv(label: &str) -> impl Fn(opencv::Error) -> ImageError + '_ {
    move |e| format_err(label, format!("OpenCV: {e}"))
}

/// Write encoded bytes atomically.
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), ImageError> {
    crate::atomic::write(path, bytes).map_err(|source| ImageError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Read an image file as 8-bit grey: 8-bit grey is returned as is, 8-bit colour (BGR or BGRA)
/// is converted. Returns `(pixels, width, height)`, rows packed. A 16-bit image is an error
/// (use [`read_u16`]).
pub fn read_grey(path: &Path) -> Result<(Vec<u8>, u32, u32), ImageError> {
    let label = path.display().to_string();
    let m = decode_file(path, &label)?;
    if m.depth() != core::CV_8U {
        return Err(format_err(
            &label,
            format!(
                "is {}, not 8-bit (a depth image? use read_u16)",
                describe(&m)
            ),
        ));
    }
    let grey = match m.channels() {
        1 => m,
        3 | 4 => {
            let code = if m.channels() == 3 {
                imgproc::COLOR_BGR2GRAY
            } else {
                imgproc::COLOR_BGRA2GRAY
            };
            let mut g = Mat::default();
            imgproc::cvt_color(&m, &mut g, code, 0).map_err(cv(&label))?;
            g
        }
        _ => {
            return Err(format_err(
                &label,
                format!("is {}, expected grey or colour", describe(&m)),
            ))
        }
    };
    let (w, h) = (grey.cols() as u32, grey.rows() as u32);
    Ok((packed_bytes(&grey, &label)?, w, h))
}

/// The channel order of packed 8-bit colour pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChannelOrder {
    Rgb,
    Bgr,
}

/// Convert `w × h` packed 3-channel 8-bit pixels to grey with OpenCV's `cvtColor`, the same
/// conversion (and so bit for bit the same grey) as [`read_grey`] applies to a colour file.
pub fn grey_from_colour(
    data: &[u8],
    w: u32,
    h: u32,
    order: ChannelOrder,
    label: &str,
) -> Result<Vec<u8>, ImageError> {
    let n = (w as usize)
        .checked_mul(3)
        .ok_or_else(|| format_err(label, "image size overflows"))?;
    let row = u32::try_from(n).map_err(|_| format_err(label, "image size overflows"))?;
    let (rows, _) = check_packed(data.len(), row, h, label)?;
    let m = Mat::new_rows_cols_with_data::<u8>(rows, n as i32, data).map_err(cv(label))?;
    let m = m.reshape(3, rows).map_err(cv(label))?;
    let code = match order {
        ChannelOrder::Rgb => imgproc::COLOR_RGB2GRAY,
        ChannelOrder::Bgr => imgproc::COLOR_BGR2GRAY,
    };
    let mut g = Mat::default();
    imgproc::cvt_color(&m, &mut g, code, 0).map_err(cv(label))?;
    packed_bytes(&g, label)
}

/// Read a 16-bit single-channel image (e.g. a depth PNG). Returns `(pixels, width, height)`.
/// Any other format is an error.
pub fn read_u16(path: &Path) -> Result<(Vec<u16>, u32, u32), ImageError> {
    let label = path.display().to_string();
    let m = decode_file(path, &label)?;
    if m.typ() != core::CV_16UC1 {
        return Err(format_err(
            &label,
            format!("is {}, expected 16-bit single channel", describe(&m)),
        ));
    }
    let m = if m.is_continuous() {
        m
    } else {
        m.try_clone().map_err(cv(&label))?
    };
    let data = m.data_typed::<u16>().map_err(cv(&label))?.to_vec();
    Ok((data, m.cols() as u32, m.rows() as u32))
}

/// Write `w × h` 8-bit grey pixels (rows packed) as a PNG (atomically, see [`crate::atomic`]).
pub fn write_grey_png(path: &Path, data: &[u8], w: u32, h: u32) -> Result<(), ImageError> {
    let label = path.display().to_string();
    let (rows, cols) = check_packed(data.len(), w, h, &label)?;
    let m = Mat::new_rows_cols_with_data::<u8>(rows, cols, data).map_err(cv(&label))?;
    let png = encode_png(&m, &label)?;
    write_file(path, &png)
}

/// Write `w × h` 16-bit pixels (rows packed) as a 16-bit grey PNG (atomically, see [`crate::atomic`]).
pub fn write_u16_png(path: &Path, data: &[u16], w: u32, h: u32) -> Result<(), ImageError> {
    let label = path.display().to_string();
    let (rows, cols) = check_packed(data.len(), w, h, &label)?;
    let m = Mat::new_rows_cols_with_data::<u16>(rows, cols, data).map_err(cv(&label))?;
    let png = encode_png(&m, &label)?;
    write_file(path, &png)
}

pub fn encode_png(m: &impl core::ToInputArray, label: &str) -> Result<Vec<u8>, ImageError> {
    let mut buf = Vector::<u8>::new();
    let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_PNG_COMPRESSION, 3]);
    let ok = imgcodecs::imencode(".png", m, &mut buf, &params).map_err(cv(label))?;
    if !ok || buf.is_empty() {
        return Err(format_err(label, "PNG encoding failed"));
    }
    Ok(buf.to_vec())
}

fn decode_file(path: &Path, label: &str) -> Result<Mat, ImageError> {
    let bytes = std::fs::read(path).map_err(|source| ImageError::Io {
        path: label.to_string(),
        source,
    })?;
    if bytes.is_empty() {
        return Err(format_err(label, "empty file"));
    }
    let buf = Vector::<u8>::from_slice(&bytes);
    let m = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_UNCHANGED).map_err(cv(label))?;
    if m.empty() || m.rows() <= 0 || m.cols() <= 0 || m.dims() != 2 {
        return Err(format_err(
            label,
            "not a readable image (corrupt or unsupported format)",
        ));
    }
    Ok(m)
}

fn describe(m: &Mat) -> String {
    let depth = match m.depth() {
        core::CV_8U => "8-bit",
        core::CV_8S => "8-bit signed",
        core::CV_16U => "16-bit",
        core::CV_16S => "16-bit signed",
        core::CV_32S => "32-bit integer",
        core::CV_32F => "32-bit float",
        core::CV_64F => "64-bit float",
        _ => "unknown depth",
    };
    format!("{depth} with {} channel(s)", m.channels())
}

fn packed_bytes(m: &Mat, label: &str) -> Result<Vec<u8>, ImageError> {
    if m.is_continuous() {
        Ok(m.data_bytes().map_err(cv(label))?.to_vec())
    } else {
        Ok(m.try_clone()
            .map_err(cv(label))?
            .data_bytes()
            .map_err(cv(label))?
            .to_vec())
    }
}

/// Checks `len == w * h` for positive sizes that fit OpenCV's `int`; returns `(rows, cols)`.
fn check_packed(len: usize, w: u32, h: u32, label: &str) -> Result<(i32, i32), ImageError> {
    let (rows, cols) = match (i32::try_from(h), i32::try_from(w)) {
        (Ok(r), Ok(c)) if r > 0 && c > 0 => (r, c),
        _ => return Err(format_err(label, format!("invalid image size {w}x{h}"))),
    };
    let n = (w as usize)
        .checked_mul(h as usize)
        .ok_or_else(|| format_err(label, "image size overflows"))?;
    if len != n {
        return Err(format_err(
            label,
            format!("{w}x{h} image needs {n} pixels, got {len}"),
        ));
    }
    Ok((rows, cols))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: u32, h: u32) -> Vec<u8> {
        (0..h)
            .flat_map(|y| (0..w).map(move |x| (40 + (x * 150 / w) + (y * 50 / h)) as u8))
            .collect()
    }

    #[test]
    fn u16_png_round_trip_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (37u32, 23u32);
        let mut data: Vec<u16> = (0..w * h).map(|i| (i * 977 % 65536) as u16).collect();
        data[0] = 0;
        data[1] = 1;
        data[2] = 255;
        data[3] = 256;
        data[4] = 65534;
        data[5] = 65535;
        let path = dir.path().join("depth.png");
        write_u16_png(&path, &data, w, h).unwrap();
        let (back, bw, bh) = read_u16(&path).unwrap();
        assert_eq!((bw, bh), (w, h));
        assert_eq!(back, data);
        // A depth image is not silently read as grey, nor a grey one as depth.
        assert!(matches!(read_grey(&path), Err(ImageError::Format { .. })));
        let gpath = dir.path().join("grey.png");
        let grey = gradient(w, h);
        write_grey_png(&gpath, &grey, w, h).unwrap();
        assert_eq!(read_grey(&gpath).unwrap(), (grey, w, h));
        assert!(matches!(read_u16(&gpath), Err(ImageError::Format { .. })));
        // Wrong buffer sizes are errors.
        assert!(write_u16_png(&path, &data[1..], w, h).is_err());
        assert!(write_grey_png(&gpath, &[], 0, 0).is_err());
    }

    #[test]
    fn colour_pixels_turn_grey_exactly_as_a_colour_file_does() {
        // A colour PPM (RGB order in the file), read by read_grey, against the same pixels
        // converted from memory in RGB and in BGR order: identical bytes.
        let (w, h) = (37u32, 11u32);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 7919 % 251) as u8).collect();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.ppm");
        let mut file = format!("P6\n{w} {h}\n255\n").into_bytes();
        file.extend(&rgb);
        std::fs::write(&path, file).unwrap();
        let (from_file, fw, fh) = read_grey(&path).unwrap();
        assert_eq!((fw, fh), (w, h));
        assert_eq!(
            grey_from_colour(&rgb, w, h, ChannelOrder::Rgb, "t").unwrap(),
            from_file
        );
        let bgr: Vec<u8> = rgb.chunks(3).flat_map(|p| [p[2], p[1], p[0]]).collect();
        assert_eq!(
            grey_from_colour(&bgr, w, h, ChannelOrder::Bgr, "t").unwrap(),
            from_file
        );
        assert!(grey_from_colour(&rgb[1..], w, h, ChannelOrder::Rgb, "t").is_err());
        assert!(grey_from_colour(&[], 0, 0, ChannelOrder::Rgb, "t").is_err());
    }

    #[test]
    fn missing_or_corrupt_files_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.png");
        assert!(matches!(read_grey(&missing), Err(ImageError::Io { .. })));
        assert!(matches!(read_u16(&missing), Err(ImageError::Io { .. })));
        let corrupt = dir.path().join("corrupt.png");
        std::fs::write(
            &corrupt,
            b"\x89PNG\r\n\x1a\nthis is not really a png at all",
        )
        .unwrap();
        assert!(matches!(
            read_grey(&corrupt),
            Err(ImageError::Format { .. })
        ));
        assert!(matches!(read_u16(&corrupt), Err(ImageError::Format { .. })));
        let empty = dir.path().join("empty.png");
        std::fs::write(&empty, b"").unwrap();
        assert!(read_grey(&empty).is_err());
        // A truncated PNG.
        let good = dir.path().join("good.png");
        write_grey_png(&good, &gradient(64, 64), 64, 64).unwrap();
        let bytes = std::fs::read(&good).unwrap();
        let cut = dir.path().join("cut.png");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        assert!(read_grey(&cut).is_err());
    }
}
