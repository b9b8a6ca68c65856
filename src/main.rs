//! `vs3d` command line: parse, dispatch, report errors once.

mod cli;

use clap::Parser;

fn main() {
    // `--config FILE.toml` becomes flags before clap parses (src/cli/config.rs).
    let argv = match cli::expand_config(std::env::args_os().collect()) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    };
    let args = cli::Cli::parse_from(argv);
    match args.run() {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    }
}
