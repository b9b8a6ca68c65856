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
//! * grey: Y8 as is; RGB8, BGR8, RGBA8, BGRA8 by the ITU-R BT.601 luma in OpenCV's fixed-point
//!   form, `Y = (4899 R + 9617 G + 1868 B + 8192) >> 14` (0.299, 0.587, 0.114 times 2¹⁴,
//!   rounded: what `cv::cvtColor(…, COLOR_RGB2GRAY)` computes, so a colour frame becomes the grey
//!   image vs3d's PNG reader would make of it); YUYV and UYVY by their Y bytes;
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

use super::{FrameSource, SourceError, SourceFrame, SourceInfo};
use crate::camera::Intrinsics;
use crate::frontend::depth::DepthImage;
use realsense_rust::frame::{ColorFrame, CompositeFrame, DepthFrame, FrameEx};
use realsense_rust::kind::{Rs2Format, Rs2StreamKind};
use realsense_rust::processing_blocks::align::Align;
use realsense_sys as sys;
use std::ffi::{CStr, CString};
use std::os::raw::{c_int, c_uint};
use std::os::unix::ffi::OsStrExt;
use std::path::Path;
use std::ptr::{self, NonNull};
use std::time::{Duration, Instant};

/// Camera streams: colour RGB8 and depth Z16 at this size and rate, which every D400 and L500
/// camera offers (librealsense's default D435 colour profile).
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

/// The colour formats vs3d turns into grey.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ColourFormat {
    Y8,
    Rgb8,
    Bgr8,
    Rgba8,
    Bgra8,
    Yuyv,
    Uyvy,
}

