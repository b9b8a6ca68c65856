//! Output records, CSV/JSON writers and plots.

#[cfg(feature = "vision")]
pub mod frames;
pub mod plots;

use serde::Serialize;
use std::io::Write;
use std::path::Path;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ReportError {
    #[error("cannot write {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("plot {path}: {msg}")]
    Plot { path: String, msg: String },
}

/// One control step of a closed-loop run (a row of `trajectory.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    /// Time (s).
    pub t: f64,
    /// ‖e‖ (m), eq. (7), over the features in the control at this step.
    pub error_norm: f64,
    /// ‖e_I‖ = ‖L L⁺ e‖ (m).
    pub e_i_norm: f64,
    /// ‖e_N‖ = ‖e − e_I‖ (m).
    pub e_n_norm: f64,
    /// Commanded (saturated) twist `[vx, vy, vz, wx, wy, wz]` (m/s, rad/s).
    pub twist: [f64; 6],
    /// Features that project inside the image at this step.
    pub visible: usize,
    /// Features in the control law at this step.
    pub n_features: usize,
    /// 1 = FoV recovery translation, 2 = the law (9).
    pub phase: u8,
}

/// The image-plane trajectory of one feature, for the image-plane plot.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureTrack {
    pub id: u64,
    /// `(u, v, phase)` per step while the feature projects in front of the camera.
    pub points: Vec<(f64, f64, u8)>,
    /// The feature's target pixel.
    pub target: Option<(f64, f64)>,
}

pub const TRAJECTORY_HEADER: &str =
    "t,error_norm,e_I_norm,e_N_norm,vx,vy,vz,wx,wy,wz,visible,n_features,phase";

/// Write `trajectory.csv` atomically (to a temporary name, then renamed), so that an
/// interrupted run never leaves a partial file under the final name.
pub fn write_trajectory_csv(path: &Path, samples: &[Sample]) -> Result<(), ReportError> {
    let mut s = String::with_capacity(samples.len() * 120);
    s.push_str(TRAJECTORY_HEADER);
    s.push('\n');
    for r in samples {
        let t = r.twist;
        s.push_str(&format!(
            "{:.6},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{},{},{}\n",
            r.t,
            r.error_norm,
            r.e_i_norm,
            r.e_n_norm,
            t[0],
            t[1],
            t[2],
            t[3],
            t[4],
            t[5],
            r.visible,
            r.n_features,
            r.phase
        ));
    }
    write_atomic(path, s.as_bytes())
}

/// Write a file atomically: `path.partial`, then rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    let io = |source| ReportError::Io {
        path: path.display().to_string(),
        source,
    };
    let tmp = path.with_extension(format!(
        "{}.partial",
        path.extension().and_then(|e| e.to_str()).unwrap_or("out")
    ));
    let mut f = std::fs::File::create(&tmp).map_err(io)?;
    f.write_all(bytes).map_err(io)?;
    f.sync_all().ok();
    drop(f);
    std::fs::rename(&tmp, path).map_err(io)
}

/// Serialise to pretty JSON and write atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ReportError> {
    let s = serde_json::to_string_pretty(value).map_err(|e| ReportError::Io {
        path: path.display().to_string(),
        source: e.into(),
    })?;
    write_atomic(path, s.as_bytes())
}
