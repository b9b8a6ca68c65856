//! The librealsense C API through realsense-sys, for what realsense-rust 1.3 does not offer:
//! owned handles (context, device, sensor, config, pipeline) that delete themselves, stream
//! descriptions, and one error convention ([`call`]).

use realsense_rust::frame::CompositeFrame;
use realsense_sys as sys;
use std::ffi::CStr;
use std::os::raw::{c_int, c_uint};
use std::ptr::{self, NonNull};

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
pub(super) fn format_name(f: sys::rs2_format) -> String {
    // SAFETY: as above.
    static_name(unsafe { sys::rs2_format_to_string(f) })
}
pub(super) fn distortion_name(d: sys::rs2_distortion) -> String {
    // SAFETY: as above.
    static_name(unsafe { sys::rs2_distortion_to_string(d) })
}

pub(super) struct Context(NonNull<sys::rs2_context>);

impl Context {
    pub(super) fn new() -> Result<Self, String> {
        let what = "creating the librealsense context";
        // SAFETY: plain constructor; the API version is the one the bindings were made for.
        let p = call(what, |e| unsafe {
            sys::rs2_create_context(sys::RS2_API_VERSION as c_int, e)
        })?;
        Ok(Context(non_null(p, what)?))
    }

    pub(super) fn devices(&self) -> Result<Vec<Device>, String> {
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
    pub(super) fn add_playback(&self, file: &CStr) -> Result<Device, String> {
        let what = "opening the recording";
        // SAFETY: live context, NUL-terminated path.
        let d = call(what, |e| unsafe {
            sys::rs2_context_add_device(self.0.as_ptr(), file.as_ptr(), e)
        })?;
        Ok(Device(non_null(d, what)?))
    }

    pub(super) fn remove_playback(&self, file: &CStr) -> Result<(), String> {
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
pub(super) struct StreamDesc {
    pub(super) stream: sys::rs2_stream,
    pub(super) format: sys::rs2_format,
    pub(super) fps: c_int,
    pub(super) intrinsics: Option<sys::rs2_intrinsics>,
}

impl StreamDesc {
    pub(super) fn describe(&self) -> String {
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

pub(super) struct Sensor(NonNull<sys::rs2_sensor>);

impl Sensor {
    pub(super) fn streams(&self) -> Result<Vec<StreamDesc>, String> {
        let what = "reading a sensor's streams";
        // SAFETY: live sensor; the list is ours and `take_profiles` deletes it.
        unsafe {
            let list = call(what, |e| sys::rs2_get_stream_profiles(self.0.as_ptr(), e))?;
            take_profiles(non_null(list, what)?)
        }
    }

    /// The depth scale, when this is a depth sensor.
    pub(super) fn depth_scale(&self) -> Option<f32> {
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

pub(super) struct Device(NonNull<sys::rs2_device>);

impl Device {
    pub(super) fn info(&self, info: sys::rs2_camera_info) -> Option<String> {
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

    pub(super) fn serial(&self) -> Option<String> {
        self.info(sys::rs2_camera_info_RS2_CAMERA_INFO_SERIAL_NUMBER)
    }

    pub(super) fn sensors(&self) -> Result<Vec<Sensor>, String> {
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

    pub(super) fn is_playback(&self) -> bool {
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
    pub(super) fn set_real_time(&self, real_time: bool) -> Result<(), String> {
        // SAFETY: live playback device.
        call("setting the playback's real-time mode", |e| unsafe {
            sys::rs2_playback_device_set_real_time(self.0.as_ptr(), real_time as c_int, e)
        })
    }

    /// Playback devices only.
    pub(super) fn is_real_time(&self) -> Result<bool, String> {
        // SAFETY: live playback device.
        call("reading the playback's real-time mode", |e| unsafe {
            sys::rs2_playback_device_is_real_time(self.0.as_ptr(), e)
        })
        .map(|v| v != 0)
    }

    /// Playback devices only.
    pub(super) fn playback_stopped(&self) -> Result<bool, String> {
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

pub(super) struct Config(NonNull<sys::rs2_config>);

impl Config {
    pub(super) fn new() -> Result<Self, String> {
        let what = "creating a pipeline configuration";
        // SAFETY: plain constructor.
        let p = call(what, |e| unsafe { sys::rs2_create_config(e) })?;
        Ok(Config(non_null(p, what)?))
    }

    /// A stream of `stream` kind, any index; 0 for width, height or fps means any.
    pub(super) fn enable_stream(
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

    pub(super) fn enable_device(&self, serial: &CStr) -> Result<(), String> {
        // SAFETY: live config, NUL-terminated serial.
        call("selecting the camera", |e| unsafe {
            sys::rs2_config_enable_device(self.0.as_ptr(), serial.as_ptr(), e)
        })
    }

    pub(super) fn enable_device_from_file(&self, file: &CStr) -> Result<(), String> {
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

pub(super) struct Pipeline {
    ptr: NonNull<sys::rs2_pipeline>,
    started: bool,
}

impl Pipeline {
    pub(super) fn new(ctx: &Context) -> Result<Self, String> {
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
    pub(super) fn resolve(&mut self, config: &Config) -> Result<Device, String> {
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
    pub(super) fn start(&mut self, config: &Config) -> Result<(Device, Vec<StreamDesc>), String> {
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
    pub(super) fn try_wait(
        &mut self,
        timeout_ms: c_uint,
    ) -> Result<Option<CompositeFrame>, String> {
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
