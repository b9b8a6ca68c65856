//! Subcommands, one file each.

mod args;
mod basin;
mod diagnose;
mod record;
mod regress;
mod replay;
mod simulate;
mod simulate_vision;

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
        }
    }
}
