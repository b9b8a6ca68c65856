//! A watchdog beside the frame loop: when no fresh frame was reported within the timeout and
//! the robot's last command is not zero, it sends a zero twist (state `watchdog`). A stalled
//! camera or a stuck loop then leaves the robot standing, not moving on its last command.

use super::{OutputState, SafeOutput};
use std::sync::atomic::{AtomicBool, Ordering};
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
    timeout: Duration,
}

impl Watchdog {
    /// Start watching `out` with `timeout` (> 0). The clock starts now.
    pub fn start(out: SharedOutput, timeout: Duration) -> Watchdog {
        let fresh = Arc::new(Mutex::new(Instant::now()));
        let fired = Arc::new(AtomicBool::new(false));
        let quit = Arc::new(AtomicBool::new(false));
        let (f, fi, q) = (fresh.clone(), fired.clone(), quit.clone());
        let period = (timeout / 4).clamp(Duration::from_millis(1), Duration::from_millis(20));
        let thread = std::thread::Builder::new()
            .name("vs3d-watchdog".into())
            .spawn(move || {
                while !q.load(Ordering::Acquire) {
                    std::thread::sleep(period);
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
            timeout,
        }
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
            .unwrap_or(self.timeout)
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
