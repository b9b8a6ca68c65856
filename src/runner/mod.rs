//! The one closed-loop runner: source → front end → law / FoV guard / saturation → command,
//! frame by frame. `simulate` (the rendered camera on `vpSimulatorCamera`), `replay` (a recorded
//! sequence, open loop) and live mode all run through [`run`]; they differ only in their
//! [`FrameSource`], in the [`RunConfig`] and in what their observer does with each
//! [`Outcome`] (samples and key frames, CSV rows, the robot output).
//!
//! Per frame: the front end tracks (and re-acquires, [`VisualTracker::step`]); with features the
//! command is the FoV guard's recovery twist or the law (9) ([`crate::step`]),
//! saturated; without (holding) it is a zero twist, and after `hold_timeout` of holding the run
//! stops with the reason. The command goes to the source ([`FrameSource::command`]: the
//! simulated camera moves) after the observer has seen the frame. Nothing is printed here.

mod start;

pub use start::{first_match, start, FirstMatch, StartError, Started};

use crate::camera::Intrinsics;
use crate::control::{projection_norms, Saturation, Twist};
use crate::fov::FovGuard;
use crate::frontend::tracker::{Step, VisualTracker};
use crate::source::{FrameSource, SourceFrame};
use crate::trace::TrackState;

/// How a run behaves.
#[derive(Debug, Clone)]
pub struct RunConfig {
    pub law: crate::control::Law,
    pub saturation: Saturation,
    /// Stop after holding this long (s, on the source's clock); `None` holds to the end of the
    /// stream (replay: every frame gets a row).
    pub hold_timeout: Option<f64>,
    /// Whether the front end re-acquires (for the stop message only).
    pub reacquire: bool,
    /// The FoV guard's blend decays by the measured interval between this frame's stamp and
    /// the previous one (live mode: a camera's period is what it is), not by a nominal period.
    pub blend_dt_from_stamps: bool,
}

/// One frame's result, for the observer.
pub struct Outcome<'a> {
    /// Ordinal of the frame in this run (0 = the first).
    pub index: usize,
    pub frame: &'a SourceFrame,
    /// The front end's output (features, state, drops, additions).
    pub step: &'a Step,
    /// `(‖e‖, ‖e_I‖, ‖e_N‖)`; `None` while holding.
    pub norms: Option<(f64, f64, f64)>,
    /// The command before and after saturation (zero while holding or stopping), its phase
    /// (1 FoV recovery, 2 the law) and the saturation factor.
    pub raw: Twist,
    pub twist: Twist,
    pub phase: u8,
    pub scale: f64,
    /// Target pixels `(id, u*, v*)` of the features in the law.
    pub target_px: Vec<(u64, f64, f64)>,
    /// Set when this frame ends the run (a stop, not the end of the stream).
    pub stop: Option<String>,
}

/// How a run ended.
#[derive(Debug, Clone, Default)]
pub struct RunEnd {
    pub frames: usize,
    /// `None`: the stream ended (every frame processed).
    pub stop_reason: Option<String>,
    /// Frames (and source time, s) spent holding.
    pub holding_frames: usize,
    pub holding_time: f64,
}

/// What the observer says after a frame.
pub type ObserverResult = Result<(), String>;

/// Run `source` through the front end `fe` (already started on `first`, the source's first
/// frame) until the stream ends or the run stops. `guard` is the FoV guard, if any. The
/// observer sees every frame; an observer error stops the run with that reason.
pub fn run(
    source: &mut dyn FrameSource,
    fe: &mut VisualTracker,
    first: SourceFrame,
    cfg: &RunConfig,
    mut guard: Option<&mut FovGuard>,
    observer: &mut dyn FnMut(&Outcome) -> ObserverResult,
) -> RunEnd {
    let k: Intrinsics = source.info().colour;
    let mut end = RunEnd::default();
    let mut first = Some(first);
    let mut hold_since: Option<f64> = None;
    let mut prev_stamp: Option<f64> = None;
    let mut phase = 2u8;
    for index in 0.. {
        let frame = match first.take() {
            Some(f) => f,
            None => match source.next_frame() {
                Ok(Some(f)) => f,
                Ok(None) => break,
                Err(e) => {
                    end.stop_reason = Some(e.to_string());
                    break;
                }
            },
        };
        let what = format!("frame {}", frame.number);
        if let Err(e) = frame.check(&k) {
            end.stop_reason = Some(e.to_string());
            break;
        }
        let st = match fe.step(&frame.grey, &frame.depth) {
            Ok(s) => s,
            Err(e) => {
                end.stop_reason = Some(format!("{what}: front end: {e}"));
                break;
            }
        };
        let mut stop = None;
        let (mut raw, mut norms) = (Twist::zero(), None);
        match &st.frame {
            None => {
                let since = *hold_since.get_or_insert(frame.stamp);
                end.holding_frames += 1;
                if let Some(p) = prev_stamp {
                    end.holding_time += frame.stamp - p;
                }
                if let Some(limit) = cfg.hold_timeout {
                    if frame.stamp - since >= limit {
                        let reason = st.hold_reason.clone().unwrap_or_default();
                        stop = Some(if cfg.reacquire {
                            format!("{reason}; no re-acquisition within {limit:.3} s (--reacquire-timeout)")
                        } else {
                            reason
                        });
                    }
                }
            }
            Some(fr) => {
                hold_since = None;
                let (cur, tgt) = (&fr.set.current, &fr.set.target);
                match projection_norms(cur, tgt) {
                    Ok(n) => norms = Some(n),
                    Err(e) => stop = Some(format!("{what}: {e}")),
                }
                if stop.is_none() {
                    if let (true, Some(g), Some(p)) =
                        (cfg.blend_dt_from_stamps, guard.as_deref_mut(), prev_stamp)
                    {
                        let dt = frame.stamp - p;
                        if dt.is_finite() && dt > 0.0 {
                            g.dt = dt;
                        }
                    }
                    let sat = &cfg.saturation;
                    match crate::step::twist(guard.as_deref_mut(), &k, cur, tgt, &cfg.law, sat) {
                        Ok(t) => {
                            raw = t.raw;
                            phase = t.phase;
                            stop = t.stop;
                        }
                        Err(e) => stop = Some(format!("{what}: the law failed: {e}")),
                    }
                }
            }
        }
        if stop.is_some() {
            raw = Twist::zero();
        }
        let sat = cfg.saturation.apply(&raw);
        let target_px = st
            .frame
            .as_ref()
            .map(|fr| {
                fr.set
                    .ids
                    .iter()
                    .filter_map(|id| fe.target_px.get(id).map(|(u, v)| (*id, *u, *v)))
                    .collect()
            })
            .unwrap_or_default();
        let outcome = Outcome {
            index,
            frame: &frame,
            step: &st,
            norms,
            raw,
            twist: sat.twist,
            phase,
            scale: sat.scale,
            target_px,
            stop: stop.clone(),
        };
        let seen = observer(&outcome);
        end.frames = index + 1;
        prev_stamp = Some(frame.stamp);
        if let Err(e) = seen {
            end.stop_reason = Some(format!("{what}: {e}"));
            break;
        }
        if stop.is_some() {
            end.stop_reason = stop;
            let _ = source.command(&[0.0; 6]);
            break;
        }
        let cmd = if st.state == TrackState::Holding {
            [0.0; 6]
        } else {
            sat.twist.to_array()
        };
        if let Err(e) = source.command(&cmd) {
            end.stop_reason = Some(format!("{what}: {e}"));
            break;
        }
    }
    end
}
