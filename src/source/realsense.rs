//! RealSense frame source (feature `realsense`): an Intel RealSense camera or a librealsense
//! recording, read through librealsense's pipeline and registered by librealsense's own `align`.
//!
//! Sources, the `spec` of [`RealsenseSource::open`]:
//! * `realsense`: the first connected camera; `realsense:SERIAL`: the camera with that serial
//!   number. Colour RGB8 and depth Z16, both [`LIVE_WIDTH`]×[`LIVE_HEIGHT`] at [`LIVE_FPS`] Hz.
//! * `playback:FILE`: a recording (`.db3`, the rosbag2 files librealsense 2.59 writes, or an
//!   older `.bag`) played through the same pipeline, **not in real time**: the playback device
//!   is set to `real_time = false` before the pipeline starts, so librealsense waits for each
//!   frame set to be taken and every recorded frame is delivered however slowly the caller reads.
//!   The end of the file is `Ok(None)`.
//!
//! Every frame set goes through `rs2_create_align(RS2_STREAM_COLOR)`: librealsense re-projects
//! each depth pixel with the depth intrinsics, the depth→colour extrinsics and the colour
//! intrinsics onto the nearest colour pixel, the nearer depth winning where several land on
//! one. Its rounding moves a few per cent of the pixels by one even with identity extrinsics
//! and equal intrinsics (holes where they left; measured in `tests/realsense.rs`).
//!
//! Conversions into a [`SourceFrame`]:
//! * grey: Y8 as is; RGB8, BGR8, RGBA8, BGRA8 by the ITU-R BT.601 luma [`super::luma`],
//!   `Y = (9798 R + 19235 G + 3735 B + 2¹⁴) >> 15`: what OpenCV 4.6's
//!   `cv::cvtColor(…, COLOR_RGB2GRAY)` computes (checked on all 2²⁴ colours), so a colour frame
//!   becomes the grey image vs3d's PNG reader would make of it; YUYV and UYVY by their Y bytes;
//!   (before 2026-12-15 this was the 14-bit form 4899/9617/1868, which is one grey level off
//!   on some colours);
//! * depth: `z = d × depth_scale` metres (`f32`), `d = 0` (no measurement) stays 0, with the
//!   depth sensor's scale (`rs2_get_depth_scale`);
//! * `number`: the colour frame's librealsense frame number; `stamp`: its time stamp (ms) / 1000.
//!
//! [`SourceInfo::colour`] is the colour stream's intrinsics. vs3d models an undistorted pinhole
//! camera, so a colour stream whose distortion model is neither `none` nor a Brown-Conrady model
//! with zero coefficients is refused when the source opens.
//!
//! Context, config, pipeline, devices and sensors go through realsense-sys: realsense-rust 1.3
//! has no playback control (`rs2_playback_device_set_real_time`) and does not expose its
//! pipeline or device handles. Frames, their stream profiles and the align block are
//! realsense-rust's.

mod convert;
mod rs2;

use super::{FrameSource, SourceError, SourceFrame, SourceInfo};
use crate::camera::Intrinsics;
use crate::depth_image::DepthImage;
use convert::{check_distortion, grey_from, metres_from, ColourFormat};
use realsense_rust::frame::{ColorFrame, CompositeFrame, DepthFrame, FrameEx};
use realsense_rust::kind::{Rs2Format, Rs2StreamKind};
use realsense_rust::processing_blocks::align::Align;
use realsense_sys as sys;
use rs2::{format_name, Config, Context, Device, Pipeline, StreamDesc};
use std::ffi::CString;
use std::os::raw::c_uint;
use std::os::unix::ffi::OsStrExt;
use std::path::Path;
use std::time::{Duration, Instant};

