//! Subcommands, one file each.

// First: the printing macros (`outln!`, `errln!`, …) are visible in the modules below.
#[macro_use]
pub mod out;
mod args;
mod basin;
mod common;
mod diagnose;
mod finish;
#[cfg(feature = "vision")]
mod live;
#[cfg(feature = "vision")]
mod paper;
#[cfg(feature = "vision")]
mod record;
#[cfg(feature = "vision")]
mod regress;
#[cfg(feature = "vision")]
mod replay;
mod simulate;
#[cfg(feature = "vision")]
mod simulate_vision;
#[cfg(feature = "vision")]
mod view;
#[cfg(not(feature = "vision"))]
mod without_vision;
#[cfg(not(feature = "vision"))]
use without_vision as record;
#[cfg(not(feature = "vision"))]
use without_vision as replay;
#[cfg(not(feature = "vision"))]
use without_vision as regress;
#[cfg(not(feature = "vision"))]
use without_vision as live;
#[cfg(not(feature = "vision"))]
use without_vision as paper;

/// The message of a command that needs the vision bridge in a build without it (`CMD` is
/// replaced by the command).
#[cfg_attr(feature = "vision", allow(dead_code))]
const NO_VISION: &str = "`vs3d CMD` needs the vision bridge (ViSP and OpenCV), and this vs3d was built without it (cargo --no-default-features). Install ViSP and OpenCV (scripts/setup) and rebuild with the default features: cargo build --release";

use clap::{Parser, Subcommand};

/// vs3d — visual servoing with 3D point features from an RGB-D camera
/// (Costanzo, De Maria, Natale, Russo, "Stability and Convergence Analysis of 3D Feature-Based
/// Visual Servoing", IEEE RA-L 2022).
///
/// Points files are JSON `{"points": [[x, y, z], ...]}` in metres in the camera frame, matched
/// by order. Angles are in degrees on the command line, SI units everywhere else.
#[derive(Debug, Parser)]
#[command(name = "vs3d", version, about, long_about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    Diagnose(diagnose::Diagnose),
    Simulate(simulate::Simulate),
    Basin(basin::Basin),
    Record(record::Record),
    Replay(replay::Replay),
    Regress(regress::Regress),
    Live(live::Live),
    Paper(paper::Paper),
}

impl Cli {
    /// Run the subcommand; returns the process exit code.
    pub fn run(self) -> anyhow::Result<i32> {
        match self.command {
            Command::Diagnose(c) => c.run(),
            Command::Simulate(c) => c.run(),
            Command::Basin(c) => c.run(),
            Command::Record(c) => c.run(),
            Command::Replay(c) => c.run(),
            Command::Regress(c) => c.run(),
            Command::Live(c) => c.run(),
            Command::Paper(c) => c.run(),
        }
    }
}
