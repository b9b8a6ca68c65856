//! The library's error type for live mode, and the helpers that give each failure its
//! context as the command line prints an error chain.

use crate::robot::signals::Interrupted;
use thiserror::Error;

/// Why a live run could not start or finish.
#[derive(Debug, Error)]
pub enum LiveError {
    /// A setting, input or output failed; the message says which and what to do.
    #[error("{0}")]
    Failed(String),
    /// A stop signal arrived before the loop (the exit code is 128 + its number).
    #[error(transparent)]
    Interrupted(#[from] Interrupted),
}

/// `e` and its sources, joined by `: ` (as the command line prints an error chain).
pub(crate) fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(c) = src {
        s.push_str(": ");
        s.push_str(&c.to_string());
        src = c.source();
    }
    s
}

/// Errors with what failed in front (`what: error: its sources`).
pub(crate) trait Context<T> {
    /// `what: the error`.
    fn ctx(self, what: impl FnOnce() -> String) -> Result<T, LiveError>;
    /// The error as it is.
    fn plain(self) -> Result<T, LiveError>;
}

impl<T, E: std::error::Error> Context<T> for Result<T, E> {
    fn ctx(self, what: impl FnOnce() -> String) -> Result<T, LiveError> {
        self.map_err(|e| LiveError::Failed(format!("{}: {}", what(), chain(&e))))
    }
    fn plain(self) -> Result<T, LiveError> {
        self.map_err(|e| LiveError::Failed(chain(&e)))
    }
}

pub(crate) fn fail<T>(msg: impl Into<String>) -> Result<T, LiveError> {
    Err(LiveError::Failed(msg.into()))
}
