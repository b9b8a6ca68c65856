//! A small CDR (XCDR1, "plain CDR") decoder for the ROS 2 messages a bag of RGB-D frames holds:
//! `sensor_msgs/msg/Image`, `sensor_msgs/msg/CameraInfo` and their nested `std_msgs/msg/Header`,
//! `builtin_interfaces/msg/Time` and `sensor_msgs/msg/RegionOfInterest` (definitions in
//! `ros2/msg/`). Pure Rust, no allocation beyond the distortion vector.
//!
//! # The wire format
//! A serialised message starts with the 4-byte encapsulation header: `00 00` (CDR big endian)
//! or `00 01` (CDR little endian), then two option bytes (ignored). The body follows; every
//! primitive is aligned to its own size (1, 4 or 8 bytes) *relative to the start of the body*
//! (after the header). A `string` is a `uint32` length that counts the terminating NUL, then
//! the bytes and the NUL; a sequence `T[]` is a `uint32` element count, then the elements; a
//! fixed array `T[N]` is the N elements with no count.
//!
//! Every length is checked against the bytes left before anything is sliced or allocated, so a
//! truncated or corrupt message is a [`CdrError`], never a panic or a huge allocation; image
//! data is borrowed from the message buffer.

use thiserror::Error;

#[derive(Debug, Error, PartialEq, Eq)]
pub enum CdrError {
    #[error("message shorter than the 4-byte CDR encapsulation header ({0} bytes)")]
    NoHeader(usize),
    #[error("CDR encapsulation {0:#06x} is not supported (plain CDR only: 0x0000 big endian, 0x0001 little endian)")]
    Encapsulation(u16),
    #[error("truncated at byte {at} reading {what}: {need} bytes needed, {left} left")]
    Truncated {
        what: &'static str,
        at: usize,
        need: usize,
        left: usize,
    },
    #[error("{what}: string is not NUL-terminated")]
    NoNul { what: &'static str },
    #[error("{what}: string is not UTF-8")]
    Utf8 { what: &'static str },
}

/// A cursor over a CDR body.
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> CdrReader<'a> {
    /// Parse the encapsulation header of `msg` and position on the body.
    pub fn new(msg: &'a [u8]) -> Result<Self, CdrError> {
        if msg.len() < 4 {
            return Err(CdrError::NoHeader(msg.len()));
        }
        let little = match u16::from_be_bytes([msg[0], msg[1]]) {
            0x0000 => false,
            0x0001 => true,
            e => return Err(CdrError::Encapsulation(e)),
        };
        Ok(CdrReader {
            body: &msg[4..],
            pos: 0,
            little,
        })
    }

    /// Bytes of the body not read yet.
    pub fn remaining(&self) -> usize {
        self.body.len() - self.pos
    }

    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], CdrError> {
        if n > self.remaining() {
            return Err(CdrError::Truncated {
                what,
                at: self.pos,
                need: n,
                left: self.remaining(),
            });
        }
        let s = &self.body[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// Skip the padding before a primitive of size `n` (1, 2, 4 or 8).
    fn align(&mut self, n: usize, what: &'static str) -> Result<(), CdrError> {
        let pad = (n - self.pos % n) % n;
        self.take(pad, what).map(|_| ())
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], CdrError> {
        self.align(N, what)?;
        let s = self.take(N, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        if self.little {
            a.reverse();
        }
        Ok(a) // big-endian order
    }

    pub fn u8(&mut self, what: &'static str) -> Result<u8, CdrError> {
        Ok(self.take(1, what)?[0])
    }
    pub fn u32(&mut self, what: &'static str) -> Result<u32, CdrError> {
        Ok(u32::from_be_bytes(self.array::<4>(what)?))
    }
    pub fn i32(&mut self, what: &'static str) -> Result<i32, CdrError> {
        Ok(i32::from_be_bytes(self.array::<4>(what)?))
    }
    pub fn f64(&mut self, what: &'static str) -> Result<f64, CdrError> {
        Ok(f64::from_be_bytes(self.array::<8>(what)?))
    }

    /// A `string`: u32 length including the NUL, the bytes, the NUL. A length of 0 (written by
    /// some encoders for the empty string) is accepted as empty.
    pub fn string(&mut self, what: &'static str) -> Result<&'a str, CdrError> {
        let n = self.u32(what)? as usize;
        if n == 0 {
            return Ok("");
        }
        let s = self.take(n, what)?;
        let (nul, text) = s.split_last().ok_or(CdrError::NoNul { what })?;
        if *nul != 0 {
            return Err(CdrError::NoNul { what });
        }
        std::str::from_utf8(text).map_err(|_| CdrError::Utf8 { what })
    }

    /// A `uint8[]`: count then bytes, borrowed.
    pub fn bytes(&mut self, what: &'static str) -> Result<&'a [u8], CdrError> {
        let n = self.u32(what)? as usize;
        self.take(n, what)
    }

    /// A `float64[]`: the count is checked against the bytes left before allocating.
    pub fn f64_seq(&mut self, what: &'static str) -> Result<Vec<f64>, CdrError> {
        let n = self.u32(what)? as usize;
        if n > 0 {
            self.align(8, what)?;
        }
        let need = n.saturating_mul(8);
        if need > self.remaining() {
            return Err(CdrError::Truncated {
                what,
                at: self.pos,
                need,
                left: self.remaining(),
            });
        }
        (0..n).map(|_| self.f64(what)).collect()
    }

    /// A `float64[N]`.
    pub fn f64_array<const N: usize>(&mut self, what: &'static str) -> Result<[f64; N], CdrError> {
        let mut a = [0.0; N];
        for x in &mut a {
            *x = self.f64(what)?;
        }
        Ok(a)
    }
}

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Time {
            sec: r.i32("header.stamp.sec")?,
            nanosec: r.u32("header.stamp.nanosec")?,
        })
    }
    /// Nanoseconds since the epoch (exact).
    pub fn nanos(&self) -> i128 {
        self.sec as i128 * 1_000_000_000 + self.nanosec as i128
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq)]
pub struct Header<'a> {
    pub stamp: Time,
    pub frame_id: &'a str,
}

impl<'a> Header<'a> {
    fn read(r: &mut CdrReader<'a>) -> Result<Self, CdrError> {
        Ok(Header {
            stamp: Time::read(r)?,
            frame_id: r.string("header.frame_id")?,
        })
    }
}

/// `sensor_msgs/msg/Image`; `data` borrows from the message.
#[derive(Debug, Clone, PartialEq)]
pub struct Image<'a> {
    pub header: Header<'a>,
    pub height: u32,
    pub width: u32,
    pub encoding: &'a str,
    pub is_bigendian: u8,
    pub step: u32,
    pub data: &'a [u8],
}

