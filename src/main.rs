//! `vs3d` command line: parse, dispatch, report errors once.

mod cli;

use clap::Parser;

fn main() {
    let args = cli::Cli::parse();
    // Printing never panics (a closed pipe, a full disk): see `cli::out`.
    let code = match args.run() {
        Ok(code) => code,
        Err(e) => {
            cli::out::stderr(format_args!("error: {e:#}\n"));
            1
        }
    };
    std::process::exit(cli::out::exit_code(code));
}