impl ColourFormat {
    fn from_rs2(format: sys::rs2_format) -> Option<Self> {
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

    fn rs2(self) -> sys::rs2_format {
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

    fn matches(self, format: Rs2Format) -> bool {
        format as i64 == self.rs2() as i64
    }

    fn bytes_per_pixel(self) -> usize {
        match self {
            Self::Y8 => 1,
            Self::Yuyv | Self::Uyvy => 2,
            Self::Rgb8 | Self::Bgr8 => 3,
            Self::Rgba8 | Self::Bgra8 => 4,
        }
    }
}

/// BT.601 luma in OpenCV's fixed point (see the module doc).
fn luma(r: u8, g: u8, b: u8) -> u8 {
    ((4899 * r as u32 + 9617 * g as u32 + 1868 * b as u32 + 8192) >> 14) as u8
}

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
fn grey_from(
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
fn metres_from(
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
fn check_distortion(k: &sys::rs2_intrinsics) -> Result<(), String> {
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

// --- librealsense C API through realsense-sys ---------------------------------------------

/// One librealsense call with an error out-parameter; a reported error becomes
/// `"{what}: {librealsense's message}"`.
fn call<T>(what: &str, f: impl FnOnce(*mut *mut sys::rs2_error) -> T) -> Result<T, String> {
    let mut err: *mut sys::rs2_error = ptr::null_mut();
    let value = f(&mut err);
    if err.is_null() {
        return Ok(value);
    }
    // SAFETY: `err` is the live error object the call just returned; its message is a
    // NUL-terminated string it owns, copied before the one `rs2_free_error`.
    let msg = unsafe {
        let m = sys::rs2_get_error_message(err);
        let text = if m.is_null() {
            "unknown librealsense error".to_string()
        } else {
            CStr::from_ptr(m).to_string_lossy().into_owned()
        };
        sys::rs2_free_error(err);
        text
    };
    Err(format!("{what}: {msg}"))
}

fn non_null<T>(p: *mut T, what: &str) -> Result<NonNull<T>, String> {
    NonNull::new(p).ok_or_else(|| format!("{what}: librealsense returned no object"))
}

/// librealsense's names for enum values (static strings), for messages.
fn static_name(p: *const std::os::raw::c_char) -> String {
    if p.is_null() {
        return "unknown".into();
    }
    // SAFETY: the rs2_*_to_string functions return pointers to static NUL-terminated strings.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}
fn stream_name(s: sys::rs2_stream) -> String {
    // SAFETY: a pure lookup; unknown values give "UNKNOWN".
    static_name(unsafe { sys::rs2_stream_to_string(s) })
}
fn format_name(f: sys::rs2_format) -> String {
    // SAFETY: as above.
    static_name(unsafe { sys::rs2_format_to_string(f) })
}
fn distortion_name(d: sys::rs2_distortion) -> String {
    // SAFETY: as above.
    static_name(unsafe { sys::rs2_distortion_to_string(d) })
}

struct Context(NonNull<sys::rs2_context>);

impl Context {
    fn new() -> Result<Self, String> {
        let what = "creating the librealsense context";
        // SAFETY: plain constructor; the API version is the one the bindings were made for.
        let p = call(what, |e| unsafe {
            sys::rs2_create_context(sys::RS2_API_VERSION as c_int, e)
        })?;
        Ok(Context(non_null(p, what)?))
    }

    fn devices(&self) -> Result<Vec<Device>, String> {
        let what = "listing RealSense devices";
        // SAFETY: the context is live; the list is deleted below, the devices made from it own
        // themselves.
        unsafe {
            let list = non_null(
                call(what, |e| sys::rs2_query_devices(self.0.as_ptr(), e))?,
                what,
            )?;
            let result = (|| -> Result<Vec<Device>, String> {
                let n = call(what, |e| sys::rs2_get_device_count(list.as_ptr(), e))?;
                let mut devices = Vec::new();
                for i in 0..n {
                    let d = call(what, |e| sys::rs2_create_device(list.as_ptr(), i, e))?;
                    devices.push(Device(non_null(d, what)?));
                }
                Ok(devices)
            })();
            sys::rs2_delete_device_list(list.as_ptr());
            result
        }
    }

    /// Load a recording into the context as a playback device (to look at it before the
    /// pipeline opens it for itself).
    fn add_playback(&self, file: &CStr) -> Result<Device, String> {
        let what = "opening the recording";
        // SAFETY: live context, NUL-terminated path.
        let d = call(what, |e| unsafe {
            sys::rs2_context_add_device(self.0.as_ptr(), file.as_ptr(), e)
        })?;
        Ok(Device(non_null(d, what)?))
    }

    fn remove_playback(&self, file: &CStr) -> Result<(), String> {
        // SAFETY: live context, NUL-terminated path.
        call("closing the recording", |e| unsafe {
            sys::rs2_context_remove_device(self.0.as_ptr(), file.as_ptr(), e)
        })
    }
}

impl Drop for Context {
    fn drop(&mut self) {
        // SAFETY: owned, deleted once.
        unsafe { sys::rs2_delete_context(self.0.as_ptr()) }
    }
}

/// A stream as librealsense describes it.
#[derive(Debug, Clone, Copy)]
struct StreamDesc {
    stream: sys::rs2_stream,
    format: sys::rs2_format,
    fps: c_int,
    intrinsics: Option<sys::rs2_intrinsics>,
}

impl StreamDesc {
    fn describe(&self) -> String {
        let size = self
            .intrinsics
            .map(|k| format!(" {}×{}", k.width, k.height))
            .unwrap_or_default();
        format!(
            "{} {}{size} {} Hz",
            stream_name(self.stream),
            format_name(self.format),
            self.fps
        )
    }
}

/// The streams of a profile list, which is deleted here.
///
/// # Safety
/// `list` must be a live profile list owned by the caller.
unsafe fn take_profiles(
    list: NonNull<sys::rs2_stream_profile_list>,
) -> Result<Vec<StreamDesc>, String> {
    let what = "reading stream profiles";
    let result = (|| -> Result<Vec<StreamDesc>, String> {
        let n = call(what, |e| {
            sys::rs2_get_stream_profiles_count(list.as_ptr(), e)
        })?;
        let mut out = Vec::new();
        for i in 0..n {
            // Owned by the list.
            let p = call(what, |e| sys::rs2_get_stream_profile(list.as_ptr(), i, e))?;
            if p.is_null() {
                continue;
            }
            let (mut stream, mut format) = (0, 0);
            let (mut index, mut uid, mut fps) = (0, 0, 0);
            call(what, |e| {
                sys::rs2_get_stream_profile_data(
                    p,
                    &mut stream,
                    &mut format,
                    &mut index,
                    &mut uid,
                    &mut fps,
                    e,
                )
            })?;
            // A plain C struct of numbers: all-zero is a valid value.
            let mut k: sys::rs2_intrinsics = std::mem::zeroed();
            // Motion and pose streams have no video intrinsics: that error only means "none".
            let intrinsics = call(what, |e| sys::rs2_get_video_stream_intrinsics(p, &mut k, e))
                .ok()
                .map(|()| k);
            out.push(StreamDesc {
                stream,
                format,
                fps,
                intrinsics,
            });
        }
        Ok(out)
    })();
    sys::rs2_delete_stream_profiles_list(list.as_ptr());
    result
}

struct Sensor(NonNull<sys::rs2_sensor>);

impl Sensor {
    fn streams(&self) -> Result<Vec<StreamDesc>, String> {
        let what = "reading a sensor's streams";
        // SAFETY: live sensor; the list is ours and `take_profiles` deletes it.
        unsafe {
            let list = call(what, |e| sys::rs2_get_stream_profiles(self.0.as_ptr(), e))?;
            take_profiles(non_null(list, what)?)
        }
    }

    /// The depth scale, when this is a depth sensor.
    fn depth_scale(&self) -> Option<f32> {
        // SAFETY: live sensor.
        unsafe {
            let is_depth = call("", |e| {
                sys::rs2_is_sensor_extendable_to(
                    self.0.as_ptr(),
                    sys::rs2_extension_RS2_EXTENSION_DEPTH_SENSOR,
                    e,
                )
            })
            .ok()?;
            if is_depth == 0 {
                return None;
            }
            call("", |e| sys::rs2_get_depth_scale(self.0.as_ptr(), e)).ok()
        }
    }
}

impl Drop for Sensor {
    fn drop(&mut self) {
        // SAFETY: owned, deleted once.
        unsafe { sys::rs2_delete_sensor(self.0.as_ptr()) }
    }
}

struct Device(NonNull<sys::rs2_device>);

impl Device {
    fn info(&self, info: sys::rs2_camera_info) -> Option<String> {
        // SAFETY: live device; the returned string is owned by it and copied at once.
        unsafe {
            let supported = call("", |e| {
                sys::rs2_supports_device_info(self.0.as_ptr(), info, e)
            });
            if supported.ok()? == 0 {
                return None;
            }
            let p = call("", |e| sys::rs2_get_device_info(self.0.as_ptr(), info, e)).ok()?;
            (!p.is_null()).then(|| CStr::from_ptr(p).to_string_lossy().into_owned())
        }
    }

    fn serial(&self) -> Option<String> {
        self.info(sys::rs2_camera_info_RS2_CAMERA_INFO_SERIAL_NUMBER)
    }

    fn sensors(&self) -> Result<Vec<Sensor>, String> {
        let what = "listing the device's sensors";
        // SAFETY: live device; the list is deleted below, the sensors made from it own themselves.
        unsafe {
            let list = non_null(
                call(what, |e| sys::rs2_query_sensors(self.0.as_ptr(), e))?,
                what,
            )?;
            let result = (|| -> Result<Vec<Sensor>, String> {
                let n = call(what, |e| sys::rs2_get_sensors_count(list.as_ptr(), e))?;
                let mut sensors = Vec::new();
                for i in 0..n {
                    let s = call(what, |e| sys::rs2_create_sensor(list.as_ptr(), i, e))?;
                    sensors.push(Sensor(non_null(s, what)?));
                }
                Ok(sensors)
            })();
            sys::rs2_delete_sensor_list(list.as_ptr());
            result
        }
    }

    fn is_playback(&self) -> bool {
        // SAFETY: live device.
        let r = call("", |e| unsafe {
            sys::rs2_is_device_extendable_to(
                self.0.as_ptr(),
                sys::rs2_extension_RS2_EXTENSION_PLAYBACK,
                e,
            )
        });
        matches!(r, Ok(v) if v != 0)
    }

    /// Playback devices only.
    fn set_real_time(&self, real_time: bool) -> Result<(), String> {
        // SAFETY: live playback device.
        call("setting the playback's real-time mode", |e| unsafe {
            sys::rs2_playback_device_set_real_time(self.0.as_ptr(), real_time as c_int, e)
        })
    }

    /// Playback devices only.
    fn is_real_time(&self) -> Result<bool, String> {
        // SAFETY: live playback device.
        call("reading the playback's real-time mode", |e| unsafe {
            sys::rs2_playback_device_is_real_time(self.0.as_ptr(), e)
        })
        .map(|v| v != 0)
    }

    /// Playback devices only.
    fn playback_stopped(&self) -> Result<bool, String> {
        // SAFETY: live playback device.
        call("reading the playback status", |e| unsafe {
            sys::rs2_playback_device_get_current_status(self.0.as_ptr(), e)
        })
        .map(|s| s == sys::rs2_playback_status_RS2_PLAYBACK_STATUS_STOPPED)
    }
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: owned, deleted once.
        unsafe { sys::rs2_delete_device(self.0.as_ptr()) }
    }
}

struct Config(NonNull<sys::rs2_config>);

impl Config {
    fn new() -> Result<Self, String> {
        let what = "creating a pipeline configuration";
        // SAFETY: plain constructor.
        let p = call(what, |e| unsafe { sys::rs2_create_config(e) })?;
        Ok(Config(non_null(p, what)?))
    }

    /// A stream of `stream` kind, any index; 0 for width, height or fps means any.
    fn enable_stream(
        &self,
        stream: sys::rs2_stream,
        width: c_int,
        height: c_int,
        format: sys::rs2_format,
        fps: c_int,
    ) -> Result<(), String> {
        // SAFETY: live config.
        call("configuring a stream", |e| unsafe {
            sys::rs2_config_enable_stream(
                self.0.as_ptr(),
                stream,
                -1,
                width,
                height,
                format,
                fps,
                e,
            )
        })
    }

    fn enable_device(&self, serial: &CStr) -> Result<(), String> {
        // SAFETY: live config, NUL-terminated serial.
        call("selecting the camera", |e| unsafe {
            sys::rs2_config_enable_device(self.0.as_ptr(), serial.as_ptr(), e)
        })
    }

    fn enable_device_from_file(&self, file: &CStr) -> Result<(), String> {
        // SAFETY: live config, NUL-terminated path; 0: play once, no repeat.
        call("selecting the recording", |e| unsafe {
            sys::rs2_config_enable_device_from_file_repeat_option(
                self.0.as_ptr(),
                file.as_ptr(),
                0,
                e,
            )
        })
    }
}

impl Drop for Config {
    fn drop(&mut self) {
        // SAFETY: owned, deleted once.
        unsafe { sys::rs2_delete_config(self.0.as_ptr()) }
    }
}

struct Pipeline {
    ptr: NonNull<sys::rs2_pipeline>,
    started: bool,
}

impl Pipeline {
    fn new(ctx: &Context) -> Result<Self, String> {
        let what = "creating the librealsense pipeline";
        // SAFETY: live context (the pipeline keeps its own reference to it).
        let p = call(what, |e| unsafe {
            sys::rs2_create_pipeline(ctx.0.as_ptr(), e)
        })?;
        Ok(Pipeline {
            ptr: non_null(p, what)?,
            started: false,
        })
    }

    /// Resolve `config` without starting: the device it selects. The config keeps the resolved
    /// profile, and [`Pipeline::start`] then uses that very device.
    fn resolve(&mut self, config: &Config) -> Result<Device, String> {
        let what = "resolving the pipeline configuration";
        // SAFETY: live pipeline and config; the profile is deleted below, the device taken from
        // it is owned by us.
        unsafe {
            let profile = call(what, |e| {
                sys::rs2_config_resolve(config.0.as_ptr(), self.ptr.as_ptr(), e)
            })?;
            let profile = non_null(profile, what)?;
            let device = call(what, |e| {
                sys::rs2_pipeline_profile_get_device(profile.as_ptr(), e)
            })
            .and_then(|d| non_null(d, what))
            .map(Device);
            sys::rs2_delete_pipeline_profile(profile.as_ptr());
            device
        }
    }

    /// Start with `config`; the active device and streams.
    fn start(&mut self, config: &Config) -> Result<(Device, Vec<StreamDesc>), String> {
        let what = "starting the librealsense pipeline";
        // SAFETY: live pipeline and config; the profile is deleted below, the device and the
        // stream list taken from it are owned by us (take_profiles deletes the list).
        unsafe {
            let profile = call(what, |e| {
                sys::rs2_pipeline_start_with_config(self.ptr.as_ptr(), config.0.as_ptr(), e)
            })?;
            let profile = non_null(profile, what)?;
            self.started = true;
            let result = (|| -> Result<(Device, Vec<StreamDesc>), String> {
                let d = call(what, |e| {
                    sys::rs2_pipeline_profile_get_device(profile.as_ptr(), e)
                })?;
                let device = Device(non_null(d, what)?);
                let list = call(what, |e| {
                    sys::rs2_pipeline_profile_get_streams(profile.as_ptr(), e)
                })?;
                Ok((device, take_profiles(non_null(list, what)?)?))
            })();
            sys::rs2_delete_pipeline_profile(profile.as_ptr());
            result
        }
    }

    /// The next frame set within `timeout_ms`, `None` when none came.
    fn try_wait(&mut self, timeout_ms: c_uint) -> Result<Option<CompositeFrame>, String> {
        let mut frame: *mut sys::rs2_frame = ptr::null_mut();
        // SAFETY: started pipeline; a frame it returns is ours, handed to CompositeFrame, which
        // releases it.
        let got = call("waiting for frames", |e| unsafe {
            sys::rs2_pipeline_try_wait_for_frames(self.ptr.as_ptr(), &mut frame, timeout_ms, e)
        })?;
        let frame = NonNull::new(frame).map(CompositeFrame::from);
        Ok(if got != 0 { frame } else { None })
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        // SAFETY: owned; stopped if started, deleted once. A failing stop is only reported to
        // the error object we free.
        unsafe {
            if self.started {
                let _ = call("", |e| sys::rs2_pipeline_stop(self.ptr.as_ptr(), e));
            }
            sys::rs2_delete_pipeline(self.ptr.as_ptr());
        }
    }
}

// --- the source ------------------------------------------------------------------------------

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
        let cases: [(ColourFormat, usize, &dyn Fn([u8; 3]) -> Vec<u8>); 5] = [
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
