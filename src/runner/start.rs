//! The start-up every mode shares before the loop: the first match of the target view on the
//! first frame ([`first_match`]).

use crate::frontend::tracker::{MatchReport, Matched, VisualTracker};
use crate::frontend::FrontendError;
use crate::source::SourceFrame;

/// How the first frame matched the target.
pub enum FirstMatch {
    /// Matched: the features to start the loop (and the FoV guard) from.
    Matched(Matched),
    /// The matching failed and the front end re-acquires: the run starts holding (zero twist)
    /// and re-acquires on the following frames, as a servo loop would.
    Holding {
        /// The report of a match that found nothing (the target's keypoint count only).
        report: MatchReport,
        /// Why the first frame did not match.
        error: String,
    },
}

impl FirstMatch {
    /// The match report (for summaries).
    pub fn report(&self) -> &MatchReport {
        match self {
            FirstMatch::Matched(m) => &m.report,
            FirstMatch::Holding { report, .. } => report,
        }
    }

    /// Why the first frame did not match (`None` when it did).
    pub fn error(&self) -> Option<&str> {
        match self {
            FirstMatch::Matched(_) => None,
            FirstMatch::Holding { error, .. } => Some(error),
        }
    }

    /// The match report and why the first frame did not match (for summaries).
    pub fn into_report(self) -> (MatchReport, Option<String>) {
        match self {
            FirstMatch::Matched(m) => (m.report, None),
            FirstMatch::Holding { report, error } => (report, Some(error)),
        }
    }
}

/// Start `tracker` on the first frame. A matching failure is [`FirstMatch::Holding`] when the
/// tracker re-acquires (`reacquire`), an error otherwise; every other front-end failure is an
/// error.
pub fn first_match(
    tracker: &mut VisualTracker,
    first: &SourceFrame,
    reacquire: bool,
) -> Result<FirstMatch, FrontendError> {
    match tracker.start(&first.grey, &first.depth) {
        Ok(m) => Ok(FirstMatch::Matched(m)),
        Err(FrontendError::Matching(error)) if reacquire => Ok(FirstMatch::Holding {
            report: MatchReport::none(tracker.reference_keypoints_count()),
            error,
        }),
        Err(e) => Err(e),
    }
}

/// Why a run could not start ([`start`]).
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The source ended before its first frame.
    #[error("no frames")]
    NoFrames,
    #[error(transparent)]
    Source(#[from] crate::source::SourceError),
    #[error(transparent)]
    Frontend(#[from] FrontendError),
}

/// The first frame and how it matched the target ([`start`]).
pub struct Started {
    pub first: SourceFrame,
    pub matched: FirstMatch,
}

/// The start-up every mode shares (`replay`, `live servo`, `simulate`'s vision loop): read
/// the source's first frame (`on_first` sees it arrive, before the matching: live mode feeds
/// its watchdog there), then match the target on it ([`first_match`]): a miss holds (zero
/// twist, re-acquiring on the following frames) when `tracker` re-acquires, and is an error
/// otherwise (`reacquire`: whether `tracker` re-acquires).
pub fn start(
    tracker: &mut VisualTracker,
    source: &mut dyn crate::source::FrameSource,
    reacquire: bool,
    on_first: &mut dyn FnMut(&SourceFrame),
) -> Result<Started, StartError> {
    let first = source.next_frame()?.ok_or(StartError::NoFrames)?;
    on_first(&first);
    let matched = first_match(tracker, &first, reacquire)?;
    Ok(Started { first, matched })
}
