//! Per-step records of a closed loop, written by the loop and read by `report` (CSV, plots).
//! The loop never calls `report`; `report` only consumes these.

use serde::Serialize;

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
    /// The front end's state (always tracking in the geometric loop).
    pub state: TrackState,
    /// Features added on this step by re-acquisition.
    pub features_added: usize,
}

/// The vision front end's state on a frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackState {
    /// Tracking the features it had.
    #[default]
    Tracking,
    /// Fewer than 3 usable features: the law gets nothing (zero twist) while re-acquiring.
    Holding,
    /// New features were added on this frame.
    Reacquired,
}

impl TrackState {
    pub fn as_str(&self) -> &'static str {
        match self {
            TrackState::Tracking => "tracking",
            TrackState::Holding => "holding",
            TrackState::Reacquired => "reacquired",
        }
    }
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