/// Camera streams: colour RGB8 and depth Z16 at this size and rate, which D400 cameras (D415,
/// D435, D455) offer for both.
pub const LIVE_WIDTH: i32 = 640;
pub const LIVE_HEIGHT: i32 = 480;
pub const LIVE_FPS: i32 = 30;
/// A camera that delivers no frame set for this long is a [`SourceError::Timeout`]
/// (librealsense's own `wait_for_frames` default is 15 s; 5 s is ample for auto-exposure).
const LIVE_TIMEOUT_MS: c_uint = 5000;
/// Playback waits for a frame set in slices of this length, checking in between whether the
/// reader has reached the end of the file.
const PLAYBACK_SLICE_MS: c_uint = 100;
/// A playback that neither delivers a frame set nor ends for this long is a timeout.
const PLAYBACK_STALL: Duration = Duration::from_secs(10);
/// The align block runs in the thread that queues the frames, so its result is there at once;
/// this only bounds a librealsense failure.
const ALIGN_TIMEOUT: Duration = Duration::from_secs(5);

/// What a spec names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Spec {
    /// `realsense` (first camera) or `realsense:SERIAL`.
    Camera { serial: Option<String> },
    /// `playback:FILE`.
    Playback(String),
}

impl Spec {
    pub fn parse(spec: &str) -> Result<Spec, SourceError> {
        let bad = |why: &str| {
            SourceError::Open(format!(
                "RealSense source '{spec}': {why} (expected realsense, realsense:SERIAL or \
                 playback:FILE)"
            ))
        };
        if spec == "realsense" {
            return Ok(Spec::Camera { serial: None });
        }
        if let Some(serial) = spec.strip_prefix("realsense:") {
            if serial.is_empty() {
                return Err(bad("empty serial number"));
            }
            return Ok(Spec::Camera {
                serial: Some(serial.to_string()),
            });
        }
        if let Some(file) = spec.strip_prefix("playback:") {
            if file.is_empty() {
                return Err(bad("empty file name"));
            }
            return Ok(Spec::Playback(file.to_string()));
        }
        Err(bad("unknown kind"))
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    Camera,
    Playback,
}

/// A RealSense camera or recording as a [`FrameSource`] (see the module doc).
pub struct RealsenseSource {
    info: SourceInfo,
    mode: Mode,
    colour_format: ColourFormat,
    ended: bool,
    // Dropped in this order: the align block, the pipeline (stopped), the device, the config,
    // the context last.
    align: Align,
    pipe: Pipeline,
    device: Device,
    _config: Config,
    _ctx: Context,
}

// SAFETY: librealsense's objects may be used from any thread (the pipeline serialises its calls
// with a mutex; realsense-rust marks its frame and align wrappers Send); the source is used
// through `&mut self` only, so one thread at a time. It is not Sync.
unsafe impl Send for RealsenseSource {}

impl RealsenseSource {
    /// Open `realsense`, `realsense:SERIAL` or `playback:FILE`.
    pub fn open(spec: &str) -> Result<Self, SourceError> {
        match Spec::parse(spec)? {
            Spec::Camera { serial } => Self::open_camera(serial.as_deref()),
            Spec::Playback(file) => Self::open_playback(Path::new(&file)),
        }
        .map_err(SourceError::Open)
    }

