//! A watchdog beside the frame loop: when no fresh frame was reported within the timeout and
//! the robot's last command is not zero, it sends a zero twist (state `watchdog`). A stalled
//! camera or a stuck loop then leaves the robot standing, not moving on its last command.
//!
//! It also acts on the stop signals ([`super::signals`]): once one arrived it sends the final
//! zero twist at once (state `stopped`), even while the frame loop is blocked.
//!
//! The timeout can follow the source ([`Watchdog::set_timeout`]): a timeout shorter than the
//! frame period would make a robot see tracking, zero, tracking, zero on a healthy stream.

use super::{OutputState, SafeOutput};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The output shared between the frame loop and the watchdog.
pub type SharedOutput = Arc<Mutex<SafeOutput>>;

pub struct Watchdog {
    fresh: Arc<Mutex<Instant>>,
    fired: Arc<AtomicBool>,
    quit: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    /// The timeout in nanoseconds (changed by [`Watchdog::set_timeout`]).
    timeout_ns: Arc<AtomicU64>,
}

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX).max(1)
}

impl Watchdog {
    /// Start watching `out` with `timeout` (> 0). The clock starts now.
    pub fn start(out: SharedOutput, timeout: Duration) -> Watchdog {
        let fresh = Arc::new(Mutex::new(Instant::now()));
        let fired = Arc::new(AtomicBool::new(false));
        let quit = Arc::new(AtomicBool::new(false));
        let timeout_ns = Arc::new(AtomicU64::new(nanos(timeout)));
        let (f, fi, q, tn) = (
            fresh.clone(),
            fired.clone(),
            quit.clone(),
            timeout_ns.clone(),
        );
        let thread = std::thread::Builder::new()
            .name("vs3d-watchdog".into())
            .spawn(move || {
                while !q.load(Ordering::Acquire) {
                    let timeout = Duration::from_nanos(tn.load(Ordering::Acquire));
                    let period =
                        (timeout / 4).clamp(Duration::from_millis(1), Duration::from_millis(20));
                    std::thread::sleep(period);
                    if super::signals::received().is_some() {
                        // A stop signal: the final zero now; the loop stops at its next check.
                        if let Ok(mut o) = out.lock() {
                            if !o.is_stopped() {
                                let (stamp, frame) =
                                    o.last().map_or((0.0, 0), |m| (m.stamp, m.frame));
                                let _ = o.stop(stamp, frame);
                            }
                        }
                        continue;
                    }
                    let stale = f.lock().map(|t| t.elapsed() > timeout).unwrap_or(true);
                    if !stale {
                        continue;
                    }
                    if let Ok(mut o) = out.lock() {
                        let moving = o.last().is_some_and(|m| !m.is_zero());
                        if moving {
                            let (stamp, frame) = o.last().map_or((0.0, 0), |m| (m.stamp, m.frame));
                            if o.zero(stamp, frame, OutputState::Watchdog).is_ok() {
                                fi.store(true, Ordering::Release);
                            }
                        }
                    }
                }
            })
            .expect("cannot start the watchdog thread");
        Watchdog {
            fresh,
            fired,
            quit,
            thread: Some(thread),
            timeout_ns,
        }
    }

    /// The timeout now.
    pub fn timeout(&self) -> Duration {
        Duration::from_nanos(self.timeout_ns.load(Ordering::Acquire))
    }

    /// Change the timeout (> 0), e.g. to follow the measured frame period.
    pub fn set_timeout(&self, timeout: Duration) {
        self.timeout_ns.store(nanos(timeout), Ordering::Release);
    }

    /// A fresh frame arrived: restart the clock.
    pub fn feed(&self) {
        if let Ok(mut t) = self.fresh.lock() {
            *t = Instant::now();
        }
    }

    /// Has the watchdog sent a zero twist since it started?
    pub fn fired(&self) -> bool {
        self.fired.load(Ordering::Acquire)
    }

    /// Time since the last fresh frame.
    pub fn since_fresh(&self) -> Duration {
        self.fresh
            .lock()
            .map(|t| t.elapsed())
            .unwrap_or_else(|_| self.timeout())
    }
}

/// The watchdog timeout before the frame period is known (ms).
pub const DEFAULT_TIMEOUT_MS: u64 = 100;
/// The automatic watchdog timeout is this many frame periods...
pub const WATCHDOG_PERIODS: u32 = 3;
/// ... within these bounds (ms): never below the default, and never so long that a stalled
/// camera leaves the robot moving on a stale command for more than a second.
pub const WATCHDOG_AUTO_MS: (u64, u64) = (DEFAULT_TIMEOUT_MS, 1000);

/// The automatic watchdog timeout for a measured frame period.
pub fn auto_timeout(period: Duration) -> Duration {
    (period * WATCHDOG_PERIODS).clamp(
        Duration::from_millis(WATCHDOG_AUTO_MS.0),
        Duration::from_millis(WATCHDOG_AUTO_MS.1),
    )
}

/// The frame period, as the median of the last intervals between frame arrivals.
#[derive(Default)]
pub struct FramePeriod {
    last: Option<Instant>,
    intervals: std::collections::VecDeque<Duration>,
}

impl FramePeriod {
    pub const WINDOW: usize = 31;

    /// A frame arrived at `at`; the median period once two frames were seen.
    pub fn arrived(&mut self, at: Instant) -> Option<Duration> {
        if let Some(prev) = self.last.replace(at) {
            if at > prev {
                if self.intervals.len() == Self::WINDOW {
                    self.intervals.pop_front();
                }
                self.intervals.push_back(at - prev);
            }
        }
        self.median()
    }

    pub fn median(&self) -> Option<Duration> {
        let mut v: Vec<Duration> = self.intervals.iter().copied().collect();
        v.sort();
        v.get(v.len() / 2).copied()
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_automatic_timeout_is_three_periods_within_bounds() {
        let ms = Duration::from_millis;
        assert_eq!(auto_timeout(ms(10)), ms(100));
        assert_eq!(auto_timeout(ms(125)), ms(375));
        assert_eq!(auto_timeout(ms(2000)), ms(1000));
    }

    #[test]
    fn the_frame_period_is_the_median_of_recent_intervals() {
        let t0 = Instant::now();
        let mut p = FramePeriod::default();
        assert_eq!(p.arrived(t0), None);
        // 8 fps with one stall of 1 s: the median stays 125 ms.
        let mut t = t0;
        for i in 0..10 {
            t += Duration::from_millis(if i == 4 { 1000 } else { 125 });
            p.arrived(t);
        }
        assert_eq!(p.median(), Some(Duration::from_millis(125)));
        // Only the last WINDOW intervals count.
        for _ in 0..FramePeriod::WINDOW {
            t += Duration::from_millis(33);
            p.arrived(t);
        }
        assert_eq!(p.median(), Some(Duration::from_millis(33)));
    }
}
