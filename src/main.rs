//! `vs3d` command line: parse, dispatch, report errors once.

mod cli;

use clap::Parser;

fn main() {
    let args = cli::Cli::parse();
    match args.run() {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    }
}