    fn open_camera(serial: Option<&str>) -> Result<Self, String> {
        let ctx = Context::new()?;
        let serials: Vec<String> = ctx
            .devices()?
            .iter()
            .map(|d| d.serial().unwrap_or_else(|| "(no serial)".into()))
            .collect();
        let chosen = match serial {
            None => serials.first().cloned().ok_or_else(|| {
                "no RealSense camera found (librealsense lists no device; is one connected, \
                 and may this user open it?)"
                    .to_string()
            })?,
            Some(s) if serials.iter().any(|x| x == s) => s.to_string(),
            Some(s) => {
                return Err(format!(
                    "no RealSense camera with serial number {s} (connected: {})",
                    if serials.is_empty() {
                        "none".to_string()
                    } else {
                        serials.join(", ")
                    }
                ))
            }
        };
        let description = format!("realsense:{chosen}");
        let cserial = CString::new(chosen).map_err(|_| "serial number with a NUL byte")?;
        let config = Config::new()?;
        config.enable_device(&cserial)?;
        config.enable_stream(
            sys::rs2_stream_RS2_STREAM_COLOR,
            LIVE_WIDTH,
            LIVE_HEIGHT,
            sys::rs2_format_RS2_FORMAT_RGB8,
            LIVE_FPS,
        )?;
        config.enable_stream(
            sys::rs2_stream_RS2_STREAM_DEPTH,
            LIVE_WIDTH,
            LIVE_HEIGHT,
            sys::rs2_format_RS2_FORMAT_Z16,
            LIVE_FPS,
        )?;
        Self::start(ctx, config, Mode::Camera, ColourFormat::Rgb8, description).map_err(|e| {
            format!(
                "camera {}: colour RGB8 and depth Z16 at {LIVE_WIDTH}×{LIVE_HEIGHT}, \
                 {LIVE_FPS} Hz: {e}",
                cserial.to_string_lossy()
            )
        })
    }

    fn open_playback(path: &Path) -> Result<Self, String> {
        let shown = path.display();
        let meta =
            std::fs::metadata(path).map_err(|e| format!("cannot read recording {shown}: {e}"))?;
        if !meta.is_file() {
            return Err(format!("recording {shown} is not a file"));
        }
        std::fs::File::open(path).map_err(|e| format!("cannot read recording {shown}: {e}"))?;
        let file = CString::new(path.as_os_str().as_bytes())
            .map_err(|_| format!("recording {shown}: the path has a NUL byte"))?;
        let ctx = Context::new()?;
        let device = ctx
            .add_playback(&file)
            .map_err(|e| format!("{shown} is not a librealsense recording (.db3 or .bag): {e}"))?;
        if !device.is_playback() {
            return Err(format!(
                "{shown} did not open as a librealsense playback device"
            ));
        }
        let mut streams = Vec::new();
        for sensor in device.sensors()? {
            streams.extend(sensor.streams()?);
        }
        let listing = || {
            let all: Vec<String> = streams.iter().map(StreamDesc::describe).collect();
            if all.is_empty() {
                "none".to_string()
            } else {
                all.join(", ")
            }
        };
        let find = |kind| streams.iter().find(|s| s.stream == kind);
        let Some(colour) = find(sys::rs2_stream_RS2_STREAM_COLOR) else {
            return Err(format!(
                "recording {shown} has no colour stream (its streams: {})",
                listing()
            ));
        };
        let Some(depth) = find(sys::rs2_stream_RS2_STREAM_DEPTH) else {
            return Err(format!(
                "recording {shown} has no depth stream (its streams: {})",
                listing()
            ));
        };
        let Some(colour_format) = ColourFormat::from_rs2(colour.format) else {
            return Err(format!(
                "recording {shown}: colour stream in {}, vs3d reads Y8, RGB8, BGR8, RGBA8, \
                 BGRA8, YUYV or UYVY",
                format_name(colour.format)
            ));
        };
        if depth.format != sys::rs2_format_RS2_FORMAT_Z16 {
            return Err(format!(
                "recording {shown}: depth stream in {}, vs3d reads Z16",
                format_name(depth.format)
            ));
        }
        // The pipeline opens the file as a device of its own (its config resolves it).
        drop(device);
        ctx.remove_playback(&file)?;
        let config = Config::new()?;
        config.enable_device_from_file(&file)?;
        config.enable_stream(
            sys::rs2_stream_RS2_STREAM_COLOR,
            0,
            0,
            colour_format.rs2(),
            0,
        )?;
        config.enable_stream(
            sys::rs2_stream_RS2_STREAM_DEPTH,
            0,
            0,
            sys::rs2_format_RS2_FORMAT_Z16,
            0,
        )?;
        let description = format!("playback:{shown}");
        Self::start(ctx, config, Mode::Playback, colour_format, description)
            .map_err(|e| format!("recording {shown}: {e}"))
    }

