//! Live mode's driver: a frame source (a RealSense camera, a librealsense recording, ROS 2
//! camera topics, or a recorded sequence), the one runner, and the robot output behind its
//! safety rules (finite, saturated, watchdog, zero twist last), with `live.csv`/`live.json`
//! and the `--record` recording. `vs3d live servo` parses its flags into [`ServoOptions`] and
//! calls [`servo`]; the Python package can call the same function.
//!
//! - `source`: `--source SPEC` opened ([`open_source`]), and the timed view of a source the
//!   runner reads (arrival times for the latency, `--realtime` pacing);
//! - `start`: the checks and start-up before the first command (record directories, the
//!   target view against the source's camera, the outputs, the robot output and its watchdog,
//!   the first frame and its match);
//! - `driver`: what happens to each frame (watchdog period, the command, the CSV row, the
//!   recording, the status line, the `--view` window, `--frames N`);
//! - `summary`: the end of a run (the final zero, the files committed, `live.json`, the text
//!   summary, the exit code);
//! - `view`: the `--view` overlay, drawn for a [`Window`] the caller opens.
//!
//! Nothing here prints: the status line and warnings go to [`Hooks`].

mod driver;
mod error;
mod options;
mod source;
mod start;
mod summary;
mod view;

pub use error::LiveError;
pub use options::{Hooks, OpenWindow, ServoEnd, ServoOptions};
pub use source::{open_source, SourceSpec};
pub use summary::summary_text;
pub use view::Window;

use crate::dataset::replay::ReplayConfig;
use crate::dataset::Sequence;

/// Servo to the target view `target_seq` with the settings `cfg` (front end, law, target
/// frame) and `opts`. Every setting is checked before the robot output opens; the robot
/// output opens before the source (a source that never delivers still ends in a zero twist);
/// the last command is a zero twist, whatever happens.
pub fn servo(
    opts: &ServoOptions,
    target_seq: &Sequence,
    cfg: ReplayConfig,
    hooks: Hooks,
) -> Result<ServoEnd, LiveError> {
    let started = start::start(opts, target_seq, cfg, hooks.window)?;
    let mut lp = driver::FrameLoop::new(opts, started.outputs, hooks.status, hooks.warning);
    let end = driver::run(opts, &mut lp, started.run)?;
    summary::finish(opts, lp, end)
}
