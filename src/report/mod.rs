//! Output records, CSV/JSON writers and plots.

mod clip;
#[cfg(feature = "vision")]
pub mod frames;
pub mod markdown;
pub mod plots;

use crate::trace::{Sample, TrackState};
use serde::Serialize;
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
    #[cfg(feature = "vision")]
    #[error(transparent)]
    Image(#[from] crate::imageio::ImageError),
}

pub const TRAJECTORY_HEADER: &str =
    "t,error_norm,e_I_norm,e_N_norm,vx,vy,vz,wx,wy,wz,visible,n_features,phase,state,features_added";

/// Write `trajectory.csv` atomically, so that an interrupted run never leaves a partial file
/// under the final name.
pub fn write_trajectory_csv(path: &Path, samples: &[Sample]) -> Result<(), ReportError> {
    let mut s = String::with_capacity(samples.len() * 120);
    s.push_str(TRAJECTORY_HEADER);
    s.push('\n');
    for r in samples {
        let t = r.twist;
        // While holding there are no features, so no error: empty fields.
        let norms = match r.state {
            TrackState::Holding => ",,".to_string(),
            _ => format!("{:.9e},{:.9e},{:.9e}", r.error_norm, r.e_i_norm, r.e_n_norm),
        };
        s.push_str(&format!(
            "{:.6},{norms},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{:.9e},{},{},{},{},{}\n",
            r.t,
            t[0],
            t[1],
            t[2],
            t[3],
            t[4],
            t[5],
            r.visible,
            r.n_features,
            r.phase,
            r.state.as_str(),
            r.features_added
        ));
    }
    write_atomic(path, s.as_bytes())
}

/// Write a file atomically (see [`crate::atomic`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    crate::atomic::write(path, bytes).map_err(|source| ReportError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Serialise to pretty JSON and write atomically.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), ReportError> {
    let s = serde_json::to_string_pretty(value).map_err(|e| ReportError::Io {
        path: path.display().to_string(),
        source: e.into(),
    })?;
    write_atomic(path, s.as_bytes())
}
