//! `vs3d` command line: parse, dispatch, report errors once.

mod cli;

use clap::Parser;

fn main() {
    let args = cli::Cli::parse();
    match args.run() {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            // A run ended by a stop signal exits as the shell reports one (128 + its number).
            let code = e
                .chain()
                .find_map(|c| c.downcast_ref::<vs3d::robot::signals::Interrupted>())
                .map_or(1, |i| i.exit_code());
            std::process::exit(code);
        }
    }
}
