//! What happens to each frame of a live run: the watchdog follows the frame period, the
//! command goes to the robot output, the row to `live.csv`, the frame to the recording, the
//! status line to the caller, the frame to the `--view` window; `--frames N` ends the run.

use super::error::LiveError;
use super::options::ServoOptions;
use super::source::TimedSource;
use super::start::{Outputs, RunParts};
use crate::dataset::replay::ReplayRow;
use crate::robot::watchdog::{auto_timeout, FramePeriod};
use crate::robot::OutputState;
use crate::runner::{Outcome, RunEnd};
use std::cell::Cell;
use std::rc::Rc;
use std::time::{Duration, Instant};

/// How the runner is told that `--frames N` were served (not a stop: the run is complete).
const FRAMES_DONE: &str = "--frames reached";

/// The stop reason when the user quits from the `--view` window.
const QUIT_FROM_VIEW: &str = "stopped from the view (q, Esc or window closed)";

/// The frame loop's state: its outputs and what the summary reports.
pub(super) struct FrameLoop<'h> {
    pub(super) o: Outputs,
    /// When the frame the runner is working on arrived (set by [`TimedSource`]; the first
    /// frame's latency also includes the initial matching).
    pub(super) arrived: Rc<Cell<Instant>>,
    pub(super) period: FramePeriod,
    explicit_watchdog: Option<u64>,
    pub(super) watchdog_warning: Option<String>,
    pub(super) latencies: Vec<f64>,
    prev: Option<u64>,
    /// Commands sent from frames.
    pub(super) sent: usize,
    /// The first and last stamps sent (the recording's frame rate).
    pub(super) stamps: (f64, f64),
    last_status: Instant,
    pub(super) quit_from_view: bool,
    frames_limit: Option<u64>,
    pub(super) frames_done: bool,
    status: &'h mut dyn FnMut(&str),
    warning: &'h mut dyn FnMut(&str),
}

impl<'h> FrameLoop<'h> {
    pub(super) fn new(
        opts: &ServoOptions,
        o: Outputs,
        status: &'h mut dyn FnMut(&str),
        warning: &'h mut dyn FnMut(&str),
    ) -> Self {
        FrameLoop {
            arrived: Rc::new(Cell::new(o.first_arrived)),
            o,
            period: FramePeriod::default(),
            explicit_watchdog: opts.watchdog_ms,
            watchdog_warning: None,
            latencies: Vec::new(),
            prev: None,
            sent: 0,
            stamps: (0.0, 0.0),
            last_status: Instant::now(),
            quit_from_view: false,
            frames_limit: opts.frames,
            frames_done: false,
            status,
            warning,
        }
    }

    /// One frame: the runner's observer. An error stops the run with that reason.
    fn observe(&mut self, o: &Outcome) -> Result<(), String> {
        self.o.dog.feed();
        // A stop signal: nothing more goes out (the watchdog thread has sent the zero).
        if let Some(i) = crate::robot::signals::received() {
            return Err(format!(
                "interrupted ({})",
                crate::robot::signals::signal_name(i.signal)
            ));
        }
        self.follow_period();
        let state: OutputState = o.step.state.into();
        let sent = self.command(o, state)?;
        let latency = self.arrived.get().elapsed().as_secs_f64() * 1e3;
        self.latencies.push(latency);
        let row = ReplayRow::from_outcome(o, self.o.target.world_from_cam.as_ref(), self.prev);
        self.prev = Some(o.frame.number);
        self.write(o, &row, latency, sent)?;
        if self.last_status.elapsed() > Duration::from_millis(500) || o.index == 0 {
            self.last_status = Instant::now();
            (self.status)(&status_line(o, state, &row, latency));
        }
        self.show(o, state, &row, latency)?;
        if self.frames_limit.is_some_and(|n| self.sent as u64 >= n) {
            self.frames_done = true;
            return Err(FRAMES_DONE.into());
        }
        Ok(())
    }

    /// The watchdog follows the frame period (or warns when a given one is too short).
    fn follow_period(&mut self) {
        let Some(p) = self.period.arrived(self.arrived.get()) else {
            return;
        };
        match self.explicit_watchdog {
            None => self.o.dog.set_timeout(auto_timeout(p)),
            Some(ms) if self.watchdog_warning.is_none() && p > Duration::from_millis(ms) => {
                let w = format!(
                    "frames arrive every {:.0} ms, longer than --watchdog-ms {ms}: the robot sees a zero twist between frames (tracking, zero, tracking, ...); leave --watchdog-ms unset (it follows the frame period) or raise it",
                    p.as_secs_f64() * 1e3
                );
                (self.warning)(&w);
                self.watchdog_warning = Some(w);
            }
            Some(_) => {}
        }
    }

