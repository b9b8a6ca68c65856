//! Subcommands, one file each.

// First: the printing macros (`outln!`, `errln!`, …) are visible in the modules below.
#[macro_use]
pub mod out;
pub mod api;
mod args;
mod basin;
mod common;
mod config;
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

use clap::{Parser, Subcommand};

pub use config::expand as expand_config;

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

// The vision build's command tree (without it, the vision commands are stand-ins that say what
// to install; scripts/check-no-vision runs those).
#[cfg(all(test, feature = "vision"))]
mod tests {
    use clap::CommandFactory;

    /// Every subcommand's path below `cmd` (`["live", "servo"]`, ...), leaves and inner nodes.
    fn paths(cmd: &clap::Command, prefix: &[String], out: &mut Vec<Vec<String>>) {
        for sc in cmd.get_subcommands() {
            let mut p = prefix.to_vec();
            p.push(sc.get_name().to_string());
            out.push(p.clone());
            paths(sc, &p, out);
        }
    }

    /// Regression test for issue #17's "A bug": `live servo` panicked in a debug build because
    /// `--colour-topic`/`--depth-topic`/`--info-topic` were defined twice (its ROS 2 source and
    /// the flattened replay options). clap checks its definitions (unique ids and flags, valid
    /// defaults, groups, conflicts) only in `debug_assertions` builds of clap_builder, which
    /// Cargo.toml enables in the release profile too, so that this test checks them under
    /// `cargo test --release` (scripts/test).
    #[test]
    fn clap_debug_asserts_pass_for_every_subcommand() {
        // First prove the checks are compiled in: a command with one flag defined twice must
        // panic in `debug_assert`. Without debug assertions in clap_builder it would not, and
        // the check of vs3d's own CLI below would pass vacuously.
        let broken = std::panic::catch_unwind(|| {
            clap::Command::new("broken")
                .arg(clap::Arg::new("a").long("same"))
                .arg(clap::Arg::new("b").long("same"))
                .debug_assert();
        });
        assert!(
            broken.is_err(),
            "clap_builder was built without debug assertions: see [profile.release.package.clap_builder] in Cargo.toml"
        );
        // The whole tree: `debug_assert` builds (and checks) every subcommand recursively.
        super::Cli::command().debug_assert();
        // And each subcommand once more on its own, parsed up to `--help`, so that a
        // definition error names the subcommand it is in.
        let mut all = Vec::new();
        paths(&super::Cli::command(), &[], &mut all);
        for want in [
            &["diagnose"][..],
            &["simulate"],
            &["basin"],
            &["record"],
            &["replay"],
            &["regress"],
            &["live", "capture-target"],
            &["live", "servo"],
            &["paper"],
        ] {
            assert!(
                all.iter().any(|p| p == want),
                "subcommand {want:?} not found in {all:?}"
            );
        }
        for p in &all {
            let argv = std::iter::once("vs3d".to_string())
                .chain(p.iter().cloned())
                .chain(["--help".to_string()]);
            let r = std::panic::catch_unwind(|| super::Cli::command().try_get_matches_from(argv));
            match r {
                Ok(Err(e)) => assert_eq!(
                    e.kind(),
                    clap::error::ErrorKind::DisplayHelp,
                    "vs3d {}: {e}",
                    p.join(" ")
                ),
                Ok(Ok(_)) => panic!("vs3d {} --help parsed as a run", p.join(" ")),
                Err(_) => panic!("vs3d {}: clap's definition check panicked", p.join(" ")),
            }
        }
    }
}
