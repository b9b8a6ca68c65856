//! One step's twist, shared by every loop (the geometric simulation and the runner of
//! `simulate`, `replay` and `live`): the FoV guard's phase-1 recovery twist while it lasts, else
//! the law (9) (blended by the guard when it has just handed over), then saturation. A
//! non-finite twist of either phase is never commanded: it is a stop with the reason, and the
//! caller stops the camera. Other failures are [`StepError`]s.

use crate::camera::Intrinsics;
use crate::control::{Gain, Law, LawError, Saturated, Saturation, Twist};
use crate::fov::{FovError, FovGuard};
use nalgebra::Vector3;
use thiserror::Error;

/// Why no twist could be chosen (a non-finite twist is a [`Command::Stop`], not an error).
#[derive(Debug, Error)]
pub enum StepError {
    #[error(transparent)]
    Fov(#[from] FovError),
    #[error(transparent)]
    Law(#[from] LawError),
}

/// What a loop commands at one step ([`command`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Command `raw` (before saturation) in `phase` (1 = FoV recovery, 2 = the law).
    Move { raw: Twist, phase: u8 },
    /// The twist of `phase` is not finite: stop the camera (zero twist) and end the run.
    Stop { reason: String, phase: u8 },
}

/// One step's twist before and after saturation ([`twist`]).
#[derive(Debug, Clone, PartialEq)]
pub struct StepTwist {
    /// Before saturation (zero on a stop).
    pub raw: Twist,
    /// After saturation (the command).
    pub saturated: Saturated,
    /// 1 = FoV recovery, 2 = the law.
    pub phase: u8,
    /// Set when the twist of `phase` was not finite: the camera is stopped (zero twist).
    pub stop: Option<String>,
}

/// The unsaturated twist of one step: the FoV guard's phase-1 recovery twist while it lasts,
/// else the law (9) over the current features `cur` and the target `tgt`.
pub fn command(
    guard: Option<&mut FovGuard>,
    k: &Intrinsics,
    cur: &[Vector3<f64>],
    tgt: &[Vector3<f64>],
    law: &Law,
) -> Result<Command, StepError> {
    let mut guard = guard;
    // Phase 1 runs far from the goal by construction (the features do not fit the view): an
    // adaptive gain applies its far-away value λ∞ there.
    let lambda = match law.gain {
        Gain::Constant { lambda } => lambda,
        Gain::Adaptive(a) => a.at_infinity,
    };
    if let Some(g) = guard.as_deref_mut() {
        match g.step(k, cur, lambda) {
            Ok(Some(raw)) => return Ok(Command::Move { raw, phase: 1 }),
            Ok(None) => {}
            Err(e @ FovError::NonFiniteTwist { .. }) => {
                return Ok(Command::Stop {
                    reason: e.to_string(),
                    phase: 1,
                })
            }
            Err(e) => return Err(e.into()),
        }
    }
    match law.twist_unchecked(cur, tgt) {
        Ok(raw) => Ok(Command::Move {
            raw: match guard {
                Some(g) => g.blend(raw),
                None => raw,
            },
            phase: 2,
        }),
        Err(e @ LawError::NonFinite) => Ok(Command::Stop {
            reason: e.to_string(),
            phase: 2,
        }),
        Err(e) => Err(e.into()),
    }
}

/// [`command`], then `saturation`: what the camera is sent this step.
pub fn twist(
    guard: Option<&mut FovGuard>,
    k: &Intrinsics,
    cur: &[Vector3<f64>],
    tgt: &[Vector3<f64>],
    law: &Law,
    saturation: &Saturation,
) -> Result<StepTwist, StepError> {
    let (raw, phase, stop) = match command(guard, k, cur, tgt, law)? {
        Command::Move { raw, phase } => (raw, phase, None),
        Command::Stop { reason, phase } => (Twist::zero(), phase, Some(reason)),
    };
    Ok(StepTwist {
        raw,
        saturated: saturation.apply(&raw),
        phase,
        stop,
    })
}