    /// The command to the robot output; the twist as sent (in the output's frame).
    fn command(&mut self, o: &Outcome, state: OutputState) -> Result<[f64; 6], String> {
        let msg = self
            .o
            .out
            .lock()
            .map_err(|_| "robot output lock poisoned".to_string())?
            .command(o.frame.stamp, o.frame.number, state, &o.twist)
            .map_err(|e| format!("the robot output failed ({e}); a zero twist was tried last"))?;
        self.sent += 1;
        self.stamps.1 = o.frame.stamp;
        Ok(msg.twist)
    }

    /// The row to `live.csv`, the frame and its command to the recording.
    fn write(
        &mut self,
        o: &Outcome,
        row: &ReplayRow,
        latency: f64,
        sent: [f64; 6],
    ) -> Result<(), String> {
        if let Some(f) = self.o.csv.as_mut() {
            f.write_row(row, &[format!("{latency:.3}")])
                .map_err(|e| format!("live.csv: {e}"))?;
        }
        if let Some(w) = self.o.recorder.as_mut() {
            w.push(
                o.frame.number,
                o.frame.stamp,
                &o.frame.grey,
                &o.frame.depth.data,
                o.frame.world_from_cam.as_ref(),
                Some(sent),
            )
            .map_err(|e| format!("--record: {e}"))?;
        }
        Ok(())
    }

    /// The frame in the `--view` window; quitting there, or a dead display, ends the run.
    fn show(
        &mut self,
        o: &Outcome,
        state: OutputState,
        row: &ReplayRow,
        latency: f64,
    ) -> Result<(), String> {
        let Some(v) = self.o.viewer.as_mut() else {
            return Ok(());
        };
        let caption = format!(
            "frame {}  {}  n = {}  |e| = {}\n|v| = {:.4} m/s  |w| = {:.2} deg/s  latency {:.1} ms",
            o.frame.number,
            state_name(state).to_uppercase(),
            row.n_features,
            o.norms.map_or("-".to_string(), |n| format!("{:.4} m", n.0)),
            o.twist.v.norm(),
            o.twist.w.norm().to_degrees(),
            latency
        );
        match v.show(o, &caption) {
            Ok(true) => {
                self.quit_from_view = true;
                Err(QUIT_FROM_VIEW.into())
            }
            Ok(false) => Ok(()),
            Err(e) => {
                // A dead display: the robot stops now, not at the end of the run.
                if let Ok(mut output) = self.o.out.lock() {
                    let (stamp, frame) = output.last().map_or((0.0, 0), |m| (m.stamp, m.frame));
                    let _ = output.stop(stamp, frame);
                }
                Err(e)
            }
        }
    }
}

/// The one-line status of a frame.
fn status_line(o: &Outcome, state: OutputState, row: &ReplayRow, latency: f64) -> String {
    format!(
        "frame {:>6}  {:<10}  n = {:>3}  |e| = {}  |v| = {:.4} m/s  |w| = {:.2} deg/s  latency {:.1} ms",
        o.frame.number,
        state_name(state),
        row.n_features,
        o.norms.map_or("-".to_string(), |n| format!("{:.4} m", n.0)),
        o.twist.v.norm(),
        o.twist.w.norm().to_degrees(),
        latency
    )
}

pub(super) fn state_name(s: OutputState) -> &'static str {
    match s {
        OutputState::Tracking => "tracking",
        OutputState::Reacquired => "reacquired",
        OutputState::Holding => "holding",
        OutputState::Watchdog => "watchdog",
        OutputState::Stopped => "stopped",
    }
}

/// What the summary needs of the run besides the loop's state.
pub(super) struct LoopEnd {
    pub(super) end: RunEnd,
    pub(super) tracker: crate::frontend::tracker::VisualTracker,
}

/// Run the frames through the runner, `lp` observing each.
pub(super) fn run(
    opts: &ServoOptions,
    lp: &mut FrameLoop,
    parts: RunParts,
) -> Result<LoopEnd, LiveError> {
    let RunParts {
        mut source,
        mut tracker,
        first,
        mut guard,
        run_cfg,
    } = parts;
    lp.stamps = (first.stamp, first.stamp);
    let pace = opts.realtime.then_some((Instant::now(), first.stamp));
    let mut src = TimedSource {
        inner: source.as_mut(),
        arrived: lp.arrived.clone(),
        pace,
        last: None,
    };
    let end = crate::runner::run(
        &mut src,
        &mut tracker,
        first,
        &run_cfg,
        guard.as_mut(),
        &mut |o: &Outcome| lp.observe(o),
    );
    Ok(LoopEnd { end, tracker })
}