    fn start(
        ctx: Context,
        config: Config,
        mode: Mode,
        colour_format: ColourFormat,
        description: String,
    ) -> Result<Self, String> {
        let mut pipe = Pipeline::new(&ctx)?;
        if mode == Mode::Playback {
            // Before the pipeline starts, so that not even its first frames are paced in real
            // time (and dropped while the caller is busy): the pipeline starts the device the
            // config resolved to.
            pipe.resolve(&config)?.set_real_time(false)?;
        }
        let (device, streams) = pipe.start(&config)?;
        if mode == Mode::Playback && device.is_real_time()? {
            return Err("the playback device is still in real-time mode".into());
        }
        let colour = streams
            .iter()
            .find(|s| s.stream == sys::rs2_stream_RS2_STREAM_COLOR)
            .ok_or("the pipeline started without a colour stream")?;
        if !streams
            .iter()
            .any(|s| s.stream == sys::rs2_stream_RS2_STREAM_DEPTH)
        {
            return Err("the pipeline started without a depth stream".into());
        }
        if colour.format != colour_format.rs2() {
            return Err(format!(
                "the colour stream is {}, {} was asked for",
                format_name(colour.format),
                format_name(colour_format.rs2())
            ));
        }
        let k = colour
            .intrinsics
            .ok_or("the colour stream has no intrinsics")?;
        check_distortion(&k)?;
        let intrinsics = Intrinsics::new(
            k.fx as f64,
            k.fy as f64,
            k.ppx as f64,
            k.ppy as f64,
            u32::try_from(k.width).map_err(|_| "negative colour width")?,
            u32::try_from(k.height).map_err(|_| "negative colour height")?,
        )
        .map_err(|e| format!("colour stream: {e}"))?;
        let mut depth_scale = None;
        for sensor in device.sensors()? {
            if let Some(scale) = sensor.depth_scale() {
                depth_scale = Some(scale);
                break;
            }
        }
        let depth_scale = depth_scale
            .filter(|s| s.is_finite() && *s > 0.0)
            .ok_or("no depth sensor with a positive depth scale")?;
        let align = Align::new(Rs2StreamKind::Color, 1)
            .map_err(|e| format!("creating the align block: {e}"))?;
        Ok(RealsenseSource {
            info: SourceInfo {
                colour: intrinsics,
                depth_scale: depth_scale as f64,
                description,
            },
            mode,
            colour_format,
            ended: false,
            align,
            pipe,
            device,
            _config: config,
            _ctx: ctx,
        })
    }

    /// The next frame set from the pipeline; `None` at the end of a recording.
    fn wait(&mut self) -> Result<Option<CompositeFrame>, SourceError> {
        let desc = &self.info.description;
        match self.mode {
            Mode::Camera => match self.pipe.try_wait(LIVE_TIMEOUT_MS) {
                Ok(Some(set)) => Ok(Some(set)),
                Ok(None) => Err(SourceError::Timeout(format!(
                    "{desc}: no frame within {} s",
                    LIVE_TIMEOUT_MS / 1000
                ))),
                Err(e) => Err(SourceError::Frame(format!("{desc}: {e}"))),
            },
            Mode::Playback => {
                let fail = |e: String| SourceError::Frame(format!("{desc}: {e}"));
                let started = Instant::now();
                loop {
                    if let Some(set) = self.pipe.try_wait(PLAYBACK_SLICE_MS).map_err(fail)? {
                        return Ok(Some(set));
                    }
                    if self.device.playback_stopped().map_err(fail)? {
                        // The reader is at the end of the file; a frame set still on its way
                        // through the pipeline's syncer arrives within one more slice.
                        return self.pipe.try_wait(PLAYBACK_SLICE_MS).map_err(fail);
                    }
                    if started.elapsed() > PLAYBACK_STALL {
                        return Err(SourceError::Timeout(format!(
                            "{desc}: the playback neither delivered a frame nor ended within \
                             {} s",
                            PLAYBACK_STALL.as_secs()
                        )));
                    }
                }
            }
        }
    }