impl<'a> Image<'a> {
    /// Decode a serialised `sensor_msgs/msg/Image` (with its encapsulation header).
    pub fn decode(msg: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(msg)?;
        Ok(Image {
            header: Header::read(&mut r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            encoding: r.string("encoding")?,
            is_bigendian: r.u8("is_bigendian")?,
            step: r.u32("step")?,
            data: r.bytes("data")?,
        })
    }
}

/// `sensor_msgs/msg/RegionOfInterest`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// `sensor_msgs/msg/CameraInfo`.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo<'a> {
    pub header: Header<'a>,
    pub height: u32,
    pub width: u32,
    pub distortion_model: &'a str,
    pub d: Vec<f64>,
    /// Row-major 3×3 intrinsic matrix `[fx 0 cx; 0 fy cy; 0 0 1]`.
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

impl<'a> CameraInfo<'a> {
    /// Decode a serialised `sensor_msgs/msg/CameraInfo` (with its encapsulation header).
    pub fn decode(msg: &'a [u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(msg)?;
        Ok(CameraInfo {
            header: Header::read(&mut r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            distortion_model: r.string("distortion_model")?,
            d: r.f64_seq("d")?,
            k: r.f64_array("k")?,
            r: r.f64_array("r")?,
            p: r.f64_array("p")?,
            binning_x: r.u32("binning_x")?,
            binning_y: r.u32("binning_y")?,
            roi: RegionOfInterest {
                x_offset: r.u32("roi.x_offset")?,
                y_offset: r.u32("roi.y_offset")?,
                height: r.u32("roi.height")?,
                width: r.u32("roi.width")?,
                do_rectify: r.u8("roi.do_rectify")? != 0,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A hand-rolled CDR writer for the tests (aligned relative to the body, like the reader).
    struct W {
        b: Vec<u8>,
        le: bool,
    }
    impl W {
        fn new(le: bool) -> Self {
            W {
                b: vec![0, le as u8, 0, 0],
                le,
            }
        }
        fn pad(&mut self, n: usize) {
            while !(self.b.len() - 4).is_multiple_of(n) {
                self.b.push(0);
            }
        }
        fn u8(&mut self, v: u8) {
            self.b.push(v);
        }
        fn u32(&mut self, v: u32) {
            self.pad(4);
            let x = if self.le {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            };
            self.b.extend(x);
        }
        fn f64(&mut self, v: f64) {
            self.pad(8);
            let x = if self.le {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            };
            self.b.extend(x);
        }
        fn string(&mut self, s: &str) {
            self.u32(s.len() as u32 + 1);
            self.b.extend(s.as_bytes());
            self.b.push(0);
        }
        fn header(&mut self, sec: i32, nsec: u32, frame: &str) {
            self.u32(sec as u32);
            self.u32(nsec);
            self.string(frame);
        }
    }

    fn image(le: bool) -> Vec<u8> {
        let mut w = W::new(le);
        w.header(1700000000, 123456789, "camera_color_optical_frame");
        w.u32(2); // height
        w.u32(3); // width
        w.string("rgb8");
        w.u8(0);
        w.u32(9);
        w.u32(18);
        w.b.extend(0u8..18);
        w.b
    }

    fn camera_info(le: bool) -> Vec<u8> {
        let mut w = W::new(le);
        w.header(5, 6, "cam");
        w.u32(480);
        w.u32(640);
        w.string("plumb_bob");
        w.u32(5);
        for _ in 0..5 {
            w.f64(0.0);
        }
        let k = [600.0, 0.0, 320.5, 0.0, 601.0, 240.25, 0.0, 0.0, 1.0];
        for v in k {
            w.f64(v);
        }
        for i in 0..9 {
            w.f64(i as f64);
        }
        for i in 0..12 {
            w.f64(-(i as f64));
        }
        w.u32(1);
        w.u32(2);
        for v in [3, 4, 5, 6] {
            w.u32(v);
        }
        w.u8(1);
        w.b
    }

    #[test]
    fn image_decodes_in_both_byte_orders() {
        for le in [true, false] {
            let b = image(le);
            let m = Image::decode(&b).unwrap();
            assert_eq!(
                m.header.stamp,
                Time {
                    sec: 1700000000,
                    nanosec: 123456789
                }
            );
            assert_eq!(m.header.frame_id, "camera_color_optical_frame");
            assert_eq!((m.height, m.width, m.step), (2, 3, 9));
            assert_eq!(m.encoding, "rgb8");
            assert_eq!(m.data, &(0u8..18).collect::<Vec<_>>()[..]);
        }
    }

    #[test]
    fn camera_info_decodes_with_eight_byte_alignment() {
        for le in [true, false] {
            let b = camera_info(le);
            let c = CameraInfo::decode(&b).unwrap();
            assert_eq!((c.width, c.height), (640, 480));
            assert_eq!(c.distortion_model, "plumb_bob");
            assert_eq!(c.d, vec![0.0; 5]);
            assert_eq!(
                (c.k[0], c.k[2], c.k[4], c.k[5]),
                (600.0, 320.5, 601.0, 240.25)
            );
            assert_eq!(c.r[8], 8.0);
            assert_eq!(c.p[11], -11.0);
            assert_eq!((c.binning_x, c.binning_y), (1, 2));
            assert_eq!(
                c.roi,
                RegionOfInterest {
                    x_offset: 3,
                    y_offset: 4,
                    height: 5,
                    width: 6,
                    do_rectify: true
                }
            );
        }
    }

    #[test]
    fn every_truncation_is_an_error() {
        let b = camera_info(true);
        for n in 0..b.len() {
            assert!(CameraInfo::decode(&b[..n]).is_err(), "cut at {n}");
        }
        let b = image(true);
        for n in 0..b.len() {
            assert!(Image::decode(&b[..n]).is_err(), "cut at {n}");
        }
    }

    #[test]
    fn huge_lengths_and_bad_headers_are_errors() {
        // A data count of 4 G bytes in a short message.
        let mut b = image(true);
        let n = b.len() - 18 - 4;
        b[n..n + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            Image::decode(&b),
            Err(CdrError::Truncated { what: "data", .. })
        ));
        // A distortion count of 2^29 doubles (4 GiB) is refused before allocating.
        let mut w = W::new(true);
        w.header(0, 0, "");
        w.u32(1);
        w.u32(1);
        w.string("plumb_bob");
        w.u32(1 << 29);
        assert!(matches!(
            CameraInfo::decode(&w.b),
            Err(CdrError::Truncated { what: "d", .. })
        ));
        assert_eq!(Image::decode(&[0, 1]), Err(CdrError::NoHeader(2)));
        let mut b = image(true);
        b[1] = 7;
        assert_eq!(Image::decode(&b), Err(CdrError::Encapsulation(7)));
        // A string without its NUL.
        let mut b = image(true);
        let at = 4 + 8 + 4 + "camera_color_optical_frame".len();
        b[at] = b'x';
        assert_eq!(
            Image::decode(&b),
            Err(CdrError::NoNul {
                what: "header.frame_id"
            })
        );
    }

    proptest! {
        /// Random bytes (and random corruptions of a valid message) never panic.
        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400),
                                    flips in proptest::collection::vec((0usize..400, any::<u8>()), 0..8)) {
            let _ = Image::decode(&bytes);
            let _ = CameraInfo::decode(&bytes);
            let mut good = camera_info(true);
            for (i, v) in &flips {
                let n = good.len();
                good[i % n] = *v;
            }
            let _ = CameraInfo::decode(&good);
            let mut img = image(false);
            for (i, v) in flips {
                let n = img.len();
                img[i % n] = v;
            }
            let _ = Image::decode(&img);
        }
    }
}
