//! The signals that end a run that commands a robot: SIGINT (Ctrl-C), SIGTERM (`kill`, a
//! service manager), SIGHUP (a closed terminal, a dropped SSH session) and SIGQUIT (Ctrl-\).
//! All four are handled the same way in every mode that sends commands (`simulate --robot`,
//! `live servo`): the signal is recorded, the [`super::Watchdog`] thread sends the final zero
//! twist at once (even while the frame loop is blocked, e.g. waiting for a camera), the loop
//! stops at its next check, the outputs are written and marked incomplete, and the process exits
//! with the shell's code for the signal, 128 + its number (130, 143, 129, 131).
//!
//! The handlers only store the signal's number ([`signal_hook::flag`], async-signal-safe);
//! nothing is done inside the handler itself.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};
use thiserror::Error;

/// The signals handled: SIGINT, SIGTERM, SIGHUP, SIGQUIT.
pub const STOP_SIGNALS: [i32; 4] = [
    signal_hook::consts::SIGINT,
    signal_hook::consts::SIGTERM,
    signal_hook::consts::SIGHUP,
    signal_hook::consts::SIGQUIT,
];

/// The number of the first stop signal received (0: none), once [`install`] ran.
static RECEIVED: OnceLock<Arc<AtomicUsize>> = OnceLock::new();

/// A run was ended by a stop signal; the exit code is [`Interrupted::exit_code`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
#[error("stopped by {} (the robot got a zero twist)", signal_name(*.signal))]
pub struct Interrupted {
    pub signal: i32,
}

impl Interrupted {
    /// 128 + the signal's number, as a shell reports a process ended by it.
    pub fn exit_code(&self) -> i32 {
        128 + self.signal
    }
}

/// `SIGINT`, `SIGTERM`, `SIGHUP`, `SIGQUIT` (or `signal N`).
pub fn signal_name(signal: i32) -> String {
    match signal {
        signal_hook::consts::SIGINT => "SIGINT".into(),
        signal_hook::consts::SIGTERM => "SIGTERM".into(),
        signal_hook::consts::SIGHUP => "SIGHUP".into(),
        signal_hook::consts::SIGQUIT => "SIGQUIT".into(),
        n => format!("signal {n}"),
    }
}

/// Install the handlers of [`STOP_SIGNALS`] (once per process; later calls are no-ops). From
/// then on these signals no longer end the process: whoever sends commands must poll
/// [`received`].
pub fn install() -> std::io::Result<()> {
    if RECEIVED.get().is_some() {
        return Ok(());
    }
    let flag = Arc::new(AtomicUsize::new(0));
    for sig in STOP_SIGNALS {
        // The first signal wins: later ones overwrite with the same kind of value, and the
        // run is already stopping.
        signal_hook::flag::register_usize(sig, flag.clone(), sig as usize)?;
    }
    let _ = RECEIVED.set(flag);
    Ok(())
}

/// The stop signal received so far, if any (always `None` before [`install`]).
pub fn received() -> Option<Interrupted> {
    let n = RECEIVED.get()?.load(Ordering::Acquire);
    (n != 0).then_some(Interrupted { signal: n as i32 })
}

/// `Err(Interrupted)` once a stop signal arrived.
pub fn check() -> Result<(), Interrupted> {
    match received() {
        Some(i) => Err(i),
        None => Ok(()),
    }
}

/// Sleep for `d`, waking every few milliseconds to check for a stop signal; `Err` as soon as
/// one arrived (a wall-clock paced loop must not sleep through Ctrl-C).
pub fn sleep(d: Duration) -> Result<(), Interrupted> {
    let end = Instant::now() + d;
    loop {
        check()?;
        let now = Instant::now();
        if now >= end {
            return Ok(());
        }
        std::thread::sleep((end - now).min(Duration::from_millis(10)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_and_names_are_the_shells() {
        let c = |s| Interrupted { signal: s }.exit_code();
        assert_eq!(c(signal_hook::consts::SIGINT), 130);
        assert_eq!(c(signal_hook::consts::SIGTERM), 143);
        assert_eq!(c(signal_hook::consts::SIGHUP), 129);
        assert_eq!(c(signal_hook::consts::SIGQUIT), 131);
        assert_eq!(signal_name(signal_hook::consts::SIGHUP), "SIGHUP");
        assert_eq!(
            Interrupted {
                signal: signal_hook::consts::SIGQUIT
            }
            .to_string(),
            "stopped by SIGQUIT (the robot got a zero twist)"
        );
    }
}