    fn convert(&self, aligned: &CompositeFrame) -> Result<SourceFrame, String> {
        let colour: Vec<ColorFrame> = aligned.frames_of_type();
        let depth: Vec<DepthFrame> = aligned.frames_of_type();
        let (Some(c), Some(d)) = (colour.first(), depth.first()) else {
            return Err(format!(
                "a frame set with {} colour and {} depth frames",
                colour.len(),
                depth.len()
            ));
        };
        let number = c.frame_number();
        let k = &self.info.colour;
        let (w, h) = (k.width as usize, k.height as usize);
        for (what, fw, fh) in [
            ("colour", c.width(), c.height()),
            ("depth", d.width(), d.height()),
        ] {
            if (fw, fh) != (w, h) {
                return Err(format!(
                    "frame {number}: {what} is {fw}×{fh}, the colour camera {w}×{h}"
                ));
            }
        }
        let format = c.stream_profile().format();
        if !self.colour_format.matches(format) {
            return Err(format!("frame {number}: colour frame in {format:?}"));
        }
        if d.stream_profile().format() != Rs2Format::Z16 {
            return Err(format!(
                "frame {number}: aligned depth in {:?}",
                d.stream_profile().format()
            ));
        }
        // SAFETY: each frame's data are `get_data_size()` bytes owned by the frame, which
        // lives (in `colour`/`depth`) until the end of this function.
        let (cdata, ddata) = unsafe {
            (
                std::slice::from_raw_parts(
                    c.get_data() as *const _ as *const u8,
                    c.get_data_size(),
                ),
                std::slice::from_raw_parts(
                    d.get_data() as *const _ as *const u8,
                    d.get_data_size(),
                ),
            )
        };
        let grey = grey_from(self.colour_format, cdata, w, h, c.stride())
            .map_err(|e| format!("frame {number}: colour: {e}"))?;
        let z = metres_from(ddata, w, h, d.stride(), self.info.depth_scale)
            .map_err(|e| format!("frame {number}: depth: {e}"))?;
        let depth = DepthImage::new(k.width, k.height, z).map_err(|e| e.to_string())?;
        Ok(SourceFrame {
            number,
            stamp: c.timestamp() / 1000.0,
            grey,
            depth,
            world_from_cam: None,
        })
    }
}

impl FrameSource for RealsenseSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next_frame(&mut self) -> Result<Option<SourceFrame>, SourceError> {
        if self.ended {
            return Ok(None);
        }
        let Some(set) = self.wait()? else {
            self.ended = true;
            return Ok(None);
        };
        let desc = self.info.description.clone();
        let fail = |e: String| SourceError::Frame(format!("{desc}: {e}"));
        self.align
            .queue(set)
            .map_err(|e| fail(format!("align: {e}")))?;
        let aligned = self
            .align
            .wait(ALIGN_TIMEOUT)
            .map_err(|e| fail(format!("align: {e}")))?;
        let frame = self.convert(&aligned).map_err(fail)?;
        frame.check(&self.info.colour)?;
        Ok(Some(frame))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse() {
        assert_eq!(
            Spec::parse("realsense").unwrap(),
            Spec::Camera { serial: None }
        );
        assert_eq!(
            Spec::parse("realsense:123").unwrap(),
            Spec::Camera {
                serial: Some("123".into())
            }
        );
        assert_eq!(
            Spec::parse("playback:a:b.db3").unwrap(),
            Spec::Playback("a:b.db3".into())
        );
        for bad in ["", "realsense:", "playback:", "camera", "bag:x"] {
            let e = Spec::parse(bad).unwrap_err().to_string();
            assert!(e.contains("expected realsense"), "{bad}: {e}");
        }
    }
}
